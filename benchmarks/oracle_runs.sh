#!/usr/bin/env bash
# Oracle-state PPO results (docs/results.md): each task with the paper's budget under the
# benchmark's rules (PixMC v1), one run per seed, evaluated, its record written to docs/runs as
# soon as it ends (run folders do not outlive a machine; records do).
# Usage: SEEDS="0 1" bash benchmarks/oracle_runs.sh OUT_DIR TASK [TASK ...]
set -euo pipefail
out=$1; shift
for task in "$@"; do
  for seed in ${SEEDS:-0}; do
    run="$out/$task-v1-state-s$seed"
    if [ -f "$run/summary.json" ]; then
      echo "$run: finished already"
    elif [ -f "$run/checkpoint.pt" ]; then
      mvp train --resume "$run" --no-progress
    else
      mvp train --task "$task" --obs state --seed "$seed" --run-dir "$run" --no-progress
    fi
    [ -f "$run/eval.json" ] || mvp eval --run "$run" --episodes 200
    mvp report oracle "$out" docs/figures --records docs/runs > /dev/null
  done
done
