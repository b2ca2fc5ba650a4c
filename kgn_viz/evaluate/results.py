"""Typed results of an evaluation run (``eval``), and their JSON form (the files ``eval --json`` writes).

``Rates`` are one tolerance's pooled counts and rates; ``EvalResult`` is a whole split: overall,
per shape, small objects, detection counts, speed, and the pybullet trial tables when run.
``to_json`` gives the same keys the files have always had, so old result files still compare.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field


@dataclass(frozen=True)
class Rates:
    """GSR / GCR / OSR at one tolerance, with the counts they come from (pooled over views)."""

    gsr: float
    gcr: float
    osr: float
    n_pred: int
    n_pred_matched: int
    n_gt: int
    n_gt_matched: int
    n_objects: int
    n_objects_success: int

    @classmethod
    def from_pool(cls, d: dict) -> "Rates":
        return cls(**{k: d[k] for k in cls.__dataclass_fields__})


@dataclass(frozen=True)
class Timing:
    forward_median: float  # ms
    decode_pnp_median: float  # ms
    end_to_end_median: float  # ms


@dataclass
class EvalResult:
    """One evaluation run over a split (``evaluate.views.evaluate`` / ``pool_views``)."""

    params: dict  # the DecodeParams fields
    tolerances: list[list[float]]  # (metres, degrees) per tolerance
    n_views: int
    overall: list[Rates]  # one per tolerance
    overall_view_mean: list[dict[str, float]]  # gsr / gcr / osr averaged over views (not pooled)
    per_type: dict[str, list[Rates]]  # shape -> one per tolerance
    small_objects: dict[str, dict[str, float]]  # stick / ring: gcr, osr averaged over tolerances
    counts_mean: dict[str, float]  # decode counts per view
    timing: Timing
    fps: float
    per_view: list[dict]  # view name, n_pred, per-tolerance rates
    sim: dict | None = None  # trials.evaluate.pool_sim of the predictions (eval --sim)
    sim_gt: dict | None = None  # the same for the ground truth (eval --sim-gt)
    run: dict = field(default_factory=dict)  # where it ran: data, split, checkpoint, runtime (set by the command)

    def to_json(self) -> dict:
        out = {}
        if self.sim is not None:
            out["sim"] = self.sim
        if self.sim_gt is not None:
            out["sim_gt"] = self.sim_gt
        out.update(
            params=self.params, tolerances=self.tolerances, n_views=self.n_views,
            overall=[asdict(r) for r in self.overall], overall_view_mean=self.overall_view_mean,
            per_type={t: [asdict(r) for r in rows] for t, rows in self.per_type.items()},
            small_objects=self.small_objects, counts_mean=self.counts_mean, timing_ms=asdict(self.timing),
            fps=self.fps, per_view=self.per_view,
        )
        out.update(self.run)
        return out
