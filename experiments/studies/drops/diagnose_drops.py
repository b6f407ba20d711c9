"""Where did the object go? Replays failed mug_in_drawer, stick_in_bin or drill_in_box episodes of an evaluation and
says, for each, how the grasp ended: the failure reason `dropped_object` lumps an object lost while the
gripper stayed closed with one the policy let go of in the wrong place.

    python experiments/studies/drops/diagnose_drops.py --checkpoint runs/train/<dir> --episodes runs/eval/<dir>/episodes.csv \
        --out results/drops/mug_in_drawer-diffuser_actor.md

The replay runs in a fresh process with mindmap/reproducible.py's numerics. It is the logged episode
when that was evaluated the same way; runs evaluated with oneDNN on (before 2026-12-13), or inside the
process that had just trained the policy, can end differently on replay (docs/findings.md), which is
why the table counts by the replayed reason and says how many replays ended as logged.
Labels (`grasp_end`), from the last moment the object stopped being grasped (robosuite's grasp check):
  never_held       the object moved but was never grasped (pushed or knocked)
  held_at_end      still grasped when the episode ended
  slipped          the grasp ended while the commanded gripper was closed (lost in the carry)
  opened_over_target / opened_over_other_bin / opened_elsewhere
                   the policy opened the gripper; where the object was then (x, y inside a bin's
                   footprint grown by `--margin` metres), world frame
`miss_cm` is the horizontal distance from the object to the target bin's centre when the grasp ended; `target_xy` is
that centre (world x, y; on the humanoid tasks the sign of y is the bin's side: + left, - right).
"""
from __future__ import annotations

import argparse
import sys
from collections import Counter
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from mindmap.atomic import atomic_write_text, csv_text
from mindmap.cli import entry_point
from mindmap.config import ConfigError
from mindmap.stages.evaluate import ExpertActor, checkpoint_config, make_actor, read_episodes_csv, run_episode

LABELS = ("never_held", "held_at_end", "slipped", "opened_over_target", "opened_over_other_bin", "opened_elsewhere")


@dataclass(frozen=True)
class TaskProbe:
    """What the tracer reads from a task's env; positions are world metres."""
    held: Callable          # env -> bool: the object is grasped (robosuite's grasp check)
    touching: Callable      # env -> bool: any hand geom touches it (a closed hand can carry without the thumb)
    object_xyz: Callable    # env -> (3,) the object's grasp reference point
    bins: Callable          # env -> [(centre (2,), half extents (2,))] of the bins' inner footprints, x, y
    target: Callable        # env -> index into bins of the right one


def _mug_probe() -> TaskProbe:
    from mindmap.tasks.arm.mug_in_drawer import BIN_INNER
    grasped = lambda env: env.is_grasping(env.mug)  # noqa: E731
    return TaskProbe(grasped, grasped, lambda env: env.mug_axis_pos(),
                     lambda env: [(env.bin_centre(i)[:2], np.asarray(BIN_INNER[:2])) for i in (0, 1)],
                     lambda env: env.target)


def _humanoid_probe(obj: str, bins: Callable, target: Callable) -> TaskProbe:  # GR1: either hand may hold it
    touching = lambda env: any(env.touching(arm, getattr(env, obj)) for arm in ("right", "left"))  # noqa: E731
    return TaskProbe(lambda env: env.held(), touching, lambda env: getattr(env, f"{obj}_pos")(), bins, target)


def _stick_probe() -> TaskProbe:
    from mindmap.tasks.humanoid.stick_in_bin import BIN_INNER
    return _humanoid_probe("stick", lambda env: [(env.bin_centre[:2], np.full(2, BIN_INNER))], lambda env: 0)


def _drill_probe() -> TaskProbe:  # bins: the four boxes, the open one the target (the others have lids)
    from mindmap.tasks.humanoid.drill_in_box import BOX_INNER
    return _humanoid_probe("drill", lambda env: [(c[:2], np.full(2, BOX_INNER)) for c in env.box_centres],
                           lambda env: env.open_index)


PROBES = {"mug_in_drawer": _mug_probe, "stick_in_bin": _stick_probe, "drill_in_box": _drill_probe}


@dataclass
class GraspEnd:
    """How the last grasp of the episode's object ended. Positions are world metres."""
    held: bool                      # the object was grasped at some step
    held_at_end: bool               # ... and still is at the last step
    gripper_closed: bool            # commanded closedness at the step the grasp ended (> 0.5, any hand)
    object_xyz: tuple               # object's reference point when the grasp ended
    bin_index: int | None           # bin whose footprint (grown by the margin) holds object_xyz's x, y
    target: int                     # the episode's target bin
    held_steps: int = 0             # control steps on which the object was grasped, over the whole episode
    miss_cm: float = float("nan")   # horizontal distance of object_xyz from the target bin's centre
    target_xy: tuple = ()           # the target bin's centre, x, y (its side: the sign of y)


def label(end: GraspEnd) -> str:
    if not end.held:
        return "never_held"
    if end.held_at_end:
        return "held_at_end"
    if end.gripper_closed:
        return "slipped"
    if end.bin_index is None:
        return "opened_elsewhere"
    return "opened_over_target" if end.bin_index == end.target else "opened_over_other_bin"


class GraspTracer:
    """Wraps an evaluation actor; after each control step it notes whether the object is grasped, and keeps
    the state at the last step on which a grasp ended."""

    def __init__(self, actor, env, margin: float, probe: TaskProbe):
        self.actor, self.env, self.margin, self.probe = actor, env, margin, probe

    def reset(self, seed):
        self.held = self.was_held = False
        self.held_steps = 0
        self.commanded_closed = False
        self.end: GraspEnd | None = None
        self.actor.reset(seed)

    def choose_next(self):
        keypose = self.actor.choose_next()
        if keypose is not None:
            self.commanded_closed = bool(np.max(keypose.closedness) > 0.5)  # the idle hand stays open
        return keypose

    def on_step(self, step):
        self.actor.on_step(step)
        # a grasp lasts while the hand stays closed on the object, even if the grasp check flickers
        held = self.probe.held(self.env) or (self.held and self.commanded_closed and self.probe.touching(self.env))
        if self.held and not held:
            self.end = self._grasp_end()
        self.held, self.was_held = held, self.was_held or held
        self.held_steps += held

    def _where(self) -> tuple[tuple, int | None, int, float, tuple]:
        xyz, bins, target = self.probe.object_xyz(self.env), self.probe.bins(self.env), self.probe.target(self.env)
        inside = [i for i, (c, half) in enumerate(bins) if np.all(np.abs(xyz[:2] - c) < half + self.margin)]
        miss = float(np.linalg.norm(xyz[:2] - bins[target][0])) * 100
        centre = tuple(np.round(np.asarray(bins[target][0], float), 3))
        return tuple(np.round(xyz, 3)), inside[0] if inside else None, target, round(miss, 1), centre

    def _grasp_end(self) -> GraspEnd:
        xyz, inside, target, miss, centre = self._where()
        return GraspEnd(True, False, self.commanded_closed, xyz, inside, target, miss_cm=miss, target_xy=centre)

    def result(self) -> GraspEnd:
        if self.end is not None and not self.held:
            return replace(self.end, held_steps=self.held_steps)
        xyz, _, target, miss, centre = self._where()
        return GraspEnd(self.was_held, self.held, self.commanded_closed, xyz, None, target, self.held_steps, miss,
                        centre)


def diagnose(checkpoint: Path, episodes_csv: Path, reasons: set[str], margin: float,
             limit: int | None = None) -> list[dict]:
    """One row per replayed episode: seed, the CSV's and the replay's failure reason, the grasp_end label,
    and for comparison the steps the scripted expert holds the object on the same seed."""
    cfg = checkpoint_config(checkpoint, [])
    if cfg.task.name not in PROBES:
        raise ConfigError(f"task {cfg.task.name!r}: diagnose_drops knows {', '.join(PROBES)}")
    probe = PROBES[cfg.task.name]()
    picked = [r for r in read_episodes_csv(episodes_csv) if not r.success and r.failure_reason in reasons]
    env, actor = make_actor(cfg, "policy", checkpoint)
    tracer, expert = GraspTracer(actor, env, margin, probe), GraspTracer(ExpertActor(env), env, margin, probe)
    rows = []
    try:
        for logged in picked[:limit]:
            replay = run_episode(env, tracer, logged.seed, cfg)
            end = tracer.result()
            run_episode(env, expert, logged.seed, replace(cfg, eval=replace(cfg.eval, max_steps=700)))
            rows.append({"seed": logged.seed, "logged_reason": logged.failure_reason,
                         "replayed_reason": replay.failure_reason or "success", "grasp_end": label(end),
                         **{k: v for k, v in asdict(end).items()
                            if k in ("object_xyz", "bin_index", "target", "target_xy", "held_steps", "miss_cm")},
                         "expert_held_steps": expert.result().held_steps})
            print(f"seed {logged.seed}: {logged.failure_reason} -> {rows[-1]['grasp_end']}", flush=True)
    finally:
        env.close()
    return rows


def markdown(rows: list[dict], title: str) -> str:
    """Counts of grasp_end per replayed failure reason (a replay may end differently from the logged
    episode when the run was evaluated by other code: see the docstring), then every row."""
    reasons = sorted({r["replayed_reason"] for r in rows})
    same = sum(r["logged_reason"] == r["replayed_reason"] for r in rows)
    lines = [f"# {title}", "", f"{len(rows)} episodes replayed; {same} ended with the logged failure reason.", "",
             "| replayed reason | " + " | ".join(LABELS) + " |", "|---" * (len(LABELS) + 1) + "|"]
    for reason in reasons:
        counts = Counter(r["grasp_end"] for r in rows if r["replayed_reason"] == reason)
        lines.append(f"| {reason} | " + " | ".join(str(counts.get(k, 0)) for k in LABELS) + " |")
    for who, key in (("policy", "held_steps"), ("expert, same seeds", "expert_held_steps")):
        held = sorted(r[key] for r in rows if r["grasp_end"] != "never_held")
        if held:
            lines += ["", f"control steps with the object grasped, {who} (episodes the policy held it): "
                          f"median {held[len(held) // 2]}, min {held[0]}, max {held[-1]}"]
    table = csv_text(list(rows[0]) if rows else ["seed"], rows)
    return "\n".join(lines + ["", "```csv", table.rstrip(), "```", ""])


@entry_point
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, required=True, help="the evaluated training run directory")
    parser.add_argument("--episodes", type=Path, required=True, help="that evaluation's episodes.csv")
    parser.add_argument("--reasons", default="dropped_object", help="comma-separated failure reasons to replay")
    parser.add_argument("--margin", type=float, default=0.03, help="metres added to each bin's half extents")
    parser.add_argument("--limit", type=int, help="replay at most this many episodes")
    parser.add_argument("--out", type=Path, required=True, help="markdown file to write")
    args = parser.parse_args(argv)
    if not args.episodes.is_file():
        raise ConfigError(f"--episodes {args.episodes}: no such file")
    rows = diagnose(args.checkpoint, args.episodes, set(args.reasons.split(",")), args.margin, limit=args.limit)
    atomic_write_text(args.out, markdown(rows, f"How the grasp ended: {args.checkpoint.name}"))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
