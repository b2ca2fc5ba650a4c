"""In real Chromium: the app shows the learned success score in the selected grasp's details, colours by it and
ranks by it (the module-scoped app, browser and page of tests/test_app_browser.py)."""

from __future__ import annotations

import numpy as np

from test_app_browser import app, browser, choose, dropdown_options, page, wait_until  # noqa: F401
from kgn_viz.style import score_colors
from kgn_viz.types import DEFAULT_DECODE, DecodeParams


def test_success_score_in_details_colour_and_rank(page, app):
    panels, s = app.panels, app.state
    # coverage ranks by the success score (hold, the default, thresholds by it and keeps the network's order): every
    # grasp is scored, the likeliest to hold first; in the network's order only a selected grasp is scored
    choose(page, panels.kgn.preset, "coverage")
    wait_until(lambda: s.params == DecodeParams(), what="the coverage decode")
    assert s.params.rank == "success"
    wait_until(lambda: panels.kgn.rank.value == "success", what="the Ranking dropdown following the preset")
    assert len(s.grasps) > 1 and s.grasps.success is not None and np.all(np.diff(s.grasps.success) <= 1e-12)
    app.pick(0)
    best = float(s.grasps.success[0])
    page.get_by_role("tab", name="Selected grasp").click()
    page.get_by_text(f"{best:.2f} (learned trial-success probability)", exact=False).first.wait_for()
    choose(page, panels.kgn.rank, "score")
    wait_until(lambda: s.params.rank == "score" and s.grasps.success is None  # only a selected grasp is scored
               and bool(np.all(np.diff(s.grasps.scores) <= 1e-12)), what="grasps ranked by the network's score")
    app.pick(1)
    alone = s.selected.success
    assert alone is not None and 0.0 <= alone <= 1.0
    page.get_by_role("tab", name="Selected grasp").click()
    page.get_by_text(f"{alone:.2f} (learned trial-success probability)", exact=False).first.wait_for()
    assert "success score" in dropdown_options(page, panels.display.color_by)
    choose(page, panels.display.color_by, "success score")
    wait_until(lambda: "success score" in panels.display.legend.content, what="the success score legend")
    page.get_by_text("learned trial success", exact=False).first.wait_for()
    assert s.grasps.success is not None and len(s.grasps.success) == len(s.grasps)
    assert np.isclose(s.grasps.success[1], alone) and s.selected is not None and s.selected.index == 1  # kept
    assert np.array_equal(app.renderer.pred_colors(), score_colors(s.grasps.success, 0.0, 1.0))
    choose(page, panels.kgn.rank, "success")
    wait_until(lambda: s.params.rank == "success" and s.grasps.success is not None
               and bool(np.all(np.diff(s.grasps.success) <= 1e-12)), what="grasps ranked by success")
    choose(page, panels.display.color_by, "score")
    choose(page, panels.kgn.preset, "hold")  # the module's app back at the default
    wait_until(lambda: s.params == DEFAULT_DECODE, what="the default decode back")
