"""Keypoint type x PnP solver ablation: on the network, and on noisy ground-truth keypoints.

Network mode runs the network once per view (the expensive part), then decodes the
cached ``RawOutputs`` with every valid (keypoint type, solver) pair; only decoding and
PnP change between pairs, so the grid costs one forward per view.

Oracle mode needs no network: each ground-truth grasp's keypoints are projected
exactly, Gaussian pixel noise is added (fixed seed), and every solver recovers the
pose. That isolates the keypoint-geometry / PnP effect from the network's errors.

Aggregation over views is pooled (micro, ``kgn_viz.rates.Pool``, shared with
``kgn_viz.evaluate.views``): GSR = all matched predictions / all predictions, GCR = all matched
GT grasps / all GT grasps, OSR = all objects with a matched prediction / all objects with
GT. The "avg" columns average over the three tolerances, as in the paper's ablation figure.

- grid.py: the pairs; rows.py: AblationRow and its accumulator
- network.py / oracle.py: the two sweeps; report.py: Markdown and CSV
- plots.py: matplotlib charts; rerun_log.py: the rerun recording
"""

from kgn_viz.ablation.grid import DEFAULT_NOISE_PX, ORACLE_MAX_GRASPS, PAPER_SOLVERS, Pair, grid
from kgn_viz.ablation.network import NetworkSweep, ablate_frame, gt_forward, run_network
from kgn_viz.ablation.oracle import OracleSweep, pose_errors, run_oracle
from kgn_viz.ablation.plots import plot_rows
from kgn_viz.ablation.report import best_row, read_csv, rows_to_markdown, write_csv
from kgn_viz.ablation.rerun_log import RunningHistory, close_recording, log_rows, open_recording
from kgn_viz.ablation.rows import AblationRow

__all__ = [
    "DEFAULT_NOISE_PX", "ORACLE_MAX_GRASPS", "PAPER_SOLVERS", "Pair", "grid",
    "NetworkSweep", "ablate_frame", "gt_forward", "run_network",
    "OracleSweep", "pose_errors", "run_oracle",
    "plot_rows", "best_row", "read_csv", "rows_to_markdown", "write_csv",
    "RunningHistory", "close_recording", "log_rows", "open_recording", "AblationRow",
]
