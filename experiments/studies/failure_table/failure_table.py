"""Failure reasons per evaluation run, as a markdown table (for docs/findings.md).

    python experiments/studies/failure_table/failure_table.py [--cache runs] [--results results] [--out FILE]

Reads <cache>/eval/*/episodes.csv (one row per episode, written by mindmap.evaluate) and the copies sweeps keep
in <results>/*/episodes/*/episodes.csv, each with the run's config.json beside it; a run found in both counts once.
One row per run (task, variant, seed, task version: the task spec's version whose hash names the run's
directory, with its success_version where it is an older one, `?` if none does; demos, map
tokens: reconstruction.num_vertices, `-` for a policy that reads no map; options: the cache.LATER_FIELDS off their default; iterations: the run's training plus every earlier
stage its train.init_from chain names, found in the cache or, when that is gone, as the run found here or the protocol
stage whose training hash names it (mindmap.sweep.earlier_stage); `+?` where neither finds one): successes, then the
count of each failure reason any run reported.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mindmap.atomic import atomic_write_text
from mindmap.cache import later_fields_set, stage_dir, stage_hash
from mindmap.config_io import load_config
from mindmap.stages.evaluate import failure_counts, read_episodes_csv
from mindmap.sweeps.warm_start import warm_start_iterations
from mindmap.tasks import task_versions


def task_version(cfg, directory: str) -> str:
    """The task version whose eval hash ends `directory`'s name (runs made before a version bump keep theirs),
    with ", success N" when the run was counted under an older success rule (the task spec's success_version)."""
    task_version, current = task_versions(cfg.task.name)
    for success in range(current, 0, -1):
        for version in range(task_version, 0, -1):
            if directory.endswith(stage_hash(cfg, "eval", task_version=version, success_version=success)):
                return str(version) + ("" if success == current else f", success {success}")
    return "?"


def training_iterations(cfg, known=None) -> str:
    """Iterations behind the run's weights: its own plus those of each checkpoint train.init_from started from
    (known: train dir name -> config of the other runs, whose training may be one of those checkpoints)."""
    earlier, complete = warm_start_iterations(cfg, known)
    return f"{cfg.train.iterations + earlier}" + ("" if complete else "+?")


def episode_files(cache: Path, results: Path | None = None) -> list[Path]:
    """Each run's episodes.csv, the cache's copy first; one per run directory name (task-variant-seed-hash)."""
    found = {}
    archived = sorted(results.glob("*/episodes/*/episodes.csv")) if results else []
    for path in sorted(cache.glob("eval/*/episodes.csv")) + archived:
        found.setdefault(path.parent.name, path)
    return sorted(found.values(), key=lambda p: p.parent.name)


def failure_table(cache: Path, results: Path | None = None) -> str:
    runs, files = [], episode_files(cache, results)
    configs = [load_config(path.parent) for path in files]
    trained = {stage_dir(c, cache, "train").name: c for c in configs}  # hashed once, not per lookup
    for path, cfg in zip(files, configs):
        episodes = read_episodes_csv(path)
        tokens = str(cfg.reconstruction.num_vertices) if "mesh" in cfg.model.inputs else "-"
        options = ", ".join(key.split(".")[1] for key in later_fields_set(cfg)) or "-"
        runs.append((cfg.task.name, cfg.variant, cfg.seed, task_version(cfg, path.parent.name), cfg.task.num_demos,
                     tokens, options, training_iterations(cfg, trained), len(episodes), sum(e.success for e in episodes),
                     failure_counts(episodes)))
    columns = sorted({reason for *_, reasons in runs for reason in reasons})
    lines = ["| task | variant | seed | task v | demos | map tokens | options | iterations | episodes | success | "
             + " | ".join(columns) + " |", "|---" * 10 + "|" + "---|" * len(columns)]
    for task, variant, seed, version, demos, tokens, options, iterations, n, wins, reasons in sorted(
            runs, key=lambda r: r[:8]):
        cells = [task, variant, str(seed), version, str(demos), tokens, options, iterations, str(n),
                 f"{wins} ({100 * wins / max(n, 1):.0f} %)"]
        lines.append("| " + " | ".join(cells + [str(reasons.get(c, 0)) for c in columns]) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cache", type=Path, default=Path("runs"))
    parser.add_argument("--results", type=Path, default=Path("results"), help="where sweeps copy episodes.csv")
    parser.add_argument("--out", type=Path, help="also write the table here")
    args = parser.parse_args(argv)
    if not episode_files(args.cache, args.results):
        print(f"no episodes.csv under --cache {args.cache}/eval/ or --results {args.results}/*/episodes/ "
              "(expected a sweep cache such as runs/, or a results folder written by a sweep)", file=sys.stderr)
        return 2
    table = failure_table(args.cache, args.results)
    if args.out:
        atomic_write_text(args.out, table)
    print(table, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
