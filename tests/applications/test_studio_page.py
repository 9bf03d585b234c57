"""The studio page as a print engineer uses it, in headless Chromium: the verdict is the problem's
success test and a failed design is drawn as failed; the target cannot leave the allowed area;
units, material and printer replan; results show when they are pending, stale or failed, with
errors in plain words; keyboard-only use; the phone layout; axe-core's audit; the state kept in
the URL; a stopped server shown as such; scales, undo and redo, examples and exports."""

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

pytest.importorskip("uvicorn", reason="the studio extra is not installed (pip install -e '.[studio]')")
playwright_api = pytest.importorskip("playwright.sync_api", reason="Playwright is not installed (the test extra)")

from studio_pages import (  # noqa: E402
    AXE,
    client_point,
    drag,
    need,
    open_page,
    set_field,
    start_studio,
    stop_studio,
    wait_fiber_current,
    wait_ready,
    wait_soft_current,
)

from amorsyn.problems.soft_robot.problem import SoftRobot  # noqa: E402


@pytest.fixture
def opened(browser, server):
    page, context, errors, failed = open_page(browser, server)
    yield page, failed
    context.close()
    assert not errors, f"JavaScript errors: {errors}"


@pytest.fixture
def page(opened):
    return opened[0]


def set_goal(page, target, obstacle) -> None:
    page.evaluate(
        """([t, o]) => {
            const fields = [["sr-target-x", t[0]], ["sr-target-y", t[1]],
                            ["sr-obstacle-x", o[0]], ["sr-obstacle-y", o[1]]];
            for (const [id, x] of fields) {
                const el = document.getElementById(id); el.value = String(x); el.dispatchEvent(new Event("change"));
            }
        }""",
        [list(target), list(obstacle)],
    )
    wait_soft_current(page)


def twenty_goals() -> np.ndarray:
    problem = SoftRobot()
    rng = np.random.default_rng(7)
    theta = problem.sample(20, rng)
    return np.round(problem.goal(theta, problem.simulate(theta), rng), 3)


def test_the_verdict_is_the_success_test_on_20_goals_and_failures_are_drawn_failed(page):
    problem = SoftRobot()
    drawn = []
    for g in twenty_goals():
        set_goal(page, g[:2], g[2:])
        answer = page.evaluate("studio.soft.last")
        assert page.evaluate("studio.soft.lastRequest.target") == pytest.approx(g[:2].tolist())
        theta = np.array([answer["design"]])
        u = problem.simulate(theta)
        success = bool(problem.succeeded(theta, u, g[None])[0])
        assert page.get_attribute("#sr-success", "data-value") == str(success).lower()
        assert page.get_attribute("#sr-verdict-line", "data-value") == str(success).lower()
        assert page.inner_text("#sr-verdict-line").startswith("\u2713 Success" if success else "\u2717 Failed")
        clear = bool(problem.clearance(u, g[None])[0] >= problem.obstacle_radius)
        assert page.get_attribute("#sr-clear", "data-value") == str(clear).lower()
        # failed: red and dashed and labelled FAILED on the canvas (colour plus a second cue)
        assert page.evaluate("studio.soft.drawn") == ("passed" if success else "failed")
        drawn.append(success)
    assert not all(drawn)  # the encoder alone misses the 0.01 tolerance on some of them


def test_a_drag_past_the_edge_is_clamped_to_the_drawn_area(page):
    area = page.evaluate("studio.soft.mesh.area")
    box = page.evaluate(
        "(() => { const r = document.getElementById('sr-canvas').getBoundingClientRect(); "
        "return [r.right, r.bottom]; })()"
    )
    start = page.evaluate("studio.soft.target")
    drag(page, "sr-canvas", [start, ("page", box[0] + 300, box[1] + 300)])
    wait_soft_current(page)
    assert page.evaluate("studio.soft.target") == [area[1][0], area[0][1]]  # the corner, not beyond it
    assert page.inner_text("#sr-error") == ""
    # still on the canvas, so it can be dragged back
    drag(page, "sr-canvas", [(area[1][0], area[0][1]), (2.0, 7.0)])
    wait_soft_current(page)
    assert page.evaluate("studio.soft.target") == pytest.approx([2.0, 7.0], abs=0.05)
    set_field(page, "#sr-target-x", "-400")  # typed, it is clamped too
    wait_soft_current(page)
    assert page.evaluate("studio.soft.target[0]") == area[0][0]
    assert page.input_value("#sr-target-x") == f"{area[0][0]:.2f}"


CSV = "x,y\n" + "".join(f"{2 + 0.2 * k:.1f},{6 + 1.5 * np.sin(k / 8):.3f}\n" for k in range(60))


def test_units_picked_after_an_upload_replan_and_the_picker_comes_first(page):
    page.click("#tab-button-fiber")
    order = page.evaluate(
        "document.getElementById('fiber-units').compareDocumentPosition(document.getElementById('fiber-file'))"
    )
    assert order & 4  # the units picker precedes the upload control
    # a file in centimetres uploaded as millimetres: too short, and the error says to check the units
    page.set_input_files("#fiber-file", files=[{"name": "wave.csv", "mimeType": "text/csv", "buffer": CSV.encode()}])
    page.wait_for_function("document.getElementById('fiber-results').dataset.state === 'error'")
    assert "check the units" in page.inner_text("#fiber-error") and page.is_disabled("#download-gcode")
    page.select_option("#fiber-units", "cm")
    wait_fiber_current(page)
    last = page.evaluate("studio.fiber.last")
    assert last["units"] == "cm" and page.evaluate("studio.fiber.lastBody.units") == "cm"
    assert np.ptp(np.array(last["target"])[:, 0]) == pytest.approx(11.8, rel=0.02)
    assert "G21 ; millimetres" in last["gcode"] and page.inner_text("#fiber-error") == ""
    page.select_option("#fiber-units", "in")
    wait_fiber_current(page)
    last = page.evaluate("studio.fiber.last")
    assert last["units"] == "in" and "G20" in last["gcode"]
    page.select_option("#fiber-material", "kevlar")
    wait_fiber_current(page)
    assert page.evaluate("studio.fiber.last.material") == "kevlar"
    assert not page.is_disabled("#download-gcode")


def test_pending_stale_and_failed_states_and_plain_errors(page):
    held = []
    page.route("**/api/soft-robot", lambda route: held.append(route))
    set_field(page, "#sr-target-x", "2.5")
    page.wait_for_function("document.getElementById('sr-results').dataset.state === 'pending'")
    assert page.get_attribute("#sr-results", "aria-busy") == "true"
    assert "Computing" in page.inner_text("#sr-state") and page.evaluate("studio.soft.drawn") == "stale"
    page.wait_for_function("true")  # let the held request reach the route
    while not held:
        page.wait_for_timeout(20)
    held.pop().fulfill(
        status=422,
        content_type="application/json",
        body=json.dumps({"error": "field 'target' = (2.5, 8) lies outside the area"}),
    )
    page.wait_for_function("document.getElementById('sr-results').dataset.state === 'error'")
    assert page.inner_text("#sr-error") == "The target = (2.5, 8) lies outside the area. Change it and try again."
    assert "previous input" in page.inner_text("#sr-state") and page.evaluate("studio.soft.drawn") == "stale"
    page.unroute("**/api/soft-robot")
    page.check("input[name=sr-mode][value=verify]")
    wait_soft_current(page)
    requests = page.evaluate("studio.soft.requests")
    set_field(page, "#sr-budget-sims", "50")  # checked on the page, in plain words, before any request
    assert page.inner_text("#sr-error") == "Enter a whole number of true simulations from 1 to 20."
    assert page.get_attribute("#sr-budget-sims", "aria-invalid") == "true"
    assert page.evaluate("studio.soft.requests") == requests  # no request was sent
    set_field(page, "#sr-budget-sims", "5")
    wait_soft_current(page)
    assert page.get_attribute("#sr-results", "data-state") == "current" and page.inner_text("#sr-error") == ""


@pytest.mark.parametrize("width", [360, 390])
def test_the_phone_layout_has_no_horizontal_scroll(browser, server, width):
    page, context, errors, _ = open_page(browser, server, viewport=(width, 800))
    for tab in ("soft-robot", "fiber", "ballistic"):
        page.click(f"#tab-button-{tab}")
        assert page.evaluate("document.documentElement.scrollWidth") <= width, tab
        canvas = {"soft-robot": "#sr-canvas", "fiber": "#fiber-canvas", "ballistic": "#bal-canvas"}[tab]
        assert page.evaluate(f"document.querySelector('{canvas}').getBoundingClientRect().right") <= width
    # on the small drawing, a press 15 CSS pixels beside the target still picks it up
    page.click("#tab-button-soft-robot")
    page.locator("#sr-canvas").scroll_into_view_if_needed()
    start = page.evaluate("studio.soft.target")
    x, y = client_point(page, "sr-canvas", *start)
    page.mouse.move(x + 15, y)
    page.mouse.down()
    page.mouse.move(x + 15, y + 40, steps=4)
    page.mouse.up()
    wait_soft_current(page)
    assert page.evaluate("studio.soft.target[1]") < start[1] - 1
    context.close()
    assert not errors


def test_keyboard_only_moves_the_target_and_reads_the_result(page):
    start = page.evaluate("studio.soft.target")
    for _ in range(40):
        page.keyboard.press("Tab")
        if page.evaluate("document.activeElement.id") == "sr-canvas":
            break
    assert page.evaluate("document.activeElement.id") == "sr-canvas"
    for _ in range(5):
        page.keyboard.press("ArrowLeft")
    page.keyboard.press("Shift+ArrowUp")
    wait_soft_current(page)
    assert page.evaluate("studio.soft.target") == pytest.approx([start[0] - 0.5, start[1] + 1.0], abs=1e-9)
    summary = page.inner_text("#sr-summary")
    answer = page.evaluate("studio.soft.last")
    assert page.get_attribute("#sr-summary", "aria-live") == "polite"
    assert (
        summary.startswith("Success" if answer["success"] else "Failed") and f"{answer['tip_distance']:.4f}" in summary
    )
    page.keyboard.press("o")
    page.keyboard.press("ArrowRight")
    wait_soft_current(page)
    assert page.evaluate("studio.soft.moving") == "obstacle" and page.is_checked("input[name=sr-move][value=obstacle]")
    page.keyboard.press("Control+z")  # undo the obstacle's move
    wait_soft_current(page)
    page.focus("#tab-button-soft-robot")
    page.keyboard.press("ArrowRight")
    assert page.get_attribute("#tab-button-fiber", "aria-selected") == "true"
    assert page.evaluate("document.activeElement.id") == "tab-button-fiber" and page.is_visible("#fiber-canvas")


def test_axe_core_finds_no_serious_or_critical_violation(page):
    need(AXE.exists(), f"axe-core is not installed (npm ci --prefix {AXE.parents[2]})")
    page.add_script_tag(path=str(AXE))
    for tab in ("soft-robot", "fiber", "ballistic"):
        page.click(f"#tab-button-{tab}")
        result = page.evaluate("axe.run(document, {resultTypes: ['violations']})")
        bad = [
            (v["id"], v["impact"], [n["target"] for n in v["nodes"]][:3])
            for v in result["violations"]
            if v["impact"] in ("serious", "critical")
        ]
        assert not bad, f"{tab}: {bad}"


def test_a_reload_keeps_the_state_in_the_url(page):
    set_goal(page, [2.2, 7.4], [-2.0, 3.5])
    page.check("input[name=sr-mode][value=refine]")
    set_field(page, "#sr-steps", "7")
    wait_soft_current(page)
    page.click("#tab-button-fiber")
    page.select_option("#fiber-units", "cm")
    page.select_option("#fiber-example", "1")
    wait_fiber_current(page)
    points = page.evaluate("studio.fiber.source.points")
    page.reload()
    wait_ready(page)
    wait_fiber_current(page)
    assert page.get_attribute("#tab-button-fiber", "aria-selected") == "true" and page.is_visible("#fiber-canvas")
    assert page.evaluate("studio.soft.target") == [2.2, 7.4] and page.evaluate("studio.soft.obstacle") == [-2.0, 3.5]
    assert page.is_checked("input[name=sr-mode][value=refine]") and page.input_value("#sr-steps") == "7"
    assert page.evaluate("studio.soft.lastRequest.refine_steps") == 7
    assert page.input_value("#fiber-units") == "cm" and page.evaluate("studio.fiber.last.units") == "cm"
    np.testing.assert_allclose(page.evaluate("studio.fiber.source.points"), points, atol=0.051)


def test_a_stopped_server_is_shown_as_such(browser):
    url, instance, thread = start_studio()
    page, context, errors, _ = open_page(browser, url)
    assert page.get_attribute("#status", "data-state") == "ready"
    stop_studio(instance, thread)
    page.wait_for_function("document.getElementById('status').dataset.state === 'offline'", timeout=15_000)
    assert "stopped" in page.inner_text("#status") and "amorsyn serve" in page.inner_text("#status")
    set_field(page, "#sr-target-x", "1.5")
    page.wait_for_function("document.getElementById('sr-error').textContent.includes('stopped')")
    assert page.get_attribute("#sr-results", "data-state") == "error"
    context.close()
    assert not errors


def test_scales_undo_redo_examples_and_exports(opened, tmp_path):
    page, failed = opened
    assert not failed, failed  # the favicon and every asset answered
    page.click("#tab-button-fiber")
    page.select_option("#fiber-printer", "servo-cut-e")
    page.select_option("#fiber-example", "0")
    wait_fiber_current(page)
    box = page.evaluate("studio.fiber.view.box")
    assert box[0] < 0 and box[1] > 235 and box[2] < 0 and box[3] > 235  # the printer's whole bed is drawn
    first = page.evaluate("studio.fiber.source.points")
    # a drawn stroke: its length shows while drawing, and it replaces the example
    page.mouse.move(*client_point(page, "fiber-canvas", 40, 40))
    page.mouse.down()
    for k in range(1, 21):
        page.mouse.move(*client_point(page, "fiber-canvas", 40 + 5 * k, 40 + 2 * k))
    live = page.inner_text("#fiber-length")
    assert float(live.split()[0]) == pytest.approx(20 * np.hypot(5, 2), rel=0.02) and live.endswith("mm")
    page.mouse.up()
    wait_fiber_current(page)
    page.click("#fiber-undo")
    wait_fiber_current(page)
    assert page.evaluate("studio.fiber.source.points") == first
    page.click("#fiber-redo")
    wait_fiber_current(page)
    assert page.evaluate("studio.fiber.source.points[0]") == [40, 40]
    with page.expect_download() as info:
        page.click("#fiber-svg")
    root = ET.parse(info.value.path()).getroot()
    assert root.tag == "{http://www.w3.org/2000/svg}svg"
    texts = [t.text for t in root.iter("{http://www.w3.org/2000/svg}text")]
    assert "x (mm on the bed; grid 10 mm)" in texts and any(
        "bed of servo-cut-e: 235 x 235 mm" in (t or "") for t in texts
    )
    with page.expect_download() as info:
        page.click("#fiber-png")
    assert info.value.path().read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    page.click("#tab-button-soft-robot")
    page.select_option("#sr-example", "2")
    wait_soft_current(page)
    assert page.evaluate("studio.soft.target") == [6.0, 3.5]
    with page.expect_download() as info:
        page.click("#sr-design")
    design = json.loads(info.value.path().read_text())
    assert len(design["design"]) == 40 and design["target"] == [6.0, 3.5] and "success" in design
    page.click("#sr-undo")
    wait_soft_current(page)
    assert page.evaluate("studio.soft.target") != [6.0, 3.5]
