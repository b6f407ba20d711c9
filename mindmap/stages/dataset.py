"""Dataset builder: demos -> per-timestamp samples (RGB-D tokens, featurized reconstruction, history,
next keypose), cached under a directory named by the dataset stage hash.

Layout of a finished dataset directory:
    config.json          the run config that built it (only the dataset-stage fields matter)
    meta.json            feature_dim, num_eef, has_head, workspace, episodes, timings, bytes per sample
    pca.npz              the PCA fitted on training frames (only when features.dim > 0)
    episode_<seed>.npz   all samples of one demo, float16 tokens, compressed
    MANIFEST.json        every file's size and crc32; written last, so its presence means complete
A build goes into `<dir>.partial/` and is renamed when complete; finished episodes in a partial
build survive a kill and are not redone.
"""
from __future__ import annotations

import io
import json
import os
import shutil
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mindmap import console
from mindmap.atomic import atomic_write_bytes
from mindmap.checksums import damaged_files, write_manifest
from mindmap.config import ExperimentConfig
from mindmap.config_io import save_config
from mindmap.data.dataset import split_episodes
from mindmap.data.demo_file import list_episodes, read_episode, read_seed
from mindmap.data.tokens import TokenBuilder, history_indices, keypose_arrays, token_feature_dim
from mindmap.features import make_extractor
from mindmap.features.pca import PCA
from mindmap.features.pca import fit as fit_pca
from mindmap.parallel import default_workers, episode_pool, in_order
from mindmap.reproducible import reproducible_numerics
from mindmap.tasks import get_task

FLOAT16_KEYS = ("rgbd_xyz", "rgbd_feat", "mesh_xyz", "mesh_feat", "ext_xyz", "ext_feat")


def is_complete(directory: Path) -> bool:
    """True when the manifest exists and every listed file has its recorded size and crc32."""
    return damaged_files(directory) == []


def _save_npz(path: Path, arrays: dict) -> None:
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    atomic_write_bytes(path, buffer.getvalue())


def _fit_pca(cfg: ExperimentConfig, pool, workers: int, demo_paths: list[Path]) -> PCA:
    """PCA on ego frames of training episodes only (every 4th frame: enough rows, a quarter of the cost)."""
    seeds = [read_seed(p) for p in demo_paths]
    train_seeds, _ = split_episodes(seeds, cfg.train.val_fraction)
    train_paths = [path for path, seed in zip(demo_paths, seeds) if seed in train_seeds]
    return fit_pca(np.concatenate(list(in_order(pool, _pca_rows_job, train_paths, workers))), cfg.features.dim)


def build_episode_samples(cfg: ExperimentConfig, builder: TokenBuilder, ep, timings: dict) -> dict:
    """Replay one demo in time order through the extractor and a fresh FeatureTSDF; a sample every
    `sample_stride` frames (and, with keep_decision_frames, on every frame a keypose was reached) uses
    only frames at or before it (no leakage from the future)."""
    builder.reset()
    t0 = time.perf_counter()
    ego_feats = builder.features(ep.ego.rgb)  # every frame is integrated, so every frame is extracted
    timings["extract"] += time.perf_counter() - t0
    keyposes = keypose_arrays(ep.kp_pos, ep.kp_quat, ep.kp_closedness, ep.kp_head_yaw)
    stride = cfg.reconstruction.sample_stride
    decisions = set(ep.reached_frame.tolist()) if cfg.reconstruction.keep_decision_frames else set()
    samples: dict[str, list] = {}
    for t in range(len(ep.ego.rgb)):
        t0 = time.perf_counter()
        builder.integrate(ep.ego.rgb[t], ep.ego.depth[t], ep.ego.intrinsics[t], ep.ego.cam_to_world[t],
                          ep.ego.robot_mask[t], ego_feats[t])
        timings["integrate"] += time.perf_counter() - t0
        indices = history_indices(ep.reached_frame, t, cfg.model.history)
        if (t % stride and t not in decisions) or indices is None:
            continue
        history, target = indices
        t0 = time.perf_counter()
        rng = np.random.default_rng([ep.seed, t])  # the vertex subsample is reproducible per frame
        tokens = {"mesh": builder.mesh_tokens(rng)}
        timings["vertices"] += time.perf_counter() - t0
        tokens["rgbd"] = builder.camera_tokens(ep.ego.depth[t], ep.ego.intrinsics[t], ep.ego.cam_to_world[t],
                                               ego_feats[t])
        if cfg.model.external_camera:
            t0 = time.perf_counter()
            tokens["ext"] = builder.external_tokens(ep.external.rgb[t], ep.external.depth[t], ep.external.intrinsics[t],
                                                    ep.external.cam_to_world[t], ep.external.robot_mask[t])
            timings["extract"] += time.perf_counter() - t0  # the VFM dominates the external tokens
        row = {"frame": np.int32(t)}
        for stream, (xyz, feat, mask) in tokens.items():
            row.update({f"{stream}_xyz": xyz, f"{stream}_feat": feat, f"{stream}_mask": mask})
        for key, value in keyposes.items():
            row[f"history_{key}"] = value[history]
            row[f"target_{key}"] = value[target]
        for key, value in row.items():
            samples.setdefault(key, []).append(value)
    return {k: np.stack(v).astype(np.float16) if k in FLOAT16_KEYS else np.stack(v) for k, v in samples.items()}


TIMINGS = ("extract", "integrate", "vertices", "write")
_WORKER: dict = {}  # this process's config and TokenBuilders, without and with the PCA


def _init_worker(cfg: ExperimentConfig) -> None:
    reproducible_numerics()  # each process alike, so an episode's samples do not depend on who built it
    _WORKER.clear()  # a single-process build runs here, in a process that may have built another dataset
    _WORKER.update(cfg=cfg, plain=TokenBuilder(cfg, get_task(cfg.task.name)))


def _pca_rows_job(path: Path) -> np.ndarray:
    """The full-width features of every 4th ego frame of one demo, (pixels, C)."""
    feats = _WORKER["plain"].extractor.extract(read_episode(path).ego.rgb[::4])
    return feats.reshape(-1, feats.shape[-1])


def _episode_job(job: tuple[Path, Path, Path | None]) -> tuple[int, int, dict]:
    """Write one demo's samples into the partial directory unless they are there; returns (seed, frames, timings)."""
    path, partial, pca_path = job
    if "builder" not in _WORKER:  # the PCA exists once the episodes start
        cfg = _WORKER["cfg"]
        plain = _WORKER["plain"]
        _WORKER["builder"] = TokenBuilder(cfg, plain.spec, PCA.load(pca_path), plain.extractor) if pca_path else plain
    timings = dict.fromkeys(TIMINGS, 0.0)
    ep = read_episode(path)
    target = partial / f"episode_{ep.seed:07d}.npz"
    if not target.is_file():
        arrays = build_episode_samples(_WORKER["cfg"], _WORKER["builder"], ep, timings)
        t0 = time.perf_counter()
        _save_npz(target, arrays)
        timings["write"] += time.perf_counter() - t0
    return ep.seed, len(ep.ego.rgb), timings


def build_dataset(cfg: ExperimentConfig, demo_dir: Path, out_dir: Path, progress: bool = True,
                  workers: int | None = None, provenance: dict | None = None) -> Path:
    """Build (or reuse) the dataset of `cfg` from the demos in `demo_dir` into `out_dir`.

    Episodes are independent, so `workers` processes (default: mindmap.parallel.default_workers()) build them at
    once, with the same samples for any worker count."""
    out_dir, workers = Path(out_dir), workers or default_workers()  # a bad setting fails before anything is written
    if is_complete(out_dir):
        return out_dir
    if out_dir.exists():  # corrupt or partial final directory: never trust it
        shutil.rmtree(out_dir)
    partial = out_dir.with_name(out_dir.name + ".partial")
    partial.mkdir(parents=True, exist_ok=True)
    save_config(cfg, partial)
    reproducible_numerics()  # features and their PCA independent of heap and import order (torch threads: as set)
    spec = get_task(cfg.task.name)
    demo_paths = list_episodes(demo_dir)
    if not demo_paths:
        raise FileNotFoundError(f"no demonstration files in {demo_dir}")
    # here, not in a worker: a bad features config then fails with its own message, not a broken pool's
    extractor_dim = make_extractor(cfg.features).dim
    pca_path = partial / "pca.npz" if 0 < cfg.features.dim < extractor_dim else None
    workers = min(workers, len(demo_paths))
    pool = episode_pool(workers, _init_worker, (cfg,))
    timings, episodes, frames, fit_s = dict.fromkeys(TIMINGS, 0.0), [], 0, 0.0
    try:
        if pca_path and not pca_path.is_file():  # a resumed build reuses the PCA its episodes were made with
            t0 = time.perf_counter()
            _fit_pca(cfg, pool, workers, demo_paths).save(pca_path)
            fit_s = time.perf_counter() - t0
        start = time.perf_counter()
        jobs = ((path, partial, pca_path) for path in demo_paths)
        results = in_order(pool, _episode_job, jobs, workers)
        for seed, n_frames, times in tqdm(results, total=len(demo_paths), desc=f"dataset {cfg.task.name}",
                                          disable=not console.show_progress(progress)):
            episodes.append(seed)
            frames += n_frames
            timings = {k: timings[k] + times[k] for k in TIMINGS}  # CPU seconds summed over workers
    finally:
        pool.shutdown(cancel_futures=True)
    num_samples = 0
    for seed in episodes:
        with np.load(partial / f"episode_{seed:07d}.npz") as data:
            num_samples += len(data["frame"])
    data_bytes = sum(p.stat().st_size for p in partial.glob("episode_*.npz"))
    wall = time.perf_counter() - start
    feature_dim = token_feature_dim(cfg.features, cfg.features.dim if pca_path else extractor_dim)
    meta = {"task": cfg.task.name, "feature_dim": feature_dim,
            "num_eef": spec.num_eef, "has_head": spec.has_head, "workspace": list(spec.workspace), "episodes": episodes,
            "num_samples": num_samples, "bytes_per_sample": data_bytes / max(num_samples, 1),
            "frames": frames, "wall_s": wall, "frames_per_s": frames / max(wall, 1e-9),
            "timings_s": timings, "pca_fit_s": fit_s, "workers": workers, "external_camera": cfg.model.external_camera,
            **(provenance or {})}  # e.g. the commit that built it
    (partial / "meta.json").write_text(json.dumps(meta, indent=2))
    write_manifest(partial)
    os.replace(partial, out_dir)
    return out_dir
