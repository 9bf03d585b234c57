"""The studio on loopback refuses what a foreign web page could send it (DNS rebinding, cross-site
POSTs, bodies that are not JSON) and bounds a body before parsing it; under a load of garbage
mixed with real requests it answers no 5xx; ``amorsyn serve`` stops on Ctrl-C with a server's
message and prints nothing with ``--quiet``."""

import json
import random
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request

import pytest

pytest.importorskip("starlette", reason="the studio extra is not installed (pip install -e '.[studio]')")
pytest.importorskip("httpx2", reason="Starlette's test client needs httpx2 (the test extra)")

from starlette.testclient import TestClient  # noqa: E402

from amorsyn.applications.studio import validation  # noqa: E402
from amorsyn.applications.studio.app import create_app  # noqa: E402
from amorsyn.applications.studio.guard import split_host  # noqa: E402

JSON = {"Content-Type": "application/json"}
DRAG = json.dumps({"target": [3.0, 8.0], "obstacle": [-3.0, 4.0]})


@pytest.fixture(scope="module")
def client():
    app = create_app(warm=False, hosts=["studio.lan"])
    with TestClient(app, base_url="http://127.0.0.1:8000", raise_server_exceptions=False) as c:
        yield c


def one_line_error(response, status):
    assert response.status_code == status, response.text
    error = response.json()["error"]
    assert error and "\n" not in error and "Traceback" not in error
    return error


@pytest.mark.parametrize(
    "host", ["127.0.0.1:8000", "localhost:8000", "LOCALHOST:8000", "[::1]:8000", "studio.lan:8000"]
)
def test_the_loopback_names_and_added_ones_are_served(client, host):
    assert client.get("/api/status", headers={"Host": host}).status_code == 200
    assert client.post("/api/ballistic", content='{"distance": 3}', headers={**JSON, "Host": host}).status_code == 200


@pytest.mark.parametrize(
    "host", ["evil.example:8000", "127.0.0.1:9999", "127.0.0.1", "localhost.evil.example:8000", "127.0.0.1:80x", ""]
)
def test_a_foreign_host_header_is_refused(client, host):
    # a rebinding page's requests carry its own name, or the server's name with another port
    assert "not this studio's address" in one_line_error(client.get("/", headers={"Host": host}), 403)
    assert one_line_error(client.post("/api/soft-robot", content=DRAG, headers={**JSON, "Host": host}), 403)


def test_cross_site_posts_are_refused_and_the_page_s_own_pass(client):
    evil = {**JSON, "Origin": "http://evil.example"}
    assert "cross-site" in one_line_error(client.post("/api/soft-robot", content=DRAG, headers=evil), 403)
    assert one_line_error(client.post("/api/soft-robot", content=DRAG, headers={**JSON, "Origin": "null"}), 403)
    other_port = {**JSON, "Origin": "http://127.0.0.1:9999"}
    assert one_line_error(client.post("/api/soft-robot", content=DRAG, headers=other_port), 403)
    fetch_site = {**JSON, "Sec-Fetch-Site": "cross-site"}
    assert one_line_error(client.post("/api/soft-robot", content=DRAG, headers=fetch_site), 403)
    own = {**JSON, "Origin": "http://127.0.0.1:8000", "Sec-Fetch-Site": "same-origin"}
    assert client.post("/api/soft-robot", content=DRAG, headers=own).status_code == 200


@pytest.mark.parametrize("kind", [None, "text/plain", "application/x-www-form-urlencoded", "multipart/form-data"])
def test_a_post_that_is_not_json_is_refused(client, kind):
    headers = {} if kind is None else {"Content-Type": kind}
    error = one_line_error(client.post("/api/soft-robot", content=DRAG, headers=headers), 415)
    assert "application/json" in error
    charset = {"Content-Type": "application/json; charset=utf-8"}
    assert client.post("/api/soft-robot", content=DRAG, headers=charset).status_code == 200


@pytest.mark.parametrize(
    ("body", "message"),
    [
        (b'{"distance": ' + b"9" * 400 + b"}", "number longer than"),
        (b'{"distance": ' + b"9" * 5000 + b"}", "number longer than"),
        (b'{"distance": 1.' + b"0" * 40 + b"e-40}", "number longer than"),
        (b'{"a": ' + b"[" * 100_000 + b"]" * 100_000 + b"}", "nests deeper"),
        (b'{"a": ' + b'{"b": ' * 50 + b"1" + b"}" * 50 + b"}", "nests deeper"),
    ],
    ids=["400-digit", "5000-digit", "long-float", "deep-arrays", "deep-objects"],
)
def test_bodies_are_bounded_before_they_are_parsed(client, body, message):
    assert message in one_line_error(client.post("/api/ballistic", content=body, headers=JSON), 400)


def test_brackets_and_digits_inside_strings_are_no_nesting():
    validation.check_shape(b'{"file": {"name": "a.csv", "text": "' + b"[[[[" * 100 + b"9" * 100 + b'"}}')
    with pytest.raises(validation.RequestError):
        validation.check_shape(b"[" * (validation.MAX_DEPTH + 1))
    validation.check_shape(b"[" * validation.MAX_DEPTH + b"]" * validation.MAX_DEPTH)


def test_host_headers_are_split_into_name_and_port():
    assert split_host("LocalHost:8000") == ("localhost", 8000)
    assert split_host("[::1]:8000") == ("[::1]", 8000)
    assert split_host("[::1]") == ("[::1]", None) and split_host("a") == ("a", None)
    assert split_host("a:b") == ("a", -1) and split_host("[::1") == ("[::1", -1)
    assert split_host("a:123456") == ("a", -1)


def garbage(rng: random.Random) -> tuple[str, str, bytes, dict[str, str]]:
    """A request a careless or hostile client might send: (method, path, body, headers)."""
    path = rng.choice(["/api/soft-robot", "/api/plan", "/api/synthesize", "/api/simulate", "/api/ballistic"])
    kind = rng.randrange(9)
    if kind == 0:
        body = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 200)))
    elif kind == 1:
        body = b'{"target": [' + b"9" * rng.randrange(41, 6000) + b", 1], " + b'"obstacle": [0, 4]}'
    elif kind == 2:
        depth = rng.randrange(17, 5000)
        body = b'{"goals": ' + b"[" * depth + b"]" * depth + b"}"
    elif kind == 3:
        value = rng.choice([None, True, "x", -1e308, 1e308, [], {}, [[1, 2]] * 3, "NaN", 10**39])
        body = json.dumps(
            {
                "target": value,
                "obstacle": value,
                "distance": value,
                "model": value,
                "goals": value,
                "designs": value,
                "points": value,
                "mode": value,
            }
        ).encode()
    elif kind == 4:
        body = b'{"distance": NaN, "target": [Infinity, -Infinity]}'
    elif kind == 5:
        body = json.dumps(
            {
                "file": {
                    "name": rng.choice(["a.svg", "b.csv", "c.exe", "../x.svg"]),
                    "text": rng.choice(["<svg>", "x,y\n1,2\n", "\x00" * 50, "<svg><path d='M 0 0 L"]),
                }
            }
        ).encode()
        path = "/api/plan"
    elif kind == 6:
        body = json.dumps({"model": "soft-robot", "goals": [[rng.uniform(-50, 50) for _ in range(4)]]}).encode()
        path = "/api/synthesize"
    elif kind == 7:
        body = json.dumps({"model": "soft-robot", "designs": [[rng.uniform(-5, 5) for _ in range(40)]]}).encode()
        path = "/api/simulate"
    else:
        body = b"[" + b'{"a":1},' * rng.randrange(1, 50) + b"1]"
    headers = dict(JSON)
    if rng.random() < 0.15:
        headers["Content-Type"] = rng.choice(["text/plain", "application/json; charset=utf-16", ""])
    return "POST", path, body, headers


def real(rng: random.Random) -> tuple[str, str, bytes, dict[str, str]]:
    body = {"target": [rng.uniform(-4, 4), rng.uniform(6, 10)], "obstacle": [rng.uniform(-4, 4), rng.uniform(2, 6)]}
    if rng.random() < 0.5:
        return "POST", "/api/ballistic", json.dumps({"distance": rng.uniform(0.5, 10)}).encode(), dict(JSON)
    return "POST", "/api/soft-robot", json.dumps(body).encode(), dict(JSON)


@pytest.fixture(scope="module")
def live_server():
    import uvicorn

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    instance = uvicorn.Server(uvicorn.Config(create_app(warm=False), host="127.0.0.1", port=port, log_level="critical"))
    thread = threading.Thread(target=instance.run, daemon=True)
    thread.start()
    while not instance.started:
        time.sleep(0.05)
    yield f"http://127.0.0.1:{port}"
    instance.should_exit = True
    thread.join(timeout=10)


def send(url: str, method: str, path: str, body: bytes, headers: dict[str, str]) -> tuple[int, bytes]:
    request = urllib.request.Request(url + path, data=body, method=method, headers=headers)
    try:
        with urllib.request.urlopen(request, timeout=60) as response:
            return response.status, response.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


def test_a_load_of_garbage_mixed_with_real_requests_gets_no_5xx(live_server):
    statuses: list[tuple[int, bytes, str]] = []

    def client(seed: int) -> None:
        rng = random.Random(seed)
        for _ in range(60):
            method, path, body, headers = (garbage if rng.random() < 0.7 else real)(rng)
            status, answer = send(live_server, method, path, body, headers)
            statuses.append((status, answer, f"{path} {body[:60]!r} {headers}"))

    threads = [threading.Thread(target=client, args=(seed,)) for seed in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(statuses) == 240
    for status, answer, request in statuses:
        assert status < 500, f"{status} for {request}: {answer[:200]!r}"
        if status >= 400:
            error = json.loads(answer)["error"]
            assert "\n" not in error, request
    assert sum(s == 200 for s, _, _ in statuses) >= 40  # the real requests among the garbage were answered
    # and a foreign Host on the live socket is refused too
    status, answer = send(live_server, "GET", "/", None, {"Host": "rebind.example:80"})
    assert status == 403 and "error" in json.loads(answer)


def start_serve(*flags: str) -> tuple[subprocess.Popen, int]:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = subprocess.Popen(
        [sys.executable, "-m", "amorsyn", "serve", "--port", str(port), *flags],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while True:
        try:
            urllib.request.urlopen(f"http://127.0.0.1:{port}/api/status", timeout=2).read()
            return server, port
        except OSError:
            assert server.poll() is None and time.monotonic() < deadline, "amorsyn serve did not start"
            time.sleep(0.1)


@pytest.mark.parametrize("quiet", [False, True])
def test_ctrl_c_stops_the_server_with_a_server_s_message(quiet):
    server, port = start_serve("--allow-host", "studio.lan", *(["--quiet"] if quiet else []))
    try:
        status, _ = send(f"http://127.0.0.1:{port}", "GET", "/api/status", None, {"Host": f"studio.lan:{port}"})
        assert status == 200
    finally:
        server.send_signal(signal.SIGINT)
        out, err = server.communicate(timeout=30)
    assert server.returncode == 0, err
    assert "shards" not in out + err and "Traceback" not in err
    if quiet:
        assert out == ""
    else:
        assert f"amorsyn studio on http://127.0.0.1:{port}/" in out and "amorsyn studio stopped" in out
