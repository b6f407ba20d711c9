"""Summary of releases.py tables: per policy, every release of the cube being stacked (green, then blue) that
was carried away from its spawn place (more than 15 cm), and its horizontal distance (cm) to the cube it belongs
on (red, green); within 2 cm is what _on_top accepts. "at the stack" counts the carried releases whose nearest
place (releases.py's "at") is the stack (red now or at its spawn, or green now for blue), "elsewhere" the rest (at
another cube, now or at its spawn). Also the releases near the cube's own spawn (lost in the pick or the lift).

    python3 experiments/studies/cube_check/release_summary.py results/cube_check/releases-*.md > results/cube_check/releases.md
"""
import re
import statistics
import sys
from collections import defaultdict

COLUMNS = ("red now", "green now", "blue now", "red spawn", "green spawn", "blue spawn")
BELOW = {"green": "red now", "blue": "green now"}
STACK = {"green": ("red now", "red spawn"), "blue": ("green now", "red now", "red spawn")}
rows = defaultdict(lambda: {"files": [], "episodes": 0, "carried": [], "at_stack": 0, "near_spawn": 0})
for path in sys.argv[1:]:
    policy = re.search(r"releases-(.+)-s\d+", path).group(1)
    rows[policy]["files"].append(path.split("/")[-1])
    seeds = set()
    for line in open(path):
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if not cells[0].isdigit():
            continue
        seeds.add(cells[0])
        cube, cm = cells[3], dict(zip(COLUMNS, cells[5:11]))
        if cube not in BELOW:
            continue
        if float(cm[f"{cube} spawn"]) > 15:
            rows[policy]["carried"].append(float(cm[BELOW[cube]]))
            rows[policy]["at_stack"] += cells[4] in STACK[cube]
        else:
            rows[policy]["near_spawn"] += 1
    rows[policy]["episodes"] += len(seeds)
print("| policy | episodes | carried releases | at the stack | elsewhere | within 2 cm of the cube below | median cm "
      "| released near own spawn |\n|---|---|---|---|---|---|---|---|")
for policy, r in rows.items():
    d = r["carried"]
    print(f"| {policy} ({', '.join(r['files'])}) | {r['episodes']} | {len(d)} | {r['at_stack']} | {len(d) - r['at_stack']} "
          f"| {sum(x <= 2 for x in d)} "
          f"| {statistics.median(d):.1f} | {r['near_spawn']} |")
