"""Markdown for the app's panels: pure functions of the state, no viser."""

from __future__ import annotations

import numpy as np

from kgn_viz.keypoints import class_range_deg
from kgn_viz.rates import pct, tolerance_label
from kgn_viz.decode import collision
from kgn_viz.decode.occlusion import REPAIRED_KEY, REPAIRED_LABEL, SHADOW_KEY, SHADOW_LABEL, TURNED_KEY, TURNED_LABEL
from kgn_viz.types import RGBDFrame
from kgn_viz.decode.workspace import RULE_KEYS, RULE_LABELS
from kgn_viz.app.robot_view import execution_rows, gripper_rows


def fmt_pct(x) -> str:
    return pct(x, missing="n/a", suffix="%")


def pair_label(row) -> str:
    """An ablation row's keypoint type x solver pair as the Ablation tab names it."""
    return f"{row.keypoint_type} + {row.solver}"


def ablation_markdown(rows, has_gt: bool) -> str:
    """Compact table for the side panel (averages over the tolerances), best GSR first."""
    run = sorted((r for r in rows if r.skipped is None), key=lambda r: -np.nan_to_num(r.gsr_avg, nan=-1.0))
    lines = ["| pair | GSR | GCR | OSR | grasps | PnP fail |", "|---|---|---|---|---|---|"]
    for r in run:
        lines.append(f"| {pair_label(r)} | {fmt_pct(r.gsr_avg)} | {fmt_pct(r.gcr_avg)} | "
                     f"{fmt_pct(r.osr_avg)} | {r.n_pred} | {r.pnp_failures}/{r.n_inputs} |")
    skipped = [f"- {pair_label(r)}: {r.skipped}" for r in rows if r.skipped is not None]
    head = "" if has_gt else "*No ground truth in this frame: rates are undefined; counts still shown.*\n\n"
    return head + "\n".join(lines) + ("\n\n**Skipped**\n" + "\n".join(skipped) if skipped else "")


def timing_markdown(s, draw_ms: float) -> str:
    """Where a frame's time goes (AppState ``s``): the network's stages once per frame, the decode's
    steps on every change, then drawing; with the frame size and the runtime."""
    st = s.stats
    size = f"{s.frame.size[0]}x{s.frame.size[1]}" if s.frame is not None else ""
    rt = getattr(getattr(s.model, "predictor", None), "runtime", "")
    net = dict(s.raw.stage_ms) if s.raw is not None and s.raw.stage_ms else {"forward": st.forward_ms}
    per = " &middot; ".join(f"{k} {v:.0f}" for k, v in net.items())
    dec = " &middot; ".join(f"{k} {v:.1f}" for k, v in s.grasps.stage_ms.items()) or f"{st.decode_ms:.1f}"
    return (f"**time (ms)** {size}{f' ({rt})' if rt else ''}: network {per} (once per frame, {st.n_forward} so far)"
            f"<br>decode {dec} &middot; metrics {st.metrics_ms:.1f} &middot; draw {draw_ms:.1f}")


def source_info_markdown(f: RGBDFrame, label: str) -> str:
    W, H = f.size
    gt = f"{len(f.gt)} ground-truth grasps on {len(set(f.gt.object_ids.tolist()))} object(s)" if f.gt is not None else "no ground truth"
    ref = f" &middot; {len(f.reference.get('grasp_pose_pred_cam', []))} reference predictions" if f.reference else ""
    return f"**{label}**<br>{W}x{H} &middot; {gt}{ref}"


def workspace_rows(c: dict) -> str:
    """Pipeline-table rows of the workspace filter: what each rule removed ('' when it is off)."""
    if "table_plane" not in c:
        return ""
    rows = "".join(f"| workspace: removed, {RULE_LABELS[k]} | {c.get(k, 0)} |\n" for k in RULE_KEYS)
    plane = "found" if c["table_plane"] else "none dominant (plane rules skipped)"
    return f"| workspace: table plane | {plane} |\n" + rows


def collision_rows(c: dict) -> str:
    """Pipeline-table rows of the collision check ('' when it is off)."""
    if "cl_table" not in c:
        return ""
    return "".join(f"| collision: {'kept' if k == 'cl_backed_off' else 'removed'}, {collision.RULE_LABELS[k]} "
                   f"| {c.get(k, 0)} |\n" for k in collision.RULE_KEYS) + (
        f"| collision: removed, {SHADOW_LABEL} | {c[SHADOW_KEY]} |\n" if SHADOW_KEY in c else "") + (
        f"| collision: kept, {REPAIRED_LABEL} | {c[REPAIRED_KEY]} |\n" if REPAIRED_KEY in c else "") + (
        f"| collision: kept, {TURNED_LABEL} | {c[TURNED_KEY]} |\n" if TURNED_KEY in c else "") + (
        f"| collision: removed, {collision.PREGRASP_LABEL} | {c[collision.PREGRASP_KEY]} |\n"
        if collision.PREGRASP_KEY in c else "") + (
        f"| collision: levelled into the table plane | {c['levelled']} |\n" if "levelled" in c else "") + (
        f"| collision: centred on what lies between the fingers | {c['centred']} |\n" if "centred" in c else "")


def gcr_note(n_pred: int, n_gt: int, n_objects: int) -> str:
    """How to read GCR: it is bounded by detections against labelled grasps, per object."""
    if not n_gt or not n_objects:
        return ""
    return (f"*GCR: the share of labelled grasps that some prediction matches. Here {n_gt / n_objects:.0f} "
            f"labelled grasps per object against {n_pred / n_objects:.0f} predictions per object (at most one per "
            "output cell and orientation class): few predictions keep GCR low even when all are right, "
            "so read it together with GSR. Peak suppression, the threshold, top-k and the collision check set how "
            "many there are.*")


def model_note(s) -> str:
    """What the shown model serves, when it is not everything (an original KGN checkpoint)."""
    m = s.model
    if m is None or s.uses_labels or not m.is_original:
        return ""
    return ("This original KGN checkpoint predicts **box** keypoints only; its poses come from "
            f"{', '.join(m.solvers)} on the original's box model (the original uses IPPE; IPPE_SQUARE wants "
            "its own corner order).")


def models_markdown(rows) -> str:
    """The model table (app.model_compare.ModelRow per model): '' with one model."""
    if not rows:
        return ""
    out = ["**Models on this frame**\n", "| model | grasps | GSR | GCR | OSR | on object | forward |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        m = r.metrics
        rates = (fmt_pct(m.gsr), fmt_pct(m.gcr), fmt_pct(m.osr)) if m is not None else ("&ndash;",) * 3
        on = fmt_pct(r.on_object) if r.on_object is not None else "&ndash;"
        out.append(f"| {r.label} | {r.n} | {' | '.join(rates)} | {on} | {r.forward_ms:.0f} ms |")
    return "\n".join(out) + "\n\n"


def metrics_markdown(s) -> str:
    """Metrics tab of AppState ``s``: the model table (two models), rates at the chosen tolerance,
    per object, pipeline counts."""
    return models_markdown(s.model_rows()) + _metrics_markdown(s)


def _metrics_markdown(s) -> str:
    c = s.counts()
    counts = (
        "| pipeline | count |\n|---|---|\n"
        f"| above threshold (top-{s.params.topk}) | {c.get('above_threshold', 0)} |\n"
        f"| after orientation check | {c.get('after_orientation', 0)} |\n"
        f"| valid PnP | {c.get('valid_pnp', 0)} |\n"
        + (f"| within max reprojection | {c['within_reproj']} |\n" if "within_reproj" in c else "")
        + gripper_rows(c)
        + collision_rows(c)
        + workspace_rows(c)
        + execution_rows(c)
        + f"| shown | {c.get('shown', len(s.grasps))} |\n"
    )
    m = s.metrics
    if m is None:
        why = s.model_error or "this frame has no ground truth"
        return f"No metrics: {why}.\n\n" + counts
    out = [
        f"**At {tolerance_label(*s.tolerance)}** ({m.n_pred} predictions, {m.n_gt} GT grasps, {m.n_objects} objects)\n",
        "| | GSR | GCR | OSR |\n|---|---|---|---|",
        f"| all | {fmt_pct(m.gsr)} | {fmt_pct(m.gcr)} | {fmt_pct(m.osr)} |",
        "\n" + gcr_note(m.n_pred, m.n_gt, m.n_objects),
    ]
    types = s.frame.gt.object_types
    po = m.per_object or {}
    if po:
        out.append("\n**Per object**\n")
        out.append("| object | GT | GCR | pred | GSR | found |\n|---|---|---|---|---|---|")
        for oid, row in sorted(po.items()):
            name = types[oid] if 0 <= int(oid) < len(types) else str(oid)
            out.append(
                f"| {oid} {name} | {row.get('n_gt', '')} | {fmt_pct(row.get('gcr'))} | {row.get('n_pred', '')} "
                f"| {fmt_pct(row.get('gsr'))} | {'yes' if row.get('success') else 'no'} |"
            )
    return "\n".join(out) + "\n\n" + counts


NO_SELECTION = "Click a predicted gripper in the 3D view."
SIM_READY = "Select a grasp, then try it in simulation."


def selection_markdown(sel, n_grasps: int, tolerance: tuple[float, float]) -> str:
    """Selected-grasp tab for a state ``Selection``."""
    t = sel.pose[:3, 3]
    R = sel.pose[:3, :3]
    rows = [
        f"**Grasp #{sel.index}** (rank {sel.index + 1} of {n_grasps})\n",
        "| | |\n|---|---|",
        f"| score | {sel.score:.3f} |",
        "| orientation class | {} ({:+d} to {:+d} deg) |".format(sel.cls, *class_range_deg(sel.cls)),
        f"| width | {sel.width * 100:.1f} cm{' (beyond the Panda stroke)' if sel.width > 0.08 else ''} |",
        f"| reprojection error | {sel.reproj_error:.2f} px |",
        *([f"| success score | {sel.success:.2f} (learned trial-success probability) |"] if sel.success is not None else []),
        f"| position (camera) | ({t[0]:+.3f}, {t[1]:+.3f}, {t[2]:+.3f}) m |",
        f"| approach (x axis) | ({R[0, 0]:+.2f}, {R[1, 0]:+.2f}, {R[2, 0]:+.2f}) |",
        f"| closing (z axis) | ({R[0, 2]:+.2f}, {R[1, 2]:+.2f}, {R[2, 2]:+.2f}) |",
    ]
    if sel.nearest_gt is not None:
        verdict = "**matched**" if sel.matched else "not matched"
        rows += [
            f"| nearest GT grasp | #{sel.nearest_gt} |",
            f"| translation error | {sel.t_err * 100:.2f} cm |",
            f"| rotation error | {sel.r_err_deg:.1f} deg |",
            f"| at {tolerance_label(*tolerance)} | {verdict} |",
        ]
    else:
        rows.append("| nearest GT grasp | no ground truth |")
    pose_txt = "\n".join("    " + " ".join(f"{v:+.4f}" for v in r) for r in sel.pose)
    return "\n".join(rows) + "\n\npose (camera frame):\n\n" + pose_txt


def trial_markdown(r, index: int) -> str:
    """Simulation tab after *Try in simulation*: the outcome of grasp ``index`` and what happened."""
    what = {
        "success": "held after lifting 10 cm and holding 1 s",
        "empty": "the fingers closed on nothing",
        "slip": "grasped, then dropped while lifting or holding",
        "collision_pregrasp": f"the hand hits {r.contact_body} already at the pregrasp (5 cm back)",
        "collision_approach": f"the hand hits {r.contact_body} while moving in",
    }[r.outcome]
    return (f"**grasp #{index}: {r.outcome}** &mdash; {what}.\n\n"
            f"opened to {100 * r.opening:.1f} cm, final gap {100 * r.gap:.1f} cm; {r.sim_steps} physics steps, "
            f"{r.wall_ms:.0f} ms. Playing back in the 3D view.")


def ssr_markdown(results, metrics, tolerance, ms: float) -> str:
    """Simulation tab after *Try all shown*: SSR beside GSR / GCR / OSR and the outcome breakdown."""
    from kgn_viz.trials.world import outcome_counts
    from kgn_viz.app.colors import outcome_legend

    n = len(results)
    c = outcome_counts(results)
    ssr = c["success"] / n if n else float("nan")
    rows = ["| SSR | GSR | GCR | OSR |", "|---|---|---|---|"]
    g = (fmt_pct(metrics.gsr), fmt_pct(metrics.gcr), fmt_pct(metrics.osr)) if metrics is not None else ("n/a",) * 3
    rows.append(f"| {fmt_pct(ssr)} | {' | '.join(g)} |")
    tol = f" (GSR / GCR / OSR at {tolerance_label(*tolerance)})" if metrics is not None else " (no ground truth)"
    breakdown = ", ".join(f"{k} {v}" for k, v in c.items())
    return (f"**{c['success']} of {n} shown grasps succeed in simulation**{tol}\n\n" + "\n".join(rows)
            + f"\n\n{breakdown}; {ms / 1e3:.1f} s for {n} trials.\n\n" + outcome_legend())
