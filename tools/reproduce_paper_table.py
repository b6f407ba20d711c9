"""Print the paper's Table 1 and Table 2 with our numbers beside the published ones.

    python tools/reproduce_paper_table.py --from results --out results/paper_comparison.md
    python tools/reproduce_paper_table.py --preset smoke          # runs both sweeps first, then prints

With --from DIR it only reads DIR/paper/runs.csv and DIR/ablations/runs.csv (for a preset other
than cpu: DIR/paper-<preset>/, as mindmap.sweep names them), and, for the seeds of a cell neither
has, DIR/paper-success1/ (rows made under an older success rule: SUPERSEDED); whichever exist. Without --from it
runs `mindmap.sweep paper` and `mindmap.sweep ablations` with --preset (other unknown options,
e.g. --jobs 2 or --launcher slurm, are passed to both sweeps), then reads their runs.csv.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mindmap.atomic import atomic_write_text
from mindmap.report.paper import CPU_PRESET, comparison_for, sweep_dir


def run_sweeps(root: Path, preset: str, extra: list[str]) -> int:
    """Run the paper and ablations sweeps through mindmap.sweep.main; the worst exit code."""
    from mindmap import sweep  # lazy: the sweep pulls in the whole pipeline
    from mindmap.cli import USAGE_ERRORS

    worst = 0
    for name in ("paper", "ablations"):
        argv = [name, "--preset", preset, "--out", str(sweep_dir(root, name, preset)), *extra]
        print(f"running: python -m mindmap.sweep {' '.join(argv)}", file=sys.stderr, flush=True)
        try:
            code = sweep.main(argv) or 0
        except SystemExit as exit_:  # argparse errors inside the sweep
            code = exit_.code if isinstance(exit_.code, int) else 2
        except USAGE_ERRORS as err:  # a bad preset, variant or override
            print(f"error: {name} sweep: {err}", file=sys.stderr)
            code = 2
        worst = max(worst, code)
    return worst


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--from", dest="source", type=Path,
                        help="results directory to read (holding paper/ and ablations/); skips running sweeps")
    parser.add_argument("--preset", default=CPU_PRESET, help=f"sweep preset (default {CPU_PRESET})")
    parser.add_argument("--results", type=Path, default=Path("results"),
                        help="where the sweeps write when run by this script (default results/)")
    parser.add_argument("--out", type=Path, help="also write the markdown here (atomically)")
    args, extra = parser.parse_known_args(argv)
    if args.source is not None and extra:
        parser.error(f"unrecognized arguments {extra}: sweep options only apply without --from")
    code = 0
    if args.source is None:
        code = run_sweeps(args.results, args.preset, extra)
    root = args.source if args.source is not None else args.results
    try:
        text = comparison_for(root, args.preset)
    except ValueError as err:  # a corrupt or foreign runs.csv
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(text, end="")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.out, text)
        print(f"wrote {args.out}", file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
