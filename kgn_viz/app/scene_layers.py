"""3D drawing: point cloud, camera frustum, and gripper layers as batched meshes.

Everything is drawn in the camera frame (OpenCV) under one root node ``/scene`` whose
transform puts the camera into a z-up world (the generator's camera pose when the frame
carries one). Each gripper layer is a handful of batched meshes: grasps are grouped by
open width (quantised into bins, one batched mesh per bin) because one mesh cannot
change width per instance; colours are per instance. Handles are updated in place.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from ..conventions import depth_to_points, invert_pose, matrix_to_quat_wxyz
from ..types import RGBDFrame

STYLES = ("light", "mesh")
BIN_M = {"light": 0.002, "mesh": 0.005}  # width quantisation per style (metres)
MAX_WIDTH_DRAWN = 0.25

# Camera frame (x right, y down, z forward) -> a z-up world looking along +y.
_R_WORLD_FROM_CAM_DEFAULT = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def world_from_camera(frame: RGBDFrame) -> np.ndarray:
    """4x4 camera-to-world transform used for display (z up)."""
    for key in ("T_world_cam", "cam_pose", "world_from_cam", "T_world_camera"):
        T = frame.meta.get(key) if frame.meta else None
        if T is not None:
            T = np.asarray(T, dtype=np.float64)
            if T.shape == (4, 4) and np.all(np.isfinite(T)):
                return T
    for key in ("T_cam_world", "cam_from_world", "extrinsics"):
        T = frame.meta.get(key) if frame.meta else None
        if T is not None:
            T = np.asarray(T, dtype=np.float64)
            if T.shape == (4, 4) and np.all(np.isfinite(T)):
                return invert_pose(T)
    T = np.eye(4)
    T[:3, :3] = _R_WORLD_FROM_CAM_DEFAULT
    return T


def _mesh_for(style: str, width: float):
    from ..gripper import light_gripper, mesh_gripper

    return light_gripper(width) if style == "light" else mesh_gripper(width)


class GripperLayer:
    """One toggleable set of grippers (predicted, ground truth or reference)."""

    def __init__(self, scene, name: str, on_pick: Callable[[int], None] | None = None) -> None:
        self.scene = scene
        self.name = name
        self.root = scene.add_frame(name, show_axes=False)
        self.handles: dict[tuple[str, int], object] = {}
        self.index_map: dict[tuple[str, int], np.ndarray] = {}
        self.on_pick = on_pick
        self.n_drawn = 0

    @property
    def visible(self) -> bool:
        return self.root.visible

    @visible.setter
    def visible(self, v: bool) -> None:
        self.root.visible = bool(v)

    def update(self, poses: np.ndarray, widths: np.ndarray, colors: np.ndarray, style: str) -> None:
        """Draw grasps (camera frame) with per-grasp colours; in-place where bins persist."""
        if style not in STYLES:
            raise ValueError(f"unknown gripper style {style!r}; choose one of {STYLES}")
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        widths = np.asarray(widths, dtype=np.float64).reshape(-1)
        colors = np.asarray(colors, dtype=np.uint8).reshape(-1, 3)
        ok = np.all(np.isfinite(poses.reshape(len(poses), 16)), axis=1) & np.isfinite(widths)
        idx_all = np.nonzero(ok)[0]
        step = BIN_M[style]
        bins = np.round(np.clip(widths[idx_all], 0.0, MAX_WIDTH_DRAWN) / step).astype(int)
        wxyz = matrix_to_quat_wxyz(poses[idx_all, :3, :3]).astype(np.float32)
        pos = poses[idx_all, :3, 3].astype(np.float32)
        keep: set[tuple[str, int]] = set()
        for b in np.unique(bins):
            sel = bins == b
            key = (style, int(b))
            keep.add(key)
            self.index_map[key] = idx_all[sel]
            h = self.handles.get(key)
            if h is None:
                m = _mesh_for(style, b * step)
                h = self.scene.add_batched_meshes_simple(
                    f"{self.name}/{style}_{int(round(b * step * 1000)):03d}mm",
                    np.asarray(m.vertices, dtype=np.float32),
                    np.asarray(m.faces, dtype=np.uint32),
                    batched_wxyzs=wxyz[sel],
                    batched_positions=pos[sel],
                    batched_colors=colors[idx_all[sel]],
                    lod="off" if style == "light" else "auto",
                    cast_shadow=False,
                    receive_shadow=False,
                )
                if self.on_pick is not None:
                    self._bind_click(h, key)
                self.handles[key] = h
            else:
                h.batched_wxyzs = wxyz[sel]
                h.batched_positions = pos[sel]
                h.batched_colors = colors[idx_all[sel]]
        for key in list(self.handles):
            if key not in keep:
                self.handles.pop(key).remove()
                self.index_map.pop(key, None)
        self.n_drawn = int(len(idx_all))

    def _bind_click(self, handle, key) -> None:
        @handle.on_click
        def _(event) -> None:
            ii = event.instance_index
            idx = self.index_map.get(key)
            if ii is None or idx is None or not 0 <= ii < len(idx):
                return
            self.on_pick(int(idx[ii]))

    def clear(self) -> None:
        self.update(np.zeros((0, 4, 4)), np.zeros(0), np.zeros((0, 3)), "light")

    def instance_counts(self) -> dict[str, int]:
        """Scene node name -> instances drawn (what tests compare with the browser)."""
        return {f"{self.name}/{s}_{int(round(b * BIN_M[s] * 1000)):03d}mm": len(i) for (s, b), i in self.index_map.items()}


class SceneLayers:
    """All 3D nodes of the app."""

    def __init__(self, server, on_pick: Callable[[int], None] | None = None) -> None:
        self.server = server
        scene = server.scene
        scene.set_up_direction("+z")
        self.root = scene.add_frame("/scene", show_axes=False)
        self.cloud = None
        self.frustum = None
        self.pred = GripperLayer(scene, "/scene/pred", on_pick=on_pick)
        self.gt = GripperLayer(scene, "/scene/gt")
        self.ref = GripperLayer(scene, "/scene/ref")
        self.selected = None
        self._sel_key = None

    def set_frame(self, frame: RGBDFrame, stride: int = 2, point_size: float = 0.002) -> None:
        """Point cloud and camera frustum of a new frame; re-aims clients' cameras."""
        scene = self.server.scene
        T = world_from_camera(frame)
        self.root.wxyz = matrix_to_quat_wxyz(T[:3, :3])
        self.root.position = T[:3, 3]
        pts, cols = depth_to_points(frame.depth, frame.K, frame.rgb, stride=stride)
        if self.cloud is None:
            self.cloud = scene.add_point_cloud(
                "/scene/cloud", pts, cols, point_size=point_size, precision="float32", point_shading="flat"
            )
        else:
            self.cloud.points = pts
            self.cloud.colors = cols
        W, H = frame.size
        fy = frame.K[1, 1]
        fov = 2.0 * np.arctan2(H / 2.0, fy)
        small = frame.rgb[::4, ::4]
        if self.frustum is not None:
            self.frustum.remove()
        self.frustum = scene.add_camera_frustum(
            "/scene/camera", fov=float(fov), aspect=W / H, scale=0.06, image=small, color=(230, 230, 230),
            thickness=0.002, jpeg_quality=70,
        )
        # Aim at the median of the points from an oblique viewpoint beside and above the
        # frame's camera, so the frustum (and its image) does not cover the scene.
        c_cam = np.median(pts, axis=0).astype(np.float64) if len(pts) else np.array([0.0, 0.0, 0.7])
        look = T[:3, :3] @ c_cam + T[:3, 3]
        v = T[:3, 3] - look
        dist = float(np.linalg.norm(v)) or 0.7
        phi = np.arctan2(v[1], v[0]) + np.radians(40.0)  # beside the camera ...
        el = np.radians(35.0)  # ... and lower than most generator cameras
        eye = look + 0.9 * dist * np.array([np.cos(el) * np.cos(phi), np.cos(el) * np.sin(phi), np.sin(el)])
        self.server.initial_camera.position = eye
        self.server.initial_camera.look_at = look
        for client in self.server.get_clients().values():
            client.camera.position = eye
            client.camera.look_at = look

    def set_selected(self, pose: np.ndarray | None, width: float = 0.0, style: str = "light") -> None:
        """Highlight one grasp (drawn slightly larger, in the selection colour)."""
        from .colors import SELECTED

        if pose is None or not np.all(np.isfinite(pose)):
            if self.selected is not None:
                self.selected.visible = False
            return
        key = (style, round(float(width), 3))
        if self.selected is None or self._sel_key != key:
            if self.selected is not None:
                self.selected.remove()
            m = _mesh_for(style, float(np.clip(width, 0, MAX_WIDTH_DRAWN)))
            self.selected = self.server.scene.add_mesh_simple(
                "/scene/selected", np.asarray(m.vertices, np.float32), np.asarray(m.faces, np.uint32),
                color=tuple(int(c) for c in SELECTED), scale=1.15, cast_shadow=False, receive_shadow=False,
            )
            self._sel_key = key
        self.selected.wxyz = matrix_to_quat_wxyz(pose[:3, :3])
        self.selected.position = pose[:3, 3]
        self.selected.visible = True
