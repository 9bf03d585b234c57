"""Warm latency of the studio's interactive requests, this tree's ``amorsyn serve`` against another's.

    python benchmarks/studio_latency.py [--baseline-src DIR] [--drags 200] [--plans 60] [--verifies 40]

Starts ``python -m amorsyn serve`` from the ``amorsyn`` this interpreter imports and, with
``--baseline-src``, a second server from that source directory (``PYTHONPATH=DIR``, e.g. an
older commit's ``src`` from ``git archive``); times each one's first page after start and waits
until its models are loaded. Then one client sends the same requests to every server in turn,
the order alternating, so that a busy moment of the shared machine touches both alike:

* ``soft-robot``: drags of the target (the shipped encoder and the FEM solve), targets: p95 <= 50 ms;
* ``plan``: fiber plans of a drawn curve (plain G-code), target: p95 <= 150 ms;
* ``plan-printer``: the same for the ``generic-marlin`` printer profile;
* ``verify``: drags in mode verify (the verified-synthesis ladder, its default budget).

Prints p50/p95/p99 per request kind and server, the server process's CPU time per request (user
plus system, which a busy machine inflates far less than the wall-clock times), the load average
of the machine (``os.getloadavg``) sampled every second during the run, and how many answers of
the two servers were identical (every number except the timings) and, for the others, the fields
they differ in (a field one tree's API has and the other's lacks counts). Verify answers can
differ when a rung is stopped by its time budget.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

from studio_load import Client, LoadSampler, bed_curve, drag_goal, drawn_curve, free_port, percentile

KINDS = ("soft-robot", "plan", "plan-printer", "verify")


class Server:
    """One ``amorsyn serve`` process on a free loopback port."""

    def __init__(self, label: str, pythonpath: str | None):
        self.label, self.port = label, free_port()
        env = dict(os.environ)
        if pythonpath is not None:
            env["PYTHONPATH"] = pythonpath
        t0 = time.perf_counter()
        self.process = subprocess.Popen(
            [sys.executable, "-m", "amorsyn", "serve", "--port", str(self.port)], stdout=subprocess.DEVNULL, env=env
        )
        url = f"http://127.0.0.1:{self.port}"
        while True:
            try:
                urllib.request.urlopen(f"{url}/", timeout=5).read()
                break
            except OSError:
                if self.process.poll() is not None:
                    sys.exit(f"amorsyn serve ({label}) exited")
                time.sleep(0.02)
        self.first_page = time.perf_counter() - t0
        while not json.load(urllib.request.urlopen(f"{url}/api/status"))["ready"]:
            time.sleep(0.05)
        self.ready = time.perf_counter() - t0
        self.client = Client(self.port)

    def ask(self, path: str, body: dict) -> tuple[float, dict]:
        status, seconds, answer = self.client.post_answer(path, body)
        if status != 200:
            sys.exit(f"{self.label}: {path} answered {status}: {answer}")
        return seconds, answer

    def cpu_seconds(self) -> float:
        """User plus system CPU time the server process has used (``/proc/PID/stat``)."""
        with open(f"/proc/{self.process.pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def stop(self) -> None:
        self.process.terminate()
        self.process.wait(timeout=30)


def request(kind: str, k: int) -> tuple[str, dict]:
    import random

    if kind == "soft-robot":
        return "/api/soft-robot", drag_goal(k)
    if kind == "verify":
        return "/api/soft-robot", {**drag_goal(7 * k + 3), "mode": "verify"}
    if kind == "plan":
        return "/api/plan", {"points": drawn_curve(random.Random(k))}
    return "/api/plan", {"points": bed_curve(random.Random(k)), "printer": "generic-marlin"}


def without_timings(answer: object) -> object:
    """The answer with every ``seconds`` field dropped (the numbers two servers must agree on)."""
    if isinstance(answer, dict):
        return {k: without_timings(v) for k, v in answer.items() if k != "seconds"}
    if isinstance(answer, list):
        return [without_timings(v) for v in answer]
    return answer


def differing(answers: list[object]) -> set[str]:
    """Fields (top level) the answers disagree on, timings aside: on a field only some of them have
    (an API that gained a field), or with other values (a field whose meaning changed)."""
    kept = [without_timings(a) for a in answers]
    if not all(isinstance(a, dict) for a in kept):
        return set() if all(a == kept[0] for a in kept) else {"(whole answer)"}
    keys = set().union(*kept)
    return {k for k in keys if any(k not in a or a[k] != kept[0].get(k) for a in kept)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--baseline-src", type=Path, help="source directory of the code to compare against")
    parser.add_argument("--drags", type=int, default=200)
    parser.add_argument("--plans", type=int, default=60, help="plans of each kind (plain, printer)")
    parser.add_argument("--verifies", type=int, default=40)
    args = parser.parse_args()

    servers = [Server("this tree", None)]
    try:
        if args.baseline_src is not None:
            servers.append(Server(f"baseline {args.baseline_src}", str(args.baseline_src.resolve())))
        for s in servers:
            print(
                f"{s.label}: first page {s.first_page:.2f} s after start (target 3 s), models loaded at {s.ready:.2f} s"
            )
        counts = {"soft-robot": args.drags, "plan": args.plans, "plan-printer": args.plans, "verify": args.verifies}
        for s in servers:  # one request of each kind, not timed
            for kind in KINDS:
                s.ask(*request(kind, 0))
        times = {(kind, s.label): [] for kind in KINDS for s in servers}
        same = dict.fromkeys(KINDS, 0)
        fields: dict[str, set[str]] = {kind: set() for kind in KINDS}
        sampler = LoadSampler()
        sampler.start()
        cpu = {}
        for kind in KINDS:
            cpu_before = {s.label: s.cpu_seconds() for s in servers}
            for k in range(counts[kind]):
                order = servers if k % 2 == 0 else servers[::-1]
                answers = {}
                for s in order:
                    seconds, answers[s.label] = s.ask(*request(kind, k))
                    times[kind, s.label].append(1000 * seconds)
                differ = differing(list(answers.values()))
                same[kind] += not differ
                fields[kind] |= differ
            for s in servers:
                cpu[kind, s.label] = 1000 * (s.cpu_seconds() - cpu_before[s.label]) / counts[kind]
        load = sampler.finish()
    finally:
        for s in servers:
            s.stop()

    print(f"\n{load}\n")
    print("| request | server | requests | p50 ms | p95 ms | p99 ms | server CPU ms per request |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for (kind, label), ts in times.items():
        print(
            f"| {kind} | {label} | {len(ts)} | {percentile(ts, 50):.1f} | {percentile(ts, 95):.1f} | "
            f"{percentile(ts, 99):.1f} | {cpu[kind, label]:.1f} |"
        )
    if len(servers) > 1:
        print()
        for kind in KINDS:
            p95 = [percentile(times[kind, s.label], 95) for s in servers]
            identical = f"identical answers {same[kind]} of {counts[kind]}"
            if fields[kind]:
                identical += f" (the others differ in {', '.join(sorted(fields[kind]))} only)"
            print(f"{kind}: p95 this tree / baseline = {p95[0] / p95[1]:.2f}; {identical}")


if __name__ == "__main__":
    main()
