"""Fingerprint every figure, array and fitted network a tree produces, to prove a refactor moves none.

Runs, with the amorsyn importable in this interpreter (point PYTHONPATH at another tree's src/ to
fingerprint that tree):

* the quick presets of the built-in problems (and EngiBench's smoke preset where it is installed),
  end to end: every array, network weight and figure of their run directories;
* ``--aggregate-only`` on a copy of every committed results directory: their reports;
* every shipped model on fixed goals: the designs it synthesizes.

and writes one JSON of SHA-256 digests. Two trees give the same figures when their files are equal:

    PYTHONPATH=/path/to/before/src python scripts/tree_fingerprint.py --out before.json
    python scripts/tree_fingerprint.py --out after.json
    python scripts/tree_fingerprint.py --diff before.json after.json

Records of time and place (seconds, dates, versions, commits, hosts) are left out of the digests.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
QUICK = [("ballistic", "quick"), ("soft-robot", "smoke"), ("extruder-path", "quick"), ("engibench:beams2d", "smoke")]
VOLATILE = {"second", "time", "elapsed", "environment", "date", "created", "host", "commit", "versions", "wall"}
"""Keys whose values say when or where a file was made, not what it holds (matched as substrings)."""


def _strip(value):
    if isinstance(value, dict):
        return {k: _strip(v) for k, v in value.items() if not any(word in k.lower() for word in VOLATILE)}
    if isinstance(value, list):
        return [_strip(v) for v in value]
    return value


WORK = [""]
"""The directory the runs are made in: named in their reports' command lines, so left out."""


def _text(path: Path) -> str:
    return path.read_text().replace(WORK[0], "WORK") if WORK[0] else path.read_text()


def digest(path: Path) -> str:
    """The file's content digest, without its records of time and place."""
    if path.suffix == ".json":
        try:
            data = _strip(json.loads(_text(path)))
            return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()
        except ValueError:
            pass
    if path.suffix == ".pt":
        import torch

        state = torch.load(path, map_location="cpu", weights_only=False)
        tensors = state.get("state_dict", state) if isinstance(state, dict) else state
        h = hashlib.sha256()
        for key in sorted(tensors) if isinstance(tensors, dict) else []:
            value = tensors[key]
            h.update(key.encode())
            h.update(value.numpy().tobytes() if hasattr(value, "numpy") else repr(value).encode())
        return h.hexdigest()
    if path.suffix == ".md":
        lines = [line for line in _text(path).splitlines() if not any(w in line.lower() for w in ("seconds", " s)"))]
        return hashlib.sha256("\n".join(lines).encode()).hexdigest()
    return hashlib.sha256(path.read_bytes()).hexdigest()


def fingerprint_dir(directory: Path, prefix: str, out: dict[str, str]) -> None:
    for path in sorted(directory.rglob("*")):
        # timings; a quick run's results.md has their columns beside results.json's numbers
        timing = ".seconds." in path.name or (prefix.startswith("quick/") and path.name == "results.md")
        if (
            path.is_file()
            and not timing
            and path.suffix not in {".log", ".lock"}
            and "data" not in path.relative_to(directory).parts
        ):
            out[f"{prefix}/{path.relative_to(directory).as_posix()}"] = digest(path)


def amorsyn(*args: str, cwd: Path) -> None:
    subprocess.run([sys.executable, "-m", "amorsyn", *args], cwd=cwd, check=True, stdout=subprocess.DEVNULL)


def _registry():
    try:  # the tree with subpackages, or the flat one before it
        from amorsyn.problem.registry import make_problem, problem_class
    except ImportError:
        from amorsyn.registry import make_problem, problem_class  # type: ignore[no-redef]
    return make_problem, problem_class


def quick_presets(work: Path, out: dict[str, str]) -> None:
    _, problem_class = _registry()

    for problem, preset in QUICK:
        try:
            problem_class(problem)
        except Exception as exc:  # EngiBench not installed
            print(f"skipped {problem}: {exc}", file=sys.stderr)
            continue
        run = work / f"{problem}-{preset}"
        amorsyn("reproduce", problem, "--preset", preset, "--out", str(run), cwd=work)
        fingerprint_dir(run, f"quick/{problem}-{preset}", out)
        print(f"quick {problem} {preset}: done", file=sys.stderr)


def committed_reports(work: Path, out: dict[str, str]) -> None:
    for source in sorted((ROOT / "results").iterdir()):
        if not (source / "preset.json").is_file():
            continue
        copy = work / "aggregate" / source.name
        shutil.copytree(source, copy)
        command = json.loads((source / "preset.json").read_text())
        problem = command.get("problem") or source.name.rsplit("-", 1)[0]
        preset = command.get("preset") or command.get("name") or source.name.rsplit("-", 1)[1]
        amorsyn("reproduce", problem, "--preset", preset, "--out", str(copy), "--aggregate-only", cwd=work)
        for name in ("results.json", "results.md"):
            if (copy / name).is_file():
                out[f"aggregate/{source.name}/{name}"] = digest(copy / name)
        print(f"aggregate {source.name}: done", file=sys.stderr)


def shipped_models(work: Path, out: dict[str, str]) -> None:
    import numpy as np

    make_problem, _ = _registry()

    models = ROOT / "src" / "amorsyn" / "models"
    if not models.is_dir():
        models = ROOT / "src" / "amorsyn" / "store" / "shipped"
    for model in sorted(p.name for p in models.iterdir() if p.is_dir()):
        problem_name = "extruder-path" if model.startswith("extruder-path") else "soft-robot"
        problem = make_problem(problem_name)
        rng = np.random.default_rng(20261224)
        theta = problem.sample(16, rng)
        goals = problem.goal(theta, problem.simulate(theta), rng)
        np.save(work / f"{model}.goals.npy", goals)
        designs = work / f"{model}.designs.npy"
        amorsyn("synthesize", problem_name, "--model", model, "--goals", str(work / f"{model}.goals.npy"),
                "--out", str(designs), "--quiet", cwd=work)  # fmt: skip
        out[f"shipped/{model}"] = hashlib.sha256(np.load(designs).tobytes()).hexdigest()
        print(f"shipped {model}: done", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, help="fingerprint JSON to write")
    parser.add_argument("--diff", nargs=2, type=Path, metavar=("BEFORE", "AFTER"), help="compare two fingerprints")
    parser.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "amorsyn-fingerprint",
                        help="directory the runs are made in, emptied first (default: %(default)s)")  # fmt: skip
    parser.add_argument("--only", choices=["quick", "aggregate", "shipped"], action="append")
    args = parser.parse_args(argv)
    if args.diff:
        before, after = (json.loads(p.read_text()) for p in args.diff)
        differ = sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))
        for key in differ:
            print(f"differs: {key}")
        print(f"{len(differ)} of {len(before.keys() | after.keys())} files differ")
        return 1 if differ else 0
    if not args.out:
        parser.error("give --out or --diff")
    os.environ.setdefault("TQDM_DISABLE", "1")
    out: dict[str, str] = {}
    # a fixed place, not a random one: the reports name it in their command line
    work = args.work
    WORK[0] = str(work)
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    for part, run in (("quick", quick_presets), ("aggregate", committed_reports), ("shipped", shipped_models)):
        if not args.only or part in args.only:
            run(work, out)
    shutil.rmtree(work, ignore_errors=True)
    args.out.write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")
    print(f"{len(out)} files fingerprinted into {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
