"""Figures: PNGs written atomically, and the success bar chart (success.png) of a sweep."""
from __future__ import annotations

import io
from pathlib import Path

from mindmap.atomic import atomic_write_bytes
from mindmap.report.tables import aggregate, task_title


def save_figure(fig, path: str | Path, dpi: float | None = None) -> Path:
    """Lay out a matplotlib figure, write it as PNG to `path` atomically (parent dirs made), close it."""
    import matplotlib.pyplot as plt  # only callers that already use matplotlib get here
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    plt.close(fig)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, buffer.getvalue())
    return path


def plot_success(rows: list[dict], path: str | Path, variants: list[str] | None = None,
                 tasks: list[str] | None = None, title: str = "Success rate") -> Path:
    """Grouped bars (tasks on x, one bar per variant): the mean success over training seeds, with error bars of its
    95 % interval with the seeds as the units (Cell.seed_interval: a bootstrap over seeds, then episodes). Missing
    cells draw no bar."""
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
            rate, (lo, hi) = cell.mean, cell.seed_interval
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
    ax.set_title(f"{title}\nerror bars: 95 % with training seeds as the units", fontsize=10)
    # explicit handles: a variant without any finished run draws no bar, and its legend entry would lose its colour
    handles = [Patch(color=f"C{i}", label=variant) for i, variant in enumerate(table.variants)]
    ax.legend(handles=handles, fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.grid(axis="y", alpha=0.3)
    return save_figure(fig, path)
