"""GUI panels (viser handles only, no logic): built once, shared by every browser tab."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..keypoints import KEYPOINT_TYPES
from ..refine import REFINE_MODES
from ..types import DecodeParams
from .colors import COLOR_MODES
from .images import HEATMAP_CHOICES
from .scene_layers import STYLES
from .sources import MODES, NUM_VIEWS
from .state import RANKINGS

NO_FILE = "(choose a file)"
PREDICTION_SOURCES = ("network", "oracle (ground truth)")


def tolerance_label(d: float, theta: float) -> str:
    return f"{d * 100:.0f} cm / {theta:.0f} deg"


@dataclass
class Panels:
    status: object
    # source
    gen_mode: object
    gen_seed: object
    gen_view: object
    new_scene: object
    file: object
    refresh_files: object
    upload: object
    source_info: object
    # KGN
    pred_source: object
    threshold: object
    topk: object
    kpt_type: object
    solver: object
    solver_note: object
    orientation: object
    depth_refine: object
    rank: object
    timing: object
    # display
    show_cloud: object
    show_camera: object
    show_pred: object
    show_gt: object
    show_ref: object
    color_by: object
    style: object
    gt_max: object
    legend: object
    # metrics
    tolerance: object
    metrics: object
    # images
    show_gt_kpts: object
    keypoint_image: object
    heatmap_choice: object
    heatmap_image: object
    # selection
    details: object
    clear_selection: object
    # recording
    record: object
    record_path: object
    serve_web: object
    web_link: object
    # ablation (every keypoint type x solver pair on the current frame)
    ablate_run: object
    ablate_table: object
    ablate_chart: object
    ablate_pair: object
    ablate_apply: object


def build_panels(server, params: DecodeParams, solvers: list[str], note: str, tolerances, files: list[str],
                 image_size: tuple[int, int] = (640, 480)) -> Panels:
    gui = server.gui
    gui.configure_theme(control_width="large", dark_mode=False, show_logo=False)
    status = gui.add_markdown("**KGN viewer** &mdash; starting&hellip;")
    blank = np.full((image_size[1] // 2, image_size[0] // 2, 3), 235, np.uint8)

    with gui.add_folder("Source"):
        gen_mode = gui.add_dropdown("Generator", MODES, initial_value=MODES[0])
        gen_seed = gui.add_number("Seed", initial_value=0, min=0, max=10**6, step=1)
        gen_view = gui.add_slider("Camera view", min=0, max=NUM_VIEWS - 1, step=1, initial_value=0)
        new_scene = gui.add_button("New scene (next seed)")
        file = gui.add_dropdown("File", (NO_FILE, *files), initial_value=NO_FILE)
        refresh_files = gui.add_button("Refresh file list")
        upload = gui.add_upload_button(
            "Upload RGB-D file", mime_type="*/*",
            hint=".npz, .rrd, or a KGN demo / png+depth set as .zip",
        )
        source_info = gui.add_markdown("")

    with gui.add_folder("KGN"):
        pred_source = gui.add_dropdown("Predictions from", PREDICTION_SOURCES, initial_value=PREDICTION_SOURCES[0])
        threshold = gui.add_slider("Center threshold", min=0.01, max=0.99, step=0.01, initial_value=params.threshold)
        topk = gui.add_slider("Top-k", min=1, max=300, step=1, initial_value=params.topk)
        kpt_type = gui.add_dropdown("Keypoint type", KEYPOINT_TYPES, initial_value=params.keypoint_type)
        solver = gui.add_dropdown("PnP solver", tuple(solvers), initial_value=params.solver)
        solver_note = gui.add_markdown(note)
        orientation = gui.add_checkbox("Orientation check", initial_value=params.orientation_check)
        depth_refine = gui.add_dropdown("Depth refinement", REFINE_MODES, initial_value=params.depth_refine)
        rank = gui.add_dropdown("Ranking", RANKINGS, initial_value=params.rank)
        timing = gui.add_markdown("")

    with gui.add_folder("Display"):
        show_cloud = gui.add_checkbox("Point cloud", initial_value=True)
        show_camera = gui.add_checkbox("Camera", initial_value=True)
        show_pred = gui.add_checkbox("Predicted grippers", initial_value=True)
        show_gt = gui.add_checkbox("Ground-truth grippers", initial_value=False)
        show_ref = gui.add_checkbox("Reference predictions", initial_value=True)
        color_by = gui.add_dropdown("Colour by", COLOR_MODES, initial_value="score")
        style = gui.add_dropdown("Gripper style", STYLES, initial_value="light")
        gt_max = gui.add_slider("Ground truth drawn (max)", min=0, max=3000, step=50, initial_value=300)
        legend = gui.add_markdown("")

    # Right-hand docked panel: what the user looks at while moving the controls.
    side = gui.add_panel()
    with side.add_tab("Images"):
        show_gt_kpts = gui.add_checkbox("Ground-truth keypoints", initial_value=True)
        keypoint_image = gui.add_image(blank, label="keypoints: predicted (coloured), ground truth (blue)", format="jpeg")
        heatmap_choice = gui.add_dropdown("Heatmap", HEATMAP_CHOICES, initial_value=HEATMAP_CHOICES[0])
        heatmap_image = gui.add_image(blank, label="center heatmap", format="jpeg")
    with side.add_tab("Metrics"):
        tol_labels = tuple(tolerance_label(d, t) for d, t in tolerances)
        tolerance = gui.add_dropdown("Tolerance", tol_labels, initial_value=tol_labels[0])
        metrics = gui.add_markdown("")
    with side.add_tab("Selected grasp"):
        details = gui.add_markdown("Click a predicted gripper in the 3D view.")
        clear_selection = gui.add_button("Clear selection")
    with side.add_tab("Ablation"):
        ablate_run = gui.add_button("Run every keypoint x solver pair on this frame")
        ablate_table = gui.add_markdown("Decodes the cached network outputs once per valid pair.")
        ablate_chart = gui.add_image(blank, label="GSR / GCR / OSR per pair (averaged over tolerances)", format="png")
        ablate_pair = gui.add_dropdown("Jump to pair", ("(run the ablation first)",))
        ablate_apply = gui.add_button("Use this pair")
    side.dock_right()
    side.set_width(420)
    server.gui.main_panel.dock_left()

    with gui.add_folder("Recording (rerun)", expand_by_default=False):
        record = gui.add_checkbox("Record to .rrd", initial_value=False)
        record_path = gui.add_markdown("not recording")
        serve_web = gui.add_checkbox("Serve rerun web viewer", initial_value=False)
        web_link = gui.add_markdown("")

    return Panels(
        status, gen_mode, gen_seed, gen_view, new_scene, file, refresh_files, upload, source_info,
        pred_source, threshold, topk, kpt_type, solver, solver_note, orientation, depth_refine, rank, timing,
        show_cloud, show_camera, show_pred, show_gt, show_ref, color_by, style, gt_max, legend,
        tolerance, metrics, show_gt_kpts, keypoint_image, heatmap_choice, heatmap_image,
        details, clear_selection, record, record_path, serve_web, web_link,
        ablate_run, ablate_table, ablate_chart, ablate_pair, ablate_apply,
    )
