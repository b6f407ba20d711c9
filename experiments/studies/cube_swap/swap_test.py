"""Does the policy's first grasp follow the cube's colour or its place? Each evaluation seed is replayed up to the
first closing keypose twice: as evaluated, and with the red and green cubes exchanged in the same scene
(CubeStackingEnv.spawn_order: each takes the other's pose; blue and everything else unchanged). The grasp is classed by the spawn point
(world xy, metres) nearest the closing keypose in each scene, when both grasps close within NEAR_CM of their cube:
  colour  the same colour both times (it went to the other place when the cubes were exchanged)
  place   the same spawn point both times, so a different colour (red <-> green)
  blue    the blue cube both times (it did not move: neither reading)
  other   a different cube and colour (e.g. green, then blue)
  far     either grasp closes farther than NEAR_CM from every cube, or no grasp within 25 decisions

    .venv/bin/python experiments/studies/cube_swap/swap_test.py runs/train/<dir> N 2>/dev/null | grep -v gym > report.md

A policy that reads colour grasps green in both scenes ("colour", green); one that goes to the stack as if carrying
grasps red in both ("colour", red); one blind to colour repeats its place ("place"). The replays use
mindmap/reproducible.py's numerics, and the seed fixes the sampling noise, so the two runs of a seed differ only by
the exchange.
"""
import importlib.util
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from mindmap.stages.evaluate import checkpoint_config, make_actor, run_episode
from mindmap.tasks.arm.cube_stacking import ORDER


def load_script(path: Path):
    """The script at `path` as a module (the tools and studies are scripts, not a package)."""
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = module
    spec.loader.exec_module(module)
    return module


GraspRecorder = load_script(Path(__file__).resolve().parents[1] / "grasp_check" / "grasp_check.py").GraspRecorder

SWAPPED = ("green", "red", "blue")
NEAR_CM = 5.0  # a cube's width: a hand closing farther from its centre holds nothing


class FirstGrasp(GraspRecorder):
    """GraspRecorder that also keeps the closing keypose's world position of the closed hand."""

    def reset(self, seed):
        super().reset(seed)
        self.pos = None

    def choose_next(self):
        keypose = super().choose_next()
        if keypose is not None and self.reference is not None and self.pos is None:
            self.pos = keypose.pos[self.reference[0]]
        return keypose


def first_grasp(env, recorder, seed, cfg, order):
    """(nearest spawn point's index in sampling order, its colour, distance cm, decision, xy) or None."""
    env.spawn_order = order
    run_episode(env, recorder, seed, cfg)
    if recorder.pos is None:
        return None
    xy = recorder.pos[:2]
    points = [env.spawn_xy[c] for c in order]
    k = int(np.argmin([np.linalg.norm(xy - p) for p in points]))
    return k, order[k], round(100 * float(np.linalg.norm(xy - points[k])), 1), recorder.record.decision, xy


def classify(normal, swapped) -> str:
    if normal is None or swapped is None or max(normal[2], swapped[2]) > NEAR_CM:
        return "far"
    if normal[0] == swapped[0]:
        return "blue" if normal[1] == "blue" else "place"
    return "colour" if normal[1] == swapped[1] else "other"


def swap_test(checkpoint: Path, episodes: int) -> list[tuple]:
    """Per seed: (seed, first grasp as evaluated, first grasp exchanged, cm between the two, class)."""
    cfg = checkpoint_config(checkpoint, [])
    env, actor = make_actor(cfg, "policy", checkpoint)
    recorder, rows = FirstGrasp(actor, env, 25), []
    try:
        for seed in range(cfg.eval.seed_offset, cfg.eval.seed_offset + episodes):
            normal, swapped = (first_grasp(env, recorder, seed, cfg, order) for order in (ORDER, SWAPPED))
            moved = "-" if normal is None or swapped is None else round(
                100 * float(np.linalg.norm(normal[4] - swapped[4])), 1)
            rows.append((seed, normal, swapped, moved, classify(normal, swapped)))
            print(rows[-1], file=sys.stderr, flush=True)
    finally:
        env.close()
    return rows


def cell(g) -> str:
    return "never closed" if g is None else f"{g[1]} {g[2]} cm (decision {g[3]})"


def report(checkpoint: Path, rows: list[tuple]) -> str:
    kinds = Counter(r[4] for r in rows)
    colours = Counter(r[1][1] for r in rows if r[4] == "colour")
    lines = [f"# Swap test: {checkpoint.name}", "", f"{len(rows)} evaluation seeds from {rows[0][0]}, each replayed to "
             "its first grasp as evaluated and with red and green exchanged (experiments/studies/cube_swap/swap_test.py).", "",
             "| follows | seeds |", "|---|---|"]
    for kind in ("colour", "place", "blue", "other", "far"):
        extra = f" ({', '.join(f'{c} {n}' for c, n in sorted(colours.items()))})" if kind == "colour" and colours else ""
        lines.append(f"| {kind} | {kinds[kind]}{extra} |")
    lines += ["", "| seed | as evaluated: nearest cube | exchanged: nearest cube | grasp moved cm | follows |",
              "|---|---|---|---|---|"]
    lines += [f"| {seed} | {cell(n)} | {cell(s)} | {moved} | {kind} |" for seed, n, s, moved, kind in rows]
    return "\n".join(lines)


if __name__ == "__main__":
    checkpoint = Path(sys.argv[1])
    print(report(checkpoint, swap_test(checkpoint, int(sys.argv[2]))))
