"""pybullet primitive-shape scenes: settle objects on a table, render RGB-D views, ground truth.

World frame: z up, table top at z = 0 (a 1 x 1 m slab). Camera poses ``T_world_cam`` are
OpenCV frames (x right, y down, z forward); pybullet's OpenGL camera is the OpenCV one
with y and z negated (``OPENGL_FROM_OPENCV``). The projection matrix is built from K so
an off-center principal point renders exactly; pybullet's non-linear depth buffer is
turned into planar z-depth with ``z = far*near / (far - (far-near)*d)``.

Ground truth of a view: each object's closed-form grasp families (kgn_viz.synth.grasp_families)
at a chosen density, moved to the object's settled pose, minus grasps whose gripper
collision volume (kgn_viz.gripper.collision_boxes at the grasp's width, each finger opened
conventions.FINGER_CLEARANCE further, as the hand is executed) hits the table or another
object, then moved into the camera frame. Only grasps whose center projects inside the image
(and in front of the camera) are kept in a view; an object hidden behind another still gets its
in-image grasps.

A scene is fully described by a ``SceneDesc`` (shapes, settled poses, cameras), stored
as scene.json, so ``scene_ground_truth(desc, camera_pose, density)`` rebuilds ground
truth at any density without re-running physics.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np
import pybullet as p

from kgn_viz.conventions import (
    DEFAULT_K, DEFAULT_SIZE, FINGER_CLEARANCE, invert_pose, make_pose, matrix_to_quat_wxyz, project_points,
    quat_wxyz_to_matrix, rotation_from_axis_angle, wxyz_to_xyzw,
)
from kgn_viz.synth.cameras import (
    NUM_VIEWS, CameraSpec, linearize_depth, projection_matrix, sample_cameras, sample_cameras_realistic, view_matrix,
)
from kgn_viz.synth.grasp_families import TRAIN_DENSITY, GraspSet, grasp_families
from kgn_viz.synth import realism as RZ
from kgn_viz.synth.realism import Realism, add_box, sensor_depth
from kgn_viz.gripper import boxes_below_plane
from kgn_viz.gripper import collision_box_arrays
from kgn_viz.synth.shapes import SHAPES, ShapeParams, bounding_radius, make_mesh, sample_shape
from kgn_viz.types import GroundTruth, RGBDFrame

TABLE_SIZE = 1.0
TABLE_THICKNESS = 0.05
TABLE_COLOR = (0.62, 0.60, 0.56)
SINGLE_XY = 0.05  # single mode: object xy uniform in +-5 cm around the table center
MULTI_RADIUS = 0.22  # multi mode: placement disk radius
PLACE_GAP = 0.01  # minimum gap between bounding circles at placement
TIME_STEP = 1.0 / 240.0
# Material of every generated object and the table; kgn_viz.trials.world builds its bodies from
# the same numbers so a trial sees the masses and friction the scene was settled with.
OBJECT_DENSITY = 500.0  # kg/m^3 (~plastic); mass = mesh volume * density
OBJECT_DYNAMICS = dict(lateralFriction=0.8, rollingFriction=0.002, spinningFriction=0.002, linearDamping=0.2, angularDamping=0.4)
TABLE_DYNAMICS = dict(lateralFriction=0.8, rollingFriction=0.002, spinningFriction=0.002)
MAX_SETTLE_STEPS = 960
HOLLOW = ("cylinder", "ring", "semi_sphere")  # need a concave copy for collision queries



@dataclass
class ObjectDesc:
    shape: ShapeParams
    pose: np.ndarray  # (4, 4) settled object pose in the world (object frame: kgn_viz.synth.shapes)

    def to_json(self) -> dict:
        return {"shape": self.shape.to_json(), "pose": self.pose.tolist()}

    @staticmethod
    def from_json(d: dict) -> "ObjectDesc":
        return ObjectDesc(ShapeParams.from_json(d["shape"]), np.array(d["pose"], float))


@dataclass
class SceneDesc:
    name: str
    mode: str
    objects: list[ObjectDesc]
    cameras: list[CameraSpec]
    seed: int = 0
    index: int = 0
    meta: dict = field(default_factory=dict)

    @property
    def object_types(self) -> list[str]:
        return [o.shape.kind for o in self.objects]

    def to_json(self) -> dict:
        return {
            "name": self.name, "mode": self.mode, "seed": self.seed, "index": self.index,
            "objects": [o.to_json() for o in self.objects],
            "cameras": [c.to_json() for c in self.cameras],
            "meta": self.meta,
        }

    @staticmethod
    def from_json(d: dict) -> "SceneDesc":
        return SceneDesc(
            d["name"], d["mode"], [ObjectDesc.from_json(o) for o in d["objects"]],
            [CameraSpec.from_json(c) for c in d["cameras"]], int(d.get("seed", 0)), int(d.get("index", 0)),
            d.get("meta", {}),
        )

    def save(self, path) -> None:
        with open(path, "w") as f:
            json.dump(self.to_json(), f)

    @staticmethod
    def load(path) -> "SceneDesc":
        with open(path) as f:
            return SceneDesc.from_json(json.load(f))



# --------------------------------------------------------------------------- pybullet
_CLIENT: int | None = None


def get_client() -> int:
    """This process's pybullet DIRECT client (connected once, reset between scenes)."""
    global _CLIENT
    if _CLIENT is None or not p.isConnected(_CLIENT):
        _CLIENT = p.connect(p.DIRECT)
    return _CLIENT


def _quat_xyzw(R: np.ndarray) -> list[float]:
    return wxyz_to_xyzw(matrix_to_quat_wxyz(R)).tolist()


def _pose_from_pb(pos, orn) -> np.ndarray:
    R = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
    return make_pose(R, np.array(pos))


def object_mass_inertia(mesh) -> tuple[float, list[float]]:
    """Mass (kg) and principal moments of a generated object's mesh at OBJECT_DENSITY.

    pybullet leaves the inertia of a vertex-list mesh at zero (the body would never move):
    use the mesh's own principal moments (our shapes are axis-aligned in their frame).
    """
    return float(mesh.volume * OBJECT_DENSITY), (np.diag(mesh.moment_inertia) * OBJECT_DENSITY).tolist()


class _World:
    """Bodies of one scene in a pybullet client: table + objects (body id -> object index)."""

    def __init__(self, client: int, table=None) -> None:
        """``table``: a kgn_viz.synth.realism.BoxSpec (top at z = 0), else today's plain 1 x 1 m slab."""
        self.p = p
        self.cid = client
        p.resetSimulation(physicsClientId=client)
        p.setGravity(0, 0, -9.81, physicsClientId=client)
        p.setTimeStep(TIME_STEP, physicsClientId=client)
        if table is not None:
            self.table = add_box(p, client, table, collision=True)
        else:
            half = [TABLE_SIZE / 2, TABLE_SIZE / 2, TABLE_THICKNESS / 2]
            col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client)
            vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=[*TABLE_COLOR, 1], physicsClientId=client)
            self.table = p.createMultiBody(0, col, vis, [0, 0, -TABLE_THICKNESS / 2], physicsClientId=client)
        p.changeDynamics(self.table, -1, physicsClientId=client, **TABLE_DYNAMICS)
        self.bodies: list[int] = []
        self.meshes = []
        self.static: list[int] = []  # surroundings (render only)

    def add_surroundings(self, boxes) -> None:
        self.static += [add_box(self.p, self.cid, b) for b in boxes]

    def add_object(self, shape: ShapeParams, pose: np.ndarray, dynamic: bool) -> int:
        p, cid = self.p, self.cid
        m = make_mesh(shape)
        verts = m.vertices.tolist()
        idx = m.faces.reshape(-1).tolist()
        col = p.createCollisionShape(p.GEOM_MESH, vertices=verts, indices=idx, physicsClientId=cid)
        vis = p.createVisualShape(
            p.GEOM_MESH, vertices=verts, indices=idx, normals=m.vertex_normals.tolist(),
            rgbaColor=[*shape.color, 1], physicsClientId=cid,
        )
        mass, inertia = object_mass_inertia(m)
        b = p.createMultiBody(mass if dynamic else 0.0, col, vis, pose[:3, 3].tolist(), _quat_xyzw(pose[:3, :3]), physicsClientId=cid)
        # Rolling friction + damping so round objects on their side come to rest.
        kw = {"localInertiaDiagonal": inertia} if dynamic else {}
        p.changeDynamics(b, -1, physicsClientId=cid, **OBJECT_DYNAMICS, **kw)
        self.bodies.append(b)
        self.meshes.append(m)
        return b

    def settle(self) -> int:
        """Step until every object is still (or MAX_SETTLE_STEPS); returns steps taken."""
        p, cid = self.p, self.cid
        still = 0
        for step in range(0, MAX_SETTLE_STEPS, 10):
            for _ in range(10):
                p.stepSimulation(physicsClientId=cid)
            v = max(
                max(np.abs(lv).max(), 0.1 * np.abs(av).max())
                for lv, av in (p.getBaseVelocity(b, physicsClientId=cid) for b in self.bodies)
            )
            still = still + 1 if v < 1e-3 else 0  # < 1 mm/s and < 0.01 rad/s
            if still >= 6 and step >= 120:
                return step + 10
        return MAX_SETTLE_STEPS

    def pose(self, i: int) -> np.ndarray:
        return _pose_from_pb(*self.p.getBasePositionAndOrientation(self.bodies[i], physicsClientId=self.cid))

    def set_pose(self, i: int, T: np.ndarray) -> None:
        self.p.resetBasePositionAndOrientation(self.bodies[i], T[:3, 3].tolist(), _quat_xyzw(T[:3, :3]), physicsClientId=self.cid)

    def render(self, cam: CameraSpec, light=None):
        """(rgb uint8 HxWx3, planar depth float32 metres, seg int32 object index / -1).

        ``light``: a kgn_viz.synth.realism.LightSpec, else today's fixed light without shadows."""
        p = self.p
        V = view_matrix(cam.T_world_cam)
        P = projection_matrix(cam.K, cam.width, cam.height)
        kw = light.camera_image_kwargs() if light is not None else {"lightDirection": [0.4, 0.3, 1.0], "shadow": 0}
        # pybullet takes column-major flat matrices.
        _, _, rgba, dbuf, seg = p.getCameraImage(
            cam.width, cam.height, V.T.reshape(-1).tolist(), P.T.reshape(-1).tolist(),
            renderer=p.ER_TINY_RENDERER, physicsClientId=self.cid, **kw,
        )
        rgb = np.asarray(rgba, np.uint8).reshape(cam.height, cam.width, 4)[..., :3].copy()
        depth = linearize_depth(np.asarray(dbuf, np.float32).reshape(cam.height, cam.width))
        seg = np.asarray(seg, np.int32).reshape(cam.height, cam.width)
        lut = np.full(max(self.bodies + [self.table]) + 2, -1, np.int32)
        for i, b in enumerate(self.bodies):
            lut[b] = i
        out = np.full_like(seg, -1)
        ok = (seg >= 0) & (seg < len(lut) - 1)
        out[ok] = lut[seg[ok]]
        return rgb, depth, out


# --------------------------------------------------------------------------- placement
def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)

    return quat_wxyz_to_matrix(q / np.linalg.norm(q))


def _rot(axis, angle) -> np.ndarray:
    return rotation_from_axis_angle(np.asarray(axis, float), np.asarray(angle, float))


def initial_orientation(kind: str, rng: np.random.Generator) -> np.ndarray:
    """Drop orientation (object -> world) that leads to a natural stable pose after settling."""
    tilt = _rot(_unit(rng.normal(size=3)), np.radians(rng.uniform(0, 4)))
    if kind == "cuboid":
        faces = [np.eye(3), _rot([1, 0, 0], np.pi / 2), _rot([0, 1, 0], np.pi / 2)]
        R = faces[rng.integers(3)]
        if rng.random() < 0.5:
            R = _rot([1, 0, 0], np.pi) @ R
    elif kind == "cylinder":
        R = np.eye(3) if rng.random() < 0.6 else _rot([1, 0, 0], np.pi / 2)
    elif kind == "stick":
        R = _rot([1, 0, 0], np.pi / 2)
    elif kind == "sphere":
        R = _random_rotation(rng)
    else:  # ring lies flat, bowl opens upwards
        R = np.eye(3)
    return tilt @ R


AXISYMMETRIC = ("cylinder", "ring", "stick", "semi_sphere")


def _align_roll(T: np.ndarray) -> np.ndarray:
    """Spin an axisymmetric object about its own axis so object +x points as far up as possible.

    The shape (up to mesh facets) does not change, but the first rotational sample of its
    families (phi = 0) then approaches from straight above when the object lies on its
    side: thin sticks keep their top-down grasps at any density.
    """
    a = T[:3, 2]
    up = np.array([0.0, 0.0, 1.0]) - a[2] * a
    if np.linalg.norm(up) < 0.1:  # axis (nearly) vertical: any roll is as good
        return T
    x = _unit(up)
    T = T.copy()
    T[:3, :3] = np.stack([x, np.cross(a, x), a], axis=1)
    return T


def _unit(v):
    return v / np.linalg.norm(v)


def _yaw(angle: float) -> np.ndarray:
    return make_pose(_rot([0, 0, 1], angle), np.zeros(3))


def _drop_pose(mesh, R: np.ndarray, xy, clearance: float = 0.003) -> np.ndarray:
    z = -(mesh.vertices @ R.T)[:, 2].min() + clearance
    return make_pose(R, np.array([xy[0], xy[1], z]))


def _rest_on_table(T: np.ndarray, mesh) -> np.ndarray:
    """Remove pybullet's contact gap/penetration so the lowest vertex is exactly at z = 0."""
    zmin = (mesh.vertices @ T[:3, :3].T + T[:3, 3])[:, 2].min()
    if abs(zmin) < 0.01:  # only on-table objects (not one leaning on another)
        T = T.copy()
        T[2, 3] -= zmin
    return T


def place_xy(radii: list[float], rng: np.random.Generator, radius: float = MULTI_RADIUS, tries: int = 500) -> np.ndarray:
    """Non-overlapping xy positions for bounding circles ``radii`` inside a disk (greedy, rejection)."""
    order = np.argsort(radii)[::-1]  # biggest first
    pos = np.zeros((len(radii), 2))
    placed: list[int] = []
    for i in order:
        for _ in range(tries):
            r = radius * np.sqrt(rng.random())
            a = rng.uniform(0, 2 * np.pi)
            xy = np.array([r * np.cos(a), r * np.sin(a)])
            if all(np.linalg.norm(xy - pos[j]) >= radii[i] + radii[j] + PLACE_GAP for j in placed):
                break
        else:
            radius *= 1.2  # crowded: widen the disk and keep going
        pos[i] = xy
        placed.append(i)
    return pos


def build_scene(
    rng: np.random.Generator,
    mode: str = "single",
    client: int | None = None,
    name: str = "scene",
    n_views: int = NUM_VIEWS,
    K: np.ndarray | None = DEFAULT_K,
    size=DEFAULT_SIZE,
    shapes: list[str] | None = None,
    realism: bool = False,
) -> tuple[SceneDesc, _World]:
    """Sample, drop and settle a scene; returns its description and the live world to render.

    ``realism``: randomised table, surroundings, lights, cameras, sensor depth and wider
    object sizes (kgn_viz.synth.realism), recorded in ``desc.meta["realism"]``; with K or size None
    each camera gets a random common sensor.
    """
    if mode not in ("single", "multi"):
        raise ValueError(f"mode must be 'single' or 'multi', got {mode!r}")
    if shapes is None:
        shapes = [SHAPES[rng.integers(len(SHAPES))]] if mode == "single" else list(SHAPES)
    params = [sample_shape(k, rng, "wide" if realism else "default") for k in shapes]
    radii = [bounding_radius(s) for s in params]
    if mode == "single":
        xy = [rng.uniform(-SINGLE_XY, SINGLE_XY, 2)]
    else:
        xy = place_xy(radii, rng)
    table = RZ.sample_table(rng, max(float(np.hypot(*q)) + r for q, r in zip(xy, radii))) if realism else None
    world = _World(get_client() if client is None else client, table)
    for s, at in zip(params, xy):
        m = make_mesh(s)
        R = initial_orientation(s.kind, rng)
        if mode == "multi":  # random yaw before the drop (single mode yaws after settling)
            R = _rot([0, 0, 1], rng.uniform(0, 2 * np.pi)) @ R
        world.add_object(s, _drop_pose(m, R, at), dynamic=True)
    steps = world.settle()
    objects = []
    for i, s in enumerate(params):
        T = world.pose(i)
        if mode == "single":
            # Random yaw about the vertical and back to the sampled xy: a rotation about z
            # keeps a resting object at rest, so physics need not run again.
            T = _yaw(rng.uniform(0, 2 * np.pi)) @ T
            T[:2, 3] = xy[0]
        if s.kind == "sphere":
            T[:3, :3] = _rot([0, 0, 1], rng.uniform(0, 2 * np.pi))  # symmetric: keep its axis vertical
        elif s.kind in AXISYMMETRIC:
            T = _align_roll(T)
        T = _rest_on_table(T, world.meshes[i])
        world.set_pose(i, T)
        objects.append(ObjectDesc(s, T))
    meta = {"settle_steps": int(steps)}
    if realism:
        cams, names = sample_cameras_realistic(rng, n_views, K, size)
        surround = RZ.sample_surroundings(rng, table, np.array([c.T_world_cam[:3, 3] for c in cams]))
        lights = [RZ.sample_light(rng) for _ in cams]
        sensors = [RZ.depth_sensor.sample_params(rng) for _ in cams]
        seeds = [int(x) for x in rng.integers(2**31, size=len(cams))]
        world.add_surroundings(surround)
        meta["realism"] = RZ.Realism(table, surround, lights, sensors, seeds, names).to_json()
    else:
        cams = sample_cameras(rng, n_views, DEFAULT_K if K is None else K, DEFAULT_SIZE if size is None else size)
    desc = SceneDesc(name, mode, objects, cams, meta=meta)
    return desc, world


def scene_realism(desc: SceneDesc):
    """The scene's kgn_viz.synth.realism.Realism, or None for a clean scene."""
    r = desc.meta.get("realism")
    return Realism.from_json(r) if r else None


def load_world(desc: SceneDesc, client: int | None = None) -> _World:
    """Static bodies of a described scene (to re-render it without physics)."""
    rz = scene_realism(desc)
    world = _World(get_client() if client is None else client, rz.table if rz else None)
    for o in desc.objects:
        world.add_object(o.shape, o.pose, dynamic=False)
    if rz:
        world.add_surroundings(rz.surroundings)
    return world


# --------------------------------------------------------------------------- ground truth
def gripper_boxes_world(poses: np.ndarray, widths: np.ndarray):
    """Collision boxes of grasps: (half (N, B, 3), T_world_box (N, B, 4, 4))."""
    centers, halves = collision_box_arrays(widths)
    Ts = np.broadcast_to(np.eye(4), (*centers.shape[:2], 4, 4)).copy()
    Ts[..., :3, 3] = centers  # boxes are axis-aligned in the gripper frame
    return halves, poses[:, None] @ Ts


def table_collision(poses: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """(N,) True where any gripper collision box reaches below the table top (z < 0)."""
    return boxes_below_plane(poses, widths, (0.0, 0.0, 1.0), 0.0)


def _object_collision(world_grasps: list[GraspSet], desc: SceneDesc, client: int | None) -> list[np.ndarray]:
    """Per object (N_i,) True where a grasp's gripper hits *another* object (pybullet query)."""
    n_obj = len(desc.objects)
    out = [np.zeros(len(g), bool) for g in world_grasps]
    if n_obj < 2 or not any(len(g) for g in world_grasps):
        return out

    cid = get_client() if client is None else client
    # Static collision copies: convex shapes as their hull, hollow ones as concave meshes
    # (a probe in a tube's hole must not collide).
    bodies, boxes_lo, boxes_hi = [], [], []
    for o in desc.objects:
        m = make_mesh(o.shape)
        flags = p.GEOM_FORCE_CONCAVE_TRIMESH if o.shape.kind in HOLLOW else 0
        col = p.createCollisionShape(
            p.GEOM_MESH, vertices=m.vertices.tolist(), indices=m.faces.reshape(-1).tolist(), flags=flags, physicsClientId=cid
        )
        bodies.append(p.createMultiBody(0, col, -1, o.pose[:3, 3].tolist(), _quat_xyzw(o.pose[:3, :3]), physicsClientId=cid))
        v = m.vertices @ o.pose[:3, :3].T + o.pose[:3, 3]
        boxes_lo.append(v.min(0))
        boxes_hi.append(v.max(0))
    box_bodies: dict[tuple, int] = {}
    try:
        for i, g in enumerate(world_grasps):
            if len(g) == 0:
                continue
            half, T = gripper_boxes_world(g.poses, g.widths + 2 * FINGER_CLEARANCE)  # opened, as executed
            ext = np.einsum("nbjk,nbk->nbj", np.abs(T[..., :3, :3]), half)  # world AABB half sizes
            lo, hi = T[..., :3, 3] - ext, T[..., :3, 3] + ext
            for j in range(n_obj):
                if j == i:
                    continue
                cand = np.all((lo <= boxes_hi[j]) & (hi >= boxes_lo[j]), axis=-1)  # (N, B) AABB overlap
                for n, b in zip(*np.nonzero(cand)):
                    if out[i][n]:
                        continue
                    key = tuple(np.round(half[n, b], 5))
                    if key not in box_bodies:
                        bc = p.createCollisionShape(p.GEOM_BOX, halfExtents=list(key), physicsClientId=cid)
                        box_bodies[key] = p.createMultiBody(0, bc, -1, [0, 0, 10], physicsClientId=cid)
                    bb = box_bodies[key]
                    Tb = T[n, b]
                    p.resetBasePositionAndOrientation(bb, Tb[:3, 3].tolist(), _quat_xyzw(Tb[:3, :3]), physicsClientId=cid)
                    if p.getClosestPoints(bb, bodies[j], 0.0, physicsClientId=cid):
                        out[i][n] = True
    finally:
        for b in bodies + list(box_bodies.values()):
            p.removeBody(b, physicsClientId=cid)
    return out


def world_grasps(desc: SceneDesc, density=TRAIN_DENSITY, client: int | None = None) -> list[GraspSet]:
    """Collision-free grasps of every object in the world frame at ``density`` = (n_t, n_r).

    The hand is tested opened as it is executed, each finger FINGER_CLEARANCE beyond the grasp's half
    width: a grasp that only clears the table at its own width (a tilted side grasp of a lying tube) has
    its opened finger in the table when the trial, or a robot, approaches (docs/eval/holds_fifth_rule.txt)."""
    gs = [grasp_families(o.shape, *density).transformed(o.pose) for o in desc.objects]
    gs = [g.subset(~table_collision(g.poses, g.widths + 2 * FINGER_CLEARANCE)) for g in gs]
    hits = _object_collision(gs, desc, client)
    return [g.subset(~h) for g, h in zip(gs, hits)]


def camera_ground_truth(
    grasps: list[GraspSet], object_types: list[str], camera: CameraSpec, in_image: bool = True
) -> GroundTruth:
    """World grasps -> camera-frame GroundTruth, keeping centers that project inside the image."""
    T_cw = invert_pose(camera.T_world_cam)
    poses = np.concatenate([T_cw @ g.poses for g in grasps]) if grasps else np.zeros((0, 4, 4))
    widths = np.concatenate([g.widths for g in grasps]) if grasps else np.zeros(0)
    ids = np.concatenate([np.full(len(g), i) for i, g in enumerate(grasps)]) if grasps else np.zeros(0, int)
    if in_image and len(poses):
        t = poses[:, :3, 3]
        z = t[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u, v = project_points(t, camera.K).T
        keep = (z > 0) & (u >= -0.5) & (u < camera.width - 0.5) & (v >= -0.5) & (v < camera.height - 0.5)
        poses, widths, ids = poses[keep], widths[keep], ids[keep]
    return GroundTruth(poses, widths, ids, list(object_types))


def scene_ground_truth(desc: SceneDesc, camera_pose, density=TRAIN_DENSITY, client: int | None = None) -> GroundTruth:
    """Ground truth of one view of a described scene at any density.

    ``camera_pose`` is a view index into ``desc.cameras`` or a CameraSpec.
    """
    cam = desc.cameras[camera_pose] if isinstance(camera_pose, (int, np.integer)) else camera_pose
    return camera_ground_truth(world_grasps(desc, density, client), desc.object_types, cam)


def render_views(desc: SceneDesc, world: _World, density=TRAIN_DENSITY, client: int | None = None) -> list[RGBDFrame]:
    """Render every camera of a scene and attach its ground truth (camera frame)."""
    wg = world_grasps(desc, density, client if client is not None else world.cid)
    rz = scene_realism(desc)
    frames = []
    for i, cam in enumerate(desc.cameras):
        rgb, depth, seg = world.render(cam, rz.lights[i] if rz else None)
        if rz:
            depth = sensor_depth(depth, rgb, cam.K, rz, i)
        gt = camera_ground_truth(wg, desc.object_types, cam)
        meta = {
            "scene": desc.name, "view": i, "mode": desc.mode, "density": list(density),
            "T_world_cam": cam.T_world_cam.tolist(), "source": "generator",
        }
        if rz:
            meta["sensor"] = rz.sensor_names[i] if rz.sensor_names else ""
            meta["depth_sensor"] = rz.sensors[i].to_json()
        frames.append(RGBDFrame(rgb, depth, cam.K.copy(), gt=gt, seg=seg, name=f"{desc.name}/view_{i}", meta=meta))
    return frames


def scene_rng(seed: int, index: int) -> np.random.Generator:
    """Per-scene RNG from (seed, scene index): output does not depend on the worker count."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), int(index)]))


def generate_scene(
    seed: int, index: int, mode: str = "single", density=TRAIN_DENSITY, name: str | None = None,
    n_views: int = NUM_VIEWS, K: np.ndarray | None = DEFAULT_K, size=DEFAULT_SIZE, client: int | None = None,
    realism: bool = False,
) -> tuple[SceneDesc, list[RGBDFrame]]:
    """One complete scene: description plus rendered views with ground truth.

    ``realism`` randomises the scene (kgn_viz.synth.realism); K / size None then means a random
    common sensor per view."""
    rng = scene_rng(seed, index)
    desc, world = build_scene(rng, mode, client, name or f"scene_{index:05d}", n_views, K, size, realism=realism)
    desc.seed, desc.index = int(seed), int(index)
    desc.meta["density"] = list(density)
    return desc, render_views(desc, world, density, client)
