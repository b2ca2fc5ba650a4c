"""Coverage per shape from holds_sweep.py's rows: GSR / GCR pooled per object kind, over one or more sweeps.

    .venv/bin/python scripts/holds_shapes.py artifacts/c4_cov_val=data/cov_val artifacts/c4_cov_val2=data/cov_val2 \
        [--variants base,hold] [--tol 2]

Each argument is OUT=DATA: a holds_sweep.py --out folder (its sim.jsonl) and the split it swept (each scene's
scene.json names its object's kind; single-object scenes). Prints one markdown table: per variant, pooled GSR /
GCR at every tolerance, then GCR at ``--tol`` (index into TOLERANCES) per shape.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from kgn_viz.evaluate.metrics import TOLERANCES
from kgn_viz.rates import Pool


def scene_kinds(data: Path) -> dict[str, str]:
    """scene folder name -> its (first) object's kind."""
    return {p.parent.name: json.loads(p.read_text())["objects"][0]["shape"]["kind"] for p in data.glob("*/scene.json")}


def pooled(rows: list[tuple[str, dict]]) -> tuple[dict[str, Pool], Pool]:
    """(per kind, all): metric counts summed over the rows (kind, row)."""
    per: dict[str, Pool] = {}
    total = Pool(len(TOLERANCES))
    for kind, r in rows:
        for pool in (per.setdefault(kind, Pool(len(TOLERANCES))), total):
            for i, m in enumerate(r["metrics"]):
                pool.add(i, **m)
    return per, total


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("sweeps", nargs="+", help="OUT=DATA pairs")
    ap.add_argument("--variants", default=None, help="comma-separated (default: every variant in the rows, in order)")
    ap.add_argument("--tol", type=int, default=2, help="tolerance index of the per-shape GCR (0: 1 cm, 1: 2 cm, 2: 3 cm)")
    a = ap.parse_args()
    rows: dict[str, list[tuple[str, dict]]] = {}
    for pair in a.sweeps:
        out, data = pair.split("=")
        kinds = scene_kinds(Path(data))
        for line in (Path(out) / "sim.jsonl").read_text().splitlines():
            r = json.loads(line)
            rows.setdefault(r["variant"], []).append((kinds[r["view"].split("/")[0]], r))
    names = [n for n in a.variants.split(",") if n in rows] if a.variants else list(rows)  # unswept names skipped
    shapes = sorted({k for rs in rows.values() for k, _ in rs})
    n_gt = {s: sum(r["metrics"][a.tol]["n_gt"] for k, r in rows[names[0]] if k == s) for s in shapes}
    print(f"GCR per shape at tolerance {a.tol} (labels per shape: "
          + ", ".join(f"{s} {n_gt[s]}" for s in shapes) + ")\n")
    print("| variant | views | GSR/GCR 1cm | 2cm | 3cm | " + " | ".join(shapes) + " |")
    print("|---" * (5 + len(shapes)) + "|")
    for n in names:
        per, total = pooled(rows[n])
        tol = [f"{100 * x['gsr']:.1f}/{100 * x['gcr']:.1f}" for x in total.rates()]
        shape_gcr = [f"{100 * per[s].rates()[a.tol]['gcr']:.1f}" if s in per else "-" for s in shapes]
        print(f"| {n} | {len(rows[n])} | " + " | ".join(tol) + " | " + " | ".join(shape_gcr) + " |")


if __name__ == "__main__":
    main()
