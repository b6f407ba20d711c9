"""Per-decision trace of one closed-loop stick_in_bin episode: the keypose chosen (both hands, world
metres, closedness, head yaw in degrees) and where the stick and bin are, to see how the policy fails.

    .venv/bin/python experiments/studies/stick_trace/trace.py CHECKPOINT SEED [CLIP_DEG] > results/stick_trace/<name>.txt

CLIP_DEG: clip the chosen head yaw to +-CLIP_DEG degrees (the demos' range is +-80) before executing it.
"""
import sys
from pathlib import Path

import numpy as np

from mindmap.report.decisions import load_actor
from mindmap.stages.evaluate import run_episode

checkpoint, seed = Path(sys.argv[1]), int(sys.argv[2])
clip = np.radians(float(sys.argv[3])) if len(sys.argv) > 3 else None
cfg, env, actor = load_actor(checkpoint, probe=False)
sticks, choose = [], actor.choose_next


def choose_and_note():
    sticks.append(env.stick_pos().copy())  # before the decision, as the recorder's state
    keypose = choose()
    if keypose is not None and clip is not None:
        keypose.head_yaw = float(np.clip(keypose.head_yaw, -clip, clip))  # the same object the history holds
    return keypose


actor.choose_next = choose_and_note
result = run_episode(env, actor, seed, cfg)
print(f"seed {seed}: success={result.success} steps={result.steps} reason={result.failure_reason}")
print(f"bin centre {np.round(env.bin_centre, 3)} side {env.side}")
print("dec step | right xyz, closed | left xyz, closed | head yaw deg | stick xyz | held")
for i, d in enumerate(actor.decisions):
    k = d["keypose"]
    if k is None:
        continue
    print(f"{i:3d} {d['step']:4d} | {np.round(k.pos[0], 3)} {k.closedness[0]:.0f} | {np.round(k.pos[1], 3)} "
          f"{k.closedness[1]:.0f} | {np.degrees(k.head_yaw):6.1f} | {np.round(sticks[i], 3)} | {d['held']}")
env.close()
