"""Load test of ``amorsyn serve`` on loopback: start-up, warm single-client latency, and many
clients at once over the JSON API.

    python benchmarks/studio_load.py [--clients 8] [--requests 2000] [--max-seconds 900]

1. Starts ``python -m amorsyn serve`` on a free port and times its first page and the moment its
   models are loaded (target: first page within 3 s).
2. One client, warm: soft-robot drags (the target moving along a path) and fiber plans of one
   drawn curve, one after another (targets: drag <= 50 ms p95, plan <= 150 ms p95), each
   followed by the same work in this process without HTTP as the baseline: the encoder plus the
   FEM solve, and ``plan.plan`` (what ``amorsyn plan`` runs, its files and figure written).
3. ``--clients`` clients at once, ``--requests`` requests in all, mixed over the endpoints
   (:data:`MIX`: soft-robot drags, verify drags, synthesize, simulate, plans plain and for a
   printer profile, ballistic); stops early after ``--max-seconds``.

Prints a table per phase (requests, errors, p50/p95/p99 latency in ms, throughput) with the
machine's load average during it (the machine may be shared), the server's resident memory
before and after the load, and each warm p95's ratio to its in-process baseline.
"""

from __future__ import annotations

import argparse
import http.client
import json
import math
import os
import random
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request

MIX = {
    "soft-robot": 0.4,
    "verify": 0.05,
    "synthesize": 0.15,
    "simulate": 0.1,
    "plan": 0.08,
    "plan-printer": 0.07,
    "ballistic": 0.15,
}
"""Shares of the concurrent phase: drags of the encoder's design and of the verified one (the
ladder, its default budget), the generic endpoints, plans with the plain G-code and for the
``generic-marlin`` printer profile, and the ballistic slider."""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return math.nan


def drawn_curve(rng: random.Random) -> list[list[float]]:
    """A hand-drawn-like stroke in mm: a wave with a random phase, amplitude and length."""
    n, length, amp, phase = 150, rng.uniform(120, 220), rng.uniform(10, 35), rng.uniform(0, 6.28)
    return [[20 + length * i / (n - 1), 80 + amp * math.sin(phase + 6.28 * i / (n - 1))] for i in range(n)]


def bed_curve(rng: random.Random) -> list[list[float]]:
    """A drawn curve moved and squeezed onto the 220 mm bed of the ``generic-marlin`` profile."""
    return [[10 + 0.8 * (x - 20), y] for x, y in drawn_curve(rng)]


def drag_goal(k: int) -> dict:
    """Point k of a drag: the target sweeps an arc above the robot, the obstacle stays."""
    a = 0.35 + 0.02 * (k % 120)
    return {"target": [6.5 * math.cos(a) + 0.25, 4.0 + 4.5 * math.sin(a)], "obstacle": [-2.5, 4.5]}


def request_body(kind: str, k: int, rng: random.Random) -> tuple[str, dict]:
    goal = drag_goal(k)
    if kind == "soft-robot":
        return "/api/soft-robot", goal
    if kind == "verify":
        return "/api/soft-robot", {**drag_goal(7 * k + 3), "mode": "verify"}
    if kind == "synthesize":
        return "/api/synthesize", {"model": "soft-robot", "goals": [goal["target"] + goal["obstacle"]]}
    if kind == "simulate":
        return "/api/simulate", {"model": "soft-robot", "designs": [[rng.uniform(0.85, 1.15) for _ in range(40)]]}
    if kind == "plan":
        return "/api/plan", {"points": drawn_curve(rng)}
    if kind == "plan-printer":
        return "/api/plan", {"points": bed_curve(rng), "printer": "generic-marlin"}
    return "/api/ballistic", {"distance": rng.uniform(0.5, 10.0)}


class Client:
    """One keep-alive connection, as a browser tab holds."""

    def __init__(self, port: int):
        self.connection = http.client.HTTPConnection("127.0.0.1", port, timeout=120)

    def post(self, path: str, body: dict) -> tuple[int, float]:
        status, seconds, _ = self.post_answer(path, body)
        return status, seconds

    def post_answer(self, path: str, body: dict) -> tuple[int, float, dict]:
        """Status, seconds from sending the request to having read the answer, and the answer."""
        data = json.dumps(body).encode()
        t0 = time.perf_counter()
        self.connection.request("POST", path, body=data, headers={"Content-Type": "application/json"})
        response = self.connection.getresponse()
        payload = response.read()
        seconds = time.perf_counter() - t0
        return response.status, seconds, json.loads(payload) if payload else {}


class LoadSampler(threading.Thread):
    """The machine's 1-minute load average (``os.getloadavg``) every second while a phase runs."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.samples: list[float] = [os.getloadavg()[0]]
        self.stopped = threading.Event()

    def run(self) -> None:
        while not self.stopped.wait(1.0):
            self.samples.append(os.getloadavg()[0])

    def finish(self) -> str:
        self.stopped.set()
        loads = [*self.samples, os.getloadavg()[0]]
        return (
            f"machine load (1-minute load average, {os.cpu_count()} cores) during it: min {min(loads):.2f}, "
            f"mean {sum(loads) / len(loads):.2f}, max {max(loads):.2f}"
        )


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, math.ceil(q / 100 * len(ordered)) - 1))]


def table(title: str, results: dict[str, list[tuple[int, float]]], wall: float) -> None:
    print(f"\n{title}\n")
    print("| endpoint | requests | errors | p50 ms | p95 ms | p99 ms | requests/s |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    rows = {**results, "all": [r for rs in results.values() for r in rs]} if len(results) > 1 else results
    for name, rs in rows.items():
        times = [1000 * s for _, s in rs]
        errors = sum(status != 200 for status, _ in rs)
        print(
            f"| {name} | {len(rs)} | {errors} | {percentile(times, 50):.1f} | {percentile(times, 95):.1f} | "
            f"{percentile(times, 99):.1f} | {len(rs) / wall:.1f} |"
        )


def sequential(port: int, kind: str, n: int, baseline) -> tuple[list[tuple[int, float]], list[float], float]:
    """``n`` requests one after another, each followed by the same work done in-process by
    ``baseline`` (interleaved, so that a busy moment of the machine touches both)."""
    client, rng = Client(port), random.Random(1)
    http, local, wall = [], [], 0.0
    for k in range(n):
        path, body = request_body(kind, k, rng)
        t0 = time.perf_counter()
        http.append(client.post(path, body))
        wall += time.perf_counter() - t0
        t0 = time.perf_counter()
        baseline(body)
        local.append(time.perf_counter() - t0)
    return http, local, wall


def concurrent(
    port: int, clients: int, total: int, max_seconds: float, server_pid: int
) -> tuple[dict, float, list[tuple[int, float]]]:
    """The mixed load; also the server's RSS (MB) after each quarter of the requests, so that a
    steady growth shows apart from a one-off rise."""
    rng = random.Random(0)
    kinds = rng.choices(list(MIX), weights=list(MIX.values()), k=total)
    results: dict[str, list[tuple[int, float]]] = {k: [] for k in MIX}
    lock, next_index, memory = threading.Lock(), [0], []
    quarters = {total * q // 4 for q in range(1, 5)}
    deadline = time.monotonic() + max_seconds

    def work(seed: int) -> None:
        client, local = Client(port), random.Random(seed)
        while time.monotonic() < deadline:
            with lock:
                k = next_index[0]
                next_index[0] += 1
            if k >= total:
                return
            try:
                status, seconds = client.post(*request_body(kinds[k], k, local))
            except OSError:
                status, seconds, client = 0, math.nan, Client(port)
            with lock:
                results[kinds[k]].append((status, seconds))
                done = sum(len(r) for r in results.values())
                if done in quarters:
                    memory.append((done, rss_mb(server_pid)))

    threads = [threading.Thread(target=work, args=(i,)) for i in range(clients)]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return results, time.perf_counter() - t0, memory


def baselines(scratch: str) -> dict:
    """The same work in this process without HTTP: ``plan.plan`` (what ``amorsyn plan`` runs, its
    files and figure written) and the soft robot's shipped encoder plus the FEM solve."""
    import numpy as np
    import torch

    torch.set_num_threads(1)
    from amorsyn.applications.printing.plan import plan
    from amorsyn.judge.evaluation import network_method
    from amorsyn.problem.registry import make_problem
    from amorsyn.store.checkpoints import load_model
    from amorsyn.store.shipped import shipped_model

    model = network_method(load_model(shipped_model("soft-robot"))[0])
    problem = make_problem("soft-robot")
    count = [0]

    def drag(body: dict) -> None:
        problem.simulate(model(np.array([body["target"] + body["obstacle"]])))

    def planned(body: dict) -> None:
        count[0] += 1
        plan(np.array(body["points"]), os.path.join(scratch, str(count[0])))

    planned({"points": drawn_curve(random.Random(2))})  # imports and the first figure
    drag(drag_goal(0))
    return {"soft-robot": drag, "plan": planned}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--clients", type=int, default=8)
    parser.add_argument("--requests", type=int, default=2000)
    parser.add_argument("--warm-drags", type=int, default=200)
    parser.add_argument("--warm-plans", type=int, default=50)
    parser.add_argument("--max-seconds", type=float, default=900.0, help="stop the concurrent phase after this")
    args = parser.parse_args()

    port = free_port()
    t0 = time.perf_counter()
    server = subprocess.Popen(
        [sys.executable, "-m", "amorsyn", "serve", "--port", str(port)], stdout=subprocess.DEVNULL
    )
    try:
        while True:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5).read()
                break
            except OSError:
                if server.poll() is not None:
                    sys.exit("amorsyn serve exited")
                time.sleep(0.02)
        first_page = time.perf_counter() - t0
        while not json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/api/status"))["ready"]:
            time.sleep(0.05)
        ready = time.perf_counter() - t0
        print(f"amorsyn serve: first page {first_page:.2f} s after start (target 3 s); models loaded at {ready:.2f} s")

        with tempfile.TemporaryDirectory() as scratch:
            base = baselines(scratch)
            load = LoadSampler()
            load.start()
            drags, drag_base, wall_d = sequential(port, "soft-robot", args.warm_drags, base["soft-robot"])
            plans, plan_base, wall_p = sequential(port, "plan", args.warm_plans, base["plan"])
        table("One client, warm (targets: soft-robot p95 <= 50 ms, plan p95 <= 150 ms)", {"soft-robot": drags}, wall_d)
        table("", {"plan": plans}, wall_p)
        print(f"\n{load.finish()}\n")
        for name, rs, local in (("soft-robot", drags, drag_base), ("plan", plans, plan_base)):
            p95, local95 = percentile([s for _, s in rs], 95), percentile(local, 95)
            what = "plan.plan (amorsyn plan's work)" if name == "plan" else "encoder + FEM"
            print(
                f"{name}: in-process {what} p95 {1000 * local95:.1f} ms, interleaved; "
                f"warm HTTP p95 / that = {p95 / local95:.2f}"
            )

        before = rss_mb(server.pid)
        load = LoadSampler()
        load.start()
        results, wall, memory = concurrent(port, args.clients, args.requests, args.max_seconds, server.pid)
        after = rss_mb(server.pid)
        done = sum(len(r) for r in results.values())
        table(f"{args.clients} clients at once, {done} requests mixed ({wall:.1f} s)", results, wall)
        print(f"\n{load.finish()}; {done / wall:.1f} requests/s in all")
        steps = ", ".join(f"{mb:.0f} MB after {n}" for n, mb in memory)
        print(f"\nserver memory (RSS): {before:.0f} MB before the load; {steps}; {after:.0f} MB at the end")
        if done < args.requests:
            print(f"stopped after --max-seconds {args.max_seconds:g}: {done} of {args.requests} requests")
        drag_median = statistics.median(s for _, s in results["soft-robot"])
        print(f"median soft-robot latency under load: {1000 * drag_median:.1f} ms")
    finally:
        server.terminate()
        server.wait(timeout=30)


if __name__ == "__main__":
    main()
