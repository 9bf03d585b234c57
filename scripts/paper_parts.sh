#!/bin/sh
# Run a `paper` preset one (seed, weight) part after another, then nothing else: rerun the same
# command to resume (finished parts are skipped, a model in training resumes from its last epoch).
# Run one such loop per core with different seeds; assemble with `--aggregate-only` at the end.
# Not for presets with `ensembles` (the soft robot's `paper`): one part at a time would train
# one-member ensembles; run the whole preset once instead (`--workers 2`), it resumes the same way.
#
#   scripts/paper_parts.sh PROBLEM OUT "SEEDS" "WEIGHTS"
#   scripts/paper_parts.sh extruder-path runs/ep-paper "0" "0.1 0.3 0.6 1 1.5"
set -eu
if [ $# -ne 4 ]; then
    echo "usage: $0 PROBLEM OUT \"SEEDS\" \"WEIGHTS\"" >&2
    exit 2
fi
problem=$1 out=$2 seeds=$3 weights=$4
amorsyn=${AMORSYN:-amorsyn}
for seed in $seeds; do
    for weight in $weights; do
        echo "$(date -u +%H:%M:%S) $problem paper part: seed $seed, weight $weight"
        "$amorsyn" reproduce "$problem" --preset paper --out "$out" --seeds "$seed" --reg-weights "$weight" \
            --no-aggregate --quiet
    done
done
