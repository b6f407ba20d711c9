"""Reporting: the runs.csv store, statistics, tables and plots of a sweep."""
from __future__ import annotations

from pathlib import Path

from mindmap.report.plots import plot_success
from mindmap.report.stats import sample_std, wilson_interval
from mindmap.report.store import (COLUMNS, STATUSES, append_run, finished_keys, git_commit, read_runs, remove_runs,
                                  run_key, run_row, validate_row)
from mindmap.report.tables import (MISSING, Cell, Table, aggregate, format_cell, partial_note, percent, table_markdown,
                                   task_title, write_table_md)

__all__ = ["COLUMNS", "MISSING", "STATUSES", "Cell", "Table", "aggregate", "append_run", "finished_keys", "format_cell",
           "git_commit", "partial_note", "percent", "plot_success", "read_runs", "remove_runs", "run_key", "run_row",
           "sample_std", "table_markdown", "task_title", "validate_row", "wilson_interval", "write_outputs", "write_table_md"]


def write_outputs(csv_path: str | Path, variants: list[str] | None = None,
                  tasks: list[str] | None = None) -> tuple[Path, Path]:
    """(Re)write table.md and success.png beside `csv_path`; return their paths."""
    csv_path = Path(csv_path).resolve()
    rows = read_runs(csv_path)
    title = csv_path.parent.name  # the sweep's name: results/<sweep>/runs.csv
    table = write_table_md(rows, csv_path.parent / "table.md", variants, tasks, title=title)
    plot = plot_success(rows, csv_path.parent / "success.png", variants, tasks, title=title)
    return table, plot
