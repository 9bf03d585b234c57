"""The studio page in a real browser (headless Chromium driven by Playwright): each tab loads, a
drag of the soft robot's target redraws the design with the API's numbers, a drawn curve is
planned and its G-code downloads, a malformed upload shows its error.

Playwright drives the system's Chromium (:mod:`studio_pages` says how it is found); without a
browser the tests are skipped with the reason, or fail where ``.ci/run`` requires them.
"""

import math

import pytest

pytest.importorskip("uvicorn", reason="the studio extra is not installed (pip install -e '.[studio]')")
playwright_api = pytest.importorskip("playwright.sync_api", reason="Playwright is not installed (the test extra)")

from studio_pages import client_point, open_page  # noqa: E402


@pytest.fixture
def page(browser, server):
    page, context, errors, _ = open_page(browser, server)
    yield page
    context.close()
    assert not errors, f"JavaScript errors: {errors}"


def test_each_tab_loads(page):
    assert page.inner_text("#sr-success") in ("yes", "no")
    assert float(page.get_attribute("#sr-tip", "data-value")) >= 0
    page.click("button[data-tab=fiber]")
    assert page.is_visible("#fiber-canvas") and not page.is_visible("#sr-canvas")
    page.click("button[data-tab=ballistic]")
    assert page.is_visible("#bal-canvas")
    assert "deg" in page.inner_text("#bal-low") and "deg" in page.inner_text("#bal-high")


def test_dragging_the_target_redraws_the_design_with_the_api_s_numbers(page, server):
    before = page.evaluate("document.getElementById('sr-canvas').toDataURL()")
    design_before = page.evaluate("window.studio.soft.last.design")
    start = page.evaluate("window.studio.soft.target")
    page.mouse.move(*client_point(page, "sr-canvas", *start))
    page.mouse.down()
    for k in range(1, 11):
        page.mouse.move(*client_point(page, "sr-canvas", start[0] - 0.7 * k, start[1] - 0.15 * k))
    page.mouse.up()
    page.wait_for_function(
        """() => { const s = window.studio.soft;
                   return !s.inFlight && !s.pending && s.lastRequest.target[0] === s.target[0]; }"""
    )
    assert page.evaluate("window.studio.soft.requests") >= 2
    after = page.evaluate("document.getElementById('sr-canvas').toDataURL()")
    assert after != before
    assert page.evaluate("window.studio.soft.last.design") != design_before
    request = page.evaluate("window.studio.soft.lastRequest")
    direct = page.request.post(f"{server}/api/soft-robot", data=request).json()
    assert float(page.get_attribute("#sr-tip", "data-value")) == pytest.approx(direct["tip_distance"], rel=1e-12)
    assert float(page.get_attribute("#sr-clearance", "data-value")) == pytest.approx(direct["clearance"], rel=1e-12)
    assert page.inner_text("#sr-success") == ("yes" if direct["success"] else "no")


def test_verify_switch_shows_the_ladder_s_verdict_within_the_budget(page, server):
    page.fill("#sr-budget-sims", "12")
    page.check("input[name=sr-mode][value=verify]")
    page.wait_for_function("window.studio.soft.last.mode === 'verify' && !window.studio.soft.inFlight")
    request = page.evaluate("window.studio.soft.lastRequest")
    assert request["budget_sims"] == 12 and request["budget_seconds"] == 1
    check = page.evaluate("window.studio.soft.last.verification")
    assert page.get_attribute("#sr-verdict", "data-value") == check["verdict"] in ("passed", "failed")
    assert page.get_attribute("#sr-rung", "data-value") == check["rung"]
    assert int(page.get_attribute("#sr-sims", "data-value")) == check["simulations"] <= 12
    assert page.inner_text("#sr-sims") == f"{check['simulations']} of 12"
    assert check["true_cost"] > 0
    assert float(page.get_attribute("#sr-cost", "data-value")) == pytest.approx(check["true_cost"], rel=1e-12)
    assert page.inner_text("#sr-time-simulate") == "-" and "ms" in page.inner_text("#sr-time-verify")


def test_a_drawn_curve_is_planned_and_its_g_code_downloads(page, tmp_path):
    page.click("button[data-tab=fiber]")
    page.mouse.move(*client_point(page, "fiber-canvas", 30, 80))
    page.mouse.down()
    for k in range(1, 41):
        x = 30 + 4.5 * k
        page.mouse.move(*client_point(page, "fiber-canvas", x, 80 + 25 * ((k % 20) / 10 - 1) ** 2))
    page.mouse.up()
    page.wait_for_function("window.studio.fiber.last")
    planned = float(page.get_attribute("#fiber-chamfer-planned", "data-value"))
    unplanned = float(page.get_attribute("#fiber-chamfer-unplanned", "data-value"))
    assert 0 < planned < unplanned
    with page.expect_download() as info:
        page.click("#download-gcode")
    path = tmp_path / "extruder_path.gcode"
    info.value.save_as(path)
    lines = path.read_text().splitlines()
    n_points = page.evaluate("window.studio.fiber.last.n_points")
    assert lines[0] == "; amorsyn studio" and "G21 ; millimetres" in lines
    assert sum(line.startswith("G1 ") for line in lines) == n_points - 1
    assert path.read_text() == page.evaluate("window.studio.fiber.last.gcode")


def test_a_printer_profile_s_program_downloads(page, tmp_path):
    page.click("button[data-tab=fiber]")
    page.wait_for_function("document.querySelectorAll('#fiber-printer option').length > 1")
    page.select_option("#fiber-printer", "servo-cut-e")
    page.mouse.move(*client_point(page, "fiber-canvas", 30, 60))
    page.mouse.down()
    for k in range(1, 31):
        page.mouse.move(*client_point(page, "fiber-canvas", 30 + 5 * k, 60 + 20 * ((k % 15) / 7.5 - 1) ** 2))
    page.mouse.up()
    page.wait_for_function("window.studio.fiber.last && window.studio.fiber.last.printer === 'servo-cut-e'")
    with page.expect_download() as info:
        page.click("#download-gcode")
    assert info.value.suggested_filename == "job-servo-cut-e.gcode"
    path = tmp_path / "job.gcode"
    info.value.save_as(path)
    text = path.read_text()
    assert text == page.evaluate("window.studio.fiber.last.gcode")
    assert "M280 P0 S90 ; blade in" in text.splitlines() and "printer profile servo-cut-e" in text
    page.select_option("#fiber-printer", "")  # back to the plain listing: the same target planned again
    page.wait_for_function("window.studio.fiber.last.printer === null")
    assert "M280" not in page.evaluate("window.studio.fiber.last.gcode")


def test_a_malformed_upload_shows_its_error(page):
    page.click("button[data-tab=fiber]")
    page.set_input_files(
        "#fiber-file", files=[{"name": "broken.svg", "mimeType": "image/svg+xml", "buffer": b"<svg><path d='M 0"}]
    )
    page.wait_for_function("document.getElementById('fiber-error').textContent.length > 0")
    assert "cannot read svg broken.svg" in page.inner_text("#fiber-error").lower()


def test_the_distance_slider_redraws_both_launch_angles(page):
    page.click("button[data-tab=ballistic]")
    page.eval_on_selector("#bal-distance", "el => { el.value = '3'; el.dispatchEvent(new Event('input')); }")
    page.wait_for_function("window.studio.ballistic.last.distance === 3 && !window.studio.ballistic.inFlight")
    low, high = (float(page.get_attribute(f"#bal-{k}", "data-value")) for k in ("low", "high"))
    assert low == pytest.approx(0.5 * math.asin(3 * 9.81 / 100)) and high > low
