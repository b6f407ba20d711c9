"""Two settings on the same episodes: per training seed, the episodes only one of them won and the exact McNemar
test; over the seeds, the mean difference and a paired t-test on the per-seed rates (a seed's two runs share its
training seed, and a warm-started one its earlier stages). For dev-split probes (results/levers-dev/).

    python tools/paired_episodes.py results/levers-dev/iterations-12k results/levers-dev/iterations-24k

Rows are matched by (task, variant, seed) across the two runs.csv; the episodes are read from each directory's
episodes/<run>/episodes.csv and must be the same episode seeds.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mindmap.cache import run_dir_name
from mindmap.report import read_runs
from mindmap.stages.evaluate import read_episodes_csv


def episode_outcomes(directory: Path) -> dict[tuple, dict[int, bool]]:
    """(task, variant, seed) -> {episode seed: success} of every ok row of directory/runs.csv."""
    if not (directory / "runs.csv").is_file():
        raise ValueError(f"{directory}: no runs.csv; expected a sweep's results directory")
    found = {}
    for row in read_runs(directory / "runs.csv"):
        if row["status"] == "ok":
            name = run_dir_name(row["task"], row["variant"], row["seed"], row["config_hash"])
            episodes = read_episodes_csv(directory / "episodes" / name / "episodes.csv")
            found[(row["task"], row["variant"], row["seed"])] = {e.seed: e.success for e in episodes}
    return found


def mcnemar_p(only_a: int, only_b: int) -> float:
    """Exact two-sided McNemar p: the discordant episodes as a fair coin's flips."""
    from scipy.stats import binomtest  # scipy comes with robosuite
    n = only_a + only_b
    return float(binomtest(only_a, n, 0.5).pvalue) if n else 1.0


def paired_markdown(a_dir: Path, b_dir: Path) -> str:
    a, b = episode_outcomes(a_dir), episode_outcomes(b_dir)
    keys = sorted(a.keys() & b.keys())
    if not keys:
        raise ValueError(f"{a_dir} and {b_dir} share no finished (task, variant, seed) run")
    lines = [f"A = {a_dir}, B = {b_dir}", "", "| task | variant | seed | A | B | only A | only B | McNemar p |",
             "|---|---|---|---|---|---|---|---|"]
    groups: dict[tuple, list] = {}  # (task, variant) -> per seed (rate A, rate B, only A, only B)
    for key in keys:
        if a[key].keys() != b[key].keys():
            raise ValueError(f"{' '.join(map(str, key))}: the two runs were evaluated on different episodes")
        only_a = sum(a[key][s] and not b[key][s] for s in a[key])
        only_b = sum(b[key][s] and not a[key][s] for s in a[key])
        n = len(a[key])
        wins_a, wins_b = sum(a[key].values()), sum(b[key].values())
        groups.setdefault(key[:2], []).append((wins_a / n, wins_b / n, only_a, only_b))
        lines.append(f"| {key[0]} | {key[1]} | {key[2]} | {wins_a}/{n} | {wins_b}/{n} | {only_a} | {only_b} | "
                     f"{mcnemar_p(only_a, only_b):.2g} |")
    lines.append("")
    for (task, variant), seeds in groups.items():
        difference = 100 * sum(rb - ra for ra, rb, _, _ in seeds) / len(seeds)
        only = [sum(s[2] for s in seeds), sum(s[3] for s in seeds)]
        line = (f"{task} {variant}, B - A over {len(seeds)} seed(s): {difference:+.1f} points; pooled episodes only A "
                f"{only[0]}, only B {only[1]} (McNemar p {mcnemar_p(*only):.2g}, as if every episode were independent)")
        if len(seeds) > 1:
            from scipy.stats import ttest_rel
            p = ttest_rel([s[1] for s in seeds], [s[0] for s in seeds]).pvalue
            line += f"; paired t-test on the per-seed rates p {p:.2g}"
        lines.append(line)
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("a", type=Path, help="results directory of setting A (holds runs.csv and episodes/)")
    parser.add_argument("b", type=Path, help="results directory of setting B")
    args = parser.parse_args(argv)
    try:
        print(paired_markdown(args.a, args.b), end="")
    except (OSError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
