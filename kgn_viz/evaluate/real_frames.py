"""Real-frame report: where predicted grasps land on frames without grasp labels (``kgn-viz eval --real``).

A grasp is *on an object* when its center projects, within a 5 x 5 pixel window, onto at least
one object pixel, and its depth (camera z) lies from 3 cm in front of the window's median
observed depth to 10 cm behind it. Object pixels are the frame's ``seg >= 0`` where it has a
segmentation, else the pixels more than 1.5 cm above the fitted table plane (depth within
1.5 m; ``kgn_viz.decode.workspace``). Frames with neither have no on-object figure.

KGN demo frames carry the original implementation's predictions: the report also gives the
share of those matched by ours (GCR with the reference as ground truth, twin-aware) at
(2 cm, 30 deg) and (3 cm, 45 deg).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Sequence

import numpy as np

from kgn_viz.conventions import pixels_to_points, project_points
from kgn_viz.rates import coverage_label, pct
from kgn_viz.conventions import surface_depth, window_pixels
from kgn_viz.types import DEFAULT_DECODE, DecodeParams, Grasps, RGBDFrame
from kgn_viz.decode.workspace import RULE_KEYS, fit_table_plane
from kgn_viz.evaluate.real_robot import filter_real, pooled_removals, robot_run, row_cells, summary_line
from kgn_viz.evaluate.stability import stability
from kgn_viz.types import TablePlane

WINDOW_RADIUS = 2  # 5 x 5 pixels
IN_FRONT, BEHIND = 0.03, 0.10  # metres around the window's median depth
OBJECT_HEIGHT = 0.015  # metres above the table plane, frames without segmentation
OBJECT_RANGE = 1.5  # metres
REFERENCE_TOLERANCES = ((0.02, 30.0), (0.03, 45.0))


def object_pixels(frame: RGBDFrame, plane: TablePlane | None) -> np.ndarray | None:
    """(H, W) bool object mask: ``seg >= 0``, else above the table plane; None without either."""
    if frame.seg is not None:
        return frame.seg >= 0
    if plane is None:
        return None
    H, W = frame.depth.shape
    v, u = np.mgrid[0:H, 0:W]
    z = frame.depth.astype(np.float64)
    pts = pixels_to_points(np.stack([u, v], -1), z, frame.K)
    return (z > 0) & (np.linalg.norm(pts, axis=-1) <= OBJECT_RANGE) & (plane.height(pts) > OBJECT_HEIGHT)


def on_object(grasps: Grasps, frame: RGBDFrame, mask: np.ndarray) -> np.ndarray:
    """(N,) bool: each grasp center on an object (module docstring)."""
    t = grasps.poses[:, :3, 3] if len(grasps) else np.zeros((0, 3))
    if len(t) == 0:
        return np.zeros(0, bool)
    uv = project_points(t, frame.K)
    H, W = mask.shape
    hit = mask[window_pixels(mask.shape, uv, WINDOW_RADIUS)].any(1)
    inside = (uv[:, 0] > -0.5) & (uv[:, 0] < W - 0.5) & (uv[:, 1] > -0.5) & (uv[:, 1] < H - 0.5)
    D = surface_depth(frame.depth, uv, WINDOW_RADIUS)
    z = t[:, 2]
    return hit & inside & (D > 0) & (z >= D - IN_FRONT) & (z <= D + BEHIND)


def frame_report(frame: RGBDFrame, grasps: Grasps, plane: TablePlane | None = None) -> dict:
    """One frame's row: grasps, how many on an object, the filter's counts, reference matches."""
    from kgn_viz.evaluate.reference import reference_grasps
    from kgn_viz.evaluate.metrics import compute_metrics
    from kgn_viz.types import GroundTruth

    if plane is None:
        plane = grasps.plane if grasps.plane is not None else fit_table_plane(frame.depth, frame.K, OBJECT_RANGE)
    mask = object_pixels(frame, plane)
    on = on_object(grasps, frame, mask) if mask is not None else None
    row = {
        "frame": frame.name,
        "size": list(frame.size),
        "object_pixels": "seg" if frame.seg is not None else ("plane" if mask is not None else "none"),
        "table_plane": plane is not None,
        "n_grasps": int(len(grasps)),
        "on_object": None if on is None else int(on.sum()),
        "share_on_object": None if on is None or not len(grasps) else float(on.mean()),
        "counts": dict(grasps.counts),
    }
    ref = reference_grasps(frame)
    if ref is not None and len(ref):
        gt = GroundTruth(ref.poses, np.nan_to_num(ref.widths), np.zeros(len(ref), np.int64), ["reference"])
        row["n_reference"] = int(len(ref))
        row["reference_matched"] = {
            f"{d * 100:g}cm_{th:g}deg": float(compute_metrics(grasps.poses, gt, d, th).gcr) for d, th in REFERENCE_TOLERANCES
        }
    return row


def real_report(paths: Sequence[Path], predictor, params: DecodeParams = DEFAULT_DECODE, progress: bool = False,
                gripper=None, filters=None, cone_axis_given: bool = False, topics: tuple = (None, None)) -> dict:
    """Network + decode on every frame; per-frame rows and pooled figures (JSON-able). ``gripper`` (a
    GripperModel) and ``filters`` (ExecutionFilters, camera frame): kgn_viz.evaluate.real_robot; ``topics``: the
    colour and depth topics of the recordings among ``paths`` (None: the defaults)."""
    from kgn_viz.decode.pipeline import decode
    from kgn_viz.io.bags import Recording
    from kgn_viz.io.frames import load_frame

    rows, e2e = [], []
    recs: dict[Path, Recording] = {}  # recordings stay open while their frames are read
    tracks: dict[Path, tuple[list, list]] = {}  # recording -> (frame indices, grasp poses) for the stability
    try:
        for item in paths:
            p, i = item if isinstance(item, tuple) else (item, None)  # (recording, frame) or a frame file
            if i is None:
                frame = load_frame(p)
            else:
                frame = (recs.get(p) or recs.setdefault(p, Recording(p, topics[0], topics[1]))).frame(i)
            t0 = time.perf_counter()
            g = decode(predictor.forward(frame, params.keypoint_type), frame, params, gripper=gripper)
            g, facts = filter_real(g, frame, filters, cone_axis_given)
            e2e.append((time.perf_counter() - t0) * 1e3)
            row = frame_report(frame, g)
            row.update(facts)  # object_mask 'none': no segmentation, the mask rule skipped; the cone axis used
            row["path"] = f"{Path(p).parent.name}/{Path(p).name}" + ("" if i is None else f"#{i}")  # no machine paths
            rows.append(row)
            if i is not None:
                tr = tracks.setdefault(p, ([], []))
                tr[0].append(i)
                tr[1].append(g.poses)
            if progress:
                print(f"{row['frame']}: {row['n_grasps']} grasps, {row['on_object']} on an object", flush=True)
        read_from = {Path(p).name: {"color": r.topics.color, "depth": r.topics.depth, "camera_info": r.topics.info}
                     for p, r in recs.items()}
    finally:
        for r in recs.values():
            r.close()
    scored = [r for r in rows if r["on_object"] is not None]
    n = sum(r["n_grasps"] for r in scored)
    on = sum(r["on_object"] for r in scored)
    pooled = {
        "frames": len(rows),
        "frames_scored": len(scored),
        "grasps": n,
        "on_object": on,
        "share_on_object": on / n if n else float("nan"),
        "frames_with_grasp_on_object": sum(r["on_object"] > 0 for r in scored),
        "frame_mean_share": float(np.mean([r["share_on_object"] or 0.0 for r in scored])) if scored else float("nan"),
    }
    refs = [r for r in rows if "n_reference" in r]
    if refs:
        tot = sum(r["n_reference"] for r in refs)
        pooled["reference_matched"] = {
            k: sum(r["reference_matched"][k] * r["n_reference"] for r in refs) / tot for k in refs[0]["reference_matched"]
        }
    out = {
        "params": {k: getattr(params, k) for k in params.__dataclass_fields__},
        "rows": rows,
        "pooled": pooled,
        "end_to_end_ms_median": float(np.median(e2e)) if e2e else float("nan"),
    }
    robot = robot_run(gripper, filters, cone_axis_given)
    if robot is not None:
        out["robot"] = robot
        pooled["removed"] = pooled_removals(rows)
    if tracks:  # recordings: does a frame's grasp persist into the next one?
        out["stability"] = {Path(p).name: stability(*tr) for p, tr in tracks.items()}
        out["topics"] = read_from  # which topics each recording's frames came from
    return out


def format_real_table(res: dict) -> str:
    """Markdown table of a ``real_report`` result."""
    p = res["params"]
    lines = [
        f"Decode: {p['keypoint_type']} + {p['solver']}, threshold {p['threshold']}, top-k {p['topk']}, "
        f"depth refinement {p['depth_refine']}{coverage_label(p)}, workspace filter "
        + (f"on (range {p['max_range']:g} m, center {p['min_height']:g} to {p['max_height']:g} m above the table, "
           f"surface under it >= {p['min_surface_height']:g} m)" if p["workspace"] else "off")
        + ".\n",
        "| frame | size | object pixels | table plane | grasps | on object | share % | collision check removed (table / surface) | workspace filter removed (range / below / high / on table) | reference matched % (2 cm, 30 / 3 cm, 45 deg) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    robot = res.get("robot")
    if robot is not None:  # the gripper's and the execution filters' removals, in two more columns
        lines[1] = lines[1][:-1] + "| gripper removed (too wide / narrow) | execution removed (cone / box / mask / width) |"
        lines[2] += "---|---|"
    for r in res["rows"]:
        c = r["counts"]
        rm = " / ".join(str(c.get(k, 0)) for k in RULE_KEYS) if "table_plane" in c else "-"
        cl = f"{c['cl_table']} / {c['cl_surface']}" if "cl_table" in c else "-"
        cl += f" (+ {c['cl_shadow']} occluded)" if "cl_shadow" in c else ""  # decode.occlusion's shadow test
        share = "-" if r["share_on_object"] is None else f"{100 * r['share_on_object']:.1f}"
        ref = " / ".join(f"{100 * v:.1f}" for v in r["reference_matched"].values()) if "reference_matched" in r else "-"
        lines.append(
            f"| {r['frame']} | {r['size'][0]}x{r['size'][1]} | {r['object_pixels']} | {'yes' if r['table_plane'] else 'no'} | "
            f"{r['n_grasps']} | {'-' if r['on_object'] is None else r['on_object']} | {share} | {cl} | {rm} | {ref} |"
            + (" {} | {} |".format(*row_cells(r)) if robot is not None else "")
        )
    q = res["pooled"]
    lines.append("")
    lines.append(
        f"Pooled: {q['on_object']} of {q['grasps']} grasp centers on an object "
        f"({100 * q['share_on_object']:.1f} %), {q['frames_with_grasp_on_object']} of {q['frames_scored']} frames with at least "
        f"one grasp on an object, per-frame mean share {100 * q['frame_mean_share']:.1f} %."
    )
    if robot is not None:
        lines.append(summary_line(robot, q["removed"], res["rows"]))
    if "reference_matched" in q:
        lines.append("Reference predictions matched (pooled): " + ", ".join(
            f"{d * 100:g} cm, {th:g} deg {100 * v:.1f} %"
            for (d, th), v in zip(REFERENCE_TOLERANCES, q["reference_matched"].values())) + ".")
    for name, st in res.get("stability", {}).items():
        share = st["share_persisting"]
        g = st["grasps_per_frame"]
        lines.append(f"Stability of {name}: {'-' if share is None else f'{100 * share:.1f} %'} of a frame's grasps "
                     f"persist into the next (within {100 * st['tolerance']['d_m']:g} cm, "
                     f"{st['tolerance']['theta_deg']:g} deg); grasps per frame {g['mean']:.1f} "
                     f"(min {g['min']}, max {g['max']}), {len(st['rows'])} frames.")
    return "\n".join(lines) + "\n"


def frames_in(folders: Sequence[Path]) -> list[Path]:
    """Every openable frame under the folders (any supported format), sorted per folder."""
    from kgn_viz.io.sources import find_frames

    out = []
    for d in folders:
        out += find_frames(d)
    return out



def format_real_comparison(reports: dict[str, dict]) -> str:
    """Markdown: one row per model (eval --real --compare): grasps, share on an object, per-frame mean."""
    lines = ["### Models side by side (same frames, each with the decode it serves)\n",
             "| model | frames | grasps | on an object % | frame mean % | frames with one on an object |",
             "|---|---|---|---|---|---|"]
    for name, r in reports.items():
        p = r["pooled"]
        lines.append(f"| {name} | {p['frames']} | {p['grasps']} | {pct(p['share_on_object'])} | "
                     f"{pct(p['frame_mean_share'])} | {p['frames_with_grasp_on_object']} |")
    return "\n".join(lines) + "\n"
