"""Copy a trained encoder (and the surrogate stored beside it) from a reproduce run into the package.

    python scripts/ship_models.py --run runs/sr-fast --problem soft-robot --method encoder-refined \
        --seed 0 --reg-weight 0.05 [--name soft-robot]

Writes src/amorsyn/store/shipped/NAME/encoder/model.pt, .../encoder/surrogate/model.pt and
.../encoder/provenance.json (the run, the preset, the method and its true-simulator metrics, the
environment it was trained in and the source commit it was shipped from), so that
`amorsyn synthesize PROBLEM --goals G.npy --out T.npy` works without training.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from amorsyn.data.files import atomic_write_bytes, atomic_write_text
from amorsyn.store.checkpoints import MODEL_FILE, read_checkpoint
from amorsyn.store.environment import source_revision

PACKAGE_MODELS = Path(__file__).resolve().parents[1] / "src" / "amorsyn" / "store" / "shipped"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", required=True, help="reproduce output directory")
    parser.add_argument("--problem", required=True)
    parser.add_argument("--method", default="encoder")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--reg-weight", required=True)
    parser.add_argument("--name", help="package model name (default: the problem name)")
    args = parser.parse_args()
    run = Path(args.run)
    source = run / "runs" / f"seed-{args.seed}" / f"reg-{args.reg_weight}" / args.method
    meta, _ = read_checkpoint(source)  # verifies the checksum
    if meta["problem"] != args.problem:
        raise SystemExit(f"{source} belongs to {meta['problem']!r}, not {args.problem!r}")
    target = PACKAGE_MODELS / (args.name or args.problem) / "encoder"
    atomic_write_bytes(target / MODEL_FILE, (source / MODEL_FILE).read_bytes())
    if (source / "surrogate" / MODEL_FILE).exists():
        read_checkpoint(source / "surrogate")
        atomic_write_bytes(target / "surrogate" / MODEL_FILE, (source / "surrogate" / MODEL_FILE).read_bytes())
    part = run / "parts" / f"seed-{args.seed}" / f"reg-{args.reg_weight}" / f"{args.method}.json"
    provenance = {
        "problem": args.problem,
        "method": args.method,
        "seed": args.seed,
        "reg_weight": float(args.reg_weight),
        "run": str(run),
        "preset": json.loads((run / "preset.json").read_text()) if (run / "preset.json").exists() else None,
        "evaluation": json.loads(part.read_text()) if part.exists() else None,
        "amorsyn_version": meta["amorsyn_version"],
        # where it was trained (run.json of a reproduce run records it) and the command that shipped it
        "made_in": {
            "environment": json.loads((source / "run.json").read_text()).get("history", {}).get("environment")
            if (source / "run.json").exists()
            else None,
            "shipped_from": source_revision(),
            "command": " ".join(["python scripts/ship_models.py", *sys.argv[1:]]),
        },
    }
    atomic_write_text(target / "provenance.json", json.dumps(provenance, indent=2))
    print(f"shipped {source} -> {target}")


if __name__ == "__main__":
    main()
