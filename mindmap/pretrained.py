"""Spatial memory at work in minutes: the shipped mug_in_drawer policies, with and without the map, side by side.

    python -m mindmap.pretrained                  # 10 test episodes each, ~10 min on 2 cores
    python -m mindmap.pretrained --episodes 3 --out runs/pretrained

Both checkpoints in pretrained/ were trained at the cpu preset with the published Table 1 configs (seed 0; how:
pretrained/README.md). Each policy runs the same test episodes (seeds eval.seed_offset + i), in its own process
when --jobs allows. The mug must go into the drawer that already holds mugs; which one it is changes between
episodes and is out of view while the mug is carried, so a policy without memory can only guess.
Writes <out>/<policy>/episodes.csv and <out>/mindmap_rollout.png (the ego view at each decision of one
mindmap episode, a success when there is one).
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from mindmap import console
from mindmap.cli import add_runtime_arguments, add_verbosity_arguments, apply_verbosity, entry_point
from mindmap.errors import ConfigError
from mindmap.report.decisions import DecisionLog
from mindmap.report.rollout_strip import draw
from mindmap.stages.evaluate import checkpoint_config, failure_counts, make_actor, run_episode, write_episodes_csv
from mindmap.sweeps.launchers import LocalLauncher

PRETRAINED_DIR = Path(__file__).resolve().parent.parent / "pretrained"
POLICIES = ("mug_in_drawer-mindmap-s0", "mug_in_drawer-diffuser_actor-s0")  # with the map first
REASONS = {"wrong_target": "the mug went into the other drawer (the one holding no mugs: memory had to rule it out)",
           "dropped_object": "the mug fell from the gripper before it reached a drawer",
           "not_picked": "the mug was never lifted", "still_held": "the episode ended with the mug in the gripper",
           "toppled": "the mug is in the right drawer but lying on its side", "timeout": "the step cap came first"}


def evaluate_pretrained(job: tuple[str, int, str, int, tuple[str, ...]]) -> dict:
    """Launcher job (checkpoint dir, episodes, out dir, max_steps or 0, --device/--precision overrides): its episodes
    and, for a policy with memory, the rollout strip of its first success (or first episode)."""
    checkpoint, episodes, out, max_steps, runtime = job
    overrides = [f"eval.episodes={episodes}", *runtime] + ([f"eval.max_steps={max_steps}"] if max_steps else [])
    cfg = checkpoint_config(Path(checkpoint), overrides)
    out = Path(out) / cfg.variant
    out.mkdir(parents=True, exist_ok=True)
    env, actor = make_actor(cfg, "policy", Path(checkpoint), policy_actor=DecisionLog)
    results, shown, start = [], None, time.perf_counter()
    try:
        for i in range(cfg.eval.episodes):
            result = run_episode(env, actor, cfg.eval.seeds()[i], cfg)
            results.append(result)
            write_episodes_csv(results, out / "episodes.csv")
            if shown is None or (result.success and not shown[0].success):
                shown = (result, list(actor.decisions))
            console.info(f"{cfg.variant} episode {i + 1}/{cfg.eval.episodes} (seed {result.seed}): "
                         f"{'success' if result.success else result.failure_reason}")
    finally:
        env.close()
    strip = None
    if actor.uses_memory:
        result, decisions = shown
        label = f"seed {result.seed}: {'success' if result.success else result.failure_reason}"
        strip = str(draw([(label, decisions)], out.parent / f"{cfg.variant}_rollout.png",
                         f"{cfg.task.name} {cfg.variant}: ego view at each decision, circle = chosen keypose"))
    return dict(variant=cfg.variant, successes=sum(r.success for r in results), episodes=len(results),
                failures=failure_counts(results), wall_s=time.perf_counter() - start, strip=strip,
                seeds=(results[0].seed, results[-1].seed))


def summary(rows: list[dict], wall_s: float, jobs: int) -> str:
    """The side-by-side table printed at the end."""
    first, last = rows[0]["seeds"]
    lines = [f"mug_in_drawer, {rows[0]['episodes']} test episodes each (seeds {first}-{last}), "
             f"{wall_s / 60:.1f} min with {jobs} process(es):", "",
             f"{'policy':16s} {'success':>9s}   failures"]
    for row in rows:
        failures = ", ".join(f"{k} {v}" for k, v in row["failures"].items()) or "none"
        lines.append(f"{row['variant']:16s} {row['successes']:>4d}/{row['episodes']:<4d}   {failures}")
    seen = sorted({reason for row in rows for reason in row["failures"]})
    lines += [""] + [f"{reason}: {REASONS[reason]}" for reason in seen if reason in REASONS]
    return "\n".join(lines)


@entry_point
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mindmap.pretrained", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=10, help="test episodes per policy (default 10)")
    parser.add_argument("--out", type=Path, default=Path("runs/pretrained"), help="default runs/pretrained")
    parser.add_argument("--jobs", type=int, default=2, help="policies evaluated at once (default 2)")
    parser.add_argument("--dir", type=Path, default=PRETRAINED_DIR, help="where the checkpoints are (default pretrained/)")
    parser.add_argument("--max-steps", type=int, default=0, help=argparse.SUPPRESS)  # tests: shorter episodes
    add_runtime_arguments(parser, training=False, evaluation=False)
    parser.set_defaults(overrides=[])
    add_verbosity_arguments(parser)
    args = parser.parse_args(argv)
    apply_verbosity(args)
    for flag, value, least in (("--episodes", args.episodes, 1), ("--jobs", args.jobs, 1),
                               ("--max-steps", args.max_steps, 0)):
        if value < least:
            raise ConfigError(f"{flag} {value}: expected a whole number >= {least}")
    checkpoints = [args.dir / name for name in POLICIES]
    for checkpoint in checkpoints:
        if not (checkpoint / "best.pt").is_file():
            raise ConfigError(f"{checkpoint}: no best.pt there; expected the shipped checkpoints in {args.dir}")
    start = time.perf_counter()
    jobs = [(str(c), args.episodes, str(args.out), args.max_steps, tuple(args.overrides)) for c in checkpoints]
    rows = {}
    for job, outcome in LocalLauncher(jobs=min(args.jobs, len(jobs))).run(evaluate_pretrained, jobs):
        if isinstance(outcome, BaseException):
            raise outcome
        rows[job[0]] = outcome
    ordered = [rows[str(c)] for c in checkpoints]
    print(summary(ordered, time.perf_counter() - start, min(args.jobs, len(jobs))))
    for row in ordered:
        print(f"wrote {args.out / row['variant'] / 'episodes.csv'}")
    print(f"wrote {ordered[0]['strip']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
