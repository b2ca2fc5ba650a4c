"""Reference predictions: the original KGN implementation's grasps stored with a demo frame.

The KGN demo loader (kgn_viz.io.frames) puts them in ``frame.reference`` (``grasp_pose_pred_cam``,
``widths``, ``reproj_errors``, ``center_scores``); the app, the recordings and
``evaluate.real_frame_report`` read them through :func:`reference_grasps`.
"""

from __future__ import annotations

import numpy as np

from kgn_viz.keypoints import orientation_class, project_centers, project_keypoints
from kgn_viz.types import Grasps, RGBDFrame

# A stored grasp without a width is drawn fully open: gripper.PANDA_MAX_WIDTH (tested equal;
# not imported, as kgn_viz.gripper pulls in trimesh and kgn_viz.io.frames re-exports this module).
REFERENCE_WIDTH = 0.08


def reference_grasps(frame: RGBDFrame, kpt_type: str = "box") -> Grasps | None:
    """``frame.reference`` as :class:`~kgn_viz.types.Grasps`, or None when it has none.

    Keypoints, centers and orientation classes are the projections of the stored poses with
    ``frame.K``; scores are ``center_scores``; missing widths are ``REFERENCE_WIDTH`` and
    other missing per-grasp arrays NaN.
    """
    ref = frame.reference or {}
    if "grasp_pose_pred_cam" not in ref:
        return None
    poses = np.asarray(ref["grasp_pose_pred_cam"], dtype=np.float64).reshape(-1, 4, 4)
    n = len(poses)

    def col(key, missing=np.nan):
        return np.asarray(ref[key], dtype=np.float64).reshape(n) if key in ref else np.full(n, missing)

    kpts = project_keypoints(poses, frame.K, kpt_type) if n else np.zeros((0, 4, 2))
    return Grasps(
        poses=poses, widths=np.nan_to_num(col("widths", REFERENCE_WIDTH), nan=REFERENCE_WIDTH),
        scores=col("center_scores"),
        classes=orientation_class(kpts).astype(int) if n else np.zeros(0, int),
        reproj_errors=col("reproj_errors"), keypoints=kpts,
        centers=project_centers(poses, frame.K) if n else np.zeros((0, 2)),
        counts={"shown": n},
    )
