"""Expert demonstrations of one task (CLI: `python -m mindmap.demos --task T --num N --out DIR`).

One HDF5 file per successful episode (mindmap.data.demo_file), named by seed and written atomically, so
a rerun resumes: finished seeds are not redone. Episode i tries seed demo_seed_offset + i; seeds whose
expert episode fails are listed in DIR/skipped.json and skipped on reruns; only successes count toward N.
Evaluation seeds (EvalConfig.seeds(): from 1,000,000) are above every seed this may try, by construction.
"""
from __future__ import annotations

import json
from pathlib import Path

from mindmap import console
from mindmap.atomic import atomic_write_text
from mindmap.checksums import damaged_files, write_manifest
from mindmap.config import ExperimentConfig, demo_seed_budget
from mindmap.data.demo_file import (episode_filename, episode_from_record, list_episodes, load_skipped, read_episode,
                                    write_episode)
from mindmap.errors import CorruptFileError
from mindmap.parallel import default_workers, episode_pool, in_order
from mindmap.tasks import get_task
from mindmap.tasks.executor import run_expert_episode



def damaged_demos(out_dir: Path) -> list[str]:
    """Demo files of a finished set that fail their MANIFEST.json checksums; a set from before manifests existed
    is read file by file instead, and gets a manifest when every file reads."""
    damaged = damaged_files(out_dir)
    if damaged is not None:
        return damaged
    damaged, names = [], []
    for path in list_episodes(out_dir):
        try:
            read_episode(path)
            names.append(path.name)
        except CorruptFileError:
            damaged.append(path.name)
    if not damaged:
        write_manifest(out_dir, names)
    return damaged


def _save_skipped(out_dir: Path, skipped: dict[str, str]) -> None:
    atomic_write_text(out_dir / "skipped.json", json.dumps(skipped, indent=1, sort_keys=True))


_ENV: dict = {}  # this process's task environment, built on its first episode


def _demo_job(job: tuple[ExperimentConfig, int, Path]):
    """(seed, episode or None, failure reason or None) for one (config, seed, file) job; None, None when the
    file is already there."""
    cfg, seed, path = job
    if path.exists():
        return seed, None, None
    spec = get_task(cfg.task.name)
    if "env" not in _ENV:
        _ENV["env"] = spec.make_env(cfg.task)  # built lazily: a fully resumed run never starts MuJoCo
    env = _ENV["env"]
    try:
        env.reset(seed)
        rec = run_expert_episode(env, spec.make_expert(env), cfg.task, record=True)
    except Exception as err:  # a physics blow-up on one seed must not end a long run
        env.close()
        del _ENV["env"]
        return seed, None, f"error: {type(err).__name__}: {err}"[:200]
    if not rec.success:
        return seed, None, rec.failure_reason or "failed"
    return seed, episode_from_record(rec, spec.num_eef, spec.has_head), None


def _close_env() -> None:
    if "env" in _ENV:
        _ENV.pop("env").close()


def generate_demos(cfg: ExperimentConfig, out_dir: str | Path, num: int | None = None,
                   progress: bool = True, workers: int | None = None) -> list[Path]:
    """Make sure `out_dir` holds `num` (default cfg.task.num_demos) successful demos; return their paths.

    `workers` processes (default: mindmap.parallel.default_workers()) run seeds at once; results are taken in
    seed order and only the first `num` successes are written, so the demo set is the one a single process makes."""
    from tqdm import tqdm


    out_dir = Path(out_dir)
    workers = workers or default_workers()  # a bad setting fails before anything is written
    out_dir.mkdir(parents=True, exist_ok=True)
    num = cfg.task.num_demos if num is None else int(num)
    skipped = load_skipped(out_dir)
    first = cfg.task.demo_seed_offset
    seeds = [s for s in range(first, first + demo_seed_budget(num)) if str(s) not in skipped]  # then it is broken
    done: list[Path] = []
    bar = tqdm(total=num, desc=f"demos {cfg.task.name}", unit="demo", disable=not console.show_progress(progress))
    pool = episode_pool(workers)
    try:
        jobs = ((cfg, seed, out_dir / episode_filename(seed)) for seed in seeds)
        for seed, episode, reason in in_order(pool, _demo_job, jobs, workers):
            if reason is not None:
                skipped[str(seed)] = reason
                _save_skipped(out_dir, skipped)
                bar.set_postfix(skipped=len(skipped))
                continue
            path = out_dir / episode_filename(seed)
            if episode is not None:
                write_episode(path, episode)
            done.append(path)
            bar.update(1)
            if len(done) >= num:
                break
    finally:
        bar.close()
        pool.shutdown(cancel_futures=True)  # seeds run ahead of the num-th success are dropped unwritten
        _close_env()
    if len(done) < num:
        raise RuntimeError(f"{cfg.task.name}: only {len(done)} of {num} demos after "
                           f"{demo_seed_budget(num)} seeds ({len(skipped)} failed, see skipped.json)")
    return done
