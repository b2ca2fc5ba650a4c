"""Grasp trials in pybullet: a free-floating hand executes one grasp in a copy of a generated scene.

Protocol (VGN's pybullet protocol, docs/sim_trials.md; every constant is a ``TrialParams`` field):

1. the open hand is placed at a pregrasp ``pregrasp_offset`` back along the approach axis;
   any contact there ends the trial as ``collision_pregrasp``;
2. it moves in along the approach axis in ``approach_step`` steps; contact before or at the
   grasp pose ends it as ``collision_approach``. VGN stops on the first contact and calls it a
   failure, so nothing is pushed before that: the approach is a kinematic sweep (the hand is
   placed at each step and checked for contact) instead of stepped physics;
3. the fingers close under position control at bounded force and the scene is simulated for
   ``close_time``; when no object touches both fingers (or the gap is below
   ``min_gap_fraction`` of the opening) the trial is ``empty``;
4. the hand lifts ``lift_height`` (world up when the approach is more than
   ``vertical_lift_deg`` from pointing straight down, else back along the approach axis) and
   holds for ``hold_time``;
5. ``success`` when that object still touches both fingers and the gap is above
   ``min_gap_fraction`` of the opening; otherwise ``slip``.

The hand: the Panda hand's collision boxes of kgn_viz.gripper (palm box, two finger-pad
boxes whose inner faces are at +-q from the gripper's closing axis), built as one pybullet
multibody whose base frame *is* the KGN gripper frame (origin at the grasp point, 7.3 mm short of the fingertips,
+x approach, z closing). The base is held by a fixed constraint (``hand_max_force``) that is
moved with ``changeConstraint``; the two fingers are prismatic joints along +-z.

Opening: the generator's labels are gripper-agnostic (widths up to 16 cm, the Panda opens
8 cm), so by default the simulated fingers open to the grasp's width plus
``finger_clearance`` on each side, up to ``max_opening`` (18 cm); set ``max_opening`` to
``PANDA_MAX_WIDTH`` for the real Panda stroke (wider grasps then meet the object with the
fingers and end ``collision_approach``). With a ``GripperModel`` (kgn_viz.io.gripper_models) the
hand is that model's boxes and opens at most its stroke.

Objects: the scene's own masses, inertia and friction (kgn_viz.synth.scene constants), settled
poses from scene.json (after ``presettle_time`` of physics, once per scene, resting bodies are
asleep and cost nothing until touched; they are then put back at the exact settled poses),
dynamic, with hollow shapes split into convex wall pieces
(kgn_viz.synth.shapes.wall_boxes) so fingers fit into holes. One ``TrialWorld`` per scene is
built once; every trial starts from a ``restoreState`` of its initial state, so one trial
never changes what another starts from and the same grasp gives the same outcome.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Sequence

import numpy as np
import pybullet as p

from kgn_viz.conventions import FINGER_CLEARANCE, make_pose
from kgn_viz.gripper import collision_boxes
from kgn_viz.io.gripper_models import GripperModel
from kgn_viz.trials import DEFAULT_PHYSICS, PHYSICS
from kgn_viz.synth.scene import (
    OBJECT_DYNAMICS, TABLE_DYNAMICS, TABLE_SIZE, TABLE_THICKNESS, SceneDesc, _pose_from_pb, _quat_xyzw,
    object_mass_inertia,
)
from kgn_viz.synth.shapes import make_mesh, wall_boxes

_URDF_CACHE = Path(tempfile.gettempdir()) / "kgn_viz_trial_urdf"
OUTCOMES = ("success", "empty", "slip", "collision_pregrasp", "collision_approach")


@dataclass(frozen=True)
class TrialParams:
    """Every constant of a trial (SI units). Defaults follow VGN where it documents one."""

    time_step: float = PHYSICS[DEFAULT_PHYSICS][0]  # s per physics step (VGN: 1/240; kgn_viz.trials.PHYSICS)
    solver_iterations: int = PHYSICS[DEFAULT_PHYSICS][1]  # constraint solver iterations per step (VGN: 150)
    contact_erp: float = 0.8  # contact error reduction per step: pybullet's default lets pads sink through sticks
    pregrasp_offset: float = 0.05  # m back along the approach axis (VGN: 5 cm)
    approach_step: float = 0.002  # m per approach step (VGN: 2 mm)
    approach_speed: float = 0.1  # m/s, only for the playback clock of the kinematic approach
    contact_distance: float = 0.0  # m: hand and a body closer than this collide (0 = overlapping)
    touch_distance: float = 0.002  # m: a finger this close to an object holds it (contacts keep a small gap)
    finger_clearance: float = FINGER_CLEARANCE  # m each finger opens beyond the grasp's half width
    max_opening: float = 0.18  # m: finger gap limit of the simulated hand (Panda: 0.08)
    finger_force: float = 20.0  # N per finger (position control force bound)
    finger_speed: float = 0.1  # m/s per finger while closing
    finger_friction: float = 1.0  # lateral friction of the finger pads (pybullet multiplies pairs)
    close_time: float = 0.5  # s simulated while closing (VGN: 0.5 s)
    lift_height: float = 0.1  # m (VGN: 10 cm)
    lift_speed: float = 0.1  # m/s (VGN: 0.1 m/s)
    hold_time: float = 1.0  # s held at the top
    vertical_lift_deg: float = 60.0  # approach more than this from straight down: lift world-up
    hand_max_force: float = 300.0  # N of the fixed constraint that carries the hand (VGN: 300)
    min_gap_fraction: float = 0.1  # of this trial's opening; a closed hand below it holds nothing
    wall_sections: int = 16  # boxes around the axis of a tube or bowl wall (the mesh has 32)
    presettle_time: float = 2.5  # s simulated once per scene so resting objects fall asleep (Bullet: 2 s)
    hand_mass: float = 0.6  # kg (palm); the constraint carries it
    finger_mass: float = 0.02  # kg per finger
    record_every: int = 4  # physics steps per recorded playback sample

    def __post_init__(self) -> None:
        for k in ("time_step", "approach_step", "approach_speed", "finger_force", "finger_speed", "lift_speed", "max_opening"):
            if not getattr(self, k) > 0:
                raise ValueError(f"TrialParams.{k} must be > 0, got {getattr(self, k)!r}")
        if self.solver_iterations < 1 or self.record_every < 1:
            raise ValueError("TrialParams.solver_iterations and record_every must be >= 1")

    def steps(self, seconds: float) -> int:
        return max(1, int(round(seconds / self.time_step)))

    @classmethod
    def physics(cls, name: str, **kw) -> "TrialParams":
        """The defaults with a named physics setting (kgn_viz.trials.PHYSICS); a clear error for an unknown name."""
        if name not in PHYSICS:
            raise ValueError(f"unknown trial physics {name!r}: choose one of {', '.join(PHYSICS)}")
        dt, it = PHYSICS[name]
        return cls(time_step=dt, solver_iterations=it, **kw)


@dataclass
class TrialResult:
    """Outcome of one trial plus its recorded motion (world frame) for playback."""

    outcome: str  # one of OUTCOMES
    opening: float  # m, finger gap the hand opened to
    gap: float  # m, finger gap at the end (opening when the hand never closed)
    object_index: int  # object held between the fingers after closing (-1: none)
    contact_body: str  # what was hit on a collision outcome ("table", "object 2"), else ""
    times: np.ndarray  # (S,) s, playback clock
    phases: list[str]  # (S,) "pregrasp" | "approach" | "close" | "lift" | "hold"
    hand_poses: np.ndarray  # (S, 4, 4) T_world_gripper (KGN gripper frame)
    finger_gaps: np.ndarray  # (S,) m
    object_poses: np.ndarray  # (S, n_objects, 4, 4)
    sim_steps: int = 0
    wall_ms: float = 0.0
    gripper: GripperModel | None = None  # the hand whose boxes ran (None: the Panda's), for playback and recordings

    @property
    def success(self) -> bool:
        return self.outcome == "success"


@dataclass
class _SampleBuffer:
    times: list = field(default_factory=list)
    phases: list = field(default_factory=list)
    hand: list = field(default_factory=list)
    gaps: list = field(default_factory=list)
    objects: list = field(default_factory=list)


def _boxes_urdf(boxes, mass: float, inertia: list[float]) -> Path:
    """A one-link URDF whose collision is the given boxes (cached by content in the temp folder)."""
    cols = []
    for h, T in boxes:
        rpy = _rpy(T[:3, :3])
        cols.append(
            f'<collision><origin xyz="{T[0, 3]:.7f} {T[1, 3]:.7f} {T[2, 3]:.7f}" rpy="{rpy[0]:.7f} {rpy[1]:.7f} {rpy[2]:.7f}"/>'
            f'<geometry><box size="{2 * h[0]:.7f} {2 * h[1]:.7f} {2 * h[2]:.7f}"/></geometry></collision>\n'
        )
    ixx, iyy, izz = inertia
    text = (
        '<?xml version="1.0"?><robot name="object"><link name="base"><inertial><origin xyz="0 0 0"/>'
        f'<mass value="{mass:.9g}"/><inertia ixx="{ixx:.9g}" iyy="{iyy:.9g}" izz="{izz:.9g}" ixy="0" ixz="0" iyz="0"/>'
        "</inertial>\n" + "".join(cols) + "</link></robot>\n"
    )
    path = _URDF_CACHE / f"{hashlib.sha1(text.encode()).hexdigest()[:16]}.urdf"
    if not path.is_file():
        _URDF_CACHE.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        tmp.replace(path)  # atomic: parallel workers may write the same file
    return path


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    """URDF roll-pitch-yaw (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    pitch = float(np.arcsin(np.clip(-R[2, 0], -1.0, 1.0)))
    if abs(np.cos(pitch)) < 1e-9:  # gimbal lock: put everything in yaw
        return 0.0, pitch, float(np.arctan2(-R[0, 1], R[1, 1]))
    return float(np.arctan2(R[2, 1], R[2, 2])), pitch, float(np.arctan2(R[1, 0], R[0, 0]))


class TrialWorld:
    """One scene in its own pybullet DIRECT client, ready to run any number of trials.

    ``objects`` is a list of (ShapeParams, T_world_object); the table is the generator's
    1 x 1 m slab with its top at z = 0.
    """

    def __init__(self, desc: SceneDesc, params: TrialParams = TrialParams(), gripper: GripperModel | None = None) -> None:
        # A gripper model gives the hand its boxes and its real stroke (fingers open at most that far);
        # None: the Panda's boxes opened up to params.max_opening (the gripper-agnostic labels).
        if gripper is not None:
            params = replace(params, max_opening=min(params.max_opening, gripper.stroke))
        self.params = params
        self.gripper = gripper
        self.desc = desc
        self.cid = p.connect(p.DIRECT)
        cid = self.cid
        p.setGravity(0, 0, -9.81, physicsClientId=cid)
        p.setPhysicsEngineParameter(
            fixedTimeStep=params.time_step, numSolverIterations=params.solver_iterations,
            contactERP=params.contact_erp, deterministicOverlappingPairs=1, physicsClientId=cid,
        )
        half = [TABLE_SIZE / 2, TABLE_SIZE / 2, TABLE_THICKNESS / 2]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
        self.table = p.createMultiBody(0, col, -1, [0, 0, -TABLE_THICKNESS / 2], physicsClientId=cid)
        p.changeDynamics(self.table, -1, physicsClientId=cid, **TABLE_DYNAMICS)
        self.bodies = [self._add_object(o.shape, o.pose) for o in desc.objects]
        self.hand = self._add_hand()
        self.constraint = p.createConstraint(
            self.hand, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], [0, 0, 2.0], physicsClientId=cid
        )
        # Let the resting objects fall asleep before the first trial: Bullet leaves sleeping
        # bodies out of the solver until something touches them, so the untouched objects of
        # a multi-object scene cost (almost) nothing. Bullet lets a body sleep after 2 s at rest
        # (ACTIVATION_STATE_SLEEP alone does not), so the scene is simulated that long once.
        for b in self.bodies:
            p.changeDynamics(b, -1, activationState=p.ACTIVATION_STATE_ENABLE_SLEEPING, physicsClientId=cid)
        for _ in range(params.steps(params.presettle_time)):
            p.stepSimulation(physicsClientId=cid)
        # Back to the exact settled poses (the drift moved thin sticks off their labels), still asleep.
        for b, o in zip(self.bodies, desc.objects):
            p.resetBasePositionAndOrientation(b, o.pose[:3, 3].tolist(), _quat_xyzw(o.pose[:3, :3]), physicsClientId=cid)
            p.resetBaseVelocity(b, [0, 0, 0], [0, 0, 0], physicsClientId=cid)
            p.changeDynamics(b, -1, activationState=p.ACTIVATION_STATE_SLEEP, physicsClientId=cid)
        self._park_hand()
        self.state = p.saveState(physicsClientId=cid)

    # ----------------------------------------------------------------- building
    def _add_object(self, shape, pose: np.ndarray) -> int:
        cid = self.cid
        boxes = wall_boxes(shape, self.params.wall_sections)
        mass, inertia = object_mass_inertia(make_mesh(shape))
        pos, orn = pose[:3, 3].tolist(), _quat_xyzw(pose[:3, :3])
        if boxes is None:  # convex: the mesh's hull is the shape
            col = p.createCollisionShape(p.GEOM_MESH, vertices=make_mesh(shape).vertices.tolist(), physicsClientId=cid)
            b = p.createMultiBody(mass, col, -1, pos, orn, physicsClientId=cid)
        else:  # createCollisionShapeArray keeps at most 16 children; a URDF link takes any number
            b = p.loadURDF(str(_boxes_urdf(boxes, mass, inertia)), pos, orn, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
        p.changeDynamics(b, -1, localInertiaDiagonal=inertia, physicsClientId=cid, **OBJECT_DYNAMICS)
        return b

    def _add_hand(self) -> int:
        """Palm + two prismatic finger pads in the KGN gripper frame (gripper.collision_boxes)."""
        cid, prm = self.cid, self.params
        boxes = collision_boxes if self.gripper is None else self.gripper.collision_boxes
        (fhalf, T_left), _, (phalf, T_palm) = boxes(prm.max_opening)
        palm = p.createCollisionShape(
            p.GEOM_BOX, halfExtents=phalf.tolist(), collisionFramePosition=T_palm[:3, 3].tolist(), physicsClientId=cid
        )
        # Finger pads in their link frames: inner faces on the link origin, so at z = +-q.
        fingers = [
            p.createCollisionShape(p.GEOM_BOX, halfExtents=fhalf.tolist(), collisionFramePosition=[T_left[0, 3], 0, s * fhalf[2]], physicsClientId=cid)
            for s in (1.0, -1.0)
        ]
        hand = p.createMultiBody(
            prm.hand_mass, palm, -1, [0, 0, 2.0], [0, 0, 0, 1],
            linkMasses=[prm.finger_mass] * 2,
            linkCollisionShapeIndices=fingers,
            linkVisualShapeIndices=[-1, -1],
            linkPositions=[[0, 0, 0], [0, 0, 0]],
            linkOrientations=[[0, 0, 0, 1]] * 2,
            linkInertialFramePositions=[[0, 0, 0]] * 2,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * 2,
            linkParentIndices=[0, 0],
            linkJointTypes=[p.JOINT_PRISMATIC] * 2,
            linkJointAxis=[[0, 0, 1], [0, 0, -1]],  # left finger opens to +z, right to -z
            physicsClientId=cid,
        )
        for j in (-1, 0, 1):
            p.changeDynamics(hand, j, lateralFriction=prm.finger_friction, physicsClientId=cid)
        return hand

    def _park_hand(self) -> None:
        self._place_hand(make_pose(np.eye(3), np.array([0.0, 0.0, 2.0])), self.params.max_opening)

    # ----------------------------------------------------------------- hand
    def _place_hand(self, T: np.ndarray, opening: float) -> None:
        cid = self.cid
        pos, orn = T[:3, 3].tolist(), _quat_xyzw(T[:3, :3])
        p.resetBasePositionAndOrientation(self.hand, pos, orn, physicsClientId=cid)
        p.resetBaseVelocity(self.hand, [0, 0, 0], [0, 0, 0], physicsClientId=cid)
        for j in (0, 1):
            p.resetJointState(self.hand, j, opening / 2, 0.0, physicsClientId=cid)
        self._hold_hand(T)
        self._drive_fingers(opening / 2)

    def _hold_hand(self, T: np.ndarray, orn: list[float] | None = None) -> None:
        """Move the constraint that carries the hand to T (``orn``: T's quaternion, if known)."""
        p.changeConstraint(
            self.constraint, T[:3, 3].tolist(), orn or _quat_xyzw(T[:3, :3]), maxForce=self.params.hand_max_force,
            physicsClientId=self.cid,
        )

    def _drive_fingers(self, target: float) -> None:
        for j in (0, 1):
            p.setJointMotorControl2(
                self.hand, j, p.POSITION_CONTROL, targetPosition=target, force=self.params.finger_force,
                maxVelocity=self.params.finger_speed, physicsClientId=self.cid,
            )

    def _gap(self) -> float:
        return float(sum(p.getJointState(self.hand, j, physicsClientId=self.cid)[0] for j in (0, 1)))

    def _hand_pose(self) -> np.ndarray:
        return _pose_from_pb(*p.getBasePositionAndOrientation(self.hand, physicsClientId=self.cid))

    def _object_poses(self) -> np.ndarray:
        return np.array([
            _pose_from_pb(*p.getBasePositionAndOrientation(b, physicsClientId=self.cid)) for b in self.bodies
        ]).reshape(len(self.bodies), 4, 4)

    def _touching(self, body: int, link: int | None = None) -> bool:
        """Collision test (whole hand, contact_distance) or touch test (one finger, touch_distance)."""
        kw = {} if link is None else {"linkIndexB": link}
        d = self.params.contact_distance if link is None else self.params.touch_distance
        return bool(p.getClosestPoints(body, self.hand, d, physicsClientId=self.cid, **kw))

    def _hand_contact(self) -> str:
        """What the hand touches now ("" for nothing): the table or an object."""
        if self._touching(self.table):
            return "table"
        for i, b in enumerate(self.bodies):
            if self._touching(b):
                return f"object {i}"
        return ""

    def _held_object(self) -> int:
        """Index of an object touching both finger pads, -1 if none."""
        for i, b in enumerate(self.bodies):
            if self._touching(b, 0) and self._touching(b, 1):
                return i
        return -1

    # ----------------------------------------------------------------- trial
    def run(self, T_world_grasp: np.ndarray, width: float) -> TrialResult:
        """Execute one grasp (KGN gripper frame in the world, open width in metres)."""
        t0 = time.perf_counter()
        prm, cid = self.params, self.cid
        T_grasp = np.asarray(T_world_grasp, float)
        if T_grasp.shape != (4, 4) or not np.all(np.isfinite(T_grasp)):
            raise ValueError(f"grasp pose must be a finite 4 x 4 matrix, got shape {T_grasp.shape}")
        if not np.isfinite(width) or width < 0:
            raise ValueError(f"grasp width must be a finite non-negative number of metres, got {width!r}")
        p.restoreState(self.state, physicsClientId=cid)
        opening = float(min(width + 2 * prm.finger_clearance, prm.max_opening))
        rec = _SampleBuffer()
        clock = [0.0]
        steps = [0]

        def record(phase: str) -> None:
            rec.times.append(clock[0])
            rec.phases.append(phase)
            rec.hand.append(self._hand_pose())
            rec.gaps.append(self._gap())
            rec.objects.append(self._object_poses())

        def finish(outcome: str, gap: float, held: int = -1, contact: str = "") -> TrialResult:
            res = TrialResult(
                outcome, opening, gap, held, contact, np.array(rec.times), rec.phases, np.array(rec.hand),
                np.array(rec.gaps), np.array(rec.objects).reshape(len(rec.times), len(self.bodies), 4, 4),
                steps[0], (time.perf_counter() - t0) * 1e3, self.gripper,
            )
            self._park_hand()
            return res

        orn = _quat_xyzw(T_grasp[:3, :3])  # the hand never turns: one quaternion for the whole trial

        def simulate(n: int, phase: str, target_of=None) -> None:
            for k in range(n):
                if target_of is not None:
                    self._hold_hand(target_of(k + 1), orn)
                p.stepSimulation(physicsClientId=cid)
                steps[0] += 1
                clock[0] += prm.time_step
                if (k + 1) % prm.record_every == 0 or k == n - 1:
                    record(phase)

        # 1. pregrasp
        approach = T_grasp[:3, 0]
        T_pre = T_grasp.copy()
        T_pre[:3, 3] -= prm.pregrasp_offset * approach
        self._place_hand(T_pre, opening)
        record("pregrasp")
        hit = self._hand_contact()
        if hit:
            return finish("collision_pregrasp", opening, contact=hit)
        # 2. approach: kinematic sweep, stop on the first contact
        n_app = max(1, int(np.ceil(prm.pregrasp_offset / prm.approach_step)))
        for k in range(1, n_app + 1):
            T = T_grasp.copy()
            T[:3, 3] -= prm.pregrasp_offset * (1 - k / n_app) * approach
            p.resetBasePositionAndOrientation(self.hand, T[:3, 3].tolist(), orn, physicsClientId=cid)
            clock[0] += prm.pregrasp_offset / n_app / prm.approach_speed
            record("approach")
            hit = self._hand_contact()
            if hit:
                return finish("collision_approach", opening, contact=hit)
        self._place_hand(T_grasp, opening)
        # 3. close
        self._drive_fingers(0.0)
        simulate(prm.steps(prm.close_time), "close")
        gap = self._gap()
        held = self._held_object()
        if held < 0 or gap <= prm.min_gap_fraction * opening:
            return finish("empty", gap)
        # 4. lift, then hold
        down = np.array([0.0, 0.0, -1.0])
        angle = np.degrees(np.arccos(np.clip(approach @ down, -1.0, 1.0)))
        lift_dir = np.array([0.0, 0.0, 1.0]) if angle > prm.vertical_lift_deg else -approach
        n_lift = prm.steps(prm.lift_height / prm.lift_speed)

        def lifted(k: int) -> np.ndarray:
            T = T_grasp.copy()
            T[:3, 3] += prm.lift_height * min(k / n_lift, 1.0) * lift_dir
            return T

        simulate(n_lift, "lift", lifted)
        simulate(prm.steps(prm.hold_time), "hold")
        gap = self._gap()
        still = self._touching(self.bodies[held], 0) and self._touching(self.bodies[held], 1)
        if still and gap > prm.min_gap_fraction * opening:
            return finish("success", gap, held)
        return finish("slip", gap, held)

    def close(self) -> None:
        if self.cid is not None and p.isConnected(self.cid):
            p.disconnect(self.cid)
        self.cid = None

    def __enter__(self) -> "TrialWorld":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --------------------------------------------------------------------------- per view
def load_scene(view_path: str | Path) -> SceneDesc:
    """The SceneDesc stored next to a view npz (DIR/<scene>/scene.json)."""
    path = Path(view_path).parent / "scene.json"
    if not path.is_file():
        raise FileNotFoundError(f"no scene.json next to {view_path}: only generated frames can be simulated")
    return SceneDesc.load(path)


def trial_view(
    scene: SceneDesc | str | Path,
    poses_cam: np.ndarray,
    widths: np.ndarray,
    T_world_cam: np.ndarray,
    params: TrialParams = TrialParams(),
    gripper: GripperModel | None = None,
) -> list[TrialResult]:
    """Run one trial per grasp of one view (camera-frame poses): a plain function of its inputs.

    ``scene`` is a SceneDesc or the path of a view npz with its scene.json beside it. Builds one
    TrialWorld and closes it, so it can run in any worker process (multiprocessing, Ray).
    """
    desc = scene if isinstance(scene, SceneDesc) else load_scene(scene)
    poses_cam = np.asarray(poses_cam, float).reshape(-1, 4, 4)
    widths = np.asarray(widths, float).reshape(-1)
    if len(widths) != len(poses_cam):
        raise ValueError(f"{len(poses_cam)} grasp poses but {len(widths)} widths")
    poses_world = np.asarray(T_world_cam, float) @ poses_cam
    with TrialWorld(desc, params, gripper) as world:
        return [world.run(T, w) for T, w in zip(poses_world, widths)]


def outcome_counts(results: Sequence[TrialResult]) -> dict[str, int]:
    """{outcome: count} over OUTCOMES (zeros included)."""
    counts = {o: 0 for o in OUTCOMES}
    for r in results:
        counts[r.outcome] += 1
    return counts

