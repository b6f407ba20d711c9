"""How far from the expert's grasp does a policy close its hand? Replays the first episodes of an evaluation
up to the first grasp and, at the decision that first closes a hand, compares the keypose with the one the
scripted expert would command there.

    python experiments/studies/grasp_check/grasp_check.py --checkpoint runs/train/<dir> --episodes runs/eval/<dir>/episodes.csv \
        --limit 30 --out results/grasp_check/drill_in_box-mindmap-s2.md

The reference is the first closing "grasp" keypose of a fresh expert's plan, computed from the scene as it is
at that decision (the object may have been pushed since the reset), so the error is the policy's, not the
object's drift. Positions are world metres (reported in cm), per end effector; orientation error is the
rotation angle between the two w-x-y-z quaternions, in degrees. Per episode:
  arm            the end effector the policy closed (its index in the keypose), and whether it is the expert's
  target_cm      |policy keypose - expert keypose| of that end effector, and its x, y, z components (world)
  reached_cm     |hand after executing that keypose - expert keypose|: what the hand actually closed at
  moved_cm       how far the expert's grasp point moved between the reset and that decision (a push)
  hand_cm        |hand when the policy decided to close - expert keypose|: how far off the hand already was
  step_cm        |policy keypose - that hand position|: how far the closing keypose moves the hand (near 0 while
                 hand_cm is not: the policy closes where the hand stands instead of going to the object)
A policy that closes no hand within --max-decisions is listed as never closing. Each row is joined with the
logged episode's failure reason: the replay uses mindmap/reproducible.py's numerics, so up to the grasp it is
the logged episode for any run evaluated that way (experiments/studies/drops/diagnose_drops.py checks whole replays).
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mindmap.atomic import atomic_write_text, csv_text
from mindmap.cli import entry_point
from mindmap.config import ConfigError
from mindmap.stages.evaluate import checkpoint_config, make_actor, read_episodes_csv, run_episode
from mindmap.tasks import get_task


def closing(keypose, closed: np.ndarray) -> np.ndarray:
    """Indices of the end effectors that `keypose` closes, given which are closed now (bool per effector)."""
    return np.flatnonzero((keypose.closedness > 0.5) & ~closed)


def expert_grasp(env):
    """(end-effector index, Keypose): the first keypose of the expert's plan that closes a hand on the object,
    planned from the current scene without executing anything."""
    closed = env.robot_state().closedness > 0.5
    for phase, keypose in get_task(env.spec.name).make_expert(env).plan():
        closes = closing(keypose, closed)
        if phase == "grasp" and closes.size:
            return int(closes[0]), keypose
    raise ValueError(f"{env.spec.name}: the expert's plan has no closing grasp keypose")


def rotation_deg(q1, q2) -> float:
    """Angle of the rotation between two unit quaternions (either order convention, both the same)."""
    return float(np.degrees(2 * np.arccos(np.clip(abs(np.dot(q1, q2)), 0.0, 1.0))))


@dataclass
class GraspRecord:
    decision: int = 0                  # 1-based decision that closed a hand; 0: none within the limit
    arm: int = -1                      # end effector closed
    expert_arm: int = -1               # the one the expert closes
    target_cm: float = float("nan")
    dx_cm: float = float("nan")
    dy_cm: float = float("nan")
    dz_cm: float = float("nan")
    rot_deg: float = float("nan")
    reached_cm: float = float("nan")
    moved_cm: float = float("nan")
    hand_cm: float = float("nan")
    step_cm: float = float("nan")


class GraspRecorder:
    """Wraps an evaluation actor; ends the episode once the first closing keypose has been executed (or after
    max_decisions), so a replay costs only the decisions up to the grasp."""

    def __init__(self, actor, env, max_decisions: int):
        self.actor, self.env, self.max_decisions = actor, env, max_decisions

    def reset(self, seed):
        self.actor.reset(seed)
        self.record, self.decisions, self.reference = GraspRecord(), 0, None
        self.closed = self.env.robot_state().closedness > 0.5
        self.start_grasp = expert_grasp(self.env)[1]

    def on_step(self, step):
        self.actor.on_step(step)

    def choose_next(self):
        if self.reference is not None:  # the closing keypose has run: where did the hand close?
            e, ref = self.reference
            self.record.reached_cm = _cm(self.env.robot_state().pos[e] - ref.pos[e])
            return None
        if self.decisions >= self.max_decisions:
            return None
        keypose = self.actor.choose_next()
        if keypose is None:
            return None
        self.decisions += 1
        closes = closing(keypose, self.closed)
        self.closed = keypose.closedness > 0.5
        if closes.size:
            e = int(closes[0])
            expert_e, ref = expert_grasp(self.env)
            d = keypose.pos[e] - ref.pos[e]
            hand = self.env.robot_state().pos[e]
            self.record = GraspRecord(self.decisions, e, expert_e, _cm(d), *np.round(d * 100, 1),
                                      round(rotation_deg(keypose.quat[e], ref.quat[e]), 1),
                                      moved_cm=_cm(ref.pos[expert_e] - self.start_grasp.pos[expert_e]),
                                      hand_cm=_cm(hand - ref.pos[e]), step_cm=_cm(keypose.pos[e] - hand))
            self.reference = (e, ref)
        return keypose


def _cm(v) -> float:
    return round(float(np.linalg.norm(v)) * 100, 1)


def check(checkpoint: Path, episodes_csv: Path, limit: int, max_decisions: int) -> list[dict]:
    cfg = checkpoint_config(checkpoint, [])
    logged = read_episodes_csv(episodes_csv)[:limit]
    env, actor = make_actor(cfg, "policy", checkpoint)
    recorder, rows = GraspRecorder(actor, env, max_decisions), []
    try:
        for episode in logged:
            run_episode(env, recorder, episode.seed, cfg)
            rows.append({"seed": episode.seed, "logged": "success" if episode.success else episode.failure_reason,
                         **vars(recorder.record)})
            print(f"seed {episode.seed}: {rows[-1]}", flush=True)
    finally:
        env.close()
    return rows


def summary(rows: list[dict]) -> list[str]:
    """A line per logged outcome: episodes, how many closed the expert's hand, median / p90 of target_cm,
    reached_cm, hand_cm and step_cm over those, and how many were pushed more than 1 cm first."""
    lines = ["| logged outcome | episodes | never closed | other hand | target cm median / p90 | "
             "reached cm median / p90 | hand before cm median / p90 | closing step cm median / p90 | "
             "pushed > 1 cm |", "|---|---|---|---|---|---|---|---|---|"]
    for outcome in sorted({r["logged"] for r in rows}):
        group = [r for r in rows if r["logged"] == outcome]
        closed = [r for r in group if r["decision"] > 0]
        right = [r for r in closed if r["arm"] == r["expert_arm"]]

        def stat(key):
            return " / ".join(f"{q:.1f}" for q in np.percentile([r[key] for r in right], [50, 90])) if right else "-"
        lines.append(f"| {outcome} | {len(group)} | {len(group) - len(closed)} | {len(closed) - len(right)} | "
                     f"{stat('target_cm')} | {stat('reached_cm')} | {stat('hand_cm')} | {stat('step_cm')} | "
                     f"{sum(r['moved_cm'] > 1 for r in closed)} |")
    return lines


def markdown(rows: list[dict], title: str) -> str:
    table = csv_text(list(rows[0]) if rows else ["seed"], rows)
    return "\n".join([f"# {title}", "", f"{len(rows)} episodes replayed up to the first grasp.", "", *summary(rows),
                      "", "```csv", table.rstrip(), "```", ""])


@entry_point
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, required=True, help="the evaluated training run directory")
    parser.add_argument("--episodes", type=Path, required=True, help="that evaluation's episodes.csv")
    parser.add_argument("--limit", type=int, default=30, help="replay the first LIMIT episodes")
    parser.add_argument("--max-decisions", type=int, default=25, help="give up on a grasp after this many")
    parser.add_argument("--out", type=Path, required=True, help="markdown report")
    args = parser.parse_args(argv)
    if not args.episodes.is_file():
        raise ConfigError(f"--episodes {args.episodes}: no such file (an evaluation's episodes.csv)")
    rows = check(args.checkpoint, args.episodes, args.limit, args.max_decisions)
    atomic_write_text(args.out, markdown(rows, f"Where the hand closed: {args.checkpoint.name}"))
    print("\n".join(summary(rows)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
