"""One run = demos -> dataset -> train -> eval, each stage cached under <cache>/<stage>/<name>-<hash>.

Demos are shared by every variant of a task, datasets by variants with the same data settings,
and a finished stage is never redone (resume after a kill picks up at the first unfinished one).
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import time
import traceback
from pathlib import Path

from mindmap.config import ExperimentConfig, from_json, save_config, stage_hash

DONE = "DONE.json"  # a stage directory is finished when this file exists


def _git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).parent, timeout=10).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _write_json(path: Path, data: dict) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2))
    os.replace(tmp, path)


def stage_dir(cfg: ExperimentConfig, root: Path, stage: str) -> Path:
    name = cfg.task.name if stage in ("demos", "dataset") else f"{cfg.task.name}-{cfg.variant}-s{cfg.seed}"
    return Path(root) / stage / f"{name}-{stage_hash(cfg, stage)}"


def demos_stage(cfg: ExperimentConfig, root: Path, progress: bool = True) -> Path:
    from mindmap.demos import generate_demos
    out = stage_dir(cfg, root, "demos")
    if not (out / DONE).is_file():
        out.mkdir(parents=True, exist_ok=True)
        save_config(cfg, out)
        start = time.perf_counter()
        generate_demos(cfg, out)  # resumable on its own: finished episodes are kept
        _write_json(out / DONE, {"wall_s": time.perf_counter() - start})
    return out


def dataset_stage(cfg: ExperimentConfig, root: Path, progress: bool = True) -> Path:
    from mindmap.data.builder import build_dataset
    return build_dataset(cfg, demos_stage(cfg, root, progress), stage_dir(cfg, root, "dataset"), progress)


def train_stage(cfg: ExperimentConfig, root: Path, progress: bool = True) -> Path:
    """Train (resuming from last.pt if a previous attempt was killed); returns the checkpoint dir."""
    from mindmap.data.builder import load_meta
    from mindmap.data.dataset import KeyposeDataset
    from mindmap.train import train
    out = stage_dir(cfg, root, "train")
    if (out / DONE).is_file():
        return out
    data_dir = dataset_stage(cfg, root, progress)
    meta = load_meta(data_dir)
    out.mkdir(parents=True, exist_ok=True)
    if (data_dir / "pca.npz").is_file():  # the checkpoint carries its feature reduction with it
        shutil.copyfile(data_dir / "pca.npz", out / "pca.npz")
    start = time.perf_counter()
    summary = train(cfg, KeyposeDataset(data_dir, "train", cfg.train.val_fraction),
                    KeyposeDataset(data_dir, "val", cfg.train.val_fraction), out,
                    feature_dim=meta["feature_dim"], num_eef=meta["num_eef"], has_head=meta["has_head"],
                    workspace=tuple(meta["workspace"]))
    _write_json(out / DONE, {"wall_s": time.perf_counter() - start, "dataset": str(data_dir), **summary})
    return out


def eval_stage(cfg: ExperimentConfig, root: Path, progress: bool = True) -> dict:
    from mindmap.evaluate import evaluate
    out = stage_dir(cfg, root, "eval")
    if not (out / DONE).is_file():
        checkpoint = train_stage(cfg, root, progress)
        out.mkdir(parents=True, exist_ok=True)
        save_config(cfg, out)
        start = time.perf_counter()
        results = evaluate(cfg, "policy", checkpoint, out_csv=out / "episodes.csv", progress=progress)
        _write_json(out / DONE, {"wall_s": time.perf_counter() - start, "episodes": len(results),
                                 "successes": sum(r.success for r in results)})
    return json.loads((out / DONE).read_text())


def run_experiment(cfg: ExperimentConfig, root: Path, progress: bool = True) -> dict:
    """All four stages of one run; returns its runs.csv row."""
    evaluation = eval_stage(cfg, root, progress)
    training = json.loads((stage_dir(cfg, root, "train") / DONE).read_text())
    return {"task": cfg.task.name, "variant": cfg.variant, "seed": cfg.seed,
            "episodes": evaluation["episodes"], "successes": evaluation["successes"],
            "success_rate": evaluation["successes"] / max(evaluation["episodes"], 1),
            "train_time_s": round(training["wall_s"], 1), "eval_time_s": round(evaluation["wall_s"], 1),
            "config_hash": stage_hash(cfg, "eval"), "git_commit": _git_commit(), "status": "ok", "error": ""}


def run_job(cfg_json: str, root: str) -> dict:
    """Launcher entry point (picklable: plain strings in, a row out)."""
    return run_experiment(from_json(cfg_json), Path(root))


def failed_row(cfg: ExperimentConfig, error: BaseException) -> dict:
    last = traceback.format_exception_only(type(error), error)[-1].strip()
    return {"task": cfg.task.name, "variant": cfg.variant, "seed": cfg.seed, "episodes": 0, "successes": 0,
            "success_rate": 0.0, "train_time_s": 0.0, "eval_time_s": 0.0, "config_hash": stage_hash(cfg, "eval"),
            "git_commit": _git_commit(), "status": "failed", "error": last[:300]}
