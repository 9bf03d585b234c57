"""Measure how much each guarded figure moves across BLAS kernels and thread counts, and write the
guard's tolerances from it (tests/expected/PROBLEM-PRESET/tolerances.json, tests/expected/TOLERANCES.md).

Each guarded preset (tests/pipeline/test_quick_guard.py: GUARDS) is run ``--runs`` times in each
setting: the kernels (``OPENBLAS_CORETYPE`` unset, i.e. what the processor selects; each of
``--kernels``, by default OpenBLAS's Haswell and an AVX2-only processor) times the thread count
(``AMORSYN_THREADS``, each of ``--threads``). Every run is a fresh ``amorsyn reproduce`` in its own
process; its results.json is kept under ``--cache`` so that a rerun resumes. A figure's spread is
the largest minus the smallest value over every run; its tolerance is 3 times its spread (0 where
every run agrees bitwise: the guard then asks for equality). A figure whose spread exceeds 5 % of
its size is dropped from the guard, and the table says so.

    python scripts/measure_guard_variation.py                       # 3 runs x 3 kernels x 2 thread counts
    python scripts/measure_guard_variation.py soft-robot --runs 1    # one problem's
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "pipeline"))

from test_quick_guard import EXPECTED, GUARDS, figures  # noqa: E402

TOLERANCE_FACTOR = 3.0
"""A figure's tolerance in units of its measured spread."""
UNSTABLE = 0.05
"""Relative spread above which a figure is dropped from the guard."""
NATIVE = "native"
"""The kernel setting with OPENBLAS_CORETYPE unset."""
AVX2 = "avx2"
"""A processor without AVX-512, as far as the libraries can be told: OpenBLAS's Haswell kernel, and
PyTorch's own, MKL's and oneDNN's code paths held to AVX2."""
AVX2_ENVIRONMENT = {
    "OPENBLAS_CORETYPE": "Haswell",
    "ATEN_CPU_CAPABILITY": "avx2",
    "MKL_ENABLE_INSTRUCTIONS": "AVX2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
}


def run_once(problem: str, preset: str, kernel: str, threads: int, target: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in AVX2_ENVIRONMENT}
    if kernel == AVX2:
        env.update(AVX2_ENVIRONMENT)
    elif kernel != NATIVE:
        env["OPENBLAS_CORETYPE"] = kernel
    env["AMORSYN_THREADS"] = str(threads)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        cmd = [sys.executable, "-m", "amorsyn", "reproduce", problem, "--preset", preset, "--out", str(out), "--quiet"]
        subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL)
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(out / "results.json", target.with_suffix(".tmp"))
        target.with_suffix(".tmp").replace(target)


def tolerances(runs: dict[str, dict[str, float]], expected: dict[str, float]) -> dict[str, dict]:
    """Per figure: the values seen, their spread, and the tolerance (or why it is dropped)."""
    out = {}
    for name, reference in expected.items():
        values = [r[name] for r in runs.values() if name in r]
        spread = max(values) - min(values) if values else math.nan
        scale = max(abs(reference), max((abs(v) for v in values), default=0.0))
        relative = spread / scale if scale > 0 else 0.0
        row = {"expected": reference, "min": min(values), "max": max(values), "spread": spread, "relative": relative}
        if relative > UNSTABLE:
            row["dropped"] = f"moves {100 * relative:.1f} % across kernels and threads (over {100 * UNSTABLE:g} %)"
        else:
            row["tolerance"] = TOLERANCE_FACTOR * spread
        out[name] = row
    return out


def table(problem: str, preset: str, rows: dict[str, dict], settings: list[str]) -> list[str]:
    lines = [
        f"## {problem} --preset {preset}",
        "",
        f"Runs: {', '.join(settings)}.",
        "",
        f"{sum(r.get('tolerance') == 0 for r in rows.values())} of {len(rows)} figures agree bit for bit.",
        "",
        "| figure | expected | min | max | spread | tolerance |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in rows.items():
        if r.get("tolerance") == 0:
            continue
        tol = r["dropped"] if "dropped" in r else f"{r['tolerance']:.3g}"
        lines.append(
            f"| `{name}` | {r['expected']:.6g} | {r['min']:.6g} | {r['max']:.6g} | {r['spread']:.3g} | {tol} |"
        )
    return [*lines, ""]


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("problems", nargs="*", help="guarded problems (default: every one)")
    parser.add_argument("--runs", type=int, default=3, help="runs per setting (default 3)")
    parser.add_argument(
        "--kernels",
        default=f"Haswell,{AVX2}",
        help=f"OPENBLAS_CORETYPE values beside the native one, or {AVX2} (every library held to AVX2)",
    )
    parser.add_argument("--threads", default="1,2", help="thread counts (default 1,2)")
    parser.add_argument("--cache", type=Path, default=ROOT / ".cache" / "guard-variation")
    args = parser.parse_args(argv)
    kernels = [NATIVE, *[k.strip() for k in args.kernels.split(",") if k.strip()]]
    threads = [int(t) for t in args.threads.split(",")]
    chosen = [(p, s) for p, s in (getattr(g, "values", g) for g in GUARDS) if not args.problems or p in args.problems]
    report = [
        "# Tolerances of the quick-preset guard",
        "",
        "Written by `python scripts/measure_guard_variation.py`: each guarded preset run "
        f"{args.runs} times in each kernel setting ({', '.join(kernels)}; {NATIVE}: OPENBLAS_CORETYPE unset, "
        f"the processor's own; {AVX2}: OpenBLAS's Haswell kernel with PyTorch, MKL and oneDNN held to AVX2) "
        f"at {' and '.join(map(str, threads))} threads. A figure's tolerance is {TOLERANCE_FACTOR:g} times "
        f"the spread of its values over every run (equal where every run agrees bit for bit); one that moves "
        f"more than {100 * UNSTABLE:g} % is not guarded. Figures not listed below agree bit for bit.",
        "",
    ]
    for problem, preset in chosen:
        runs: dict[str, dict[str, float]] = {}
        for kernel in kernels:
            for t in threads:
                for r in range(args.runs):
                    name = f"{kernel}-t{t}-r{r}"
                    target = args.cache / f"{problem}-{preset}" / f"{name}.json"
                    if not target.is_file():
                        t0 = time.perf_counter()
                        run_once(problem, preset, kernel, t, target)
                        print(f"{problem} {preset} {name}: {time.perf_counter() - t0:.0f} s", flush=True)
                    runs[name] = figures(json.loads(target.read_text()))
        expected = figures(json.loads((EXPECTED / f"{problem}-{preset}" / "results.json").read_text()))
        rows = tolerances(runs, expected)
        settings = sorted({n.rsplit("-r", 1)[0] for n in runs})
        path = EXPECTED / f"{problem}-{preset}" / "tolerances.json"
        path.write_text(json.dumps({"settings": settings, "runs_per_setting": args.runs, "figures": rows}, indent=2))
        report += table(problem, preset, rows, [f"{s} x {args.runs}" for s in settings])
        print(f"{path.relative_to(ROOT)}: {sum('dropped' in r for r in rows.values())} of {len(rows)} dropped")
    if not args.problems:
        (EXPECTED / "TOLERANCES.md").write_text("\n".join(report))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
