#!/usr/bin/env bash
# One run of the published cpu-preset protocol (results/paper/COMMAND.txt): 3000 iterations, then 9000 more
# warm-started from them (train.init_from: fresh AdamW and LR schedule; cube_stacking then 12000 and 24000 more,
# each from the stage before), then the 50-episode evaluation, whose row lands in results/<sweep>/runs.csv (or
# $OUT/runs.csv). Since 2026-12-14 this is the sweep itself, whose cpu preset trains in those stages
# (variants.warm_start_schedule): the config hashes are those of the earlier two-command script, so its cached
# stages are reused. Every step is cached under runs/, so rerunning after a kill resumes.
# usage: [OUT=results/DIR] [PYTHON=...] experiments/protocol.sh SWEEP TASK VARIANT SEED [--set KEY=VALUE ...]
# (the --set overrides apply to both stages; a changed config is a different run in the cache)
set -euo pipefail
if [ $# -lt 4 ]; then echo "usage: $0 SWEEP TASK VARIANT SEED [--set KEY=VALUE ...]" >&2; exit 2; fi
sweep=$1 task=$2 variant=$3 seed=$4
shift 4
out=(--out "${OUT:-results/$sweep}")  # the published table unless OUT names another
exec "${PYTHON:-.venv/bin/python}" -m mindmap.sweep "$sweep" --preset cpu --tasks "$task" --variants "$variant" \
    --seeds "$seed" --cache runs "${out[@]}" "$@"
