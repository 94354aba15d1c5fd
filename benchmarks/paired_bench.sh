#!/usr/bin/env bash
# Paired `ucgr bench` of two trees, alternating (A B A B), so that a machine's drifting speed falls on
# both alike: usage  benchmarks/paired_bench.sh BASE_TREE NEW_TREE TASK OUT_DIR [PAIRS]
# (a tree: a checkout of the repository, e.g. `git worktree add --detach ../base <commit>`). Each run
# imports its own tree's src/; compare with: python benchmarks/compare_bench.py OUT_DIR
set -euo pipefail
base=$(cd "$1" && pwd); new=$(cd "$2" && pwd); task=$3; out=$4; pairs=${5:-2}
py=${PYTHON:-.venv/bin/python}
mkdir -p "$out"
for i in $(seq 1 "$pairs"); do
  for side in base new; do
    tree=$base; [ "$side" = new ] && tree=$new
    PYTHONPATH="$tree/src" "$py" -m ucgr.cli bench --env "$task" --methods crl,ucgr --rounds 8 --reps 3 \
      --out "$out/$side-$i.json" > "$out/$side-$i.log" 2>&1
  done
done
