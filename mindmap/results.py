"""A sweep's tables: (re)write them from runs.csv, or verify that published ones follow from their evidence.

    python -m mindmap.results results/ablations/runs.csv            # (re)writes table.md and success.png beside it
    python -m mindmap.results verify results/paper results/ablations
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mindmap.cli import add_verbosity_arguments, apply_verbosity, entry_point
from mindmap.errors import ConfigError
from mindmap.report import read_runs, write_outputs
from mindmap.sweeps.definition import table_order
from mindmap.report.verify import verify


def verify_main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m mindmap.results verify",
                                     description="Check published results directories against their episodes.")
    parser.add_argument("dirs", nargs="+", type=Path, help="results directories (runs.csv, episodes/, table.md)")
    add_verbosity_arguments(parser)
    args = parser.parse_args(argv)
    apply_verbosity(args)
    problems = verify(args.dirs)
    for line in problems:
        print(line)
    print(f"{len(problems)} problem(s) in {', '.join(map(str, args.dirs))}", file=sys.stderr)
    return 1 if problems else 0


@entry_point
def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["verify"]:
        return verify_main(argv[1:])
    parser = argparse.ArgumentParser(prog="python -m mindmap.results", description=__doc__.splitlines()[0])
    parser.add_argument("csv", type=Path, help="results/<sweep>/runs.csv (or `verify DIR ...`)")
    parser.add_argument("--variants", nargs="+", help="row order (default: the sweep definition's the directory is "
                                                      "named after, as the sweep writes it; else first appearance)")
    parser.add_argument("--tasks", nargs="+", help="column order (default: as for --variants)")
    add_verbosity_arguments(parser)
    args = parser.parse_args(argv)
    apply_verbosity(args)
    if not args.csv.is_file():
        raise ConfigError(f"{args.csv}: no such file; expected results/<sweep>/runs.csv")
    variants, tasks = table_order(args.csv.parent, read_runs(args.csv))
    try:
        table, plot = write_outputs(args.csv, args.variants or variants, args.tasks or tasks)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    print(table.read_text(encoding="utf-8"), end="")
    print(f"wrote {table} and {plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
