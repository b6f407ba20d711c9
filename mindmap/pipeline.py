"""One run = demos -> dataset -> train -> eval, each stage cached (mindmap.cache) and never redone once finished:
resume after a kill picks up at the first unfinished stage."""
from __future__ import annotations

import contextlib
import shutil
import time
from dataclasses import replace
from functools import lru_cache
from pathlib import Path

from mindmap import console
from mindmap.atomic import atomic_write_bytes
from mindmap.cache import DONE, read_done, stage_dir, stage_hash, stage_lock, write_json
from mindmap.checksums import write_manifest
from mindmap.config import ExperimentConfig
from mindmap.config_io import from_json, load_config, save_config
from mindmap.data.dataset import load_meta
from mindmap.device import device_name, prepare
from mindmap.distributed import current_world
from mindmap.report.store import RUNTIME_DEFAULTS, git_commit, run_row
from mindmap.stages.dataset import build_dataset
from mindmap.stages.demos import damaged_demos, generate_demos
from mindmap.stages.evaluate import evaluate, failure_counts
from mindmap.stages.train import launch, train_on


def demos_stage(cfg: ExperimentConfig, root: Path, progress: bool = True) -> Path:
    """The task's demos, made once; a finished set whose files no longer match their checksums (truncated,
    changed on disk) has those demos removed and made again, the same seeds in the same order."""
    out = stage_dir(cfg, root, "demos")
    with stage_lock(out):
        if (out / DONE).is_file():
            damaged = damaged_demos(out)
            for name in damaged:
                console.info(f"{out / name}: damaged on disk (checksum or read failed); rebuilding it")
                (out / name).unlink(missing_ok=True)
            if damaged:
                (out / DONE).unlink()
        if not (out / DONE).is_file():
            out.mkdir(parents=True, exist_ok=True)
            save_config(cfg, out)
            start = time.perf_counter()
            paths = generate_demos(cfg, out, progress=progress)  # resumable on its own: finished episodes are kept
            write_manifest(out, [p.name for p in paths])
            write_json(out / DONE, {"wall_s": time.perf_counter() - start, "git_commit": loaded_commit()})
    return out


def dataset_stage(cfg: ExperimentConfig, root: Path, progress: bool = True) -> Path:
    demos = demos_stage(cfg, root, progress)
    out = stage_dir(cfg, root, "dataset")
    with stage_lock(out):
        return build_dataset(cfg, demos, out, progress, provenance={"git_commit": loaded_commit()})


def train_stage(cfg: ExperimentConfig, root: Path, progress: bool = True) -> Path:
    """Train (resuming from last.pt if a previous attempt was killed); returns the checkpoint dir.

    With runtime.nproc_per_node > 1 the training runs under torchrun (mindmap.stages.train.launch). Inside a
    torchrun job (`torchrun -m mindmap.train`) every rank calls this: rank 0 holds the stage lock and writes DONE,
    the others wait on the dataset's lock for the dataset one of them builds and then train beside it."""
    out = stage_dir(cfg, root, "train")
    world = current_world()
    with stage_lock(out) if world.is_main else contextlib.nullcontext():
        if (out / DONE).is_file():  # trained before, or by another process while this one waited
            return out
        data_dir = dataset_stage(cfg, root, progress)
        out.mkdir(parents=True, exist_ok=True)
        if world.is_main and (data_dir / "pca.npz").is_file():  # the checkpoint carries its feature reduction
            shutil.copyfile(data_dir / "pca.npz", out / "pca.npz")
        if world.size == 1 and cfg.runtime.nproc_per_node > 1:
            summary = launch(cfg, data_dir, out)
        else:
            summary = train_on(cfg, data_dir, out, progress)
        if not world.is_main:
            return out
        if not (out / "best.pt").is_file():  # never a finished-looking stage without its checkpoint
            raise RuntimeError(f"{out}: training ended without writing best.pt ({summary})")
        # wall_s: the training's own time, summed over a killed attempt and its resume
        write_json(out / DONE, {"wall_s": summary["total_seconds"], "dataset": str(data_dir),
                                "git_commit": loaded_commit(), **summary})
    return out


ARCHIVED_FILES = ("episodes.csv", "config.json")  # what results/<sweep>/episodes/<run>/ keeps of a run
PROVENANCE = "stages.json"  # and, for runs made since it exists, each stage's directory, commit and time


@lru_cache(maxsize=1)
def loaded_commit() -> str:
    """results.git_commit() when this process first asked: a job asks as it starts, so later commits made while it
    runs (its code is already imported) do not relabel its rows."""
    return git_commit(Path(__file__).parent)


def eval_stage(cfg: ExperimentConfig, root: Path, progress: bool = True) -> dict:
    out = stage_dir(cfg, root, "eval")
    with stage_lock(out):
        if not (out / DONE).is_file():
            checkpoint = train_stage(cfg, root, progress)
            out.mkdir(parents=True, exist_ok=True)
            device = prepare(cfg.runtime)
            save_config(replace(cfg, runtime=replace(cfg.runtime, device=str(device))), out)  # as it runs
            start = time.perf_counter()
            results = evaluate(cfg, "policy", checkpoint, out_csv=out / "episodes.csv", progress=progress,
                               resume=True)  # a killed evaluation keeps its finished episodes
            # wall_s: the episodes' own time (with W workers, W episodes run at once); elapsed_s: this attempt's
            write_json(out / DONE, {"wall_s": sum(r.wall_s for r in results), "episodes": len(results),
                                     "successes": sum(r.success for r in results),
                                     "failures": failure_counts(results), "git_commit": loaded_commit(),
                                     "device": device_name(device), "eval_workers": cfg.runtime.eval_workers,
                                     "elapsed_s": time.perf_counter() - start})
    return read_done(out)


def training_chain(cfg: ExperimentConfig, root: Path) -> list[tuple[Path, dict]]:
    """(directory, DONE) of the run's training stage and of every earlier stage its weights started from
    (train.init_from, followed back), latest first; it stops at a stage no longer in the cache."""
    chain, directory = [], stage_dir(cfg, root, "train")
    while (directory / DONE).is_file():
        chain.append((directory, read_done(directory)))
        source = load_config(directory).train.init_from
        if not source:
            break
        directory = Path(source).parent if source.endswith(".pt") else Path(source)
    return chain


def provenance(cfg: ExperimentConfig, root: Path, evaluation: dict) -> dict:
    """Each stage of a finished run: its directory, the commit it ran on and its wall time (stages.json);
    `evaluation` is its eval stage's DONE marker."""
    def entry(directory: Path, done: dict) -> dict:
        return {"dir": directory.name, "git_commit": done.get("git_commit", "unknown"), "wall_s": done.get("wall_s")}
    dataset = stage_dir(cfg, root, "dataset")
    meta = load_meta(dataset) if (dataset / "meta.json").is_file() else {}
    demos = stage_dir(cfg, root, "demos")
    return {"demos": entry(demos, read_done(demos)) if (demos / DONE).is_file() else None,
            "dataset": entry(dataset, meta) if meta else None,
            "train": [entry(d, done) for d, done in training_chain(cfg, root)],
            "eval": entry(stage_dir(cfg, root, "eval"), evaluation)}


def run_experiment(cfg: ExperimentConfig, root: Path, progress: bool = True) -> dict:
    """All four stages of one run; returns its runs.csv row (train_time_s: summed over its training stages)."""
    evaluation = eval_stage(cfg, root, progress)
    stages = provenance(cfg, root, evaluation)
    write_json(stage_dir(cfg, root, "eval") / PROVENANCE, stages)
    train_time = sum(stage["wall_s"] or 0.0 for stage in stages["train"])
    # DONE markers from before these were recorded: what every such run was (cpu, one process)
    trained = {**RUNTIME_DEFAULTS, **read_done(stage_dir(cfg, root, "train"))}
    evaluated = {**RUNTIME_DEFAULTS, **evaluation}
    device = trained["device"]
    return run_row(cfg.task.name, cfg.variant, cfg.seed, split=cfg.eval.split, episodes=evaluation["episodes"],
                   device=device if evaluated["device"] == device else f"{device}, eval on {evaluated['device']}",
                   world_size=trained["world_size"], eval_workers=evaluated["eval_workers"],
                   successes=evaluation["successes"], train_time_s=round(train_time, 1),
                   eval_time_s=round(evaluation["wall_s"], 1), config_hash=stage_hash(cfg, "eval"),
                   # the commit the evaluation ran on, also when another sweep reuses the cached run
                   git_commit=evaluation.get("git_commit") or loaded_commit())


def archive_episodes(cfg: ExperimentConfig, root: Path, dest: Path) -> Path:
    """Copy a finished run's per-episode rows and config into `dest`/<eval dir name>/, so results/ keeps what
    failure tables are made from when the cache does not survive (a fresh machine starts with none)."""
    src = stage_dir(cfg, root, "eval")
    return copy_run_files(src, Path(dest) / src.name)


def copy_run_files(src: Path, target: Path) -> Path:
    """Copy a run's episodes.csv and config.json from `src` (an eval stage or an archive of one) into `target`."""
    target.mkdir(parents=True, exist_ok=True)
    for name in ARCHIVED_FILES:
        atomic_write_bytes(target / name, (src / name).read_bytes())
    if (src / PROVENANCE).is_file():
        atomic_write_bytes(target / PROVENANCE, (src / PROVENANCE).read_bytes())
    return target


def run_job(job: tuple[str, str, tuple[str, ...]]) -> dict:
    """Launcher entry point (picklable): (config JSON, cache root, earlier stages' config JSON) -> runs.csv row.
    The earlier stages (sweep --warm-start) are trained first, in order: each one's checkpoint is the next one's
    train.init_from, the last one's the run's."""
    cfg_json, root, earlier_json = job
    loaded_commit()  # the code this job runs is the tree as it starts
    for stage_json in earlier_json:
        train_stage(from_json(stage_json), Path(root))
    return run_experiment(from_json(cfg_json), Path(root))


def prepare_job(job: tuple[str, str]) -> str:
    """Launcher entry point of a data job (sweep on Slurm with data.* resources): (config JSON, cache root) ->
    the run's dataset directory, its demos made first; the run's own job then finds both finished."""
    cfg_json, root = job
    loaded_commit()
    return str(dataset_stage(from_json(cfg_json), Path(root)))


def failed_row(cfg: ExperimentConfig, error: BaseException) -> dict:
    return run_row(cfg.task.name, cfg.variant, cfg.seed, split=cfg.eval.split, config_hash=stage_hash(cfg, "eval"),
                   git_commit=loaded_commit(), error=error)
