"""Summary of grasp_error.py tables: per policy, the grasp decisions made at a cube (keypose within 2 cm of its
centre's height and 3 cm of it along each face), by the yaw error's size, and how many of them carried the cube
rather than lost it or never held it (a grasp still held near its place when the episode ended is left out).

    python3 experiments/studies/cube_check/grasp_summary.py results/cube_check/grasp_error-*.md > results/cube_check/grasps.md
"""
import re
import sys
from collections import defaultdict

BINS = ((0, 15), (15, 30), (30, 46))  # |yaw error| deg, folded into [0, 45]
counts = defaultdict(lambda: defaultdict(lambda: [0, 0]))  # policy -> bin -> [carried, grasps]
misplaced = defaultdict(int)
for path in sys.argv[1:]:
    policy = re.search(r"grasp_error-(.+)-s\d+", path).group(1)
    for line in open(path):
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if not cells[0].isdigit():
            continue
        outcome, (a, b, dz, yaw) = cells[3], map(float, cells[5:9])  # a later column: the turn
        if outcome == "still held":
            continue
        if abs(dz) > 2 or abs(a) > 3 or abs(b) > 3:
            misplaced[policy] += 1
            continue
        low = next(lo for lo, hi in BINS if abs(yaw) < hi)
        counts[policy][low][0] += outcome == "carried"
        counts[policy][low][1] += 1
print("| policy | " + " | ".join(f"yaw error {lo}-{min(hi, 45)} deg: carried / grasps" for lo, hi in BINS)
      + " | grasp decisions away from any cube |\n|---|" + "---|" * (len(BINS) + 1))
for policy, bins in counts.items():
    cells = [f"{bins[lo][0]} / {bins[lo][1]}" for lo, _ in BINS]
    print(f"| {policy} | " + " | ".join(cells) + f" | {misplaced[policy]} |")
