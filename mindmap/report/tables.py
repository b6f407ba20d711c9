"""The paper-style table: runs.csv rows aggregated per (variant, task) cell, written as markdown (table.md).

Cells show the mean over training seeds of each seed's success rate, the seeds' spread, the pooled episodes' Wilson
interval and the interval with the seeds as the units (a hierarchical bootstrap); tables show percent.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from mindmap.atomic import atomic_write_text
from mindmap.report.stats import sample_std, seed_interval, wilson_interval
from mindmap.report.store import run_key

TASK_TITLES = {"cube_stacking": "Cube Stacking", "mug_in_drawer": "Mug in Drawer",
               "drill_in_box": "Drill in Box", "stick_in_bin": "Stick in Bin"}
MISSING = "–"  # en dash, as in the paper's tables


def _in_order(items) -> list:
    return list(dict.fromkeys(items))  # first appearance order, each once


def task_title(task: str) -> str:
    """Display name of a task: the paper's name where known, else the id in title case."""
    return TASK_TITLES.get(task, task.replace("_", " ").title())


@dataclass
class Cell:
    """Statistics of one (variant, task): over seeds (mean, sample std, the hierarchical bootstrap interval over
    seeds then episodes) and pooled over episodes (Wilson)."""
    seed_rates: dict[int, float] = field(default_factory=dict)
    seed_episodes: dict[int, int] = field(default_factory=dict)
    seed_successes: dict[int, int] = field(default_factory=dict)
    parts: list = field(default_factory=list)  # average cells: the task cells averaged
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

    def seed_counts(self) -> list[tuple[int, int]]:
        return [(self.seed_successes[s], self.seed_episodes[s]) for s in sorted(self.seed_successes)]

    @property
    def seed_interval(self) -> tuple[float, float] | None:
        """95 % interval of the mean with training seeds as the units (mindmap.report.stats.seed_interval);
        an average's resamples every task it averages."""
        cells = [c.seed_counts() for c in (self.parts or [self]) if c.seed_successes]
        return seed_interval(cells) if cells else None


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
    variants = list(variants) if variants else _in_order(r["variant"] for r in latest.values())
    tasks = list(tasks) if tasks else _in_order(r["task"] for r in latest.values())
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
        cell.seed_successes[seed] = row["successes"]
        cell.successes += row["successes"]
        cell.episodes += row["episodes"]
    average, covered = {}, {}
    for variant in variants:
        average[variant], covered[variant] = _average_cell([cells[(variant, t)] for t in tasks])
    return Table(variants, tasks, cells, average, covered, failures)


def _average_cell(cells: list[Cell]) -> tuple[Cell, int]:
    present = [c for c in cells if c.has_data]
    average = Cell(failed=sum(c.failed for c in cells), parts=present)
    if len({c.episodes for c in present}) == 1:  # only then is the pooled rate the mean of the task means
        average.successes, average.episodes = sum(c.successes for c in present), sum(c.episodes for c in present)
    if present:
        common = set.intersection(*(set(c.seed_rates) for c in present))
        # per-seed averages give the seed spread; the reported mean is the mean of task means
        average.seed_rates = {s: sum(c.seed_rates[s] for c in present) / len(present) for s in sorted(common)}
        average.task_mean = sum(c.mean for c in present) / len(present)
    return average, len(present)


# ---------------------------------------------------------------- table.md

def percent(x: float) -> str:
    return f"{100 * x:.0f}"


def partial_note(covered: int, n_tasks: int) -> str:
    """' (k/n tasks)' after an average over some but not all of a table's tasks; '' otherwise."""
    return f" ({covered}/{n_tasks} tasks)" if 0 < covered < n_tasks else ""


def format_cell(cell: Cell, note: str = "") -> str:
    """`47 % ± 5 [38-56] {30-62}`: mean ± sample std over seeds [Wilson 95 % on pooled episodes] {hierarchical
    bootstrap 95 % over seeds, then episodes}; `–` when no data."""
    mean = cell.mean
    if mean is None:
        return MISSING + (f" ({cell.failed} failed)" if cell.failed else "")
    text = f"{percent(mean)} %"
    if cell.spread is not None:
        text += f" ± {percent(cell.spread)}"
    if cell.wilson is not None:  # an average over tasks with unequal episode counts has none
        lo, hi = cell.wilson
        text += f" [{percent(lo)}-{percent(hi)}]"
    seeds = cell.seed_interval  # a 10,000-draw bootstrap: once per cell
    if seeds is not None:
        lo, hi = seeds
        text += f" {{{percent(lo)}-{percent(hi)}}}"
    return text + note


def table_markdown(rows: list[dict], variants: list[str] | None = None, tasks: list[str] | None = None,
                   title: str | None = None) -> str:
    """The markdown table (rows variants, columns average + tasks) with its legend and failure notes."""
    table = aggregate(rows, variants, tasks)
    lines = [f"## {title}", ""] if title else []
    lines += ["| variant | average | " + " | ".join(task_title(t) for t in table.tasks) + " |",
              "|---" * (len(table.tasks) + 2) + "|"]
    for variant in table.variants:
        cells = [format_cell(table.average[variant], partial_note(table.average_tasks[variant], len(table.tasks)))]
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
            f"[95 % Wilson interval on the pooled episodes, as if every episode were independent] "
            "{95 % interval with training seeds as the units: a hierarchical bootstrap, seeds then episodes}; "
            f"average = mean of the task means (its Wilson interval only when every task has as many episodes); "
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
