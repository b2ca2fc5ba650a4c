"""In real Chromium: the KGN panel's "Decode preset" switches the whole decode (the module-scoped app, browser and
page of tests/test_app_browser.py), the sliders follow it, and "hold" brings the default back."""

from __future__ import annotations

from test_app_browser import app, browser, choose, dropdown_options, page, set_slider, wait_until  # noqa: F401
from kgn_viz.types import DEFAULT_DECODE, DecodeParams


def test_hold_preset_sets_the_decode_and_coverage_restores_it(page, app):
    panels, s = app.panels, app.state
    assert dropdown_options(page, panels.kgn.preset) == ["coverage", "hold", "hold-fine", "paper", "custom"]
    box = page.locator(f'[id="{panels.kgn.preset._impl.uuid}"]')
    hold = DecodeParams().with_preset("hold")
    assert s.params == hold == DEFAULT_DECODE  # the app starts at the default, and the dropdown says so
    wait_until(lambda: box.input_value() == "hold", what="the dropdown showing hold")
    choose(page, panels.kgn.preset, "coverage")
    wait_until(lambda: s.params == DecodeParams(), what="the coverage decode")
    wait_until(lambda: abs(panels.kgn.collision_margin.value - 4.0) < 1e-9, what="coverage's collision margin slider")
    choose(page, panels.kgn.preset, "hold")
    wait_until(lambda: s.params == hold, what="the hold preset's decode")
    # the slider shows the preset's -3 mm (the renderer sets it after the re-decode)
    wait_until(lambda: abs(panels.kgn.collision_margin.value - (-3.0)) < 1e-9, what="the collision margin slider")
    wait_until(lambda: "levelled into the table plane" in panels.metrics_tab.metrics.content, what="the levelling row")
    assert s.grasps.success is not None and (len(s.grasps) == 0 or s.grasps.success.min() >= hold.min_success)
    # hold backs hands off the surface (its fifteenth pass): the row counts them, whichever way the scene goes
    assert f"| collision: kept, backed off along the approach | {s.grasps.counts['cl_backed_off']} |" in \
        panels.metrics_tab.metrics.content
    wait_until(lambda: panels.kgn.success_model.value == "far-tip", what="hold's far-tip score in the dropdown")
    choose(page, panels.kgn.preset, "hold-fine")  # hold's decode with the finer surface grid, the base score
    wait_until(lambda: s.params == DecodeParams().with_preset("hold-fine"), what="the hold-fine preset's decode")
    wait_until(lambda: panels.kgn.success_model.value == "base", what="hold-fine's base score in the dropdown")
    wait_until(lambda: s.grasps.counts.get("cl_surface") is not None, what="hold-fine's collision counts")
    choose(page, panels.kgn.preset, "paper")
    wait_until(lambda: s.params.nms_kernel == 3 and s.params.threshold == 0.3 and s.params.min_success == 0.0,
               what="the paper's decode")
    wait_until(lambda: abs(panels.kgn.threshold.value - 0.3) < 1e-9, what="the threshold slider")
    choose(page, panels.kgn.preset, "hold")
    wait_until(lambda: s.params == DEFAULT_DECODE, what="the default decode back")


def test_a_slider_moved_off_a_preset_shows_custom(page, app):
    """The dropdown names the decode shown: a moved slider makes it "custom" (choosing that changes nothing), a
    preset chosen again names it again."""
    panels, s = app.panels, app.state
    box = page.locator(f'[id="{panels.kgn.preset._impl.uuid}"]')
    wait_until(lambda: s.params == DEFAULT_DECODE, what="the default decode")
    set_slider(page, panels.kgn.threshold, 0.42)
    wait_until(lambda: s.params.threshold == 0.42, what="the typed threshold")
    wait_until(lambda: box.input_value() == "custom", what="the dropdown showing custom in the browser")
    moved = s.params
    choose(page, panels.kgn.preset, "custom")
    page.wait_for_timeout(500)
    assert s.params == moved and panels.kgn.preset.value == "custom"
    choose(page, panels.kgn.preset, "coverage")
    wait_until(lambda: s.params == DecodeParams(), what="the coverage preset's decode")
    wait_until(lambda: box.input_value() == "coverage", what="the dropdown showing coverage")
    choose(page, panels.kgn.preset, "hold")
    wait_until(lambda: s.params == DEFAULT_DECODE, what="the default decode back")
    wait_until(lambda: box.input_value() == "hold", what="the dropdown showing hold")


def test_the_success_score_dropdown_picks_the_shipped_score(page, app):
    """Choosing the other shipped score re-decodes with it: hold with the base score is a custom decode whose grasps
    are scored by the base file."""
    from kgn_viz.decode.pipeline import score_grasps

    panels, s = app.panels, app.state
    box = page.locator(f'[id="{panels.kgn.preset._impl.uuid}"]')
    assert dropdown_options(page, panels.kgn.success_model) == ["base", "far-tip"]
    choose(page, panels.kgn.preset, "hold")
    wait_until(lambda: s.params == DecodeParams().with_preset("hold"), what="the hold preset's decode")
    choose(page, panels.kgn.success_model, "base")
    wait_until(lambda: s.params.success_model == "base", what="the base score chosen")
    wait_until(lambda: box.input_value() == "custom", what="the dropdown showing custom")
    g = s.grasps
    if len(g):
        base = score_grasps(g, s.frame, s.params, index=0)[0]
        far_tip = score_grasps(g, s.frame, s.params.with_(success_model="far-tip"), index=0)[0]
        assert abs(base - g.success[0]) < 1e-6 < abs(far_tip - g.success[0])  # the base file's score, not far-tip's
    choose(page, panels.kgn.preset, "hold")
    wait_until(lambda: s.params == DEFAULT_DECODE, what="the default decode back")
    wait_until(lambda: panels.kgn.success_model.value == "far-tip", what="the default's score in the dropdown")
