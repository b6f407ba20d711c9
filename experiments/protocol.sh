#!/usr/bin/env bash
# The published cpu-preset protocol for one run (results/paper/COMMAND.txt): 3000 iterations, then 9000 more
# warm-started from them (train.init_from: fresh AdamW and LR schedule), then the 50-episode evaluation, whose
# row lands in results/<sweep>/runs.csv. Every step is cached under runs/, so rerunning after a kill resumes.
# usage: experiments/protocol.sh SWEEP TASK VARIANT SEED        (PYTHON=... to pick the interpreter)
set -euo pipefail
if [ $# -ne 4 ]; then echo "usage: $0 SWEEP TASK VARIANT SEED" >&2; exit 2; fi
sweep=$1 task=$2 variant=$3 seed=$4
py=${PYTHON:-.venv/bin/python}
first=$($py -m mindmap.train --task "$task" --variant "$variant" --seed "$seed" --preset cpu --cache runs \
        | sed -n 's/^checkpoint: //p' | tail -n 1)
if [ -z "$first" ]; then echo "$0: the first training stage printed no checkpoint" >&2; exit 1; fi
$py -m mindmap.sweep "$sweep" --preset cpu --tasks "$task" --variants "$variant" --seeds "$seed" --cache runs \
    --set train.iterations=9000 --set "train.init_from=$first"
