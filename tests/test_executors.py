"""Where simulations run, within the machine's means: worker caps, workers that leave with their
parent, and a Dask run that loses its scheduler or its workers."""

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from contextlib import contextmanager

import numpy as np
import pytest

import amorsyn.data as data
from amorsyn.data import executors
from amorsyn.problems.ballistic import Ballistic


def test_workers_are_capped_at_cores_and_tasks_in_one_line(capsys, monkeypatch):
    monkeypatch.setattr(executors, "available_cores", lambda: 2)
    assert executors.capped_workers(1000, 30) == 2
    assert capsys.readouterr().err.strip() == (
        "amorsyn: using 2 worker processes, not 1000 (2 cores available, 30 shards to run)"
    )
    assert executors.capped_workers(1000, 1) == 1 and "1 shards" in capsys.readouterr().err
    assert executors.capped_workers(2, 30) == 2 and capsys.readouterr().err == ""
    assert 1 <= executors.available_cores() <= (os.cpu_count() or 1)


def test_generate_and_simulate_start_no_more_workers_than_cores_and_tasks(tmp_path, monkeypatch, capsys):
    started, original = [], executors.open_executor

    @contextmanager
    def recording(workers=1, scheduler=None):
        started.append(workers)
        with original(1, scheduler) as executor:  # in this process: only the count matters
            yield executor

    monkeypatch.setattr(executors, "available_cores", lambda: 2)
    monkeypatch.setattr(executors, "open_executor", recording)
    data.generate(Ballistic(), 30, tmp_path / "d", shard_size=10, workers=1000, progress=False)
    u = data.simulate(Ballistic(), np.full((8, 1), 0.5), workers=1000)
    assert started == [2, 2] and u.shape == (8, 1)
    assert capsys.readouterr().err.count("not 1000") == 2


def test_spawn_workers_exit_when_their_parent_is_killed(tmp_path):
    script = textwrap.dedent(
        """
        import os, sys, time
        from amorsyn.data.executors import open_executor

        with open_executor(2) as pool:
            futures = [pool.submit(time.sleep, 0.3) for _ in range(4)]
            [f.result() for f in futures]
            print(" ".join(str(p.pid) for p in pool._processes.values()), flush=True)
            time.sleep(120)
        """
    )
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        workers = [int(p) for p in parent.stdout.readline().split()]
        assert len(workers) == 2
        parent.send_signal(signal.SIGKILL)  # the main process alone, not its group
        parent.wait(timeout=10)
        deadline = time.time() + 15
        while time.time() < deadline and any(_alive(p) for p in workers):
            time.sleep(0.1)
        assert not any(_alive(p) for p in workers), "workers outlived their parent"
    finally:
        parent.stdout.close()
        if parent.poll() is None:
            parent.kill()
            parent.wait()


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is dead but not yet reaped by init
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[1][0] != "Z"
    except OSError:
        return False


@pytest.fixture
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address="127.0.0.1:0"
    ) as local:
        yield local


def test_losing_the_dask_scheduler_is_one_line_and_keeps_finished_shards(tmp_path, cluster):
    from toy_problems import SlowBallistic

    out = tmp_path / "d"
    outcome = {}

    def run():
        try:
            data.generate(
                SlowBallistic(delay=0.05), 40, out, shard_size=4, scheduler=cluster.scheduler_address, progress=False
            )
        except data.DataError as e:
            outcome["error"] = str(e)

    thread = threading.Thread(target=run)
    thread.start()
    deadline = time.time() + 60
    while time.time() < deadline and len(list(out.glob("shard-*.npz"))) < 2:
        time.sleep(0.05)
    cluster.close()  # the scheduler (and its worker) go away mid-run
    thread.join(timeout=60)
    assert not thread.is_alive()
    message = outcome["error"]
    assert message.startswith(f"lost the Dask scheduler at {cluster.scheduler_address}") and "\n" not in message
    kept = len(list(out.glob("shard-*.npz")))
    assert f"the {kept} of 10 shards finished are kept" in message and kept >= 2
    resumed = data.generate(SlowBallistic(delay=0.05), 40, out, shard_size=4, progress=False)
    assert resumed["resumed_from"] == 4 * kept


def test_a_dask_cluster_without_workers_is_reported_after_the_timeout(tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    monkeypatch.setenv(executors.NO_WORKERS_TIMEOUT, "2")
    with distributed.LocalCluster(n_workers=0, processes=True, dashboard_address="127.0.0.1:0") as empty:
        t0 = time.perf_counter()
        with pytest.raises(data.DataError, match=r"has had no workers for 2 s \(AMORSYN_DASK_NO_WORKERS_TIMEOUT\)"):
            data.generate(
                Ballistic(), 20, tmp_path / "d", shard_size=10, scheduler=empty.scheduler_address, progress=False
            )
        assert time.perf_counter() - t0 < 30


def test_reproduce_jobs_start_no_more_workers_than_cores(monkeypatch, capsys):
    from amorsyn.pipeline import jobs

    monkeypatch.setattr(jobs, "available_cores", lambda: 1)
    ran = []
    jobs.run_jobs(["a", "b"], ran.append, workers=1000, worker=print)  # capped to 1: in this process
    assert ran == ["a", "b"]
    assert capsys.readouterr().err.strip() == "amorsyn: using 1 worker processes, not 1000 (1 cores available)"


def test_a_lost_dask_scheduler_is_one_line_on_stderr_of_the_command(tmp_path):
    """The command line, with a scheduler in its own process killed mid-run: amorsyn's one line,
    none of distributed's or tornado's tracebacks (they go to the Dask log file)."""
    import socket
    import subprocess
    import sys

    pytest.importorskip("distributed")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    scheduler = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", str(port)]
        + ["--dashboard-address", ":0"],
        **quiet,
    )
    worker = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1", "--no-dashboard"], **quiet
    )
    out = tmp_path / "d"
    try:
        run = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "amorsyn",
                "generate",
                "toy_problems:SlowBallistic",
                "--n",
                "400",
                "--shard-size",
                "4",
                "--out",
                str(out),
                "--scheduler",
                address,
                "--quiet",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, "AMORSYN_DASK_LOG": str(tmp_path / "dask.log")},
        )
        deadline = time.time() + 120
        while time.time() < deadline and len(list(out.glob("shard-*.npz"))) < 2 and run.poll() is None:
            time.sleep(0.05)
        scheduler.kill()
        _, err = run.communicate(timeout=120)
    finally:
        for p in (scheduler, worker):
            p.kill()
            p.wait()
    lines = [line for line in err.splitlines() if line.strip()]
    assert run.returncode == 2 and len(lines) == 1, err
    assert lines[0].startswith(f"amorsyn generate: error: lost the Dask scheduler at {address}")
