"""Sweep results: the runs.csv file, success statistics, the paper-style table and the bar chart.

One row of `results/<sweep>/runs.csv` is one finished run (task, variant, seed). The file holds at
most one row per run key: appending a run whose key is already there replaces the old row, so a
failed run that a resumed sweep retries is overwritten by its new outcome, and `finished_keys`
(status "ok" only) tells the sweep what to skip. Every write goes through a temporary file,
fsync and os.replace, so a kill at any moment leaves either the old or the new complete CSV.

    python -m mindmap.results results/ablations/runs.csv    # (re)writes table.md and success.png beside it

Success rates are fractions in [0, 1] in code and CSV; tables and plots show percent.
"""
from __future__ import annotations

import argparse
import contextlib
import csv
import math
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

from mindmap.atomic import atomic_write_text, csv_text, exclusive_lock, save_figure
from mindmap.cli import add_verbosity_arguments, apply_verbosity

COLUMNS = ("task", "variant", "seed", "episodes", "successes", "success_rate", "train_time_s",
           "eval_time_s", "config_hash", "git_commit", "status", "error")
STATUSES = ("ok", "failed")
INT_COLUMNS = ("seed", "episodes", "successes")
FLOAT_COLUMNS = ("success_rate", "train_time_s", "eval_time_s")
# numbers a failed run may not have; an ok run must have all of them
OPTIONAL_FOR_FAILED = ("episodes", "successes", "success_rate", "train_time_s", "eval_time_s")

TASK_TITLES = {"cube_stacking": "Cube Stacking", "mug_in_drawer": "Mug in Drawer",
               "drill_in_box": "Drill in Box", "stick_in_bin": "Stick in Bin"}
MISSING = "–"  # en dash, as in the paper's tables

RunKey = tuple  # (task, variant, seed)


def task_title(task: str) -> str:
    """Display name of a task: the paper's name where known, else the id in title case."""
    return TASK_TITLES.get(task, task.replace("_", " ").title())


# ---------------------------------------------------------------- rows

def run_row(task: str, variant: str, seed: int, *, episodes: int | None = None, successes: int | None = None,
            train_time_s: float | None = None, eval_time_s: float | None = None, config_hash: str = "",
            git_commit: str = "", error: str | BaseException | None = None) -> dict:
    """A complete runs.csv row; status is "failed" when `error` is given, success_rate is computed."""
    rate = successes / episodes if episodes and successes is not None else None
    if error is not None and not isinstance(error, str):
        error = f"{type(error).__name__}: {error}"
    return {"task": task, "variant": variant, "seed": seed, "episodes": episodes, "successes": successes,
            "success_rate": rate, "train_time_s": train_time_s, "eval_time_s": eval_time_s,
            "config_hash": config_hash, "git_commit": git_commit,
            "status": "failed" if error is not None else "ok", "error": error or ""}


def git_commit(cwd: str | Path | None = None) -> str:
    """Short hash of HEAD with "-dirty" when tracked files outside results/ have changes (the rows a sweep
    writes there do not make the code dirty); "unknown" outside a git checkout."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=cwd, capture_output=True,
                              text=True, timeout=10)
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ":/",
                                ":(top,exclude)results"], cwd=cwd,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return head.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"


def run_key(row: dict) -> RunKey:
    return (row["task"], row["variant"], int(row["seed"]))


def validate_row(row: dict) -> dict:
    """Check columns and values of one row; return it typed. ValueError says what is wrong and what is allowed."""
    unknown = sorted(set(row) - set(COLUMNS))
    missing = [c for c in COLUMNS if c not in row]
    if unknown or missing:
        parts = [f"unknown columns {unknown}"] if unknown else []
        parts += [f"missing columns {missing}"] if missing else []
        raise ValueError(f"runs.csv row: {'; '.join(parts)}; allowed columns: {', '.join(COLUMNS)}")
    typed = {c: _parse(c, row[c]) for c in COLUMNS}
    if typed["status"] not in STATUSES:
        raise ValueError(f"runs.csv row: status {typed['status']!r}; allowed: {', '.join(STATUSES)}")
    for name in ("task", "variant"):
        if not typed[name]:
            raise ValueError(f"runs.csv row: {name} is empty; expected a name")
    if typed["seed"] is None:
        raise ValueError("runs.csv row: seed is empty; expected an integer")
    if typed["status"] == "ok":
        _check_ok_row(typed)
    elif not typed["error"]:
        raise ValueError("runs.csv row: a failed run needs a non-empty error message")
    return typed


def _check_ok_row(row: dict) -> None:
    empty = [c for c in OPTIONAL_FOR_FAILED if row[c] is None]
    if empty:
        raise ValueError(f"runs.csv row: status ok but {empty} empty; an ok run needs all of them")
    if row["error"]:
        raise ValueError(f"runs.csv row: status ok but error is {row['error']!r}; it must be empty when ok")
    if not 0 <= row["successes"] <= row["episodes"] or row["episodes"] == 0:
        raise ValueError(f"runs.csv row: successes={row['successes']}, episodes={row['episodes']}; "
                         "expected 0 <= successes <= episodes and episodes > 0")
    if abs(row["success_rate"] - row["successes"] / row["episodes"]) > 1e-6:
        raise ValueError(f"runs.csv row: success_rate={row['success_rate']} but successes/episodes="
                         f"{row['successes'] / row['episodes']:.6f}")


def _parse(column: str, value):
    """CSV text (or a Python value) -> typed value; empty text -> None for numbers."""
    if column in INT_COLUMNS or column in FLOAT_COLUMNS:
        if value is None or (isinstance(value, str) and not value.strip()):
            return None
        try:
            number = float(value)
        except (TypeError, ValueError):
            kind = "an integer" if column in INT_COLUMNS else "a number"
            raise ValueError(f"runs.csv row: {column}={value!r}; expected {kind} or empty") from None
        if column in INT_COLUMNS:
            if number != int(number):
                raise ValueError(f"runs.csv row: {column}={value!r}; expected an integer")
            return int(number)
        return number
    return "" if value is None else str(value)


def _format(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(round(value, 6))  # round: times and rates need no more, and the CSV stays readable
    return str(value)


# ---------------------------------------------------------------- the CSV file

def read_runs(csv_path: str | Path) -> list[dict]:
    """All rows of runs.csv, typed (ints, floats, None for empty numbers); [] when the file does not exist."""
    path = Path(csv_path)
    if not path.exists():
        return []
    with open(path, newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        if reader.fieldnames is None:
            return []
        if tuple(reader.fieldnames) != COLUMNS:
            raise ValueError(f"{path}: header {reader.fieldnames} is not the runs.csv schema {list(COLUMNS)}")
        rows = []
        for line, row in enumerate(reader, start=2):
            try:
                rows.append(validate_row(row))
            except ValueError as err:
                raise ValueError(f"{path}:{line}: {err}") from None
    return rows


def finished_keys(csv_path: str | Path) -> dict[RunKey, str]:
    """{(task, variant, seed): config hash} of every status-ok row: a resumed sweep skips these and retries
    failed ones."""
    return {run_key(r): r["config_hash"] for r in read_runs(csv_path) if r["status"] == "ok"}


def append_run(csv_path: str | Path, row: dict) -> dict:
    """Add one run to runs.csv atomically (a row with the same key is replaced); return the typed row.

    Reads the existing rows, writes all of them plus the new one to a temporary file in the same
    directory, fsyncs it and os.replace()s it over the CSV, so readers and a kill at any moment see
    either the old or the new complete file. An advisory lock serialises concurrent writers.
    """
    new = validate_row(row)
    path = Path(csv_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with _locked(path) as exclusive:
        if exclusive:  # without the lock a live writer's tmp file might be among them
            _remove_stale_tmp(path)
        rows = [r for r in read_runs(path) if run_key(r) != run_key(new)]
        rows.append(new)
        atomic_write_text(path, _csv_text(rows))
    return new


def remove_runs(csv_path: str | Path, keys: set[RunKey]) -> None:
    """Drop the rows with these (task, variant, seed) keys from runs.csv, atomically, under append_run's lock."""
    path = Path(csv_path)
    with _locked(path):
        atomic_write_text(path, _csv_text([r for r in read_runs(path) if run_key(r) not in keys]))


def _remove_stale_tmp(path: Path) -> None:
    """Delete tmp files of writers killed before their os.replace (safe: we hold the lock)."""
    for tmp in path.parent.glob(f".{path.name}.*.tmp"):
        with contextlib.suppress(OSError):
            tmp.unlink()


def _csv_text(rows: list[dict]) -> str:
    return csv_text(COLUMNS, ({c: _format(row[c]) for c in COLUMNS} for row in rows))


def _locked(path: Path):
    """Exclusive lock on `.<csv>.lock` so concurrent writers never drop each other's rows (the sweep
    driver is normally the only writer)."""
    return exclusive_lock(path.with_name(f".{path.name}.lock"))


# ---------------------------------------------------------------- statistics

def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (fractions); (0, 1) when n == 0."""
    if n < 0 or not 0 <= successes <= n:
        raise ValueError(f"wilson_interval: successes={successes}, n={n}; expected 0 <= successes <= n")
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    denominator = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z / denominator * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (max(0.0, centre - half), min(1.0, centre + half))


def sample_std(values: list[float]) -> float | None:
    """Sample standard deviation (n - 1); None for fewer than two values."""
    if len(values) < 2:
        return None
    mean = sum(values) / len(values)
    return math.sqrt(sum((v - mean) ** 2 for v in values) / (len(values) - 1))


@dataclass
class Cell:
    """Statistics of one (variant, task): over seeds (mean, sample std) and pooled over episodes (Wilson)."""
    seed_rates: dict[int, float] = field(default_factory=dict)
    seed_episodes: dict[int, int] = field(default_factory=dict)
    successes: int = 0
    episodes: int = 0
    failed: int = 0
    task_mean: float | None = None  # set on average cells: the mean of the task means

    @property
    def has_data(self) -> bool:
        return bool(self.seed_rates) or self.task_mean is not None

    @property
    def mean(self) -> float | None:
        if self.task_mean is not None:
            return self.task_mean
        return sum(self.seed_rates.values()) / len(self.seed_rates) if self.seed_rates else None

    @property
    def spread(self) -> float | None:
        return sample_std(list(self.seed_rates.values()))

    @property
    def pooled_rate(self) -> float | None:
        return self.successes / self.episodes if self.episodes else None

    @property
    def wilson(self) -> tuple[float, float] | None:
        return wilson_interval(self.successes, self.episodes) if self.episodes else None


@dataclass
class Table:
    """aggregate() output: ordered variants and tasks, cells[(variant, task)], average[variant], failures."""
    variants: list[str]
    tasks: list[str]
    cells: dict[tuple[str, str], Cell]
    average: dict[str, Cell]
    average_tasks: dict[str, int]   # how many tasks the average of a variant covers
    failures: list[dict]


def aggregate(rows: list[dict], variants: list[str] | None = None, tasks: list[str] | None = None) -> Table:
    """Per (variant, task): mean and sample std of success over seeds, pooled successes/episodes + Wilson 95 %.

    The average of a variant is the mean of its task means over the tasks that have data; its
    spread is the sample std over seeds of the per-seed average across those tasks (seeds present
    in every such task), and its Wilson interval pools all the variant's episodes when every such task has the
    same number of them (else the pooled rate is not the mean of task means, and the average has no interval). Variant and task
    order come from the given lists, else from first appearance in `rows`. Later rows with the same
    (task, variant, seed) replace earlier ones, as in runs.csv.
    """
    latest = {run_key(r): r for r in rows}
    variants = list(variants) if variants else _unique(r["variant"] for r in latest.values())
    tasks = list(tasks) if tasks else _unique(r["task"] for r in latest.values())
    cells = {(v, t): Cell() for v in variants for t in tasks}
    failures = []
    for (task, variant, seed), row in latest.items():
        cell = cells.get((variant, task))
        if cell is None:
            continue  # outside the requested variants/tasks
        if row["status"] != "ok":
            cell.failed += 1
            failures.append(row)
            continue
        cell.seed_rates[seed] = row["successes"] / row["episodes"]
        cell.seed_episodes[seed] = row["episodes"]
        cell.successes += row["successes"]
        cell.episodes += row["episodes"]
    average, covered = {}, {}
    for variant in variants:
        average[variant], covered[variant] = _average_cell([cells[(variant, t)] for t in tasks])
    return Table(variants, tasks, cells, average, covered, failures)


def _average_cell(cells: list[Cell]) -> tuple[Cell, int]:
    present = [c for c in cells if c.has_data]
    average = Cell(failed=sum(c.failed for c in cells))
    if len({c.episodes for c in present}) == 1:  # only then is the pooled rate the mean of the task means
        average.successes, average.episodes = sum(c.successes for c in present), sum(c.episodes for c in present)
    if present:
        common = set.intersection(*(set(c.seed_rates) for c in present))
        # per-seed averages give the seed spread; the reported mean is the mean of task means
        average.seed_rates = {s: sum(c.seed_rates[s] for c in present) / len(present) for s in sorted(common)}
        average.task_mean = sum(c.mean for c in present) / len(present)
    return average, len(present)


def _unique(items) -> list:
    seen = []
    for item in items:
        if item not in seen:
            seen.append(item)
    return seen


# ---------------------------------------------------------------- table.md

def percent(x: float) -> str:
    return f"{100 * x:.0f}"


def format_cell(cell: Cell, note: str = "") -> str:
    """`47 % ± 5 [38-56]`: mean ± sample std over seeds [Wilson 95 % on pooled episodes]; `–` when no data."""
    mean = cell.mean
    if mean is None:
        return MISSING + (f" ({cell.failed} failed)" if cell.failed else "")
    text = f"{percent(mean)} %"
    if cell.spread is not None:
        text += f" ± {percent(cell.spread)}"
    if cell.wilson is not None:  # an average over tasks with unequal episode counts has none
        lo, hi = cell.wilson
        text += f" [{percent(lo)}-{percent(hi)}]"
    return text + note


def table_markdown(rows: list[dict], variants: list[str] | None = None, tasks: list[str] | None = None,
                   title: str | None = None) -> str:
    """The markdown table (rows variants, columns average + tasks) with its legend and failure notes."""
    table = aggregate(rows, variants, tasks)
    lines = [f"## {title}", ""] if title else []
    lines += ["| variant | average | " + " | ".join(task_title(t) for t in table.tasks) + " |",
              "|---" * (len(table.tasks) + 2) + "|"]
    for variant in table.variants:
        partial = 0 < table.average_tasks[variant] < len(table.tasks)
        note = f" ({table.average_tasks[variant]}/{len(table.tasks)} tasks)" if partial else ""
        cells = [format_cell(table.average[variant], note)]
        cells += [format_cell(table.cells[(variant, t)]) for t in table.tasks]
        lines.append(f"| {variant} | " + " | ".join(cells) + " |")
    lines += ["", _legend(table)]
    lines += _failure_notes(table)
    return "\n".join(lines) + "\n"


def _legend(table: Table) -> str:
    seeds = sorted({len(c.seed_rates) for c in table.cells.values() if c.has_data})
    episodes = sorted({n for c in table.cells.values() for n in c.seed_episodes.values()})
    counts = (f" Seeds per cell: {_span(seeds)}; episodes per seed: {_span(episodes)}." if seeds else "")
    return ("Cells: mean success over seeds ± sample std over seeds (omitted with one seed) "
            f"[95 % Wilson interval on the pooled episodes]; average = mean of the task means (its interval only "
            f"when every task has as many episodes); "
            f"{MISSING} = no finished run.{counts}")


def _span(values: list[int]) -> str:
    return str(values[0]) if len(values) == 1 else f"{values[0]}-{values[-1]}"


def _failure_notes(table: Table) -> list[str]:
    if not table.failures:
        return []
    lines = ["", f"Failed runs: {len(table.failures)} (not counted above; a resumed sweep retries them)"]
    for row in table.failures:
        lines_of_error = row["error"].strip().splitlines() or [""]
        # the last line of a traceback is the exception itself; otherwise the first line says it
        summary = lines_of_error[-1] if lines_of_error[0].startswith("Traceback") else lines_of_error[0]
        lines.append(f"- {row['variant']} / {row['task']} / seed {row['seed']}: {summary[:200]}")
    return lines


def write_table_md(rows: list[dict], path: str | Path, variants: list[str] | None = None,
                   tasks: list[str] | None = None, title: str | None = None) -> Path:
    """Write the paper-style markdown table of `rows` to `path` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, table_markdown(rows, variants, tasks, title))
    return path


# ---------------------------------------------------------------- success.png

def plot_success(rows: list[dict], path: str | Path, variants: list[str] | None = None,
                 tasks: list[str] | None = None, title: str = "Success rate") -> Path:
    """Grouped bars (tasks on x, one bar per variant): pooled success rate with Wilson 95 % error bars.

    The bar is the pooled rate, which equals the seed mean when every seed has the same number
    of episodes, and always lies inside its Wilson interval. Missing cells draw no bar.
    """
    import matplotlib
    matplotlib.use("Agg")  # headless: no display on CI or cluster nodes
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    table = aggregate(rows, variants, tasks)
    width = 0.8 / max(1, len(table.variants))
    fig, ax = plt.subplots(figsize=(max(5.0, 1.6 * len(table.tasks) + 2), 4.0), dpi=120)
    for i, variant in enumerate(table.variants):
        xs, heights, low, high = [], [], [], []
        for j, task in enumerate(table.tasks):
            x, cell = j - 0.4 + width * (i + 0.5), table.cells[(variant, task)]
            if not cell.episodes:  # no finished run: mark the gap instead of a silent hole
                ax.text(x, 1, "n/a", ha="center", va="bottom", fontsize=7, color="grey", rotation=90)
                continue
            rate, (lo, hi) = cell.pooled_rate, cell.wilson
            xs.append(x)
            heights.append(100 * rate)
            low.append(100 * max(0.0, rate - lo))
            high.append(100 * max(0.0, hi - rate))
            # value above the error bar, where it cannot collide with the bar or the whisker
            ax.text(x, 100 * hi + 1.5, f"{100 * rate:.0f}", ha="center", va="bottom", fontsize=7)
        ax.bar(xs, heights, width * 0.92, yerr=[low, high], capsize=3, color=f"C{i}")
    ax.set_xticks(range(len(table.tasks)), [task_title(t) for t in table.tasks])
    ax.set_xlim(-0.5, len(table.tasks) - 0.5)
    ax.set_ylim(0, 112)
    ax.set_ylabel("success rate (%)")
    ax.set_title(f"{title} (error bars: Wilson 95 % on pooled episodes)", fontsize=10)
    # explicit handles: a variant without any finished run draws no bar, and its legend entry would lose its colour
    handles = [Patch(color=f"C{i}", label=variant) for i, variant in enumerate(table.variants)]
    ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.grid(axis="y", alpha=0.3)
    return save_figure(fig, path)


def write_outputs(csv_path: str | Path, variants: list[str] | None = None,
                  tasks: list[str] | None = None) -> tuple[Path, Path]:
    """(Re)write table.md and success.png beside `csv_path`; return their paths."""
    csv_path = Path(csv_path).resolve()
    rows = read_runs(csv_path)
    title = csv_path.parent.name  # the sweep's name: results/<sweep>/runs.csv
    table = write_table_md(rows, csv_path.parent / "table.md", variants, tasks, title=title)
    plot = plot_success(rows, csv_path.parent / "success.png", variants, tasks, title=title)
    return table, plot


# ---------------------------------------------------------------- CLI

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
