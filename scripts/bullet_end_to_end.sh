#!/usr/bin/env bash
# extruder-path end to end on the Bullet engine: data generated through a Dask
# LocalCluster, surrogate and encoder trained on it, designs re-simulated with Bullet.
#
# Usage: scripts/bullet_end_to_end.sh [N_PATHS] [OUT]     (defaults: 40 paths, runs/ext-bullet)
# Needs: pip install "amorsyn[bullet]" (pybullet) and dask[distributed].
# Writes OUT/summary.json: Chamfer on the test paths (laid by Bullet) for the Bullet-trained
# encoder, the shipped leash-trained encoder, nearest-neighbour, and seconds per path.
set -euo pipefail
n=${1:-40}
out=${2:-runs/ext-bullet}
train=$((n * 8 / 10)); val=$((n / 10)); test=$((n - train - val))
split="$train,$val,$test"
mkdir -p "$out"
rm -f "$out/scheduler.txt"

# A 2-process LocalCluster (one thread each) kept alive in the background.
python "$(dirname "$0")/dask_local_cluster.py" "$out/scheduler.txt" --workers 2 &
cluster_pid=$!
trap 'kill $cluster_pid 2>/dev/null || true' EXIT
for _ in $(seq 120); do [ -s "$out/scheduler.txt" ] && break; sleep 0.5; done
scheduler=$(cat "$out/scheduler.txt")
echo "Dask LocalCluster at $scheduler"

common=(extruder-path --simulator bullet)
t0=$(date +%s)
amorsyn generate "${common[@]}" --n "$n" --out "$out/data" --seed 0 --scheduler "$scheduler" --quiet
t1=$(date +%s)
# Tiny data: one path per step, 10 epochs (the paper's schedule), so the nets see enough steps.
amorsyn train "${common[@]}" --method surrogate --data "$out/data" --out "$out/surrogate" --split "$split" \
    --preset paper --quiet
amorsyn train "${common[@]}" --method encoder --data "$out/data" --surrogate "$out/surrogate" \
    --out "$out/encoder" --split "$split" --preset paper --quiet
t2=$(date +%s)
eval_args=(--data "$out/data" --split "$split" --workers 2)
amorsyn evaluate "${common[@]}" --method encoder --model "$out/encoder" "${eval_args[@]}" \
    --out "$out/eval-encoder.json" > /dev/null
shipped=$(python -c "from amorsyn.runs import shipped_model; print(shipped_model('extruder-path-carbon-fiber').parent)")
amorsyn evaluate "${common[@]}" --method encoder --model "$shipped" "${eval_args[@]}" \
    --out "$out/eval-shipped-leash-encoder.json" > /dev/null
amorsyn evaluate "${common[@]}" --method nearest-neighbour "${eval_args[@]}" \
    --out "$out/eval-nearest-neighbour.json" > /dev/null
t3=$(date +%s)

python - "$out" "$n" "$test" "$((t1 - t0))" "$((t2 - t1))" "$((t3 - t2))" <<'PY'
import json, sys
from pathlib import Path
from amorsyn.data import atomic_write_text, failures
out, n, test, gen_s, train_s, eval_s = Path(sys.argv[1]), *map(int, sys.argv[2:])
rows = {name: json.loads((out / f"eval-{name}.json").read_text())
        for name in ("encoder", "shipped-leash-encoder", "nearest-neighbour")}
summary = {
    "simulator": "bullet", "n_paths": n, "n_test_paths": test,
    "generate_seconds": gen_s, "generate_seconds_per_path_per_worker": 2 * gen_s / n,
    "train_seconds": train_s, "evaluate_seconds": eval_s,
    "failed_simulations": len(failures(out / "data")),
    "chamfer": {name: r["metrics"]["chamfer"] for name, r in rows.items()},
}
atomic_write_text(out / "summary.json", json.dumps(summary, indent=2))
print(json.dumps(summary, indent=2))
PY
