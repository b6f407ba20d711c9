"""(Re)write table.md and success.png beside a sweep's runs.csv.

    python -m mindmap.results results/ablations/runs.csv
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mindmap.cli import add_verbosity_arguments, apply_verbosity
from mindmap.report import write_outputs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mindmap.results",
                                     description="(Re)write table.md and success.png beside a sweep's runs.csv.")
    parser.add_argument("csv", type=Path, help="results/<sweep>/runs.csv")
    parser.add_argument("--variants", nargs="+", help="row order (default: order of first appearance)")
    parser.add_argument("--tasks", nargs="+", help="column order (default: order of first appearance)")
    add_verbosity_arguments(parser)
    args = parser.parse_args(argv)
    apply_verbosity(args)
    if not args.csv.is_file():
        print(f"error: {args.csv}: no such file; expected results/<sweep>/runs.csv", file=sys.stderr)
        return 2
    try:
        table, plot = write_outputs(args.csv, args.variants, args.tasks)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(table.read_text(encoding="utf-8"), end="")
    print(f"wrote {table} and {plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
