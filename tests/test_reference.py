"""Reference predictions (the original KGN's stored grasps) as Grasps."""

from __future__ import annotations

import numpy as np

from kgn_viz.conventions import DEFAULT_K
from kgn_viz.gripper import PANDA_MAX_WIDTH
from kgn_viz.evaluate.reference import REFERENCE_WIDTH, reference_grasps
from kgn_viz.types import RGBDFrame


def _frame(reference):
    return RGBDFrame(np.zeros((48, 64, 3), np.uint8), np.full((48, 64), 0.7, np.float32), DEFAULT_K.copy(),
                     name="ref", reference=reference)


def test_missing_widths_are_drawn_fully_open():
    assert REFERENCE_WIDTH == PANDA_MAX_WIDTH
    poses = np.tile(np.eye(4), (3, 1, 1))
    poses[:, 2, 3] = 0.6
    g = reference_grasps(_frame({"grasp_pose_pred_cam": poses}))
    assert len(g) == 3 and np.all(g.widths == REFERENCE_WIDTH) and np.all(np.isnan(g.scores))
    g = reference_grasps(_frame({"grasp_pose_pred_cam": poses, "widths": np.array([0.02, np.nan, 0.05])}))
    np.testing.assert_array_equal(g.widths, [0.02, REFERENCE_WIDTH, 0.05])
    assert reference_grasps(_frame(None)) is None
