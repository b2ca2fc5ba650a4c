"""`kgn-viz eval` on a backend (kgn_viz.backends.executors): one task per view, pooled in view order.

Each worker process loads the checkpoint once (on its first view) and keeps it; results come
back in any order and are sorted into view order before pooling, so the pooled numbers are
the ones a single in-process run gives (``evaluate.pool_views`` is the one pooling code).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

from kgn_viz.evaluate.results import EvalResult
from kgn_viz.evaluate.views import ViewResult, evaluate_view, pool_views
from kgn_viz.evaluate.metrics import TOLERANCES
from kgn_viz.settings import DEFAULT_RUNTIME
from kgn_viz.types import DEFAULT_DECODE, DecodeParams

# Per worker process: (checkpoint path, runtime) -> Predictor (the network is loaded once, not per view).
_PREDICTORS: dict = {}


@dataclass(frozen=True)
class EvalJob:
    checkpoint: str
    params: DecodeParams = DEFAULT_DECODE
    tolerances: tuple = TOLERANCES
    runtime: str = DEFAULT_RUNTIME  # predictor.RUNTIMES: every worker runs the network the same way
    sim: object | None = None  # kgn_viz.trials.evaluate.SimJob: pybullet trials per view (eval --sim / --sim-gt)
    gripper: object | None = None  # io.gripper_models.GripperModel applied after the decode (eval --gripper)
    filters: object | None = None  # decode.execution.ExecutionFilters (eval --approach-cone ...)


@dataclass
class EvalRun:
    result: EvalResult | None  # pooled result; None when a view failed
    failed: list[dict] = field(default_factory=list)  # {"view": path, "error": "Type: message"}


def _predictor(job: EvalJob):
    from kgn_viz.network.original_predictor import load_any

    key = (job.checkpoint, job.runtime)
    if key not in _PREDICTORS:
        _PREDICTORS[key] = load_any(job.checkpoint, runtime=job.runtime)
    return _PREDICTORS[key]


def _view_task(job: EvalJob, recorder, item: tuple[int, str]) -> ViewResult:
    i, path = item
    return evaluate_view(path, _predictor(job), job.params, job.tolerances, recorder, i, job.sim, job.gripper,
                         job.filters)


def evaluate_on(backend, views: Sequence[Path], job: EvalJob, predictor=None, recorder=None,
                progress: bool = True) -> EvalRun:
    """Every view as one task on ``backend`` (an entered LocalBackend or RayBackend).

    ``predictor``: the already loaded network for ``job.checkpoint``, reused by in-process
    work. ``recorder`` needs the views in this process (LocalBackend with one worker).
    """
    from tqdm import tqdm

    if predictor is not None:
        _PREDICTORS[(job.checkpoint, job.runtime)] = predictor
    items = [(i, str(p)) for i, p in enumerate(views)]
    results: list[ViewResult | None] = [None] * len(items)
    failed = []
    with tqdm(total=len(items), desc=f"eval ({backend.name})", disable=not progress, mininterval=5) as bar:
        for o in backend.map(functools.partial(_view_task, job, recorder), items):
            if o.ok:
                results[o.index] = o.value
            else:
                failed.append({"view": o.item[1], "error": o.error})
                bar.write(f"view {o.item[1]} failed: {o.error}")
            bar.update(1)
    if failed:
        return EvalRun(None, sorted(failed, key=lambda f: f["view"]))
    return EvalRun(pool_views(results, job.params, job.tolerances))
