"""GUI panels (viser handles only, no logic): built once, shared by every browser tab.

One builder per folder / tab, each returning a typed dataclass of the handles it made (the
way viser's own examples return handles from ``add_*``); ``build_panels`` lays them out and
returns them all as ``Panels``, one attribute per folder / tab. The KGN panel's number sliders
are built from ``DECODE_SLIDERS``; a typed value is clamped to ``DecodeParams``' own bounds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import viser

from kgn_viz.keypoints import KEYPOINT_TYPES
from kgn_viz.style import COLOR_MODES
from kgn_viz.trials import DEFAULT_PHYSICS, PHYSICS
from kgn_viz.types import DECODE_BOUNDS, DECODE_PRESETS, RANKS, REFINE_MODES, SUCCESS_MODELS, DecodeParams, preset_name
from kgn_viz.app import text
from kgn_viz.app.doctor_panel import DoctorPanel, build_doctor_panel
from kgn_viz.app.recording_source import FramePanel, build_frame_panel
from kgn_viz.app.gripper_panel import ExportPanel, RobotPanel, build_export_panel, build_robot_panel
from kgn_viz.app.images import HEATMAP_CHOICES
from kgn_viz.app.scene_layers import DEFAULT_STYLE, STYLES
from kgn_viz.app.slim_grippers import DRAW_MAX
from kgn_viz.app.sources import MODES
from kgn_viz.app.state import PREDICTION_SOURCES
from kgn_viz.synth.cameras import NUM_VIEWS
from kgn_viz.rates import tolerance_label

NO_FILE = "(choose a file)"
PRESET_HINT = ("hold: the default, grasps to execute (they hold in pybullet and clear real surfaces: docs/holds.md); "
               "coverage: the most grasps and the fastest decode (about 3 x hold's frame rate), fewer of them hold; "
               "hold-fine: hold with "
               "a finer surface test (more grasps hold, a slower decode); paper: the paper's decode; custom: shown "
               "when the sliders match no preset (choosing it changes nothing).")
CUSTOM_PRESET = "custom"  # the dropdown's entry for a decode that matches no preset
PRESET_OPTIONS = (*DECODE_PRESETS, CUSTOM_PRESET)


def shown_preset(params: DecodeParams, base: DecodeParams | None = None) -> str:
    """The dropdown entry for ``params``: the preset it equals (over ``base``), else custom."""
    return preset_name(params, base) or CUSTOM_PRESET


@dataclass(frozen=True)
class DecodeSlider:
    """A KGN-panel slider for one numeric DecodeParams field. ``lo``..``hi`` is the slider's own
    (narrower) range in shown units; a typed value is clamped to the field's bounds instead."""

    field: str  # the DecodeParams field (and the KgnPanel handle's name)
    label: str
    lo: float
    hi: float
    step: float
    scale: float = 1.0  # shown value = field value * scale (1e3: metres shown in mm)
    hint: str | None = None

    @property
    def whole(self) -> bool:
        return DECODE_BOUNDS[self.field].whole

    @property
    def bounds(self) -> tuple[float, float]:
        """The field's valid range (DECODE_BOUNDS) in shown units."""
        b = DECODE_BOUNDS[self.field]
        return b.lo * self.scale, b.hi * self.scale

    def shown(self, params: DecodeParams) -> float:
        """The slider's value for ``params`` (an int for whole fields: the slider then gives ints)."""
        v = getattr(params, self.field) * self.scale
        return int(round(v)) if self.whole else v

    def value(self, shown: float) -> float:
        """The field's value for a shown (already clamped) slider value."""
        return int(shown) if self.whole else shown / self.scale


DECODE_SLIDERS = (
    DecodeSlider("threshold", "Center threshold", 0.01, 0.99, 0.01),
    DecodeSlider("topk", "Top-k", 1, 300, 1),
    DecodeSlider("collision_margin", "Collision margin mm", -20.0, 20.0, 0.5, scale=1e3,
                 hint="Overlap with the observed surface tolerated (negative: clearance the hand must keep from it)"),
    DecodeSlider("max_reproj", "Max reprojection px", 0.0, 10.0, 0.5,
                 hint="Drop grasps whose four keypoints no rigid gripper explains within this many pixels (0 = off)"),
)
_SLIDER = {sl.field: sl for sl in DECODE_SLIDERS}


@dataclass
class SourcePanel:
    gen_mode: viser.GuiDropdownHandle[str]
    gen_seed: viser.GuiNumberHandle[int]
    gen_view: viser.GuiSliderHandle[int]
    new_scene: viser.GuiButtonHandle
    file: viser.GuiDropdownHandle[str]
    refresh_files: viser.GuiButtonHandle
    upload: viser.GuiUploadButtonHandle
    source_info: viser.GuiMarkdownHandle


NO_COMPARE = "(none)"


@dataclass
class ModelPanel:
    """Which checkpoint runs, and a second one on the same frame (app.model_control)."""

    model: viser.GuiDropdownHandle[str]
    compare: viser.GuiDropdownHandle[str]
    show_compare: viser.GuiCheckboxHandle
    note: viser.GuiMarkdownHandle


def build_model(gui: viser.GuiApi, choices: list[str]) -> ModelPanel:
    with gui.add_folder("Model"):
        return ModelPanel(
            model=gui.add_dropdown("Model", tuple(choices), initial_value=choices[0],
                                   hint="The shipped checkpoint, --checkpoint, or any .pt/.pth in models/"),
            compare=gui.add_dropdown("Compare with", (NO_COMPARE, *choices), initial_value=NO_COMPARE,
                                     hint="A second model on the same frame: its own layer and Metrics row"),
            show_compare=gui.add_checkbox("Second model's grippers", initial_value=True),
            note=gui.add_markdown(""),
        )


@dataclass
class KgnPanel:
    pred_source: viser.GuiDropdownHandle[str]
    preset: viser.GuiDropdownHandle[str]
    threshold: viser.GuiSliderHandle[float]
    topk: viser.GuiSliderHandle[int]
    kpt_type: viser.GuiDropdownHandle[str]
    solver: viser.GuiDropdownHandle[str]
    solver_note: viser.GuiMarkdownHandle
    orientation: viser.GuiCheckboxHandle
    depth_refine: viser.GuiDropdownHandle[str]
    workspace: viser.GuiCheckboxHandle
    collision: viser.GuiCheckboxHandle
    collision_margin: viser.GuiSliderHandle[float]
    peaks: viser.GuiDropdownHandle[str]
    max_reproj: viser.GuiSliderHandle[float]
    rank: viser.GuiDropdownHandle[str]
    success_model: viser.GuiDropdownHandle[str]
    timing: viser.GuiMarkdownHandle

    def sliders(self) -> tuple[tuple[DecodeSlider, viser.GuiSliderHandle], ...]:
        """(spec, handle) of every DECODE_SLIDERS slider."""
        return tuple((sl, getattr(self, sl.field)) for sl in DECODE_SLIDERS)


def peak_label(kernel: int) -> str:
    """Dropdown label of a peak-suppression window (DecodeParams.nms_kernel)."""
    return "off (every cell)" if kernel == 1 else f"{kernel}x{kernel} local maxima"


def peak_kernel(label: str) -> int:
    return 1 if label.startswith("off") else int(label.split("x")[0])


@dataclass
class DisplayPanel:
    show_cloud: viser.GuiCheckboxHandle
    show_camera: viser.GuiCheckboxHandle
    show_pred: viser.GuiCheckboxHandle
    show_gt: viser.GuiCheckboxHandle
    show_ref: viser.GuiCheckboxHandle
    show_plane: viser.GuiCheckboxHandle
    color_by: viser.GuiDropdownHandle[str]
    style: viser.GuiDropdownHandle[str]
    gt_max: viser.GuiSliderHandle[int]
    legend: viser.GuiMarkdownHandle
    draw_max: viser.GuiSliderHandle[int]  # predicted grippers drawn, best first (kgn_viz.app.slim_grippers)
    view_sensor: viser.GuiButtonHandle  # the tab's camera (kgn_viz.app.viewpoint)
    view_top: viser.GuiButtonHandle
    view_reset: viser.GuiButtonHandle


@dataclass
class ImagesTab:
    show_gt_kpts: viser.GuiCheckboxHandle
    keypoint_image: viser.GuiImageHandle
    heatmap_choice: viser.GuiDropdownHandle[str]
    heatmap_image: viser.GuiImageHandle


@dataclass
class MetricsTab:
    tolerance: viser.GuiDropdownHandle[str]
    metrics: viser.GuiMarkdownHandle
    layers: viser.GuiMarkdownHandle | None = None  # one row per grasp layer (app/grasp_layers.py)


@dataclass
class SelectionTab:
    details: viser.GuiMarkdownHandle
    clear_selection: viser.GuiButtonHandle
    layers: viser.GuiMarkdownHandle | None = None  # which layer, nearest grasp in the others (app/grasp_layers.py)


@dataclass
class AblationTab:
    """Every keypoint type x solver pair on the current frame."""

    ablate_run: viser.GuiButtonHandle
    ablate_table: viser.GuiMarkdownHandle
    ablate_chart: viser.GuiImageHandle
    ablate_pair: viser.GuiDropdownHandle[str]
    ablate_apply: viser.GuiButtonHandle


@dataclass
class SimulationTab:
    """pybullet trials of the shown grasps (kgn_viz.app.simulation)."""

    try_selected: viser.GuiButtonHandle
    try_all: viser.GuiButtonHandle
    physics: viser.GuiDropdownHandle  # kgn_viz.trials.PHYSICS by name, as eval's --sim-physics
    sim_result: viser.GuiMarkdownHandle


@dataclass
class RecordingPanel:
    record: viser.GuiCheckboxHandle
    record_path: viser.GuiMarkdownHandle
    serve_web: viser.GuiCheckboxHandle
    web_link: viser.GuiMarkdownHandle


@dataclass
class Panels:
    status: viser.GuiMarkdownHandle
    source: SourcePanel
    kgn: KgnPanel
    display: DisplayPanel
    images_tab: ImagesTab
    metrics_tab: MetricsTab
    selection_tab: SelectionTab
    ablation_tab: AblationTab
    simulation_tab: SimulationTab
    recording: RecordingPanel
    model: "ModelPanel"
    frames: FramePanel | None = None  # the recording's Frame slider (app/recording_source.py)
    doctor: DoctorPanel | None = None  # Check input (app/doctor_panel.py)
    robot: RobotPanel | None = None  # app.gripper_panel
    robot_export: ExportPanel | None = None


def build_source(gui: viser.GuiApi, files: list[str]) -> SourcePanel:
    with gui.add_folder("Source"):
        return SourcePanel(
            gen_mode=gui.add_dropdown("Generator", MODES, initial_value=MODES[0]),
            gen_seed=gui.add_number("Seed", initial_value=0, min=0, max=10**6, step=1),
            gen_view=gui.add_slider("Camera view", min=0, max=NUM_VIEWS - 1, step=1, initial_value=0),
            new_scene=gui.add_button("New scene (next seed)"),
            file=gui.add_dropdown("File", (NO_FILE, *files), initial_value=NO_FILE),
            refresh_files=gui.add_button("Refresh file list"),
            upload=gui.add_upload_button(
                "Upload RGB-D file", mime_type="*/*",
                hint=".npz, .rrd, or a KGN demo / png+depth set as .zip",
            ),
            source_info=gui.add_markdown(""),
        )


def _add_slider(gui: viser.GuiApi, field: str, params: DecodeParams) -> viser.GuiSliderHandle:
    sl = _SLIDER[field]
    return gui.add_slider(sl.label, min=sl.lo, max=sl.hi, step=sl.step, initial_value=sl.shown(params), hint=sl.hint)


def build_kgn(gui: viser.GuiApi, params: DecodeParams, solvers: list[str], note: str) -> KgnPanel:
    with gui.add_folder("KGN"):
        return KgnPanel(
            pred_source=gui.add_dropdown("Predictions from", PREDICTION_SOURCES, initial_value=PREDICTION_SOURCES[0]),
            preset=gui.add_dropdown("Decode preset", PRESET_OPTIONS, initial_value=shown_preset(params),
                                    hint=PRESET_HINT),
            threshold=_add_slider(gui, "threshold", params),
            topk=_add_slider(gui, "topk", params),
            kpt_type=gui.add_dropdown("Keypoint type", KEYPOINT_TYPES, initial_value=params.keypoint_type),
            solver=gui.add_dropdown("PnP solver", tuple(solvers), initial_value=params.solver),
            solver_note=gui.add_markdown(note),
            orientation=gui.add_checkbox("Orientation check", initial_value=params.orientation_check),
            depth_refine=gui.add_dropdown("Depth refinement", REFINE_MODES, initial_value=params.depth_refine),
            workspace=gui.add_checkbox(
                "Workspace filter", initial_value=params.workspace,
                hint="Fit the table plane to the depth; drop grasps beyond range, below or high above it, or on it",
            ),
            collision=gui.add_checkbox(
                "Collision check", initial_value=params.collision,
                hint="Drop grasps whose hand, fingers opened for the approach, would hit the table or the observed surface",
            ),
            collision_margin=_add_slider(gui, "collision_margin", params),
            peaks=gui.add_dropdown(
                "Peak suppression", tuple(dict.fromkeys(peak_label(k) for k in (1, 3, 5, params.nms_kernel))),
                initial_value=peak_label(params.nms_kernel),
                hint="Off: every heatmap cell above the threshold is a grasp (more coverage, docs/coverage.md)",
            ),
            max_reproj=_add_slider(gui, "max_reproj", params),
            rank=gui.add_dropdown("Ranking", RANKS, initial_value=params.rank,
                                  hint="The order grasps are drawn (the best N), listed and exported in: success (the "
                                       "learned success score: the first are the likeliest to hold), score (the "
                                       "network's) or reproj (PnP error)"),
            success_model=gui.add_dropdown(
                "Success score", SUCCESS_MODELS, initial_value=params.success_model,
                hint="The learned success score (the grasp details, ranking and colour by success): base, or "
                     "far-tip (hold's: it also reads how far behind the observed surface the fingertips reach)"),
            timing=gui.add_markdown(""),
        )


def build_display(gui: viser.GuiApi) -> DisplayPanel:
    with gui.add_folder("Display"):
        return DisplayPanel(
            show_cloud=gui.add_checkbox("Point cloud", initial_value=True),
            show_camera=gui.add_checkbox("Camera", initial_value=True),
            show_pred=gui.add_checkbox("Predicted grippers", initial_value=True),
            show_gt=gui.add_checkbox("Ground-truth grippers", initial_value=False),
            show_ref=gui.add_checkbox("Reference predictions", initial_value=True),
            show_plane=gui.add_checkbox("Table plane (workspace filter)", initial_value=False),
            color_by=gui.add_dropdown("Colour by", COLOR_MODES, initial_value="score"),
            style=gui.add_dropdown("Gripper style", STYLES, initial_value=DEFAULT_STYLE),
            gt_max=gui.add_slider("Ground truth drawn (max)", min=0, max=3000, step=50, initial_value=300),
            legend=gui.add_markdown(""),
            draw_max=gui.add_slider("Draw at most N", min=1, max=300, step=1, initial_value=DRAW_MAX,
                                    hint="Predicted grippers drawn, best first by the ranking; "
                                         "Metrics and the images count every shown grasp"),
            view_sensor=gui.add_button("View from sensor", hint="This tab's camera at the sensor, as the photo"),
            view_top=gui.add_button("Top view"),
            view_reset=gui.add_button("Reset view", hint="Behind and above the sensor, the whole workspace in view"),
        )


def build_images(gui: viser.GuiApi, blank: np.ndarray) -> ImagesTab:
    return ImagesTab(
        show_gt_kpts=gui.add_checkbox("Ground-truth keypoints", initial_value=True),
        keypoint_image=gui.add_image(blank, label="keypoints: predicted (coloured), ground truth (blue)", format="jpeg"),
        heatmap_choice=gui.add_dropdown("Heatmap", HEATMAP_CHOICES, initial_value=HEATMAP_CHOICES[0]),
        heatmap_image=gui.add_image(blank, label="center heatmap", format="jpeg"),
    )


def build_metrics(gui: viser.GuiApi, tolerances) -> MetricsTab:
    tol_labels = tuple(tolerance_label(d, t) for d, t in tolerances)
    return MetricsTab(
        tolerance=gui.add_dropdown("Tolerance", tol_labels, initial_value=tol_labels[0]),
        metrics=gui.add_markdown(""),
        layers=gui.add_markdown(""),
    )


def build_selection(gui: viser.GuiApi) -> SelectionTab:
    return SelectionTab(
        details=gui.add_markdown(text.NO_SELECTION),
        clear_selection=gui.add_button("Clear selection"),
        layers=gui.add_markdown(""),
    )


def build_ablation(gui: viser.GuiApi, blank: np.ndarray) -> AblationTab:
    return AblationTab(
        ablate_run=gui.add_button("Run every keypoint x solver pair on this frame"),
        ablate_table=gui.add_markdown("Decodes the cached network outputs once per valid pair."),
        ablate_chart=gui.add_image(blank, label="GSR / GCR / OSR per pair (averaged over tolerances)", format="png"),
        ablate_pair=gui.add_dropdown("Jump to pair", ("(run the ablation first)",)),
        ablate_apply=gui.add_button("Use this pair"),
    )


def build_simulation(gui: viser.GuiApi) -> SimulationTab:
    return SimulationTab(
        try_selected=gui.add_button("Try in simulation", hint="Execute the selected grasp with a Panda hand in pybullet"),
        try_all=gui.add_button("Try all shown", hint="Execute every shown grasp; colours grippers by outcome"),
        physics=gui.add_dropdown("Physics", tuple(PHYSICS), initial_value=DEFAULT_PHYSICS,
                                 hint="vgn: VGN's 1/240 s x 150 solver iterations (converged); fast: 1/120 s x 30, "
                                      "about 5x cheaper, slips some grasps on thin sticks that hold "
                                      "(as eval --sim-physics)"),
        sim_result=gui.add_markdown(text.SIM_READY),
    )


def build_recording(gui: viser.GuiApi) -> RecordingPanel:
    with gui.add_folder("Recording (rerun)", expand_by_default=False):
        return RecordingPanel(
            record=gui.add_checkbox("Record to .rrd", initial_value=False),
            record_path=gui.add_markdown("not recording"),
            serve_web=gui.add_checkbox("Serve rerun web viewer", initial_value=False),
            web_link=gui.add_markdown(""),
        )


def build_panels(server: viser.ViserServer, params: DecodeParams, solvers: list[str], note: str, tolerances,
                 files: list[str], image_size: tuple[int, int] = (640, 480),
                 models: list[str] | None = None) -> Panels:
    gui = server.gui
    gui.configure_theme(control_width="large", dark_mode=False, show_logo=False)
    status = gui.add_markdown("**KGN viewer** &mdash; starting&hellip;")
    blank = np.full((image_size[1] // 2, image_size[0] // 2, 3), 235, np.uint8)

    source = build_source(gui, files)
    model = build_model(gui, models or ["network"])
    frames = build_frame_panel(gui)
    doctor = build_doctor_panel(gui)
    kgn = build_kgn(gui, params, solvers, note)
    display = build_display(gui)

    # Right-hand docked panel: what the user looks at while moving the controls.
    side = gui.add_panel()
    with side.add_tab("Images"):
        images = build_images(gui, blank)
    with side.add_tab("Metrics"):
        metrics = build_metrics(gui, tolerances)
    with side.add_tab("Selected grasp"):
        selection = build_selection(gui)
        # the side panel shows only four tab labels at its width: simulation sits with the selection
        with gui.add_folder("Simulation (pybullet)"):
            simulation = build_simulation(gui)
        robot_export = build_export_panel(gui)
    with side.add_tab("Ablation"):
        ablation = build_ablation(gui, blank)
    side.dock_right()
    side.set_width(420)
    server.gui.main_panel.dock_left()

    recording = build_recording(gui)
    robot = build_robot_panel(gui)
    return Panels(status, source, kgn, display, images, metrics, selection, ablation, simulation, recording, model,
                  frames, doctor, robot=robot, robot_export=robot_export)
