"""Move finished rows of a sweep (and their archived episodes) to another results directory: for rows that a
version bump superseded, which mindmap.sweep will not overwrite (its error points here).

    python experiments/studies/success_check/move_runs.py results/paper results/paper-success1 --tasks drill_in_box stick_in_bin [--variants V ...]

Each row is written to DST/runs.csv before it leaves SRC/runs.csv and its episodes move as one directory, so an
interruption leaves every row in at least one place (rerun to finish). Both table.md and success.png are rewritten.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from mindmap import report
from mindmap.cache import run_dir_name


def move_runs(src: Path, dst: Path, tasks: list[str], variants: list[str] | None = None) -> list[dict]:
    """Move the rows of `tasks` (and `variants`, default all) from src/runs.csv to dst/runs.csv; return them."""
    moving = [r for r in report.read_runs(src / "runs.csv")
              if r["task"] in tasks and (variants is None or r["variant"] in variants)]
    if not moving:
        return []
    for row in moving:
        report.append_run(dst / "runs.csv", row)
        name = run_dir_name(row["task"], row["variant"], row["seed"], row["config_hash"])
        if (src / "episodes" / name).is_dir():
            (dst / "episodes").mkdir(parents=True, exist_ok=True)
            os.replace(src / "episodes" / name, dst / "episodes" / name)
    report.remove_runs(src / "runs.csv", {report.run_key(r) for r in moving})
    for directory in (src, dst):
        report.write_outputs(directory / "runs.csv")
    return moving


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("src", type=Path, help="results directory holding runs.csv")
    parser.add_argument("dst", type=Path, help="results directory to move the rows to (made if absent)")
    parser.add_argument("--tasks", nargs="+", required=True)
    parser.add_argument("--variants", nargs="+")
    args = parser.parse_args(argv)
    if not (args.src / "runs.csv").is_file():
        print(f"error: {args.src / 'runs.csv'}: no such file; SRC is a results directory with runs.csv", file=sys.stderr)
        return 2
    try:
        moved = move_runs(args.src, args.dst, args.tasks, args.variants)
    except ValueError as err:  # a corrupt or foreign runs.csv
        print(f"error: {err}", file=sys.stderr)
        return 2
    if not moved:
        print(f"error: no row of {args.src / 'runs.csv'} has task in {args.tasks}"
              + (f" and variant in {args.variants}" if args.variants else ""), file=sys.stderr)
        return 2
    for row in moved:
        print(f"moved {row['task']} {row['variant']} seed={row['seed']} ({row['config_hash']}) to {args.dst}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
