#!/usr/bin/env bash
# The scripted solvers' table of docs/tasks.md: 100 episodes per task (seed 0) under the
# benchmark's rules (PixMC v1; TASK_VERSION=0 for the first draft's), 8 envs for the Franka tasks
# and 50 for the Kuka tasks, as the table was first measured.
# Usage: bash benchmarks/solve_table.sh [TASK ...]
set -euo pipefail
tasks=("$@")
[ ${#tasks[@]} -gt 0 ] || tasks=(FrankaReach KukaReach FrankaCabinet KukaCabinet FrankaPick KukaPick FrankaMove KukaMove)
for task in "${tasks[@]}"; do
  envs=8
  [[ $task == Kuka* ]] && envs=50
  mvp solve --task "$task" --task-version "${TASK_VERSION:--1}" --episodes 100 --num-envs "$envs" --seed 0
done
