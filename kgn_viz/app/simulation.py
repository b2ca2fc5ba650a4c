"""The app's *Try in simulation*: pybullet trials of shown grasps and their 3D playback.

``SimulationControl`` is the Simulation folder (its buttons, the result text, colouring the
grippers by outcome); ``Simulator`` runs the trials and plays one back.

Trials need the frame's scene (a SceneDesc: shapes, settled poses) and camera pose, so only
generated frames (and dataset views with a scene.json beside them) can be simulated; for any
other frame ``SimScene.reason`` says why not. One TrialWorld per scene is kept, so trying
grasp after grasp does not rebuild the physics.

Playback draws, under ``/sim`` in the world frame (the display root ``/scene`` is the
camera in that same world), the hand as its three collision boxes (palm and finger pads, the
boxes the trial simulates) and every object as its mesh, and moves them through the
recorded poses in a background thread at real time.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np

from kgn_viz.conventions import matrix_to_quat_wxyz
from kgn_viz.gripper import collision_boxes
from kgn_viz.style import TRIAL_FINGER_COLOR, TRIAL_HAND_COLOR
from kgn_viz.synth.scene import SceneDesc
from kgn_viz.synth.shapes import make_mesh
from kgn_viz.trials.world import TrialParams, TrialResult, TrialWorld
from kgn_viz.app import text
from kgn_viz.app.callbacks import Callbacks
from kgn_viz.app.panels import DisplayPanel, SimulationTab
from kgn_viz.app.recording_control import RecordingControl
from kgn_viz.app.render import Renderer
from kgn_viz.app.sources import SceneSources
from kgn_viz.app.state import AppState

NO_SCENE = ("this frame has no simulated scene (only generated frames, or dataset views with a "
            "scene.json beside them, can be tried in simulation)")


@dataclass
class SimScene:
    """What a frame needs for trials: its scene and camera pose, or the reason it has none."""

    desc: SceneDesc | None
    T_world_cam: np.ndarray | None
    reason: str = ""

    @property
    def ok(self) -> bool:
        return self.desc is not None and self.T_world_cam is not None


class Simulator:
    """Runs trials for the app (one cached TrialWorld per scene) and plays one back in viser."""

    def __init__(self, server, params: TrialParams = TrialParams(), speed: float = 1.0) -> None:
        self.server = server
        self.params = params
        self.speed = speed
        self._world: TrialWorld | None = None
        self._world_key = None
        self._play_id = 0
        self._play_lock = threading.Lock()
        self.playing = threading.Event()  # set while a playback runs (tests wait on it)
        self.played_samples = 0  # samples shown by the last playback
        self.gripper = None  # the Robot folder's GripperModel: the trial hand's boxes and stroke (None: the Panda's)

    # ----------------------------------------------------------------- trials
    def world(self, scene: SimScene) -> TrialWorld:
        key = (scene.desc.name, scene.desc.seed, scene.desc.index, id(scene.desc), self.gripper)
        if self._world is None or self._world_key != key:
            if self._world is not None:
                self._world.close()
            self._world = TrialWorld(scene.desc, self.params, self.gripper)
            self._world_key = key
        return self._world

    def run(self, scene: SimScene, poses_cam: np.ndarray, widths: np.ndarray) -> list[TrialResult]:
        """Trials of camera-frame grasps in the frame's scene (in order)."""
        if not scene.ok:
            raise ValueError(scene.reason or NO_SCENE)
        w = self.world(scene)
        poses = scene.T_world_cam @ np.asarray(poses_cam, float).reshape(-1, 4, 4)
        return [w.run(pose, float(wd)) for pose, wd in zip(poses, np.asarray(widths, float).reshape(-1))]

    def set_params(self, params: TrialParams) -> None:
        """New trial constants (the Physics dropdown): the cached world is rebuilt on the next trial."""
        self.params = params
        self._drop_world()

    def _drop_world(self) -> None:
        if self._world is not None:
            self._world.close()
            self._world = None

    def close(self) -> None:
        self.stop_playback()
        self._drop_world()

    # ----------------------------------------------------------------- playback
    def stop_playback(self) -> None:
        with self._play_lock:
            self._play_id += 1

    def clear(self) -> None:
        self.stop_playback()
        try:
            self.server.scene.remove_by_name("/sim")
        except Exception:  # nothing drawn yet
            pass

    def play(self, scene: SimScene, result: TrialResult, background: bool = True) -> None:
        """Draw the scene's objects and the hand, then move them through the recorded trial."""
        with self._play_lock:
            self._play_id += 1
            pid = self._play_id
        sc = self.server.scene
        root = sc.add_frame("/sim", show_axes=False)
        root.visible = True
        objs = []
        for i, o in enumerate(scene.desc.objects):
            m = make_mesh(o.shape)
            objs.append(sc.add_mesh_simple(
                f"/sim/object_{i}", np.asarray(m.vertices, np.float32), np.asarray(m.faces, np.uint32),
                color=tuple(int(255 * c) for c in o.shape.color), opacity=0.85,
            ))
        hand = sc.add_frame("/sim/hand", show_axes=False)
        # the boxes the trial simulates
        boxes = collision_boxes if self.gripper is None else self.gripper.collision_boxes
        (finger_half, left_pose), _, (palm_half, palm_pose) = boxes(result.opening)
        sc.add_box("/sim/hand/palm", color=TRIAL_HAND_COLOR, dimensions=tuple(2 * palm_half),
                   position=tuple(palm_pose[:3, 3]))
        cx = float(left_pose[0, 3])
        fingers = [sc.add_box(f"/sim/hand/{n}", color=TRIAL_FINGER_COLOR, dimensions=tuple(2 * finger_half),
                              position=(cx, 0.0, 0.0))
                   for n in ("left", "right")]

        def show(k: int) -> None:
            hand_pose = result.hand_poses[k]
            hand.wxyz, hand.position = matrix_to_quat_wxyz(hand_pose[:3, :3]), hand_pose[:3, 3]
            q = float(result.finger_gaps[k]) / 2 + float(finger_half[2])
            fingers[0].position, fingers[1].position = (cx, 0.0, q), (cx, 0.0, -q)
            for h, object_pose in zip(objs, result.object_poses[k]):
                h.wxyz, h.position = matrix_to_quat_wxyz(object_pose[:3, :3]), object_pose[:3, 3]

        def loop() -> None:
            self.playing.set()
            try:
                t0 = time.perf_counter()
                n = 0
                for k, t in enumerate(result.times):
                    if pid != self._play_id:
                        return
                    wait = t / self.speed - (time.perf_counter() - t0)
                    if wait > 0:
                        time.sleep(wait)
                    elif k not in (0, len(result.times) - 1) and wait < -0.05:
                        continue  # behind real time: skip samples rather than fall further behind
                    with self.server.atomic():
                        show(k)
                    n += 1
                self.played_samples = n
            finally:
                self.playing.clear()

        if len(result.times) == 0:
            return
        with self.server.atomic():
            show(0)
        if background:
            threading.Thread(target=loop, name="kgn-sim-play", daemon=True).start()
        else:
            loop()


class SimulationControl:
    """The Simulation folder: ``scene`` is the shown frame's SimScene, ``last_trial`` the last
    TrialResult played back; the outcomes of *Try all shown* go to the state."""

    def __init__(self, server, state: AppState, tab: SimulationTab, display: DisplayPanel, sources: SceneSources,
                 callbacks: Callbacks, renderer: Renderer, recording: RecordingControl) -> None:
        self.state, self.tab, self.display, self.sources = state, tab, display, sources
        self.callbacks, self.renderer, self.recording = callbacks, renderer, recording
        self.simulator = Simulator(server)
        self.scene = SimScene(None, None, NO_SCENE)
        self.last_trial: TrialResult | None = None

    def bind(self) -> None:
        self.tab.try_selected.on_click(self.callbacks.locked(lambda _e: self.try_selected()))
        self.tab.try_all.on_click(self.callbacks.locked(lambda _e: self.try_all()))
        self.tab.physics.on_update(self.callbacks.locked(lambda _e: self.set_physics(self.tab.physics.value)))

    def set_physics(self, name: str) -> None:
        """The Physics dropdown: later trials run at that setting (kgn_viz.trials.PHYSICS)."""
        with self.state.lock:
            self.simulator.set_params(TrialParams.physics(name))

    def _physics_note(self) -> str:
        """The physics these outcomes ran at (set_physics applies the dropdown under the same lock)."""
        return f"\n\nPhysics: {self.tab.physics.value}."

    def _check_scene(self) -> None:
        if not self.scene.ok:
            raise ValueError(f"cannot simulate: {self.scene.reason}")

    def try_selected(self, background: bool = True) -> TrialResult:
        """*Try in simulation*: run the selected grasp in pybullet and play it back."""
        with self.state.lock:
            sel = self.state.selected
            self._check_scene()
            if sel is None:
                raise ValueError("select a grasp first (click a predicted gripper)")
            self.simulator.gripper = self.state.robot.gripper
            r = self.simulator.run(self.scene, sel.pose[None], [sel.width])[0]
            self.last_trial = r
            self.tab.sim_result.content = text.trial_markdown(r, sel.index) + self._physics_note()
            self.recording.log_trial(r, self.scene.desc, f"grasp #{sel.index}")
            self.simulator.play(self.scene, r, background=background)
            return r

    def try_all(self) -> list[TrialResult]:
        """*Try all shown*: every shown grasp in pybullet; grippers coloured by outcome, SSR shown."""
        with self.state.lock:
            s = self.state
            self._check_scene()
            t0 = time.perf_counter()
            self.simulator.gripper = s.robot.gripper
            res = self.simulator.run(self.scene, s.grasps.poses, s.grasps.widths)
            s.set_trial_outcomes([r.outcome for r in res])
            self.tab.sim_result.content = text.ssr_markdown(res, s.metrics, s.tolerance,
                                                            (time.perf_counter() - t0) * 1e3) + self._physics_note()
            with self.callbacks.programmatic():
                self.display.color_by.value = "simulation"
            self.renderer.render(decode=True)
            return res

    def update_scene(self) -> None:
        """A new frame: enable the buttons for frames with a scene, else say why not."""
        f = self.state.frame
        desc = self.sources.scene_of(f) if f is not None else None
        camera_pose = f.camera_pose if f is not None else None
        reason = "" if desc is not None and camera_pose is not None else NO_SCENE
        self.scene = SimScene(desc, camera_pose, reason)
        self.simulator.clear()
        self.tab.try_selected.disabled = self.tab.try_all.disabled = not self.scene.ok
        self.tab.sim_result.content = text.SIM_READY if self.scene.ok else f"Simulation unavailable: {reason}."

    def close(self) -> None:
        self.simulator.close()
