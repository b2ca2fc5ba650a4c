"""App state and logic, free of viser: the one owner of what the app shows.

One frame, where its predictions come from (the network or the encoded labels), its cached
network outputs, the decode settings, the generator spec and the trial outcomes. The network
runs once per frame (``set_frame``); every decode/PnP setting change (``set_params``)
re-decodes the cached ``RawOutputs``; a tolerance change only recomputes metrics; a selection
change touches neither. All mutation happens under ``self.lock`` (an RLock, because viser
fires update callbacks synchronously when the server assigns a handle's value, so a callback
may re-enter).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from kgn_viz.decode.pipeline import decode, frame_geometry, geometry_key, score_grasps
from kgn_viz.evaluate.metrics import TOLERANCES, compute_metrics
from kgn_viz.decode.pnp import check_solver
from kgn_viz.decode.pnp import solver_support as _support
from kgn_viz.network.original_decode import check_original_params
from kgn_viz.keypoints import KEYPOINT_TYPES
from kgn_viz.types import DEFAULT_DECODE, SOLVERS, DecodeParams, FrameError, Grasps, RawOutputs, RGBDFrame, require_dz
from kgn_viz.app.model_compare import Comparison
from kgn_viz.app.sources import GeneratorSpec
from kgn_viz.app.robot_view import RobotSettings

ForwardFn = Callable[[RGBDFrame], RawOutputs]

# Where the shown predictions come from: the network, or the frame's labels encoded as outputs.
NETWORK, LABELS = PREDICTION_SOURCES = ("network", "labels (ground truth)")

# Order in which a replacement solver is picked when the current one cannot take a keypoint set.
SOLVER_PREFERENCE = ("IPPE", "P3P", "AP3P", "SQPNP", "ITERATIVE", "IPPE_SQUARE", "EPNP")


def tolerances() -> tuple[tuple[float, float], ...]:
    return tuple(TOLERANCES)


def solver_support(kpt_type: str) -> dict[str, str | None]:
    """solver -> None if usable with ``kpt_type`` else the reason (kgn_viz.decode.pnp)."""
    return dict(_support(kpt_type))


def valid_solvers(kpt_type: str) -> tuple[list[str], dict[str, str]]:
    """(usable solvers in SOLVERS order, {unusable solver: reason})."""
    sup = solver_support(kpt_type)
    return [s for s, r in sup.items() if r is None], {s: r for s, r in sup.items() if r is not None}


def solver_note(kpt_type: str) -> str:
    """Markdown line explaining which solvers the keypoint set rules out, and why."""
    _, bad = valid_solvers(kpt_type)
    if not bad:
        return f"All PnP solvers accept **{kpt_type}** keypoints."
    lines = [f"Not available for **{kpt_type}**:"]
    lines += [f"- `{s}`: {r}" for s, r in bad.items()]
    return "\n".join(lines)


@dataclass
class Selection:
    """Details of one clicked predicted grasp (everything the details panel shows)."""

    index: int
    score: float
    cls: int
    width: float
    reproj_error: float
    pose: np.ndarray
    keypoints: np.ndarray  # (4, 2) px
    center: np.ndarray  # (2,) px
    nearest_gt: int | None = None
    t_err: float | None = None
    r_err_deg: float | None = None
    matched: bool | None = None
    success: float | None = None  # learned trial-success probability (decode.score)


@dataclass
class Stats:
    """Counters and timings; tests use the counters to prove caching works."""

    n_forward: int = 0
    n_decode: int = 0
    n_metrics: int = 0
    forward_ms: float = 0.0
    decode_ms: float = 0.0
    metrics_ms: float = 0.0


@dataclass(frozen=True)
class Outputs:
    """A frame's network outputs computed outside the lock (AppState.run_forward)."""

    forward: object
    raw: RawOutputs | None
    forward_ms: float


class AppState:
    """The app's single source of truth. Viser-free so it can be unit-tested."""

    def __init__(self, forward: ForwardFn | None, params: DecodeParams | None = None, tolerance_index: int = 0) -> None:
        self.lock = threading.RLock()
        self.forward = forward  # what set_frame runs: the network's forward, the labels', or None
        self.network: ForwardFn | None = forward  # the loaded network's forward (None: none loaded)
        self.prediction_source = NETWORK
        self.network_note = ""  # why the network is not available, when it is not
        self.model = None  # app.models.LoadedModel behind ``network`` (None: injected or none loaded)
        self.app_params = params or DEFAULT_DECODE  # the CLI's decode: what a kgn-viz network starts with
        # A second model on the same frame (app.model_compare.Comparison), drawn as its own layer
        self.comparison = None
        self.generator = GeneratorSpec()  # the generator's scene (shown or not: the Source panel's choice)
        self.params = params or DEFAULT_DECODE
        self.tolerance_index = tolerance_index
        self.frame: RGBDFrame | None = None
        self.source_label = ""
        self.raw: RawOutputs | None = None
        self.grasps: Grasps = Grasps.empty()
        self.metrics = None
        self.selected: Selection | None = None
        # Whether each decode scores every grasp with the learned success score (the "success score" colouring
        # needs them all, ~3 ms of a slider update); otherwise only the selected grasp's is computed, for its details
        self.score_every = False
        self.stats = Stats()
        self.frame_index = -1  # bumps per frame (rerun's frame timeline)
        self.decode_step = -1  # bumps per decode (rerun's decode timeline)
        self.model_error: str | None = None  # why no predictions are shown, if so
        # The table plane and the collision check's observed points depend on the frame and a few
        # settings, not on the sliders: made once per (frame, workspace, collision, max_range), not on
        # every re-decode.
        self._geometry_key: tuple | None = None
        self._frame_geometry = None  # decode.FrameGeometry of the current frame
        # ((frame_index, decode_step), one trial outcome per shown grasp) of the last *Try all shown*
        self._trial_outcomes: tuple[tuple[int, int], list[str]] | None = None
        self.robot = RobotSettings()  # gripper, TCP, base frame, execution filters (app.gripper_panel)

    # ---- helpers -------------------------------------------------------------------------
    @property
    def tolerance(self) -> tuple[float, float]:
        return tolerances()[self.tolerance_index]

    @property
    def uses_labels(self) -> bool:
        return self.prediction_source == LABELS

    def shown_outcomes(self) -> list[str] | None:
        """Trial outcomes of the shown grasps when they were tried at the current decode, else None."""
        o = self._trial_outcomes
        return o[1] if o is not None and o[0] == (self.frame_index, self.decode_step) else None

    # ---- mutations -----------------------------------------------------------------------
    def set_prediction_source(self, source: str) -> None:
        """Predictions from the network or from the frame's labels (takes effect with the next frame)."""
        if source not in PREDICTION_SOURCES:
            raise ValueError(f"predictions come from one of {PREDICTION_SOURCES}, got {source!r}")
        with self.lock:
            self.prediction_source = source
            if source == LABELS:
                from kgn_viz.app.models import labels_forward  # lazy: app.models imports torch

                self.forward = labels_forward
            else:
                self.forward = self.network

    def set_model(self, model) -> None:
        """Run ``model`` (app.models.LoadedModel) from the next frame on, starting from the decode it
        serves (an original checkpoint: the original's; ours: the app's). Re-run ``set_frame`` after."""
        with self.lock:
            self.model, self.network, self.network_note = model, model.forward, ""
            if not self.uses_labels:
                self.forward = self.network
            self.params = model.decode_defaults or self.app_params

    def preset_base(self) -> DecodeParams:
        """What a decode preset leaves the fields it does not set at: the shown model's own decode (an original
        checkpoint's), else ``DecodeParams()``."""
        return getattr(self.model, "decode_defaults", None) or DecodeParams()

    def comparison_for(self, model) -> Comparison:
        """A second model (app.models.LoadedModel) with the decode it serves; run it, then set_comparison."""
        return Comparison(model, model.decode_defaults or self.app_params)

    def set_comparison(self, comparison: Comparison | None) -> None:
        """Show ``comparison`` beside the shown model on every frame (None: none). Its forward on the
        shown frame is best run before (``comparison.run``, no lock); set_frame runs it on later frames."""
        with self.lock:
            self.comparison = comparison
            if comparison is not None and self.frame is not None:
                comparison.run(self.frame, self.frame_index)

    def model_rows(self) -> list:
        """Metrics-tab rows (app.model_compare.ModelRow) of the shown and the second model; [] without one."""
        c = self.comparison
        if c is None or self.frame is None:
            return []
        label = LABELS if self.uses_labels else (self.model.label if self.model is not None else "network")
        return c.rows((label, self.grasps, self.stats.forward_ms, self.metrics), self.frame, self.tolerance)

    def serves(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """(keypoint types, solvers) the shown predictions can be decoded with."""
        if self.model is None or self.uses_labels:
            return KEYPOINT_TYPES, SOLVERS
        return self.model.keypoint_types, self.model.solvers

    def usable_solvers(self, kpt_type: str | None = None) -> list[str]:
        """Solvers for ``kpt_type`` (default the current one) that this model serves, in SOLVERS order."""
        ok, _ = valid_solvers(kpt_type or self.params.keypoint_type)
        return [s for s in ok if s in self.serves()[1]]

    def set_trial_outcomes(self, outcomes: list[str]) -> None:
        """One outcome per shown grasp, tried at the current decode."""
        with self.lock:
            self._trial_outcomes = ((self.frame_index, self.decode_step), list(outcomes))

    def run_forward(self, frame: RGBDFrame, label: str = "") -> "Outputs":
        """The network on ``frame``; takes no lock, so the slow forward never blocks other
        callers (pass the result to :meth:`set_frame`). FrameError when the model fails."""
        if not isinstance(frame, RGBDFrame):
            raise FrameError(f"expected an RGBDFrame, got {type(frame).__name__}")
        fwd = self.forward
        if fwd is None:
            return Outputs(None, None, 0.0)
        t0 = time.perf_counter()
        try:
            raw = fwd(frame)
        except Exception as e:
            raise FrameError(f"{label or frame.name}: the model failed on this frame "
                             f"({type(e).__name__}: {e})") from e
        return Outputs(fwd, raw, (time.perf_counter() - t0) * 1e3)

    def set_frame(self, frame: RGBDFrame, label: str = "", outputs: "Outputs | None" = None) -> None:
        """New frame: run the network once (or take ``outputs`` from :meth:`run_forward`), cache
        its outputs, decode.

        If the network fails on ``frame`` the previous frame stays (re-decoded) and FrameError says why.
        """
        if not isinstance(frame, RGBDFrame):
            raise FrameError(f"expected an RGBDFrame, got {type(frame).__name__}")
        with self.lock:
            if outputs is None or outputs.forward is not self.forward:  # none yet, or the network changed since
                try:
                    outputs = self.run_forward(frame, label)
                except FrameError:
                    if self.frame is not None:  # keep (and redraw) the previous frame
                        self._redecode()
                    raise
            raw = outputs.raw
            self.model_error = "no model loaded" if self.forward is None else None
            if self.forward is not None:
                self.stats.forward_ms = outputs.forward_ms
                self.stats.n_forward += 1
            self.frame, self.raw, self.source_label = frame, raw, label or frame.name
            self.frame_index += 1
            self.selected = None
            self._redecode()
            if self.comparison is not None:
                self.comparison.run(frame, self.frame_index)

    def set_params(self, **changes) -> list[str]:
        """Change decode settings; re-decode the cached outputs if anything changed.

        Returns human-readable notes (e.g. the solver was switched because the new
        keypoint set cannot use it). An explicit invalid solver raises SolverError.
        """
        notes: list[str] = []
        with self.lock:
            new = self.params.with_(**changes)
            if "keypoint_type" in changes and "solver" not in changes:
                ok, bad = self.usable_solvers(new.keypoint_type), valid_solvers(new.keypoint_type)[1]
                if new.solver not in ok:
                    repl = next(s for s in SOLVER_PREFERENCE if s in ok)
                    notes.append(
                        f"{new.solver} cannot take {new.keypoint_type} keypoints "
                        f"({bad.get(new.solver, 'unsupported')}); switched to {repl}."
                    )
                    new = new.with_(solver=repl)
            check_solver(new.keypoint_type, new.solver)
            if self.raw is not None:
                require_dz(new.depth_refine, self.raw.dz is not None)  # before anything changes
            if self.raw is not None and self.raw.original is not None:
                check_original_params(new)  # what an original checkpoint cannot serve, by name
            new = new.with_(topk=int(new.topk), threshold=float(new.threshold))
            if new != self.params:
                self.params = new
                self._redecode()
            return notes

    def set_robot(self, **changes) -> None:
        """Change the robot settings (app.robot_view.RobotSettings fields) and re-decode."""
        with self.lock:
            for k, v in changes.items():
                if not hasattr(self.robot, k):
                    raise ValueError(f"no robot setting {k!r}")
                setattr(self.robot, k, v)
            if self.frame is not None:
                self._redecode()

    def set_tolerance(self, index: int) -> None:
        with self.lock:
            index = int(index)
            if not 0 <= index < len(tolerances()):
                raise ValueError(f"tolerance index {index} out of range")
            if index != self.tolerance_index:
                self.tolerance_index = index
                self._recompute_metrics()
                if self.selected is not None:
                    self.select(self.selected.index)

    def select(self, index: int | None) -> Selection | None:
        """Select predicted grasp ``index`` (in the current decode), or clear with None."""
        with self.lock:
            if index is None or not 0 <= int(index) < len(self.grasps):
                self.selected = None
                return None
            i = int(index)
            g = self.grasps
            sel = Selection(
                index=i,
                score=float(g.scores[i]),
                cls=int(g.classes[i]),
                width=float(g.widths[i]),
                reproj_error=float(g.reproj_errors[i]),
                pose=np.array(g.poses[i]),
                keypoints=np.array(g.keypoints[i]),
                center=np.array(g.centers[i]),
                success=float(g.success[i]) if g.success is not None else self._success_of(i),
            )
            m = self.metrics
            if m is not None and len(m.nearest_gt) > i and m.n_gt > 0:
                sel.nearest_gt = int(m.nearest_gt[i])
                sel.t_err = float(m.nearest_t_err[i])
                sel.r_err_deg = float(m.nearest_r_err_deg[i])
                sel.matched = bool(m.pred_matched[i])
            self.selected = sel
            return sel

    def set_score_every(self, on: bool) -> None:
        """Score every grasp of each decode (on: the success colouring shows them), or only the selected one.
        Turning it on scores the grasps shown now, without a re-decode, so the selection stays."""
        with self.lock:
            self.score_every = bool(on)
            g = self.grasps
            if self.score_every and g.success is None and len(g) and self.frame is not None:
                self.grasps = replace(g, success=score_grasps(g, self.frame, self.params, self._geometry(),
                                                              self.robot.gripper))

    # ---- internals -----------------------------------------------------------------------
    def _success_of(self, i: int) -> float | None:
        """The learned success score of shown grasp ``i`` alone (its details show it)."""
        if self.frame is None:
            return None
        return float(score_grasps(self.grasps, self.frame, self.params, self._geometry(), self.robot.gripper, i)[0])

    def _redecode(self) -> None:
        if self.raw is None or self.frame is None:
            self.grasps = Grasps.empty()
        else:
            if self.params.depth_refine == "learned" and self.raw.dz is None:
                # new outputs (another checkpoint) without a dz head: the paper's refinement instead
                self.params = self.params.with_(depth_refine="surface")
            t0 = time.perf_counter()
            params = self.params.with_(success_score=True) if self.score_every else self.params
            self.grasps = self.robot.apply(decode(self.raw, self.frame, params, geometry=self._geometry(),
                                                  gripper=self.robot.gripper), self.frame)
            self.stats.decode_ms = (time.perf_counter() - t0) * 1e3
            self.stats.n_decode += 1
        self.decode_step += 1
        self._recompute_metrics()
        self.selected = None  # a re-decode renumbers the grasps

    def _geometry(self):
        """The frame's table plane and observed points, fitted once per frame and settings."""
        p = self.params
        key = (self.frame_index, id(self.frame)) + geometry_key(p)
        if key != self._geometry_key:
            self._geometry_key, self._frame_geometry = key, frame_geometry(self.frame, p)
        return self._frame_geometry

    def _recompute_metrics(self) -> None:
        if self.frame is None or self.frame.gt is None:
            self.metrics = None
            return
        d, theta = self.tolerance
        t0 = time.perf_counter()
        self.metrics = compute_metrics(self.grasps.poses, self.frame.gt, d, theta)
        self.stats.metrics_ms = (time.perf_counter() - t0) * 1e3
        self.stats.n_metrics += 1

    # ---- read-only views -----------------------------------------------------------------
    def counts(self) -> dict[str, int]:
        c = dict(self.grasps.counts)
        c.setdefault("shown", len(self.grasps))
        return c
