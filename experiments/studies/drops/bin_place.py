"""stick_in_bin: success against where the episode's bin stood, per evaluation run.

A policy that knows the bin's side (the hand it picks with carries it, results/phase_check/stick_in_bin-hand_choice.md)
but not the bin's place drops the stick at the place it saw most often; it succeeds only where the bin happens to
stand near it. The bin centre is at |azimuth| 60-100 deg, radius 0.52-0.58 m (mindmap/tasks/humanoid/stick_in_bin.py),
so bins on one side span ~38 cm of arc, against an inner half width of 14 cm.

    .venv/bin/python experiments/studies/drops/bin_place.py results/paper/episodes/stick_in_bin-*/episodes.csv
"""
import sys
from pathlib import Path

import numpy as np

from mindmap.stages.evaluate import read_episodes_csv
from mindmap.tasks.humanoid.stick_in_bin import sample_bin_place

BUCKETS = ((60, 70), (70, 80), (80, 90), (90, 100))  # |azimuth| of the bin centre, degrees


def main(paths: list[str]) -> int:
    print("| run | " + " | ".join(f"bin at {a}-{b} deg" for a, b in BUCKETS) + " | all |")
    print("|---" * (len(BUCKETS) + 2) + "|")
    for path in paths:
        hits, counts = np.zeros(len(BUCKETS), int), np.zeros(len(BUCKETS), int)
        for episode in read_episodes_csv(Path(path)):
            centre, _ = sample_bin_place(np.random.default_rng(episode.seed))
            azimuth = abs(np.degrees(np.arctan2(centre[1], centre[0])))
            k = min(int((azimuth - BUCKETS[0][0]) // 10), len(BUCKETS) - 1)
            counts[k] += 1
            hits[k] += episode.success
        cells = [f"{h}/{c}" for h, c in zip(hits, counts)]
        print(f"| `{Path(path).parent.name}` | " + " | ".join(cells) + f" | {hits.sum()}/{counts.sum()} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
