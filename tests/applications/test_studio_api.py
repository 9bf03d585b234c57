"""The studio's JSON API: every answer checked against the library computing the same thing
directly, and every bad request refused with a 4xx and a one-line JSON message."""

import json
import math
import socket
import subprocess
import sys
import time
import urllib.request

import numpy as np
import pytest
import torch

pytest.importorskip("starlette", reason="the studio extra is not installed (pip install -e '.[studio]')")
pytest.importorskip("httpx2", reason="Starlette's test client needs httpx2 (the test extra)")

from starlette.testclient import TestClient  # noqa: E402

from amorsyn.applications.studio import validation  # noqa: E402
from amorsyn.applications.studio.app import create_app  # noqa: E402
from amorsyn.applications.studio.command import is_loopback  # noqa: E402
from amorsyn.applications.studio.fiber import demo_target  # noqa: E402
from amorsyn.judge.evaluation import network_method  # noqa: E402
from amorsyn.problems.soft_robot.mesh import TOP_MIDPOINT  # noqa: E402
from amorsyn.problems.soft_robot.problem import SoftRobot  # noqa: E402
from amorsyn.store.checkpoints import load_model
from amorsyn.store.shipped import shipped_model  # noqa: E402

GOAL = [3.0, 8.0, -3.0, 4.0]


@pytest.fixture(scope="module")
def client():
    with TestClient(create_app(warm=False), base_url="http://127.0.0.1:8000", raise_server_exceptions=False) as c:
        yield c


def post(client, path, body):
    content = body if isinstance(body, (bytes, str)) else json.dumps(body)
    return client.post(path, content=content, headers={"Content-Type": "application/json"})


def test_page_and_its_assets_are_served_from_the_package(client):
    page = client.get("/")
    assert page.status_code == 200 and "amorsyn studio" in page.text
    for asset in ("/static/studio.js", "/static/studio.css"):
        assert client.get(asset).status_code == 200
    assert client.get("/favicon.ico").headers["content-type"] == "image/svg+xml"
    for script in ("studio.js", "soft-robot.js", "fiber.js", "ballistic.js", "draw.js"):
        text = client.get(f"/static/{script}").text
        assert text and "https:" not in text  # nothing fetched from elsewhere
        assert "http:" not in text.replace("http://www.w3.org/2000/svg", "")  # the SVG namespace is no address


def test_soft_robot_answer_is_the_shipped_encoder_and_the_fem(client):
    answer = post(client, "/api/soft-robot", {"target": GOAL[:2], "obstacle": GOAL[2:]}).json()
    model, _, _ = load_model(shipped_model("soft-robot"))
    g = np.array([GOAL])
    theta = network_method(model)(g)
    problem = SoftRobot()
    u = problem.simulate(theta)
    np.testing.assert_allclose(answer["design"], theta[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(answer["realization"], u[0], rtol=0, atol=1e-9)
    assert answer["clearance"] == pytest.approx(problem.clearance(u, g)[0], abs=1e-9)
    assert answer["tip_distance"] == pytest.approx(np.linalg.norm(u[0, TOP_MIDPOINT] - g[0, :2]), abs=1e-9)
    assert answer["success"] == bool(problem.succeeded(theta, u, g)[0])
    assert answer["clear"] == (answer["clearance"] >= 0.9)
    assert answer["seconds"]["total"] >= answer["seconds"]["simulate"] > 0


def twenty_goals() -> np.ndarray:
    """20 soft-robot goals of the evaluation's kind (targets the robot reaches, obstacles beside it)."""
    problem = SoftRobot()
    rng = np.random.default_rng(7)
    theta = problem.sample(20, rng)
    return problem.goal(theta, problem.simulate(theta), rng)


@pytest.mark.parametrize("mode", ["encoder", "verify"])
def test_success_is_the_problem_s_success_test_and_clear_the_paper_s(client, mode):
    problem = SoftRobot()
    goals = twenty_goals()
    seen = set()
    for g in goals:
        body = {"target": g[:2].tolist(), "obstacle": g[2:].tolist(), "mode": mode}
        answer = post(client, "/api/soft-robot", body).json()
        theta, u = np.array([answer["design"]]), np.array([answer["realization"]])
        assert answer["success"] == bool(problem.succeeded(theta, u, g[None])[0])
        assert answer["clear"] == bool(problem.clearance(u, g[None])[0] >= problem.obstacle_radius)
        if mode == "verify":
            assert answer["success"] == (answer["verification"]["verdict"] == "passed")
        seen.add((answer["success"], answer["clear"]))
    if mode == "encoder":  # the two criteria differ on these goals: clear designs that miss the target
        assert (False, True) in seen


@pytest.mark.parametrize("model", ["soft-robot", "soft-robot-paper"])
def test_generic_synthesize_and_simulate_give_the_tab_s_answer(client, model):
    tab = post(client, "/api/soft-robot", {"target": GOAL[:2], "obstacle": GOAL[2:], "model": model}).json()
    designs = post(client, "/api/synthesize", {"model": model, "goals": [GOAL]}).json()["designs"]
    realizations = post(client, "/api/simulate", {"model": "soft-robot", "designs": designs}).json()
    np.testing.assert_allclose(designs[0], tab["design"], atol=1e-12)
    np.testing.assert_allclose(realizations["realizations"][0], tab["realization"], atol=1e-9)
    assert realizations["failed"] == 0


def test_verify_runs_the_ladder_and_its_design_passes_on_the_fem(client):
    body = {"target": GOAL[:2], "obstacle": GOAL[2:], "mode": "verify", "budget_sims": 20, "budget_seconds": 2.0}
    answer = post(client, "/api/soft-robot", body).json()
    check = answer["verification"]
    assert check["method"] == "verified-synthesis" and check["budget"] == {"simulations": 20, "seconds": 2.0}
    # the encoder's design misses the target by more than 0.01 here; a rung of the ladder fixes it
    assert check["encoder_verdict"] == "failed" and check["verdict"] == "passed" and check["stopped"] == ""
    assert check["rung"] in [r["rung"] for r in check["ladder"]][1:] and check["ladder"][0]["rung"] == "encoder"
    assert 2 <= check["simulations"] == sum(r["simulations"] for r in check["ladder"]) <= 20
    assert 0 < check["seconds"] <= answer["seconds"]["total"]
    problem = SoftRobot()
    g = np.array([GOAL])
    theta = np.array([answer["design"]])
    u = problem.simulate(theta)  # the design shown is the one verified, and it passes on the FEM
    np.testing.assert_allclose(answer["realization"], u[0], atol=1e-9)
    assert problem.succeeded(theta, u, g)[0] and answer["tip_distance"] <= check["tip_tolerance"] == 0.01
    cost = float(problem.cost(*(torch.as_tensor(x) for x in (theta, u, g)))[0])
    assert check["true_cost"] == pytest.approx(cost, rel=1e-9)


def test_a_budget_of_one_simulation_is_the_encoder_s_check_alone(client):
    body = {"target": GOAL[:2], "obstacle": GOAL[2:], "mode": "verify", "budget_sims": 1}
    answer = post(client, "/api/soft-robot", body).json()
    plain = post(client, "/api/soft-robot", {"target": GOAL[:2], "obstacle": GOAL[2:]}).json()
    check = answer["verification"]
    assert check["simulations"] == 1 and [r["rung"] for r in check["ladder"]] == ["encoder"]
    assert check["verdict"] == check["encoder_verdict"] == "failed" and check["rung"] == "failed"
    assert check["stopped"] == "true-simulation budget"
    np.testing.assert_allclose(answer["design"], plain["design"], atol=1e-12)  # the failed goal keeps its best
    assert answer["tip_distance"] == pytest.approx(plain["tip_distance"], abs=1e-9) and plain["tip_distance"] > 0.01


def test_refine_lowers_the_surrogate_cost_of_the_design(client):
    from amorsyn.store.checkpoints import load_companion_surrogate

    body = {"target": [-4.0, 7.0], "obstacle": [-1.5, 4.2]}
    plain = post(client, "/api/soft-robot", body).json()
    refined = post(client, "/api/soft-robot", {**body, "mode": "refine", "refine_steps": 20}).json()
    problem = SoftRobot()
    surrogate = load_companion_surrogate(shipped_model("soft-robot").parent, problem)
    g = torch.tensor([body["target"] + body["obstacle"]], dtype=torch.float64)

    def surrogate_cost(design):
        theta = torch.tensor([design], dtype=torch.float64)
        with torch.no_grad():
            return float(problem.cost(theta, surrogate(theta.float()).double(), g)[0])

    assert refined["refine_steps"] == 20 and refined["design"] != plain["design"]
    assert surrogate_cost(refined["design"]) < surrogate_cost(plain["design"])


def test_plan_matches_amorsyn_plan(client, tmp_path):
    from amorsyn.applications.printing.plan import plan

    target = demo_target()
    answer = post(client, "/api/plan", {"points": target.tolist(), "material": "kevlar"}).json()
    summary = plan(target, tmp_path, material="kevlar")
    assert answer["chamfer_planned"] == pytest.approx(summary["chamfer_planned"], rel=1e-9)
    assert answer["chamfer_unplanned"] == pytest.approx(summary["chamfer_unplanned"], rel=1e-9)
    assert answer["chamfer_planned"] < answer["chamfer_unplanned"]
    np.testing.assert_allclose(
        np.loadtxt(tmp_path / "extruder_path.csv", delimiter=",", skiprows=1), answer["path"], atol=2e-6
    )
    moves = lambda text: [line for line in text.splitlines() if line.startswith("G")]  # noqa: E731
    assert moves(answer["gcode"]) == moves((tmp_path / "extruder_path.gcode").read_text())
    for name in ("planned", "unplanned"):
        fiber = np.loadtxt(tmp_path / f"fiber_{name}.csv", delimiter=",", skiprows=1)
        np.testing.assert_allclose(answer[name], fiber, atol=2e-6)


def test_a_printer_profile_gives_the_program_of_amorsyn_plan_printer(client):
    from amorsyn.applications.printing.gcode import job_gcode
    from amorsyn.applications.printing.profiles import load_profile, shipped_profiles

    assert [p["name"] for p in client.get("/api/printers").json()["printers"]] == shipped_profiles()
    target = demo_target().tolist()
    plain = post(client, "/api/plan", {"points": target}).json()
    answer = post(client, "/api/plan", {"points": target, "printer": "cutter-mcode-axis"}).json()
    profile = load_profile("cutter-mcode-axis")
    assert answer["printer"] == "cutter-mcode-axis" and plain["printer"] is None
    np.testing.assert_allclose(answer["path"], plain["path"], atol=1e-12)  # the same plan, another program
    comment = "amorsyn studio, printer cutter-mcode-axis"
    assert answer["gcode"] == job_gcode([("target", np.array(answer["path"]))], profile, comment=comment)
    lines = answer["gcode"].splitlines()
    assert "M810 ; the cutter macro" in lines and "M810" not in plain["gcode"]
    moves = [(i, line) for i, line in enumerate(lines) if line.startswith("G1 ")]
    xy = np.array([[float(w[1:]) for w in line.split()[1:3]] for _, line in moves])
    after_cut = [k for k, (i, _) in enumerate(moves) if i > lines.index("M810 ; the cutter macro")]
    laid_after = np.hypot(*np.diff(xy[after_cut[0] - 1 :], axis=0).T).sum()
    assert laid_after == pytest.approx(profile.cutter_offset, abs=1e-3)  # the cut 25 mm before the end
    fed = float(moves[-1][1].split()[3][1:])  # the A axis, absolute from 0 at the path's start
    length = np.hypot(*np.diff(np.concatenate([answer["path"][:1], xy]), axis=0).T).sum()
    assert fed == pytest.approx(length, abs=1e-3)


def test_uploaded_csv_and_svg_are_planned(client):
    csv = "x,y\n" + "".join(f"{x},{y}\n" for x, y in demo_target())
    from_csv = post(client, "/api/plan", {"file": {"name": "mine.csv", "text": csv}}).json()
    assert from_csv["chamfer_planned"] > 0
    svg = '<svg xmlns="http://www.w3.org/2000/svg"><path d="M 10 10 C 60 80 120 -40 180 30"/></svg>'
    from_svg = post(client, "/api/plan", {"file": {"name": "curve.svg", "text": svg}}).json()
    assert from_svg["target"][0][1] == pytest.approx(-10, abs=1e-6)  # SVG's y axis points down


def test_ballistic_candidates_both_land_at_the_distance(client):
    answer = post(client, "/api/ballistic", {"distance": 6.0}).json()
    low, high = answer["angles"]
    assert low + high == pytest.approx(math.pi / 2) and low < math.pi / 4 < high
    assert answer["landing"] == pytest.approx([6.0, 6.0], abs=1e-9)
    for flight in answer["trajectories"]:
        assert (
            flight[0] == [0.0, 0.0]
            and flight[-1][0] == pytest.approx(6.0)
            and flight[-1][1] == pytest.approx(0.0, abs=1e-9)
        )


def test_models_lists_the_shipped_ones_with_their_shapes(client):
    models = {m["name"]: m for m in client.get("/api/models").json()["models"]}
    assert models["soft-robot"]["goal_shape"] == [4] and models["soft-robot"]["design_shape"] == [40]
    assert models["extruder-path-kevlar"]["problem"] == "extruder-path"


VERIFY = {"target": [3, 8], "obstacle": [0, 4], "mode": "verify"}
TOO_MANY_POINTS = {"points": [[float(i), 0.0] for i in range(validation.MAX_POINTS + 1)]}
BAD_REQUESTS = [
    ("/api/soft-robot", b"{not json", 400, "not JSON"),
    ("/api/soft-robot", b"[1, 2]", 400, "JSON object"),
    ("/api/soft-robot", {"obstacle": [0, 4]}, 422, "missing field 'target'"),
    ("/api/soft-robot", b'{"target": [NaN, 8], "obstacle": [0, 4]}', 422, "NaN"),
    ("/api/soft-robot", {"target": [3, 8, 1], "obstacle": [0, 4]}, 422, "shape"),
    ("/api/soft-robot", {"target": [30, 8], "obstacle": [0, 4]}, 422, "outside the area"),
    ("/api/soft-robot", {"target": [3, 8], "obstacle": [0, 4], "mode": "fast"}, 422, "unknown mode"),
    ("/api/soft-robot", {"target": [3, 8], "obstacle": [0, 4], "mode": "refine", "refine_steps": 500}, 422, "[0, 50]"),
    ("/api/soft-robot", {"target": "here", "obstacle": [0, 4]}, 422, "must be a list"),
    ("/api/soft-robot", {**VERIFY, "budget_sims": 21}, 422, "[1, 20]"),
    ("/api/soft-robot", {**VERIFY, "budget_sims": 0}, 422, "[1, 20]"),
    ("/api/soft-robot", {**VERIFY, "budget_seconds": 60}, 422, "[0.05, 2]"),
    ("/api/soft-robot", {**VERIFY, "budget_seconds": "soon"}, 422, "must be an integer or a number"),
    ("/api/soft-robot", {**VERIFY, "budget_sims": 2.5}, 422, "integer"),
    ("/api/soft-robot", {"target": [3, 8], "obstacle": [0, 4], "budget_sims": 5}, 422, "mode 'verify' only"),
    (
        "/api/soft-robot",
        {"target": [3, 8], "obstacle": [0, 4], "model": "extruder-path-kevlar"},
        422,
        "not of the soft",
    ),
    ("/api/synthesize", {"model": "../../etc/passwd", "goals": [GOAL]}, 422, "unknown model"),
    ("/api/synthesize", {"model": "soft-robot", "goals": [GOAL] * 65}, 413, "at most 64"),
    ("/api/synthesize", {"model": "soft-robot", "goals": [[1, 2, 3]]}, 422, "shape (n, 4)"),
    ("/api/synthesize", {"model": "soft-robot", "goals": [[3, 8, 0, 400]]}, 422, "must lie in"),
    ("/api/synthesize", {"model": "soft-robot", "goals": [[1, 2], [3]]}, 422, "rectangular"),
    ("/api/simulate", {"model": "soft-robot", "designs": [[5.0] * 40]}, 422, "outside the design space"),
    ("/api/simulate", {"model": "soft-robot", "designs": [[True] * 40]}, 422, "not true/false"),
    ("/api/plan", TOO_MANY_POINTS, 413, "at most"),
    ("/api/plan", {"points": [[0, 0], [1, 1]]}, 422, "shorter than"),
    ("/api/plan", {"points": [[0, 0], [100, 0], [100, 50], [50, -50]]}, 422, "crosses"),
    ("/api/plan", {"points": [[0, 0], [4000, 0]]}, 422, "more than"),
    ("/api/plan", {"points": [[0, 0], [50, 0]], "material": "steel"}, 422, "unknown material"),
    ("/api/plan", {"file": {"name": "bad.svg", "text": "<svg><path d='M 0 0 L"}}, 422, "cannot read SVG"),
    ("/api/plan", {"file": {"name": "empty.svg", "text": "<svg xmlns='http://www.w3.org/2000/svg'/>"}}, 422, "no path"),
    ("/api/plan", {"file": {"name": "bad.csv", "text": "x,y\n1,2\nthree,4\n"}}, 422, "bad.csv, line 3"),
    ("/api/plan", {"file": {"name": "shape.exe", "text": "1,2"}}, 415, ".csv or .svg"),
    ("/api/plan", {"file": "shape.csv"}, 422, "must be an object"),
    ("/api/plan", b'{"file": {"name": "odd.csv", "text": "\\ud800"}}', 422, "not valid text"),
    ("/api/plan", {"points": [[0, 0], [50, 0]], "printer": "../../etc/passwd"}, 422, "unknown printer"),
    ("/api/plan", {"points": [[0, 0], [50, 0]], "printer": "generic-marlin.toml"}, 422, "unknown printer"),
    ("/api/plan", {"points": [[10, 10], [60, 10]], "printer": "generic-marlin", "feed_rate": 100}, 422, "print_speed"),
    ("/api/plan", {"points": [[10, 10], [45, 10]], "printer": "cutter-mcode-axis"}, 422, "shorter than the 40 mm"),
    ("/api/plan", {"points": [[150, 10], [250, 10]], "printer": "generic-marlin"}, 422, "outside the 220 x 220 mm bed"),
    ("/api/ballistic", {"distance": 12.0}, 422, "distance must lie in"),
    ("/api/ballistic", {"distance": True}, 422, "boolean"),
]


@pytest.mark.parametrize(("path", "body", "status", "message"), BAD_REQUESTS, ids=lambda x: str(x)[:40])
def test_bad_requests_are_refused_with_a_json_message(client, path, body, status, message):
    response = post(client, path, body)
    assert response.status_code == status, response.text
    error = response.json()["error"]
    assert "\n" not in error and "Traceback" not in error
    if message:
        assert message in error


def test_oversized_body_is_refused_before_it_is_read(client):
    body = b'{"points": [' + b"[1.0, 2.0], " * (validation.MAX_BODY_BYTES // 10) + b"[0, 0]]}"
    response = post(client, "/api/plan", body)
    assert response.status_code == 413 and "at most" in response.json()["error"]


def test_unknown_routes_methods_and_static_escapes_are_json_4xx(client):
    assert client.get("/api/nowhere").status_code == 404
    assert client.get("/api/soft-robot").status_code == 405
    escape = client.get("/static/../app.py")
    assert escape.status_code == 404 and "error" in escape.json()


def test_loopback_hosts():
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("example.org")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("host", ["127.0.0.1", "0.0.0.0"])
def test_serve_answers_and_warns_off_loopback(host):
    port = free_port()
    server = subprocess.Popen(
        [sys.executable, "-m", "amorsyn", "serve", "--port", str(port), "--host", host],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                page = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2).read().decode()
                break
            except OSError:
                assert server.poll() is None and time.monotonic() < deadline, "amorsyn serve did not start"
                time.sleep(0.1)
        assert "amorsyn studio" in page
    finally:
        server.terminate()
        _, err = server.communicate(timeout=30)
    assert ("warning: listening on 0.0.0.0" in err) == (host == "0.0.0.0")


def test_serve_refuses_a_bad_port(capsys):
    from amorsyn.cli.main import main

    assert main(["serve", "--port", "70000"]) == 2
    assert "amorsyn serve: error: --port must be in 0..65535" in capsys.readouterr().err


def test_a_failed_simulation_is_null_not_a_server_error(client):
    answer = post(client, "/api/simulate", {"model": "extruder-path-carbon-fiber", "designs": [[[0.0, 0.0]] * 146]})
    assert answer.status_code == 200, answer.text
    assert answer.json()["realizations"] == [None] and answer.json()["failed"] == 1


def test_inference_mode_drags_give_the_fem_s_numbers_and_leave_its_gradients_working():
    # a fresh interpreter, so that the studio's first simulation is the one that makes the FEM's
    # cached constant tensors (made in inference mode, they broke autograd through fem.positions)
    code = """if True:
        import numpy as np, torch
        from amorsyn.applications.studio.engine import true_realizations
        from amorsyn.problems.soft_robot import fem
        from amorsyn.problems.soft_robot.problem import SoftRobot
        theta = np.linspace(0.85, 1.15, 40)[None]
        other = theta[:, ::-1].copy()
        first, fast = true_realizations(SoftRobot(), theta), true_realizations(SoftRobot(), other)
        assert np.array_equal(first, SoftRobot().simulate(theta))
        assert np.array_equal(fast, SoftRobot().simulate(other)), "inference mode changed the answer"
        t = torch.tensor(theta, requires_grad=True)
        fem.simulate_torch(t)[0, 5, 1].backward()
        assert torch.isfinite(t.grad).all() and t.grad.abs().max() > 0
        q = fem.coordinates(torch.tensor(first)).requires_grad_()
        fem.total_energy(fem.positions(q, torch.tensor(theta))).sum().backward()  # the cached mesh too
        assert torch.isfinite(q.grad).all()
    """
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr[-2000:]


def test_a_slow_request_does_not_hold_up_quick_ones():
    import threading

    import uvicorn

    port = free_port()
    server = uvicorn.Server(uvicorn.Config(create_app(warm=False), host="127.0.0.1", port=port, log_level="warning"))
    threading.Thread(target=server.run, daemon=True).start()
    url = f"http://127.0.0.1:{port}"

    def call(path, body=None):
        data = None if body is None else json.dumps(body).encode()
        request = urllib.request.Request(url + path, data, {"Content-Type": "application/json"})
        return json.load(urllib.request.urlopen(request, timeout=120))

    try:
        while not server.started:
            time.sleep(0.02)
        call("/api/synthesize", {"model": "soft-robot", "goals": [GOAL]})  # the model loaded
        designs = np.random.default_rng(0).uniform(0.85, 1.15, (64, 40)).tolist()
        # many more batches of 64 FEM solves than heavy workers (2,048 solves: seconds even with the
        # compiled FEM on an idle machine), so they are still queued when the quick requests return
        slow = [
            threading.Thread(target=call, args=("/api/simulate", {"model": "soft-robot", "designs": designs}))
            for _ in range(32)
        ]
        for thread in slow:
            thread.start()
        time.sleep(0.05)  # the FEM solves are under way
        assert call("/api/status")["models"]
        assert call("/api/ballistic", {"distance": 5.0})["landing"] == pytest.approx([5.0, 5.0])
        assert call("/api/synthesize", {"model": "soft-robot", "goals": [GOAL]})["designs"]
        waiting = sum(thread.is_alive() for thread in slow)
        assert waiting >= 3, "the quick requests should have been answered while the simulations ran"
        for thread in slow:
            thread.join()
    finally:
        server.should_exit = True


def contrast(hex_colour: str, background: str = "#ffffff") -> float:
    """WCAG contrast ratio of two sRGB colours."""

    def luminance(h: str) -> float:
        rgb = [int(h[i : i + 2], 16) / 255 for i in (1, 3, 5)]
        lin = [c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4 for c in rgb]
        return 0.2126 * lin[0] + 0.7152 * lin[1] + 0.0722 * lin[2]

    high, low = sorted((luminance(hex_colour), luminance(background)), reverse=True)
    return (high + 0.05) / (low + 0.05)


def test_the_drawings_colours_have_aa_contrast_on_white(client):
    import re

    script = client.get("/static/draw.js").text
    table = re.search(r"draw\.colors = \{(.*?)\};", script, re.S).group(1)
    colours = dict(re.findall(r"(\w+): \"(#[0-9a-f]{6})\"", table))
    assert {"ink", "muted", "rest", "blue", "red", "orange", "obstacle", "area", "bed"} <= colours.keys()
    decoration = {"grid", "gridMajor", "outside"}  # background tints behind the information, not information
    for name, colour in colours.items():
        if name not in decoration:
            assert contrast(colour) >= 3.0, (name, colour, contrast(colour))  # graphics: 3:1
    for name in ("ink", "muted", "blue", "red", "orange", "bed"):  # also used for text on the canvas
        assert contrast(colours[name]) >= 4.5, (name, colours[name])
    assert contrast("#ffffff", "#595959") == pytest.approx(7.0, abs=0.01)  # the formula, on a known pair
