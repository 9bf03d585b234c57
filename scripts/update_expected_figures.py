"""Rewrite the expected figures the quick-preset guard compares with (tests/expected/).

Runs each guarded preset (tests/pipeline/test_quick_guard.py: GUARDS) in a temporary directory and
keeps its results.json as tests/expected/PROBLEM-PRESET/results.json. Run it in the commit whose
change moves a figure, and say in that commit's message why the figures moved:

    python scripts/update_expected_figures.py            # every guarded preset
    python scripts/update_expected_figures.py soft-robot  # one problem's
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "pipeline"))

from test_quick_guard import EXPECTED, GUARDS  # noqa: E402


def main(argv: list[str]) -> int:
    import torch

    from amorsyn.pipeline import Reproduction

    torch.set_num_threads(1)
    chosen = [(p, s) for p, s in GUARDS if not argv or p in argv]
    if not chosen:
        print(f"update_expected_figures: error: no guarded preset of {', '.join(argv)}", file=sys.stderr)
        return 2
    for problem, preset in chosen:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            Reproduction(problem, preset, Path(tmp) / "run", progress=False, log=lambda m: None).run()
            target = EXPECTED / f"{problem}-{preset}"
            target.mkdir(parents=True, exist_ok=True)
            shutil.copy(Path(tmp) / "run" / "results.json", target / "results.json")
            print(f"{target.relative_to(ROOT)}/results.json ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
