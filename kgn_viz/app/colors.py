"""The colour legend of the app's grippers; the colours themselves are kgn_viz.style's."""

from __future__ import annotations

import numpy as np

from kgn_viz.keypoints import NUM_CLASSES, class_range_deg
from kgn_viz.rates import tolerance_label
from kgn_viz.style import (
    CLASS_COLORS, GT_COLOR, MATCHED, NO_GT, NOT_TRIED, OUTCOME_COLORS, OVER_STROKE, REF_COLOR, SELECTED, SUCCESS_MODE,
    UNMATCHED, score_colors,
)


def _hex(c) -> str:
    return "#%02x%02x%02x" % tuple(int(v) for v in c[:3])


def _swatch(c, text: str) -> str:
    return f'<span style="color:{_hex(c)};font-size:1.1em">&#9632;</span>&nbsp;{text}'


def outcome_legend() -> str:
    """Swatches of the simulation outcomes (colour mode "simulation")."""
    return "simulation: " + " &nbsp; ".join(_swatch(c, k.replace("_", " ")) for k, c in OUTCOME_COLORS.items()) + (
        " &nbsp; " + _swatch(NOT_TRIED, "not tried (press Try all shown)"))


def legend_markdown(mode: str, has_gt: bool, threshold: float, tolerance: tuple[float, float]) -> str:
    """Legend for the colour mode plus the fixed GT / reference colours."""
    if mode == "score":
        stops = [threshold, (threshold + 1) / 2, 1.0]
        body = " &nbsp; ".join(_swatch(score_colors(np.array([s]), lo=threshold)[0], f"{s:.2f}") for s in stops)
        body = "score: " + body
    elif mode == SUCCESS_MODE:  # decode.score's learned trial-success probability
        body = "success score (learned trial success): " + " &nbsp; ".join(
            _swatch(score_colors(np.array([v]))[0], f"{v:.1f}") for v in (0.0, 0.5, 1.0))
    elif mode == "simulation":
        body = outcome_legend()
    elif mode == "class":
        body = "orientation class (p1&rarr;p2 angle):<br>" + " ".join(
            _swatch(CLASS_COLORS[c], f"{c}:{class_range_deg(c)[0]:+d}&deg;") for c in range(NUM_CLASSES)
        )
    else:
        if has_gt:
            body = f"match at {tolerance_label(*tolerance).replace(' deg', '&deg;')}: " + _swatch(MATCHED, "matched") + " &nbsp; " + _swatch(
                UNMATCHED, "unmatched"
            )
        else:
            body = _swatch(NO_GT, "no ground truth in this frame")
    extra = _swatch(GT_COLOR, "ground truth") + " &nbsp; " + _swatch(REF_COLOR, "reference") + " &nbsp; " + _swatch(
        SELECTED, "selected"
    ) + "<br>" + _swatch(OVER_STROKE, "fingers: width beyond the Panda's 8 cm stroke")
    return body + "<br>" + extra


def style_legend(style: str) -> str:
    """How to read the gripper style (the slim one's lines and dot); '' for the mesh styles."""
    if style != "slim":
        return ""
    return ("<br>slim gripper: two fingers, palm bar, approach stem; the dot at the palm picks it "
            "(the picked grasp is drawn as the full hand)")
