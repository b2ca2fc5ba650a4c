"""The viser app: wires GUI handles -> AppState -> scene layers / panels / rerun recording.

GUI handles and scene nodes live on the server (``server.gui`` / ``server.scene``), so
every connected tab shows the same state. Callbacks run in viser's thread pool; each one
takes ``state.lock`` for the whole mutate-and-draw step, so two tabs moving sliders at
once are serialised and the scene always matches ``state``. Opening a file or an upload is
the exception: unpacking it and the network's forward run outside the lock and only the
swap to the new state holds it, so other tabs are not frozen meanwhile. Limits (upload
size, point budget, recording cap) are :class:`kgn_viz.limits.Limits` (docs/limits.md).
"""

from __future__ import annotations

import math
import re
import signal
import threading
import time
import traceback
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator

import cv2
import numpy as np
import viser

from kgn_viz.io.frames import upload_name
from kgn_viz.keypoints import project_keypoints
from kgn_viz.limits import DEFAULT_LIMITS, Limits, size_text
from kgn_viz.settings import recordings_dir
from kgn_viz.rates import tolerance_label
from kgn_viz.evaluate.reference import reference_grasps
from kgn_viz.settings import DEFAULT_RUNTIME
from kgn_viz.types import TOPK_RANGE, DecodeParams, FrameError, RGBDFrame
from kgn_viz.app import colors as C
from kgn_viz.app import text, upload_guard
from kgn_viz.app.images import draw_keypoints, draw_selected, heatmap_channel, heatmap_overlay
from kgn_viz.app.panels import NO_FILE, PREDICTION_SOURCES, Panels, build_panels, peak_kernel, peak_label
from kgn_viz.app.scene_layers import SceneLayers
from kgn_viz.app.simulation import NO_SCENE, SimScene, Simulator
from kgn_viz.app.sources import GeneratorSpec, SceneSources, parse_scene_arg
from kgn_viz.app.state import AppState, solver_note, tolerances, valid_solvers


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
        params: DecodeParams = DecodeParams(),
        limits: Limits | None = None,
        runtime: str = DEFAULT_RUNTIME,
    ) -> None:
        self.host, self.port = host, port
        self.limits = DEFAULT_LIMITS if limits is None else limits
        self.runtime = runtime
        self.checkpoint = checkpoint
        self.scene_arg = scene
        self.rrd = rrd
        self.verbose = verbose
        self._network = forward  # injected forward (tests) or loaded Predictor.forward
        self.sources = sources or SceneSources()
        # the CLI's decode options (DecodeParams); outputs without a dz head fall back to surface
        self.state = AppState(forward=None, params=params)
        self.ready = threading.Event()
        self.t_start = time.perf_counter()
        self.t_first_grasps: float | None = None
        self.last_update_ms = 0.0
        self.draw_ms = 0.0
        self.recorder = None  # one Recorder per app session; the Record toggle pauses it
        self.last_recording: Path | None = None
        self._cap_notified = False
        self._typed_notes: list[str] = []  # typed slider values that were clamped
        self.record_error: str | None = None
        self._syncing = False  # set while the app itself assigns handle values (see _programmatic)
        self._files: dict[str, Path] = {}
        self._ablation_pairs: dict[str, tuple[str, str]] = {}  # dropdown label -> (keypoint type, solver)
        self.ablation_rows: list = []
        self._gen = GeneratorSpec()
        self._gt_key = None
        self._hm_key = None
        self._hm_base = None
        self.server = None
        self.panels: Panels | None = None
        self.layers: SceneLayers | None = None
        self.model_note = ""
        self.simulator: Simulator | None = None
        self.sim_scene = SimScene(None, None, NO_SCENE)
        self._sim_outcomes: tuple | None = None  # ((frame_index, decode_step), [outcome per shown grasp])
        self.last_trial = None  # the last TrialResult played back

    # ------------------------------------------------------------------ lifecycle
    def start(self, background: bool = True) -> "KgnApp":
        self.server = viser.ViserServer(host=self.host, port=self.port, verbose=False)
        self.port = self.server.get_port()
        upload_guard.install(self.server, self.limits.max_upload_bytes, self._upload_refused)
        try:
            self._files = self.sources.listed()
        except Exception:  # a broken recordings folder must not stop the app
            self._files = {}
        p = self.state.params
        ok, _ = valid_solvers(p.keypoint_type)
        self.panels = build_panels(self.server, p, ok, solver_note(p.keypoint_type), tolerances(), list(self._files))
        self.layers = SceneLayers(self.server, on_pick=self._on_pick)
        self.simulator = Simulator(self.server)
        self._bind()
        self.server.on_client_connect(self._on_connect)
        if self.verbose:
            print(f"kgn-viz app: open http://{self.host}:{self.port} in a browser", flush=True)
            if self.rrd not in (None, "off"):
                where = recordings_dir() if self.rrd == "auto" else Path(self.rrd)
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
        if self.simulator is not None:
            self.simulator.close()
        if self.recorder is not None:
            try:
                self.recorder.close()
            except Exception:
                pass
            self.recorder = None
        if self.server is not None:
            self.server.stop()

    def _boot(self) -> None:
        """Load the model and the first scene in parallel, then draw."""
        model_box: dict = {}

        def load_model() -> None:
            if self._network is not None:
                return
            try:
                from kgn_viz.app.models import load_network  # lazy: torch (~8 s) loads here, beside the first scene

                self._network = load_network(self.checkpoint, runtime=self.runtime)
            except Exception as e:  # no checkpoint yet: fall back to the oracle, say so
                model_box["error"] = f"{type(e).__name__}: {e}"

        th = threading.Thread(target=load_model, name="kgn-model", daemon=True)
        th.start()
        self._set_status("loading scene&hellip;")
        try:
            target = parse_scene_arg(self.scene_arg)
            if isinstance(target, Path):
                frame, label = self.sources.open_path(target), str(target)
            else:
                self._gen = target
                frame, label = self.sources.generated(target), target.label()
        except Exception as e:
            traceback.print_exc()
            self._set_status(f"could not load the start scene: {e}")
            th.join()
            return
        if th.is_alive():
            # Show the scene (cloud, camera, ground truth) while the network still loads.
            with self.state.lock:
                self._sync_generator_widgets()
                self._load(frame, label)
                self._set_status(f"{label}: loading the network&hellip;")
        th.join()
        try:
            self._finish_boot(frame, label, model_box)
        except Exception as e:  # keep the server up and say what went wrong
            traceback.print_exc()
            self._set_status(f"start-up failed on {label}: {type(e).__name__}: {e}")
            return
        self.t_first_grasps = time.perf_counter() - self.t_start
        self.ready.set()
        if self.verbose:
            print(f"kgn-viz app: first grasps drawn {self.t_first_grasps:.1f} s after start "
                  f"({len(self.state.grasps)} grasps)", flush=True)

    def _finish_boot(self, frame: RGBDFrame, label: str, model_box: dict) -> None:
        with self.state.lock:
            if "error" in model_box:
                self.model_note = f"network unavailable ({model_box['error']}); showing the ground-truth labels"
                with self._programmatic():
                    self.panels.kgn.pred_source.value = PREDICTION_SOURCES[1]
            self._sync_generator_widgets()
            self._apply_forward()
            self._load(frame, label)
            if self.rrd not in (None, "off"):
                R = self.panels.recording
                with self._programmatic():
                    try:
                        R.record.value = True
                        self._set_recording(True)
                    except Exception as e:  # a recording problem must not stop the app
                        traceback.print_exc()
                        R.record.value = False
                        R.record_path.content = f"recording failed: {type(e).__name__}: {e}"

    def _forward_fn(self):
        if self.panels.kgn.pred_source.value == PREDICTION_SOURCES[1]:
            from kgn_viz.app.models import labels_forward  # lazy: app.models imports torch

            return labels_forward
        return self._network

    def _apply_forward(self) -> None:
        self.state.forward = self._forward_fn()

    # ------------------------------------------------------------------ callbacks
    @contextmanager
    def _programmatic(self) -> Iterator[None]:
        """The app itself assigns widget values: viser fires their on_update callbacks
        synchronously in this thread, and ``_guard`` skips them while this is active."""
        outer = self._syncing
        self._syncing = True
        try:
            yield
        finally:
            self._syncing = outer

    def _guard(self, fn: Callable) -> Callable:
        """Run a GUI callback under the state lock; report failures to the acting client."""

        def wrapped(event) -> None:
            # Checked under the lock: only the app's own (same-thread) assignments are skipped.
            with self.state.lock:
                if self._syncing:
                    return
                t0 = time.perf_counter()
                try:
                    fn(event)
                except Exception as e:
                    traceback.print_exc()
                    self._notify(event, "Error", f"{type(e).__name__}: {e}", color="red")
                    if self.state.frame is not None:  # show the state that actually holds
                        try:
                            self._render_panels_text()
                        except Exception:
                            traceback.print_exc()
                self.last_update_ms = (time.perf_counter() - t0) * 1e3

        return wrapped

    def _guard_unlocked(self, fn: Callable) -> Callable:
        """Like :meth:`_guard` for callbacks whose slow part (opening a file, the network's
        forward) must not hold the state lock; ``fn`` takes the lock to swap the state in."""

        def wrapped(event) -> None:
            with self.state.lock:  # the app's own assignments happen under the lock
                if self._syncing:
                    return
            try:
                fn(event)
            except Exception as e:
                traceback.print_exc()
                self._notify(event, "Error", f"{type(e).__name__}: {e}", color="red")

        return wrapped

    def _upload_refused(self, client_id: int, filename: str, size: int) -> None:
        """upload_guard: an upload over the size limit, refused before its bytes were kept."""
        shown, _ = upload_name(filename)
        client = self.server.get_clients().get(client_id)
        if client is None:
            return
        client.add_notification(
            f"Could not open upload {shown}",
            f"{shown}: upload is {size_text(size)}, over the size limit of {size_text(self.limits.max_upload_bytes)} "
            "(set KGN_VIZ_MAX_UPLOAD_BYTES to raise it); nothing was kept (the current scene is kept)",
            color="red", auto_close_seconds=12.0, with_close_button=True)

    def _typed(self, handle, label: str, cast: Callable, lo: float, hi: float):
        """A slider's value clamped to the parameter's valid range (DecodeParams): its number
        box lets users type anything. Not the slider's own, narrower range, which the values a
        user passes through while typing (0 on the way to 0.05) would trip."""
        v = handle.value
        ok = isinstance(v, (int, float)) and math.isfinite(v)
        c = min(max(v, lo), hi) if ok else lo
        if cast is int:
            c = int(round(c))
        if not ok or c != v:
            self._typed_notes.append(f"{label}: {v!r} is outside {lo:g} to {hi:g}; using {c:g}.")
            with self._programmatic():
                handle.value = c
        return cast(c)

    def _notify(self, event, title: str, body: str, color: str = "red", auto_close: float | None = 12.0) -> None:
        client = getattr(event, "client", None)
        targets = [client] if client is not None else list(self.server.get_clients().values())
        for c in targets:
            c.add_notification(title, body, color=color, auto_close_seconds=auto_close, with_close_button=True)

    def _bind(self) -> None:
        self._bind_kgn(self.panels.kgn)
        self._bind_view(self.panels)
        self._bind_source(self.panels.source)
        self._bind_side(self.panels)
        self._bind_recording(self.panels.recording)
        T = self.panels.simulation_tab
        T.try_selected.on_click(self._guard(lambda _e: self.try_selected()))
        T.try_all.on_click(self._guard(lambda _e: self.try_all()))

    def _decode_change(self, **kw_from_event: Callable[[], object]) -> Callable:
        """Callback that applies decode settings read from the widgets, then redraws."""

        def cb(event) -> None:
            self._typed_notes.clear()
            kw = {k: f() for k, f in kw_from_event.items()}
            if self._typed_notes:
                self._notify(event, "Value out of range", " ".join(self._typed_notes), color="yellow")
            notes = self.state.set_params(**kw)
            if notes:
                self._notify(event, "PnP solver", " ".join(notes), color="yellow")
            self._render(decode=True)

        return cb

    def _bind_kgn(self, K) -> None:
        g, change = self._guard, self._decode_change
        K.threshold.on_update(g(change(threshold=lambda: self._typed(K.threshold, "Center threshold", float, 0.0, 1.0))))
        K.topk.on_update(g(change(topk=lambda: self._typed(K.topk, "Top-k", int, *TOPK_RANGE))))
        K.solver.on_update(g(change(solver=lambda: K.solver.value)))
        K.orientation.on_update(g(change(orientation_check=lambda: bool(K.orientation.value))))
        K.depth_refine.on_update(g(change(depth_refine=lambda: K.depth_refine.value)))
        K.workspace.on_update(g(change(workspace=lambda: bool(K.workspace.value))))
        K.collision.on_update(g(change(collision=lambda: bool(K.collision.value))))
        K.collision_margin.on_update(g(change(
            collision_margin=lambda: self._typed(K.collision_margin, "Collision margin mm", float, 0.0, 50.0) / 1e3)))
        K.peaks.on_update(g(change(nms_kernel=lambda: peak_kernel(K.peaks.value))))
        K.max_reproj.on_update(
            g(change(max_reproj=lambda: self._typed(K.max_reproj, "Max reprojection px", float, 0.0, 100.0))))
        K.rank.on_update(g(change(rank=lambda: K.rank.value)))
        K.kpt_type.on_update(g(change(keypoint_type=lambda: K.kpt_type.value)))

        @K.pred_source.on_update
        @g
        def _(event) -> None:
            self._apply_forward()
            if self.state.frame is not None:
                self._load_or_keep(event, lambda: self.state.frame, self.state.source_label)

    def _bind_view(self, P: Panels) -> None:
        g, D = self._guard, self.panels.display

        @P.metrics_tab.tolerance.on_update
        @g
        def _(event) -> None:
            labels = [tolerance_label(d, t) for d, t in tolerances()]
            self.state.set_tolerance(labels.index(P.metrics_tab.tolerance.value))
            self._render(decode=True)

        for h in (D.color_by, D.style, D.gt_max, P.images_tab.show_gt_kpts):
            h.on_update(g(lambda _e: self._render(decode=True)))
        P.images_tab.heatmap_choice.on_update(g(lambda _e: self._render_images()))
        for h in (D.show_cloud, D.show_camera, D.show_pred, D.show_gt, D.show_ref, D.show_plane):
            h.on_update(g(lambda _e: self._render_visibility()))

    def _bind_source(self, S) -> None:
        g = self._guard

        # Generating a scene takes about a second of pybullet: it runs outside the state lock
        # (the sources serialise generation themselves), so other tabs keep moving sliders.
        def gen_change(_event) -> None:
            with self.state.lock:
                self._gen = GeneratorSpec(S.gen_mode.value, int(S.gen_seed.value), int(S.gen_view.value))
            self._load_generated()

        for h in (S.gen_mode, S.gen_seed, S.gen_view):
            h.on_update(self._guard_unlocked(gen_change))

        @S.new_scene.on_click
        @self._guard_unlocked
        def _(event) -> None:
            with self.state.lock:
                self._gen = GeneratorSpec(self._gen.mode, self._gen.seed + 1, 0)
                self._sync_generator_widgets()
            self._load_generated()

        @S.file.on_update
        @self._guard_unlocked
        def _(event) -> None:
            label = S.file.value
            if label == NO_FILE:
                return
            path = self._files.get(label)
            if path is None:
                raise FrameError(f"{label}: not in the file list any more (press Refresh)")
            self._load_or_keep(event, lambda: self.sources.open_path(path, self.limits), label)

        @S.refresh_files.on_click
        @g
        def _(event) -> None:
            self._refresh_files()

        @S.upload.on_upload
        @self._guard_unlocked
        def _(event) -> None:
            name, content = event.target.value.name, event.target.value.content
            upload_guard.release(event.target)  # viser would keep the bytes as the button's value
            ok = self.open_upload(name, content, event)
            del content
            if ok:
                with self.state.lock, self._programmatic():
                    S.file.value = NO_FILE

    def _bind_side(self, P: Panels) -> None:
        g, A = self._guard, P.ablation_tab

        @P.selection_tab.clear_selection.on_click
        @g
        def _(event) -> None:
            self.state.select(None)
            self._render_selection()

        @A.ablate_run.on_click
        @g
        def _(event) -> None:
            self.run_ablation()

        @A.ablate_apply.on_click
        @g
        def _(event) -> None:
            pair = self._ablation_pairs.get(A.ablate_pair.value)
            if pair is None:
                raise ValueError("run the ablation first, then pick a pair")
            self.state.set_params(keypoint_type=pair[0], solver=pair[1])
            self._render(decode=True)

    def _bind_recording(self, R) -> None:
        g = self._guard

        @R.record.on_update
        @g
        def _(event) -> None:
            self._set_recording(bool(R.record.value))

        @R.serve_web.on_update
        @g
        def _(event) -> None:
            self._set_web(bool(R.serve_web.value))

    def run_ablation(self) -> list:
        """Every valid keypoint type x solver pair on the current frame's cached outputs."""
        from kgn_viz.ablation import ablate_frame, plot_rows  # lazy: matplotlib + rerun (~4 s), only for this tab

        s, A = self.state, self.panels.ablation_tab
        if s.raw is None or s.frame is None:
            raise ValueError("no frame with network outputs loaded")
        rows = ablate_frame(s.raw, s.frame, s.params)
        A.ablate_table.content = text.ablation_markdown(rows, s.frame.gt is not None)
        run = [r for r in rows if r.skipped is None]
        A.ablate_chart.image = plot_rows(rows)
        self._ablation_pairs = {f"{r.keypoint_type} + {r.solver}": r.pair for r in run}
        order = sorted(run, key=lambda r: -np.nan_to_num(r.gsr_avg, nan=-1.0))
        A.ablate_pair.options = tuple(f"{r.keypoint_type} + {r.solver}" for r in order)
        self.ablation_rows = rows
        return rows

    def _on_connect(self, client) -> None:
        cam = self.server.initial_camera
        client.camera.position = cam.position
        client.camera.look_at = cam.look_at

    def _on_pick(self, index: int) -> None:
        with self.state.lock:
            self.pick(index)

    # ------------------------------------------------------------------ public actions (tests use these)
    def pick(self, index: int | None) -> None:
        """Select a predicted grasp (what a click on its gripper does)."""
        with self.state.lock:
            self.state.select(index)
            self._render_selection()

    def try_selected(self, background: bool = True):
        """*Try in simulation*: run the selected grasp in pybullet and play it back."""
        with self.state.lock:
            sel = self.state.selected
            if not self.sim_scene.ok:
                raise ValueError(f"cannot simulate: {self.sim_scene.reason}")
            if sel is None:
                raise ValueError("select a grasp first (click a predicted gripper)")
            r = self.simulator.run(self.sim_scene, sel.pose[None], [sel.width])[0]
            self.last_trial = r
            self.panels.simulation_tab.sim_result.content = text.trial_markdown(r, sel.index)
            if self.recorder is not None:
                self.recorder.log_trial(r, self.sim_scene.desc, f"grasp #{sel.index}")
            self.simulator.play(self.sim_scene, r, background=background)
            return r

    def try_all(self) -> list:
        """*Try all shown*: every shown grasp in pybullet; grippers coloured by outcome, SSR shown."""
        with self.state.lock:
            s = self.state
            if not self.sim_scene.ok:
                raise ValueError(f"cannot simulate: {self.sim_scene.reason}")
            t0 = time.perf_counter()
            res = self.simulator.run(self.sim_scene, s.grasps.poses, s.grasps.widths)
            self._sim_outcomes = ((s.frame_index, s.decode_step), [r.outcome for r in res])
            self.panels.simulation_tab.sim_result.content = text.ssr_markdown(res, s.metrics, s.tolerance,
                                                                              (time.perf_counter() - t0) * 1e3)
            with self._programmatic():
                self.panels.display.color_by.value = "simulation"
            self._render(decode=True)
            return res

    def _update_sim_scene(self) -> None:
        """Enable the simulation buttons for frames with a scene, else say why not."""
        f = self.state.frame
        desc = self.sources.scene_of(f) if f is not None else None
        T = f.camera_pose if f is not None else None
        reason = "" if desc is not None and T is not None else NO_SCENE
        self.sim_scene = SimScene(desc, T, reason)
        self._sim_outcomes = None
        self.simulator.clear()
        P = self.panels.simulation_tab
        P.try_selected.disabled = P.try_all.disabled = not self.sim_scene.ok
        P.sim_result.content = ("Select a grasp, then try it in simulation." if self.sim_scene.ok
                                else f"Simulation unavailable: {reason}.")

    def _shown_outcomes(self):
        """Trial outcomes of the shown grasps when they were tried at the current decode, else None."""
        s = self.state
        o = self._sim_outcomes
        return o[1] if o is not None and o[0] == (s.frame_index, s.decode_step) else None

    def open_upload(self, name: str, content: bytes, event=None) -> bool:
        """Open uploaded bytes; on failure notify (naming the upload, never a server path) and
        keep the current scene. Returns success. Unpacking and the forward run outside the lock."""
        shown, _ = upload_name(name)
        return self._load_or_keep(event, lambda: self.sources.open_bytes(name, content, self.limits),
                                  f"upload {shown}", upload=True)

    # ------------------------------------------------------------------ loading
    def _load_generated(self) -> None:
        """Generate (or take from the cache) the chosen scene and show it; the lock is held only
        to swap it in, so call this without holding it."""
        spec = self._gen
        self._set_status(f"generating {spec.label()}&hellip;")
        if self._load_or_keep(None, lambda: self.sources.generated(spec), spec.label()):
            with self.state.lock, self._programmatic():  # so choosing the same file again reloads it
                self.panels.source.file.value = NO_FILE

    def _load_or_keep(self, event, get_frame: Callable[[], RGBDFrame], label: str, upload: bool = False) -> bool:
        """Open a frame and show it; on failure notify and keep the current scene.

        Opening (reading, unpacking) and the network's forward run before the lock is taken;
        only the swap to the new state and the redraw hold it."""
        try:
            frame = get_frame()
            outputs = self.state.run_forward(frame, label)
        except Exception as e:  # FrameError and anything a broken file throws
            if isinstance(e, FrameError):
                msg = str(e)
            else:  # an unexpected error's text may hold server paths: uploads get its type only
                msg = f"could not be read ({type(e).__name__})" if upload else f"{type(e).__name__}: {e}"
            self._notify(event, f"Could not open {label}", msg + " (the current scene is kept)")
            with self.state.lock:
                if self.state.frame is not None:
                    self._render_status()
            return False
        with self.state.lock:
            self._load(frame, label, outputs)
        return True

    def _load(self, frame: RGBDFrame, label: str, outputs=None) -> None:
        self.state.set_frame(frame, label, outputs)  # on a model failure the state keeps the previous frame
        self._gt_key = self._hm_key = None
        self._update_sim_scene()
        self._render(frame=True, decode=True)
        if self.recorder is not None:
            self._log_frame()

    def _refresh_files(self) -> None:
        self._files = self.sources.listed()
        with self._programmatic():
            self.panels.source.file.options = (NO_FILE, *self._files)

    def _sync_generator_widgets(self) -> None:
        S = self.panels.source
        with self._programmatic():
            S.gen_mode.value = self._gen.mode
            S.gen_seed.value = self._gen.seed
            S.gen_view.value = self._gen.view

    # ------------------------------------------------------------------ recording (rerun)
    def _set_recording(self, on: bool) -> None:
        """The Record toggle: the first tick opens the session's one file; later ticks pause
        and resume it."""
        P = self.panels.recording
        rec = self.recorder
        if not on:
            if rec is not None and not rec.capped:
                rec.paused = True
                P.record_path.content = f"paused; file: `{rec.path}` (tick Record to resume it)"
            elif rec is None:
                P.record_path.content = "not recording"
            return
        if rec is not None and rec.capped:
            with self._programmatic():
                P.record.value = False
            raise ValueError(f"{rec.path.name} reached the recording cap of {size_text(rec.max_bytes)} "
                             "(setting recording_max_bytes); restart the app to record again")
        if rec is None:
            from kgn_viz.recording.recorder import Recorder, resolve_rrd_option  # lazy: rerun (~2 s) only once recording is switched on

            src = re.sub(r"[^A-Za-z0-9_.-]+", "_", self.state.source_label or "app").strip("_") or "app"
            path = None if self.rrd in (None, "off") else resolve_rrd_option(self.rrd, src)  # a folder: a file in it
            rec = Recorder(path, source=src, max_bytes=self.limits.recording_max_bytes, web_host=self.host)
            self.recorder, self.last_recording = rec, rec.path
            if P.serve_web.value:
                self._set_web(True)
        rec.paused = False
        P.record_path.content = f"recording to `{rec.path}` (stops at {size_text(rec.max_bytes)})"
        if self.state.frame is not None:
            self._log_frame()

    def _set_web(self, on: bool) -> None:
        """Rerun's web viewer for the session's recording, on the app's own host; off stops it."""
        P, rec = self.panels.recording, self.recorder
        if not on:
            if rec is not None:
                rec.stop_web()
            P.web_link.content = ""
            return
        if rec is None or rec.capped:
            P.web_link.content = "tick *Record to .rrd* to stream to the rerun web viewer"
            return
        P.web_link.content = f"[open the live rerun viewer]({rec.start_web()})"

    def _check_cap(self) -> None:
        rec = self.recorder
        if rec is None or not rec.capped or self._cap_notified:
            return
        self._cap_notified = True
        R = self.panels.recording
        self._notify(None, "Recording stopped",
                     f"{rec.path.name} reached the size cap of {size_text(rec.max_bytes)} (setting recording_max_bytes) "
                     "and was closed; the app goes on without recording", color="yellow", auto_close=None)
        with self._programmatic():
            R.record.value = False
        R.record_path.content = f"stopped at the size cap; file: `{rec.path}`"
        R.web_link.content = ""

    def _log_frame(self) -> None:
        s = self.state
        try:
            self.recorder.log_frame(s.frame, s.raw, frame_index=s.frame_index)
            self._log_decode()
            self._check_cap()
        except Exception as e:
            traceback.print_exc()
            self.panels.recording.record_path.content = f"recording failed: {e}"

    def _log_decode(self) -> None:
        s = self.state
        if self.recorder is None:
            return
        try:
            self.recorder.log_decode(s.frame, s.grasps, s.params, s.metrics, step=s.decode_step, tolerance=s.tolerance)
            self._check_cap()
        except Exception as e:
            traceback.print_exc()
            self.panels.recording.record_path.content = f"recording failed: {e}"

    # ------------------------------------------------------------------ drawing
    def _set_status(self, text: str) -> None:
        if self.panels is not None:
            self.panels.status.content = f"**KGN viewer** &mdash; {text}"

    def _render_status(self) -> None:
        s = self.state
        n = len(s.grasps)
        src = s.source_label or "no scene"
        extra = f"<br>{self.model_note}" if self.model_note else ""
        if self.panels.kgn.pred_source.value == PREDICTION_SOURCES[1] and s.frame is not None and s.frame.gt is None:
            extra += "<br>the oracle needs ground truth, which this frame does not have"
        self._set_status(f"{src}: **{n}** grasps shown{extra}")

    def _render(self, frame: bool = False, decode: bool = True) -> None:
        """Draw everything that depends on the state (under the state lock)."""
        if self.state.frame is None:
            return
        t0 = time.perf_counter()
        with self.server.atomic():
            if frame:
                self.layers.set_frame(self.state.frame, max_points=self.limits.browser_points)
                self._render_source_info()
                self._render_reference()
            if decode:
                self._render_grasps()
                self.layers.set_plane(self.state.grasps.plane, self.layers.cloud_center)
                self._render_panels_text()
                self._render_images()
                self._render_selection(images=False)
            self._render_visibility()
            self._render_status()
        self.draw_ms = (time.perf_counter() - t0) * 1e3
        self.panels.kgn.timing.content = text.timing_markdown(self.state.stats, self.draw_ms)
        if decode and not frame and self.recorder is not None:
            self._log_decode()

    def _pred_colors(self) -> np.ndarray:
        s, g = self.state, self.state.grasps
        matched = s.metrics.pred_matched if s.metrics is not None else None
        return C.grasp_colors(self.panels.display.color_by.value, g.scores, g.classes, matched, lo=s.params.threshold,
                              outcomes=self._shown_outcomes())

    def _gt_subset(self) -> np.ndarray:
        gt = self.state.frame.gt
        if gt is None:
            return np.zeros(0, int)
        n, cap = len(gt), int(self.panels.display.gt_max.value)
        if n <= cap:
            return np.arange(n)
        return np.unique(np.linspace(0, n - 1, cap).round().astype(int))

    def _render_grasps(self) -> None:
        s, D = self.state, self.panels.display
        style = D.style.value
        g = s.grasps
        self.layers.pred.update(g.poses, g.widths, self._pred_colors(), style)
        gt = s.frame.gt
        mode = D.color_by.value
        key = (s.frame_index, style, int(D.gt_max.value), mode, s.tolerance_index if mode == "match" else None,
               s.decode_step if mode == "match" else None)
        if gt is not None and key != self._gt_key:
            idx = self._gt_subset()
            covered = np.asarray(s.metrics.gt_matched, bool)[idx] if mode == "match" and s.metrics is not None else None
            col = C.gt_colors(covered, len(idx))
            self.layers.gt.update(gt.poses[idx], gt.widths[idx], col, style)
            self._gt_key = key
        elif gt is None:
            self.layers.gt.clear()

    def _render_reference(self) -> None:
        ref = reference_grasps(self.state.frame)
        if ref is None or not len(ref):
            self.layers.ref.clear()
            return
        self.layers.ref.update(ref.poses, ref.widths, np.tile(C.REF_COLOR, (len(ref), 1)), self.panels.display.style.value)

    def _render_visibility(self) -> None:
        P, L = self.panels.display, self.layers
        if L.cloud is not None:
            L.cloud.visible = bool(P.show_cloud.value)
        if L.frustum is not None:
            L.frustum.visible = bool(P.show_camera.value)
        L.pred.visible = bool(P.show_pred.value)
        L.gt.visible = bool(P.show_gt.value)
        L.ref.visible = bool(P.show_ref.value)
        if L.plane is not None:
            L.plane.visible = bool(P.show_plane.value) and self.state.grasps.plane is not None

    def _render_source_info(self) -> None:
        self.panels.source.source_info.content = text.source_info_markdown(self.state.frame, self.state.source_label)

    def _render_panels_text(self) -> None:
        s, K, D = self.state, self.panels.kgn, self.panels.display
        p = s.params
        ok, _ = valid_solvers(p.keypoint_type)
        with self._programmatic():
            if tuple(K.solver.options) != tuple(ok):
                K.solver.options = ok
            K.solver.value = p.solver
            K.kpt_type.value = p.keypoint_type
            K.depth_refine.value = p.depth_refine
            K.workspace.value = p.workspace
            K.collision.value = p.collision
            K.peaks.value = peak_label(p.nms_kernel)
        K.solver_note.content = solver_note(p.keypoint_type)
        D.legend.content = C.legend_markdown(D.color_by.value, s.frame.gt is not None, p.threshold, s.tolerance)
        self.panels.metrics_tab.metrics.content = text.metrics_markdown(s)

    def _render_images(self) -> None:
        s, P = self.state, self.panels.images_tab
        f = s.frame
        img = f.rgb.copy()
        kt = s.params.keypoint_type
        if P.show_gt_kpts.value and f.gt is not None and len(f.gt):
            idx = self._gt_subset()
            gk = project_keypoints(f.gt.poses[idx], f.K, kt)
            draw_keypoints(img, gk, kt, tuple(int(v) for v in C.GT_COLOR), thickness=1, dots=False)
        g = s.grasps
        if len(g):
            draw_keypoints(img, g.keypoints, kt, self._pred_colors(), thickness=1, dots=len(g) <= 120)
        if s.selected is not None:
            draw_selected(img, s.selected.keypoints, s.selected.center, kt)
        P.keypoint_image.image = img
        # Heatmap: the blend only changes with the frame or the chosen channel.
        ch = heatmap_channel(P.heatmap_choice.value)
        if s.raw is not None:
            key = (s.frame_index, ch)
            if key != self._hm_key:
                self._hm_base = heatmap_overlay(f.rgb, s.raw.hm, ch)
                self._hm_key = key
            hm = self._hm_base.copy()
            for (u, v), c in zip(g.centers, self._pred_colors()):
                if np.isfinite(u) and np.isfinite(v):
                    cv2.drawMarker(hm, (int(u), int(v)), tuple(int(x) for x in c), cv2.MARKER_CROSS, 8, 1)
            P.heatmap_image.image = hm

    def _render_selection(self, images: bool = True) -> None:
        s, T = self.state, self.panels.selection_tab
        sel = s.selected
        if sel is None:
            T.details.content = text.NO_SELECTION
            self.layers.set_selected(None)
        else:
            T.details.content = text.selection_markdown(sel, len(s.grasps), s.tolerance)
            self.layers.set_selected(sel.pose, sel.width, self.panels.display.style.value)
        if images:
            self._render_images()

    # ------------------------------------------------------------------ introspection (tests, bench)
    def drawn_counts(self) -> dict[str, int]:
        return {"pred": self.layers.pred.n_drawn, "gt": self.layers.gt.n_drawn, "ref": self.layers.ref.n_drawn}


def run_app(host: str = "127.0.0.1", port: int = 8080, checkpoint=None, scene=None, rrd="auto",
            params: DecodeParams = DecodeParams(), runtime: str = DEFAULT_RUNTIME) -> None:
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
