"""The viser app: wires GUI handles -> AppState -> scene layers / panels / rerun recording.

GUI handles and scene nodes live on the server (``server.gui`` / ``server.scene``), so
every connected tab shows the same state. Callbacks run in viser's thread pool; each one
takes ``state.lock`` for the whole mutate-and-draw step (kgn_viz.app.callbacks), so two tabs
moving sliders at once are serialised and the scene always matches ``state``. Opening a file
or an upload is the exception: unpacking it and the network's forward run outside the lock and
only the swap to the new state holds it (kgn_viz.app.loading), so other tabs are not frozen
meanwhile. Limits (upload size, point budget, recording cap) are :class:`kgn_viz.limits.Limits`
(docs/limits.md).

``KgnApp`` builds one object per job and binds the Display, Metrics, Images and Selection
controls itself: ``state`` (what is shown), ``panels`` (the handles), ``renderer`` (drawing),
``decode_controls`` (the KGN panel), ``loader`` (the Source panel), ``recording``,
``simulation`` and ``ablation``.
"""

from __future__ import annotations

import signal
import threading
import time
import traceback
from pathlib import Path
from typing import Callable

import viser

from kgn_viz.limits import DEFAULT_LIMITS, Limits, size_text
from kgn_viz.rates import tolerance_label
from kgn_viz.settings import DEFAULT_RUNTIME, recordings_dir
from kgn_viz.types import DEFAULT_DECODE, DecodeParams, RGBDFrame
from kgn_viz.style import SUCCESS_MODE
from kgn_viz.app import upload_guard
from kgn_viz.app.ablation_tab import AblationControl
from kgn_viz.app.bundle_control import BundleControl
from kgn_viz.app.callbacks import Callbacks
from kgn_viz.app.decode_controls import DecodeControls
from kgn_viz.app.grasp_layers import GraspLayersControl
from kgn_viz.app.doctor_panel import DoctorControl
from kgn_viz.app.gripper_panel import GripperPanel
from kgn_viz.app.labels import shown_path
from kgn_viz.app.loading import FrameLoader
from kgn_viz.app.model_control import ModelControl, model_choices
from kgn_viz.app.panels import Panels, build_panels
from kgn_viz.app.recording_control import RecordingControl
from kgn_viz.app.recording_source import RecordingScrubber
from kgn_viz.app.render import Renderer
from kgn_viz.app.scene_layers import SceneLayers
from kgn_viz.app.stability_plot import StabilityControl
from kgn_viz.app.simulation import SimulationControl
from kgn_viz.app.sources import SceneSources, parse_scene_arg
from kgn_viz.app.state import LABELS, AppState, Outputs, solver_note, tolerances, valid_solvers
from kgn_viz.app.view_controls import bind_view_buttons


class KgnApp:
    """The KGN debugging app. ``start()`` returns once the server listens; ``ready`` is set
    when the first frame's grasps are drawn."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 8080,
        checkpoint: str | Path | None = None,
        scene: str | None = None,
        rrd: str | None = "off",
        forward: Callable | None = None,
        sources: SceneSources | None = None,
        verbose: bool = True,
        params: DecodeParams = DEFAULT_DECODE,
        limits: Limits | None = None,
        runtime: str = DEFAULT_RUNTIME,
    ) -> None:
        self.host, self.port = host, port
        self.limits = DEFAULT_LIMITS if limits is None else limits
        self.runtime = runtime
        self.checkpoint = checkpoint
        self.scene_arg = scene
        self._rrd_option = rrd  # the RecordingControl's, once started
        self.verbose = verbose
        self.sources = sources or SceneSources()
        # the CLI's decode options (DecodeParams); outputs without a dz head fall back to surface
        self.state = AppState(forward=None, params=params)
        self.state.network = forward  # injected (tests), else loaded at start
        self.ready = threading.Event()
        self.t_start = time.perf_counter()
        self.t_first_grasps: float | None = None
        # one object per job, made by start()
        self.server: viser.ViserServer | None = None
        self.panels: Panels | None = None
        self.layers: SceneLayers | None = None
        self.callbacks: Callbacks | None = None
        self.renderer: Renderer | None = None
        self.recording: RecordingControl | None = None
        self.loader: FrameLoader | None = None
        self.decode_controls: DecodeControls | None = None
        self.simulation: SimulationControl | None = None
        self.ablation: AblationControl | None = None
        self.models: ModelControl | None = None
        self.grasp_layers: GraspLayersControl | None = None
        self.scrubber: RecordingScrubber | None = None
        self.doctor: DoctorControl | None = None
        self.bundles: BundleControl | None = None
        self.stability: StabilityControl | None = None
        self.frame_listeners: list = []  # (frame, label) -> None, called for every shown frame under the lock
        self.gripper_panel: GripperPanel | None = None

    # ------------------------------------------------------------------ lifecycle
    def start(self, background: bool = True) -> "KgnApp":
        self.server = server = viser.ViserServer(host=self.host, port=self.port, verbose=False)
        self.port = server.get_port()
        state, files = self.state, FrameLoader.list_files(self.sources)
        p = state.params
        ok, _ = valid_solvers(p.keypoint_type)
        self.model_choices = (model_choices(self.checkpoint, float_twin=self.runtime in ("auto", "int8"))
                              if self.state.network is None else {"network": None})
        self.panels = panels = build_panels(server, p, ok, solver_note(p.keypoint_type), tolerances(), list(files),
                                            models=list(self.model_choices))
        self.layers = SceneLayers(server, on_pick=self._on_pick)
        self.callbacks = callbacks = Callbacks(server, state)
        self.recording = RecordingControl(state, panels.recording, callbacks, self.limits, self._rrd_option, self.host)
        self.renderer = Renderer(server, state, panels, self.layers, callbacks, self.recording, self.limits)
        callbacks.on_error = self.renderer.draw_panels_text
        self.loader = FrameLoader(server, state, panels.source, self.sources, callbacks, self.renderer, self.limits,
                                  files, show_frame=self.show_frame)
        self.decode_controls = DecodeControls(state, panels.kgn, callbacks, self.renderer, self.loader)
        self.simulation = SimulationControl(server, state, panels.simulation_tab, panels.display, self.sources,
                                            callbacks, self.renderer, self.recording)
        self.ablation = AblationControl(state, panels.ablation_tab, callbacks, self.renderer)
        self.models = ModelControl(state, panels.model, callbacks, self.renderer, self.loader,
                                   {k: v for k, v in self.model_choices.items() if v is not None}, self.runtime)
        self.grasp_layers = GraspLayersControl(server, state, panels, self.layers, callbacks, self.limits)
        self.renderer.grasp_layers = self.grasp_layers
        self.scrubber = RecordingScrubber(state, panels.frames, callbacks, self.loader, self.limits)
        self.doctor = DoctorControl(state, panels.doctor, callbacks, self.loader)
        self.loader.recordings = self.scrubber  # a recording chosen under File opens in the scrubber
        self.stability = StabilityControl(state, panels.frames, callbacks, self.scrubber)
        self.bundles = BundleControl(state, panels, callbacks, self.renderer, self.doctor,
                                     lambda: state.model.path if state.model is not None else self.checkpoint)
        self.frame_listeners = [self.scrubber.frame_shown, self.doctor.frame_shown, self.bundles.frame_shown]
        self.gripper_panel = GripperPanel(server, state, panels.robot, panels.robot_export, callbacks, self.renderer,
                                          self.layers)
        upload_guard.install(server, self.limits.max_upload_bytes, self.loader.upload_refused)
        self._bind()
        server.on_client_connect(self._on_connect)
        if self.verbose:
            print(f"kgn-viz app: open http://{self.host}:{self.port} in a browser", flush=True)
            if self.recording.wanted_at_start:
                where = recordings_dir() if self.recording.rrd == "auto" else Path(self.recording.rrd)
                print(f"kgn-viz app: recording to {where} (one .rrd per session, capped at "
                      f"{size_text(self.limits.recording_max_bytes)})", flush=True)
        if background:
            threading.Thread(target=self._boot, name="kgn-boot", daemon=True).start()
        else:
            self._boot()
        return self

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def stop(self) -> None:
        if self.simulation is not None:
            self.simulation.close()
        if self.recording is not None:
            self.recording.close()
        if self.scrubber is not None:  # closes an open recording; deletes an uploaded one's temporary folder
            self.scrubber.close()
        if self.server is not None:
            self.server.stop()

    def _boot(self) -> None:
        """Load the model and the first scene in parallel, then draw."""
        model_box: dict = {}

        def load_model() -> None:
            if self.state.network is not None:
                return
            try:
                from kgn_viz.app.models import load_model  # lazy: torch (~8 s) loads here, beside the first scene

                label, choice = next(iter(self.model_choices.items()))
                model_box["model"] = load_model(choice.path, label=label, runtime=choice.runtime or self.runtime)
            except Exception as e:  # no checkpoint yet: fall back to the oracle, say so
                model_box["error"] = f"{type(e).__name__}: {e}"

        th = threading.Thread(target=load_model, name="kgn-model", daemon=True)
        th.start()
        self.renderer.set_status("loading scene&hellip;")
        try:
            target = parse_scene_arg(self.scene_arg)
            if isinstance(target, Path):
                frame, label = self.sources.open_path(target), shown_path(target)
            else:
                self.state.generator = target
                frame, label = self.sources.generated(target), target.label()
        except Exception as e:
            traceback.print_exc()
            self.renderer.set_status(f"could not load the start scene: {e}")
            th.join()
            return
        if th.is_alive():
            # Show the scene (cloud, camera, ground truth) while the network still loads.
            with self.state.lock:
                self.loader.sync_generator_widgets()
                self.show_frame(frame, label)
                self.renderer.set_status(f"{label}: loading the network&hellip;")
        th.join()
        try:
            self._finish_boot(frame, label, model_box)
        except Exception as e:  # keep the server up and say what went wrong
            traceback.print_exc()
            self.renderer.set_status(f"start-up failed on {label}: {type(e).__name__}: {e}")
            return
        if isinstance(target, Path) and self.scrubber.handles(target):  # --scene a recording: its Frame slider
            self.scrubber.open(target, target.name)
        self.t_first_grasps = time.perf_counter() - self.t_start
        self.ready.set()
        if self.verbose:
            print(f"kgn-viz app: first grasps drawn {self.t_first_grasps:.1f} s after start "
                  f"({len(self.state.grasps)} grasps)", flush=True)

    def _finish_boot(self, frame: RGBDFrame, label: str, model_box: dict) -> None:
        state = self.state
        with state.lock:
            if "model" in model_box:
                state.set_model(model_box["model"])
                self.models.adopt(model_box["model"])
            if "error" in model_box:
                state.network_note = f"network unavailable ({model_box['error']}); showing the ground-truth labels"
                state.set_prediction_source(LABELS)
                with self.callbacks.programmatic():
                    self.panels.kgn.pred_source.value = LABELS
            else:
                state.set_prediction_source(state.prediction_source)
            self.loader.sync_generator_widgets()
            self.show_frame(frame, label)
            if self.recording.wanted_at_start:
                self.recording.start_at_boot()

    # ------------------------------------------------------------------ actions
    def show_frame(self, frame: RGBDFrame, label: str, outputs: Outputs | None = None) -> None:
        """A new frame (under the state lock): into the state, drawn, its trial scene, recorded."""
        self.state.set_frame(frame, label, outputs)  # on a model failure the state keeps the previous frame
        self.simulation.update_scene()
        self.renderer.render(frame=True, decode=True)
        self.recording.log_frame()
        for listener in self.frame_listeners:  # the doctor's report, the recording scrubber
            listener(frame, label)

    def pick(self, index: int | None) -> None:
        """Select a predicted grasp (what a click on its gripper does)."""
        with self.state.lock:
            self.state.select(index)
            self.renderer.draw_selection()

    def drawn_counts(self) -> dict[str, int]:
        """Grippers drawn per layer (tests, benchmarks)."""
        return {"pred": self.layers.pred.n_drawn, "gt": self.layers.gt.n_drawn, "ref": self.layers.ref.n_drawn,
                "compare": self.layers.compare.n_drawn}

    def _on_connect(self, client) -> None:
        with self.state.lock:  # a new tab gets the shown frame's default view
            self.layers.aim(client.camera, self.layers.default_view())

    def _on_pick(self, index: int) -> None:
        with self.state.lock:
            self.pick(index)

    # ------------------------------------------------------------------ binding
    def _bind(self) -> None:
        self.decode_controls.bind()
        self._bind_view(self.panels)
        self.loader.bind()
        self.models.bind()
        self.recording.bind()
        self.simulation.bind()
        self.ablation.bind()
        self.grasp_layers.bind()
        self.scrubber.bind()
        self.doctor.bind()
        self.bundles.bind()
        self.stability.bind()
        self.gripper_panel.bind()

    def _bind_view(self, panels: Panels) -> None:
        locked, display, images, renderer = self.callbacks.locked, panels.display, panels.images_tab, self.renderer

        @panels.metrics_tab.tolerance.on_update
        @locked
        def _(event) -> None:
            labels = [tolerance_label(d, t) for d, t in tolerances()]
            self.state.set_tolerance(labels.index(panels.metrics_tab.tolerance.value))
            renderer.render(decode=True)

        bind_view_buttons(display, self.layers, locked)
        for h in (display.style, display.draw_max):  # the reference layer follows the style and the cap
            h.on_update(locked(lambda _e: renderer.draw_reference() if self.state.frame is not None else None))
        @display.color_by.on_update
        @locked
        def _(event) -> None:
            self.state.set_score_every(display.color_by.value == SUCCESS_MODE)
            renderer.render(decode=True)

        for h in (display.style, display.gt_max, display.draw_max, images.show_gt_kpts):
            h.on_update(locked(lambda _e: renderer.render(decode=True)))
        images.heatmap_choice.on_update(locked(lambda _e: renderer.draw_images()))
        for h in (display.show_cloud, display.show_camera, display.show_pred, display.show_gt, display.show_ref,
                  display.show_plane):
            h.on_update(locked(lambda _e: renderer.draw_visibility()))

        @panels.selection_tab.clear_selection.on_click
        @locked
        def _(event) -> None:
            self.state.select(None)
            renderer.draw_selection()


def run_app(host: str = "127.0.0.1", port: int = 8080, checkpoint=None, scene=None, rrd="auto",
            params: DecodeParams = DEFAULT_DECODE, runtime: str = DEFAULT_RUNTIME) -> None:
    """Start the app and serve until interrupted (``kgn-viz serve``); SIGINT and SIGTERM both
    close the recording cleanly (its footer written, ``rerun rrd verify`` passes)."""

    def _terminate(signum, _frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _terminate)
    app = KgnApp(host=host, port=port, checkpoint=checkpoint, scene=scene, rrd=rrd,
                 params=params, runtime=runtime).start(background=True)
    try:
        while True:
            time.sleep(3600)
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
