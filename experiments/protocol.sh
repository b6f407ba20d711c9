#!/usr/bin/env bash
# One run of the published cpu-preset protocol (results/paper/COMMAND.txt): 3000 iterations, then 9000 more
# warm-started from them (train.init_from: fresh AdamW and LR schedule; cube_stacking then 12000 and 24000 more,
# each from the stage before), then the 50-episode evaluation, whose row lands in results/<sweep>/runs.csv (or
# $OUT/runs.csv). Since 2026-12-14 this is the sweep itself, whose cpu preset trains in those stages
# (variants.warm_start_schedule): the config hashes are those of the earlier two-command script, so its cached
# stages are reused. Every step is cached under runs/, so rerunning after a kill resumes.
# PRESET=cpu_long runs that preset's protocol instead (one 12,000-iteration stage more) into results/<sweep>-cpu_long.
# usage: [PRESET=cpu_long] [OUT=results/DIR] [PYTHON=...] experiments/protocol.sh SWEEP TASK VARIANT SEED [--set ...]
# (the --set overrides apply to both stages; a changed config is a different run in the cache)
set -euo pipefail
if [ $# -lt 4 ]; then echo "usage: $0 SWEEP TASK VARIANT SEED [--set KEY=VALUE ...]" >&2; exit 2; fi
sweep=$1 task=$2 variant=$3 seed=$4
shift 4
preset=${PRESET:-cpu}
published=results/$sweep$([ "$preset" = cpu ] || echo "-$preset")  # where the sweep names a preset's table
out=(--out "${OUT:-$published}")  # the published table unless OUT names another
exec "${PYTHON:-.venv/bin/python}" -m mindmap.sweep "$sweep" --preset "$preset" --tasks "$task" --variants "$variant" \
    --seeds "$seed" --cache runs "${out[@]}" "$@"
