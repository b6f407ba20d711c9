"""drill_in_box: success and wrong boxes against where the episode's open box stood, per evaluation run.

The four boxes stand at azimuth +62 / +100 deg (left front / back) and -62 / -100 deg (right), 0.55 m from the
robot (mindmap/tasks/humanoid/drill_in_box.py). Which of a side's two boxes is open must be remembered; a policy
without memory drops the drill into the place it saw most often, and this table says which place that is. The open box of each episode seed
is read off the task env after its reset, as evaluation draws it.

    .venv/bin/python experiments/studies/drops/box_place.py results/paper/episodes/drill_in_box-*/episodes.csv
"""
import sys
from pathlib import Path

from mindmap.stages.evaluate import read_episodes_csv
from mindmap.tasks import get_task, task_config

PLACES = ("front (62 deg)", "back (100 deg)")  # the open box's place; box indices 0, 2 front and 1, 3 back
BOXES = ("left front", "left back", "right front", "right back")  # env.open_index order; its side picks the hand


def open_box_indices(seeds: set[int]) -> dict[int, int]:
    """Episode seed -> the open box's index (0-3, BOXES' order), as evaluation's reset draws it."""
    env = get_task("drill_in_box").make_env(task_config("drill_in_box"))
    indices = {}
    for seed in sorted(seeds):
        env.reset(seed)
        indices[seed] = env.open_index
    return indices


def main(paths: list[str]) -> int:
    runs = {path: read_episodes_csv(Path(path)) for path in paths}
    boxes = open_box_indices({episode.seed for episodes in runs.values() for episode in episodes})
    print("| run | " + " | ".join(f"open box {p}: success / wrong box / episodes" for p in PLACES) + " | all |")
    print("|---" * (len(PLACES) + 2) + "|")
    for path, episodes in runs.items():
        cells = []
        for place in range(len(PLACES)):
            here = [e for e in episodes if boxes[e.seed] % 2 == place]
            wrong = sum(e.failure_reason == "wrong_target" for e in here)
            cells.append(f"{sum(e.success for e in here)} / {wrong} / {len(here)}")
        total = sum(e.success for e in episodes)
        print(f"| `{Path(path).parent.name}` | " + " | ".join(cells) + f" | {total}/{len(episodes)} |")
    # the open box's side is the hand the expert grasps with: a failed grasp by box says which hand and place
    print("\n| run | " + " | ".join(f"not picked, open box {b}" for b in BOXES) + " |")
    print("|---" * (len(BOXES) + 1) + "|")
    for path, episodes in runs.items():
        cells = []
        for box in range(len(BOXES)):
            here = [e for e in episodes if boxes[e.seed] == box]
            cells.append(f"{sum(e.failure_reason == 'not_picked' for e in here)} / {len(here)}")
        print(f"| `{Path(path).parent.name}` | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
