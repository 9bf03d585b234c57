"""Do the two fiber simulators, the Bullet chain and the leash, lay the same fibers? For a reproduce report.

Lays the square, star and H shapes and N random printed paths (the problem's own design sampler)
with the Bullet engine and the leash model, and writes DIR/extruder/crosscheck.json: the Chamfer
distance between the two simulators' fibers per case, and the leash parameters that best fit the
Bullet fibers. The next `amorsyn reproduce extruder-path ... --out DIR` (or `--aggregate-only`)
puts it in DIR/results.md.

    python experiments/extruder_crosscheck.py DIR [--paths 50] [--material carbon-fiber]

The comparison and the fit are library code (:mod:`amorsyn.applications.printing.crosscheck`); the
report section of the extruder problem reads the JSON.

Answer (docs/notes/extruder-path.md; ``results/extruder-path-fast --paths 50``, carbon fiber): Chamfer
between the two
fibers against the leash preset (l = 0.15, lambda_b = 0.05) square 0.0044, star 0.0144, H 0.0129,
and 0.0181 on average over 50 random printed paths; 0.0032 / 0.0034 / 0.0042 and 0.0058 against
the leash that best fits Bullet (l = 0.116, lambda_b = 0.015): once fitted the two engines agree
nearly to the metric's floor (the data's own floor is 0.0048). 2 of the 53 Bullet runs failed
(time limit; reported, not dropped).
After the Bullet engine's fix (its oldest link without bed contact), run into a fresh DIR: all 53
lay; 0.0028 / 0.0038 / 0.0033 and 0.0050 against the best-fitting leash (l = 0.118, lambda_b =
0.0142), 0.0172 on average against the preset.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from amorsyn.applications.printing.crosscheck import cross_check, fit_leash_to_bullet, lay_bullet_fibers
from amorsyn.data.files import atomic_write_text
from amorsyn.problems.extruder_path.bullet import bullet_material
from amorsyn.problems.extruder_path.materials import material
from amorsyn.problems.extruder_path.problem import ExtruderPath
from amorsyn.problems.extruder_path.shapes import SHAPES, shape


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", help="reproduce directory")
    parser.add_argument("--paths", type=int, default=50)
    parser.add_argument("--material", default="carbon-fiber")
    parser.add_argument("--seed", type=int, default=12345)
    args = parser.parse_args()
    problem = ExtruderPath(material=args.material)
    bullet, leash = bullet_material(args.material), material(args.material)
    cases = {name: shape(name) for name in SHAPES}
    designs = problem.sample(args.paths, np.random.default_rng(args.seed))
    cases.update({f"random-{i}": d for i, d in enumerate(designs)})
    t0 = time.perf_counter()
    fibers = lay_bullet_fibers(list(cases.values()), bullet, progress=True)
    seconds = (time.perf_counter() - t0) / len(cases)
    report = cross_check(list(cases.values()), bullet, leash, bullet_fibers=fibers)
    best = fit_leash_to_bullet(list(cases.values()), bullet, bullet_fibers=fibers)
    refit = cross_check(list(cases.values()), bullet, best, bullet_fibers=fibers)
    chamfer = np.asarray(report["chamfer"], dtype=float)
    refit_chamfer = np.asarray(refit["chamfer"], dtype=float)
    names = list(cases)
    out = {
        "material": args.material,
        "n_random_paths": args.paths,
        "seconds_per_path_bullet": seconds,
        "leash_preset": {"free_length": leash.free_length, "bending_length": leash.bending_length},
        "best_fit_leash": {"free_length": best.free_length, "bending_length": best.bending_length},
        "chamfer_vs_preset": {n: float(c) for n, c in zip(names, chamfer, strict=True)},
        "chamfer_vs_best_fit": {n: float(c) for n, c in zip(names, refit_chamfer, strict=True)},
        "random_mean_vs_preset": float(np.nanmean(chamfer[len(SHAPES) :])) if args.paths else None,
        "random_mean_vs_best_fit": float(np.nanmean(refit_chamfer[len(SHAPES) :])) if args.paths else None,
        "failed": int(np.isnan(chamfer).sum()),
    }
    path = Path(args.out) / "extruder" / "crosscheck.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(out, indent=2))
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
