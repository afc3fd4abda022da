#!/usr/bin/env bash
# Oracle-state PPO results (docs/results.md): each task with the paper's budget, one seed.
# Usage: bash benchmarks/oracle_runs.sh OUT_DIR TASK [TASK ...]
set -euo pipefail
out=$1; shift
for task in "$@"; do
  mvp train --task "$task" --obs state --seed 0 --run-dir "$out/$task-state-s0" --no-progress
  mvp eval --run "$out/$task-state-s0" --episodes 200
done
