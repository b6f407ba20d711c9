#!/usr/bin/env bash
# The published cpu-preset protocol for one run (results/paper/COMMAND.txt): 3000 iterations, then 9000 more
# warm-started from them (train.init_from: fresh AdamW and LR schedule), then the 50-episode evaluation, whose
# row lands in results/<sweep>/runs.csv (or $OUT/runs.csv). Every step is cached under runs/, so rerunning after
# a kill resumes.
# usage: [OUT=results/DIR] [PYTHON=...] experiments/protocol.sh SWEEP TASK VARIANT SEED [--set KEY=VALUE ...]
# (the --set overrides apply to both steps; a changed config is a different run in the cache)
set -euo pipefail
if [ $# -lt 4 ]; then echo "usage: $0 SWEEP TASK VARIANT SEED [--set KEY=VALUE ...]" >&2; exit 2; fi
sweep=$1 task=$2 variant=$3 seed=$4
shift 4
py=${PYTHON:-.venv/bin/python}
out=()
if [ -n "${OUT:-}" ]; then out=(--out "$OUT"); fi
first=$($py -m mindmap.train --task "$task" --variant "$variant" --seed "$seed" --preset cpu --cache runs "$@" \
        | sed -n 's/^checkpoint: //p' | tail -n 1)
if [ -z "$first" ]; then echo "$0: the first training stage printed no checkpoint" >&2; exit 1; fi
$py -m mindmap.sweep "$sweep" --preset cpu --tasks "$task" --variants "$variant" --seeds "$seed" --cache runs \
    "${out[@]}" "$@" --set train.iterations=9000 --set "train.init_from=$first"
