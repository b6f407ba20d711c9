"""Per-decision trace of one humanoid evaluation episode: the expert's grasping hand's keypose and position
against the grasp the scripted expert commands in that scene (grasp_check.expert_grasp, taken at the
reset), in cm along that hand's palm normal (negative: short of the grasp) and across it, with the predicted
closedness of both hands and the head yaw (radians). The replay is the logged episode (mindmap/reproducible.py).

    .venv/bin/python experiments/studies/grasp_check/decision_trace.py runs/train/<dir> EPISODE_SEED DECISIONS > trace.txt
"""
import sys
from pathlib import Path

from grasp_check import expert_grasp  # this directory is on the path when run as a script
from palm_summary import palm_components

from mindmap.stages.evaluate import checkpoint_config, make_actor, run_episode

ckpt, seed, n = Path(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
cfg = checkpoint_config(ckpt, [])
env, actor = make_actor(cfg, "policy", ckpt)


class Trace:
    """An actor wrapper that prints each decision and stops after n."""

    def reset(self, episode_seed):
        actor.reset(episode_seed)
        self.k = 0
        self.e, self.ref = expert_grasp(env)

    def on_step(self, step):
        actor.on_step(step)

    def choose_next(self):
        if self.k >= n:
            return None
        kp = actor.choose_next()
        self.k += 1
        line = f"{self.k:3d} closed={kp.closedness.round(0)}"
        for name, pos in (("kp", kp.pos[self.e]), ("hand", env.robot_state().pos[self.e])):
            along, across = palm_components(self.e, (pos - self.ref.pos[self.e]) * 100)
            line += f" | {name}: along {along:+6.1f} across {across:5.1f}"
        print(f"{line} | head yaw {kp.head_yaw:+.2f}", flush=True)
        return kp


run_episode(env, Trace(), seed, cfg)
env.close()
