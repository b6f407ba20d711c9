"""Replays the successful episodes of an evaluation and prints, at the step success() first held (where the
evaluation stopped), the hands' commanded closedness (right, left), held() and whether any hand touches the object.
A hand still closed there means the episode was counted before the policy let go (held_probe.py: held() misses
the humanoid grasp at times). Replays use mindmap/reproducible.py's numerics; each line says whether the replay
ended as logged.

    .venv/bin/python experiments/studies/success_check/success_hands.py runs/train/<dir> runs/eval/<dir>/episodes.csv
"""
import sys
from pathlib import Path

from mindmap.stages.evaluate import checkpoint_config, make_actor, read_episodes_csv, run_episode

checkpoint, episodes = Path(sys.argv[1]), Path(sys.argv[2])
cfg = checkpoint_config(checkpoint, [])
env, actor = make_actor(cfg, "policy", checkpoint)
obj = env.drill if cfg.task.name == "drill_in_box" else env.stick


class Watch:
    """The policy actor, remembering the state after the last control step."""

    def reset(self, seed):
        actor.reset(seed)
        self.last = None

    def on_step(self, step):
        actor.on_step(step)
        touching = any(env.touching(arm, obj) for arm in ("right", "left"))
        self.last = (step, env.robot_state().closedness.round(2).tolist(), env.held(), touching)

    def choose_next(self):
        return actor.choose_next()


watch = Watch()
print(f"{checkpoint.name}\n\n| seed | replayed as logged | step | closedness (right, left) | held() | touching |\n"
      "|---|---|---|---|---|---|")
for episode in read_episodes_csv(episodes):
    if episode.success:
        result = run_episode(env, watch, episode.seed, cfg)
        step, closedness, held, touching = watch.last
        print(f"| {episode.seed} | {result.success and result.steps == episode.steps} | {step} | {closedness} "
              f"| {held} | {touching} |", flush=True)
env.close()
