"""Every variant against mindmap, per task and over the tasks, with training seeds as the units: the difference of
the seed means, its 95 % hierarchical bootstrap interval (seeds, then episodes) and Welch's t-test on the per-seed
rates (mindmap.report.stats.seed_difference). The p values the docs quote come from here.

    python tools/seed_tests.py results/paper results/ablations --out results/seed_tests.md
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mindmap.atomic import atomic_write_text
from mindmap.report import aggregate, partial_note, read_runs, task_title
from mindmap.report.stats import same_seed_counts, seed_difference
from mindmap.sweeps.definition import table_order

BASELINE = "mindmap"


def p_text(p: float | None) -> str:
    if p is None or p != p:
        return "–"
    return f"{p:.2g}" if p >= 1e-3 else f"{p:.0e}"


def seed_tests_markdown(result_dirs: list[Path]) -> str:
    lines = ["# Differences with training seeds as the units", "",
             f"Each row: a variant against `{BASELINE}` on the same task (or the mean over the table's tasks), from the",
             "rows of the named runs.csv. Difference of the means over seeds in points; 95 % interval from a hierarchical",
             "bootstrap (seeds drawn with replacement, then each seed's episodes; 10,000 draws, generator seed 0);",
             "p from Welch's t-test on the per-seed success rates (two-sided; with 3 seeds per cell it has 2-4 degrees",
             "of freedom, so only large, consistent differences reach p < 0.05). Written by tools/seed_tests.py.", ""]
    for directory in result_dirs:
        rows = read_runs(directory / "runs.csv")
        table = aggregate(rows, *table_order(directory, rows))  # the order of its table.md, not of its rows
        lines += [f"## {directory.name}", "", "| variant | task | seeds (successes/episodes) | mindmap seeds | "
                  "difference | 95 % interval | Welch p |", "|---|---|---|---|---|---|---|"]
        unequal = []
        for variant in [v for v in table.variants if v != BASELINE]:
            rows = []
            for task in table.tasks:
                ours, base = table.cells[(variant, task)], table.cells[(BASELINE, task)]
                if ours.seed_successes and base.seed_successes:
                    rows.append((task_title(task), [ours.seed_counts()], [base.seed_counts()]))
            if len(rows) > 1:
                mine_cells, base_cells = [r[1][0] for r in rows], [r[2][0] for r in rows]
                if same_seed_counts(mine_cells) and same_seed_counts(base_cells):
                    rows.append(("average" + partial_note(len(rows), len(table.tasks)), mine_cells, base_cells))
                else:  # a partial table, still being run
                    unequal.append(variant)
            for name, mine, theirs in rows:
                test = seed_difference(mine, theirs)
                lo, hi = test["interval"]
                counts = " / ".join(f"{s}/{n}" for s, n in mine[0]) if len(mine) == 1 else "–"
                base_counts = " / ".join(f"{s}/{n}" for s, n in theirs[0]) if len(theirs) == 1 else "–"
                points = round(100 * test["difference"], 9)  # the order tasks are summed in must not tip a half point
                lines.append(f"| {variant} | {name} | {counts} | {base_counts} | {points:+.0f} | "
                             f"{100 * lo:+.0f} to {100 * hi:+.0f} | {p_text(test['welch_p'])} |")
        if unequal:
            lines += ["", f"No average for {', '.join(unequal)}: its tasks' cells have different numbers of seeds."]
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dirs", nargs="+", type=Path, help="results directories holding runs.csv")
    parser.add_argument("--out", type=Path, help="also write the markdown here")
    args = parser.parse_args(argv)
    missing = [d for d in args.dirs if not (d / "runs.csv").is_file()]
    if missing:
        print(f"error: no runs.csv in {', '.join(map(str, missing))}", file=sys.stderr)
        return 2
    text = seed_tests_markdown(args.dirs)
    print(text, end="")
    if args.out:
        atomic_write_text(args.out, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
