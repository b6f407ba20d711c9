"""Loss curves of training runs: the training loss (a running mean) and the validation loss against
iterations, one line per run, from each checkpoint directory's log.csv.

    python tools/plot_training.py runs/train/mug_in_drawer-mindmap-s0-* --out results/training/loss.png

The total is 30 L1(position noise) + 10 L1(rotation noise) + BCE(closedness) + MSE(head yaw);
the position term alone is drawn dashed, scaled by its weight, to show what dominates.
"""
from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mindmap.policy.model import POSITION_WEIGHT  # noqa: E402
from mindmap.report.plots import save_figure  # noqa: E402


def read_log(path: Path) -> dict:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    column = lambda k: np.array([float(r[k]) if r[k] != "" else np.nan for r in rows])  # noqa: E731
    return {k: column(k) for k in ("iteration", "total", "pos", "val_total", "elapsed_s")}


def running_mean(x: np.ndarray, window: int) -> np.ndarray:
    window = max(1, min(window, len(x)))
    return np.convolve(x, np.ones(window) / window, mode="valid")


def warm_start_offset(run: Path) -> int:
    """Iterations of the stages this run was warm-started from (train.init_from, followed back), so a later stage
    is drawn after the earlier ones; 0 for a run trained from scratch or whose parent is gone."""
    from mindmap.config_io import load_config
    from mindmap.sweeps.warm_start import warm_start_iterations
    return warm_start_iterations(load_config(run))[0] if (run / "config.json").is_file() else 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", type=Path, nargs="+", help="checkpoint directories (with log.csv)")
    parser.add_argument("--window", type=int, default=100, help="running-mean window in iterations")
    parser.add_argument("--labels", nargs="+", help="one legend label per run (default: the run name)")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    if args.labels and len(args.labels) != len(args.runs):
        print(f"--labels: {len(args.labels)} given for {len(args.runs)} runs", file=sys.stderr)
        return 2
    missing = [str(r) for r in args.runs if not (r / "log.csv").is_file()]
    if missing:
        print(f"no log.csv in: {', '.join(missing)}", file=sys.stderr)
        return 2
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for i, run in enumerate(args.runs):
        log = read_log(run / "log.csv")
        log["iteration"] = log["iteration"] + warm_start_offset(run)
        it = log["iteration"][args.window - 1:] if len(log["iteration"]) >= args.window else log["iteration"][-1:]
        label = args.labels[i] if args.labels else run.name.rsplit("-", 1)[0]
        ax.plot(it, running_mean(log["total"], args.window), color=f"C{i}", label=f"{label} train")
        ax.plot(it, POSITION_WEIGHT * running_mean(log["pos"], args.window), "--", color=f"C{i}", alpha=0.6,
                label=f"{label} train, position term")
        val = ~np.isnan(log["val_total"])
        ax.plot(log["iteration"][val], log["val_total"][val], "o-", color=f"C{i}", ms=3, lw=1, label=f"{label} val")
        rate = len(log["elapsed_s"]) / max(log["elapsed_s"][-1], 1e-9)
        print(f"{run.name}: {len(log['elapsed_s'])} iterations in {log['elapsed_s'][-1] / 60:.1f} min "
              f"({rate:.2f} it/s), final train {running_mean(log['total'], args.window)[-1]:.2f}, "
              f"best val {np.nanmin(log['val_total']) if val.any() else float('nan'):.2f}")
    ax.set_yscale("log"), ax.set_xlabel("iteration"), ax.set_ylabel("loss (log scale)")
    ax.grid(alpha=0.3, which="both"), ax.legend(fontsize=7)
    save_figure(fig, args.out, dpi=110)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
