#!/usr/bin/env bash
# Train the extruder-path encoders that ship in the package (one per material), then copy them in.
# Usage: scripts/train_extruder_models.sh [N_PATHS] [OUT]   (defaults: 2000 paths, runs/extruder-models)
# MATERIALS="kevlar" trains only those materials (default: carbon-fiber kevlar); WORKERS=2 generates
# the data on two processes.
set -euo pipefail
n=${1:-2000}
out=${2:-runs/extruder-models}
train=$((n * 9 / 10)); val=$((n / 20)); test=$((n - train - val))
for material in ${MATERIALS:-carbon-fiber kevlar}; do
  d="$out/$material"
  amorsyn generate extruder-path --option material="$material" --n "$n" --out "$d/data" --seed 0 --workers "${WORKERS:-1}" --quiet
  amorsyn train extruder-path --method surrogate --data "$d/data" --out "$d/surrogate" --preset paper \
    --split "$train,$val,$test" --quiet
  amorsyn train extruder-path --method encoder --data "$d/data" --surrogate "$d/surrogate" --out "$d/encoder" \
    --preset paper --split "$train,$val,$test" --quiet
  amorsyn evaluate extruder-path --method encoder --model "$d/encoder" --data "$d/data" --split "$train,$val,$test" \
    --out "$d/encoder-eval.json"
  python - "$d" "$material" <<'PY'
import json, sys
from pathlib import Path
from amorsyn.data import atomic_write_bytes, atomic_write_text
run, material = Path(sys.argv[1]), sys.argv[2]
target = Path("src/amorsyn/store/shipped") / f"extruder-path-{material}" / "encoder"
for rel in ("model.pt", "surrogate/model.pt"):
    atomic_write_bytes(target / rel, (run / "encoder" / rel).read_bytes())
atomic_write_text(target / "provenance.json", json.dumps({
    "problem": "extruder-path", "material": material, "method": "encoder",
    "produced_by": "scripts/train_extruder_models.sh", "run": str(run),
    "evaluation": json.loads((run / "encoder-eval.json").read_text())}, indent=2))
print("shipped", target)
PY
done
