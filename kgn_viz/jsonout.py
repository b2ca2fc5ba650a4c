"""JSON the way every kgn-viz output file is written: strictly valid, NaN and infinities as null.

Python's ``json`` writes ``NaN``/``Infinity`` by default, which no strict parser accepts; a grasp
with no reprojection error or a metric with nothing to average must read back as ``null``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np


def finite_or_none(obj):
    """``obj`` with numpy values as Python ones and every non-finite float as None (recursively)."""
    if isinstance(obj, dict):
        return {str(k): finite_or_none(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite_or_none(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return finite_or_none(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, (str, type(None))):
        return obj
    if isinstance(obj, Path):
        return str(obj)
    return str(obj)


def dumps(obj, indent: int | None = 1) -> str:
    return json.dumps(finite_or_none(obj), indent=indent, allow_nan=False)


def write_json(path: str | Path, obj, indent: int | None = 1) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(dumps(obj, indent) + "\n")
    return path
