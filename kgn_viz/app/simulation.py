"""The app's *Try in simulation*: pybullet trials of shown grasps and their 3D playback.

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
from kgn_viz.synth.scene import SceneDesc
from kgn_viz.synth.shapes import make_mesh
from kgn_viz.trials.world import TrialParams, TrialResult, TrialWorld

NO_SCENE = ("this frame has no simulated scene (only generated frames, or dataset views with a "
            "scene.json beside them, can be tried in simulation)")
HAND_COLOR = (200, 200, 210)
FINGER_COLOR = (70, 70, 80)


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

    # ----------------------------------------------------------------- trials
    def world(self, scene: SimScene) -> TrialWorld:
        key = (scene.desc.name, scene.desc.seed, scene.desc.index, id(scene.desc))
        if self._world is None or self._world_key != key:
            if self._world is not None:
                self._world.close()
            self._world = TrialWorld(scene.desc, self.params)
            self._world_key = key
        return self._world

    def run(self, scene: SimScene, poses_cam: np.ndarray, widths: np.ndarray) -> list[TrialResult]:
        """Trials of camera-frame grasps in the frame's scene (in order)."""
        if not scene.ok:
            raise ValueError(scene.reason or NO_SCENE)
        w = self.world(scene)
        poses = scene.T_world_cam @ np.asarray(poses_cam, float).reshape(-1, 4, 4)
        return [w.run(T, float(wd)) for T, wd in zip(poses, np.asarray(widths, float).reshape(-1))]

    def close(self) -> None:
        self.stop_playback()
        if self._world is not None:
            self._world.close()
            self._world = None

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
        (fhalf, T_left), _, (phalf, T_palm) = collision_boxes(result.opening)  # the boxes the trial simulates
        sc.add_box("/sim/hand/palm", color=HAND_COLOR, dimensions=tuple(2 * phalf), position=tuple(T_palm[:3, 3]))
        cx = float(T_left[0, 3])
        fingers = [sc.add_box(f"/sim/hand/{n}", color=FINGER_COLOR, dimensions=tuple(2 * fhalf), position=(cx, 0.0, 0.0))
                   for n in ("left", "right")]

        def show(k: int) -> None:
            T = result.hand_poses[k]
            hand.wxyz, hand.position = matrix_to_quat_wxyz(T[:3, :3]), T[:3, 3]
            q = float(result.finger_gaps[k]) / 2 + float(fhalf[2])
            fingers[0].position, fingers[1].position = (cx, 0.0, q), (cx, 0.0, -q)
            for h, P in zip(objs, result.object_poses[k]):
                h.wxyz, h.position = matrix_to_quat_wxyz(P[:3, :3]), P[:3, 3]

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
