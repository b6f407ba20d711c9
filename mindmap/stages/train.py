"""Policy training: AdamW, linear LR decay, an optional weight average, validation, best/last checkpoints,
exact resume.

`train(...)` takes the config, the datasets and an output directory; `train_on` builds them from a dataset
directory, and `launch` runs train_on in runtime.nproc_per_node processes under torchrun, each rank started as
`python -m mindmap.stages.train REQUEST_JSON DATASET_DIR OUT_DIR`; mindmap.pipeline.train_stage calls one of the
two (CLI: python -m mindmap.train).

Determinism: batches are a pure function of (seed, iteration) (a fresh permutation per epoch),
diffusion noise comes from one torch.Generator saved in the checkpoint, validation uses its own
fixed-seed generator, so a run killed and resumed from last.pt continues bit for bit.
"""
from __future__ import annotations

import csv
import json
import os
import random
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import default_collate

from mindmap import console
from mindmap.atomic import atomic_write_csv, atomic_write_text
from mindmap.cache import stage_hash
from mindmap.config import ConfigError, ExperimentConfig
from mindmap.config_io import from_dict, load_config, save_config, to_dict, to_json
from mindmap.data.augment import draw_shifts, shift_scene
from mindmap.data.dataset import KeyposeDataset, load_meta
from mindmap.data.sample import PolicyShape
from mindmap.device import CPU, autocast, device_name, prepare, to_device
from mindmap.distributed import current_world, init_group, mean_over_ranks, run_torchrun
from mindmap.policy.checkpoint import build_policy, load_checkpoint, save_checkpoint
from mindmap.policy.ema import WeightAverage
from mindmap.policy.model import Policy, describe_parameters, parameter_count
from mindmap.reproducible import reproducible_numerics

LOG_FIELDS = ("iteration", "lr", "total", "pos", "rot", "closedness", "head_yaw", "val_total", "elapsed_s")


def batch_indices(seed: int, iteration: int, batch_size: int, num_samples: int) -> list[int]:
    """Indices of training batch `iteration`: consecutive slices of a per-epoch permutation."""
    indices = []
    position = iteration * batch_size
    while len(indices) < batch_size:
        epoch, offset = divmod(position, num_samples)
        perm = torch.randperm(num_samples, generator=torch.Generator().manual_seed(seed * 100_003 + epoch))
        take = perm[offset:offset + batch_size - len(indices)].tolist()
        indices += take
        position += len(take)
    return indices


def make_optimizer(policy: Policy, cfg: ExperimentConfig):
    """AdamW with weight decay on Linear weights only (no decay on biases, norms, embeddings)."""
    decay = {id(m.weight) for m in policy.modules() if isinstance(m, torch.nn.Linear)}
    params = [p for p in policy.parameters() if p.requires_grad]
    groups = [{"params": [p for p in params if id(p) in decay], "weight_decay": cfg.train.weight_decay},
              {"params": [p for p in params if id(p) not in decay], "weight_decay": 0.0}]
    optimizer = torch.optim.AdamW(groups, lr=cfg.train.lr)
    decay_iters = max(1.0, cfg.train.lr_decay_fraction * cfg.train.iterations)
    final = cfg.train.lr_final_scale
    scheduler = torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda i: 1.0 - (1.0 - final) * min(i / decay_iters, 1.0))
    return optimizer, scheduler


def _rng_state(noise_gen: torch.Generator) -> dict:
    return dict(torch=torch.get_rng_state(), python=random.getstate(), numpy=np.random.get_state(),
                noise=noise_gen.get_state())


def _restore_rng(state: dict, noise_gen: torch.Generator) -> None:
    torch.set_rng_state(state["torch"])
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    noise_gen.set_state(state["noise"])


@torch.no_grad()
def validate(policy: Policy, dataset, batch_size: int, seed: int, device: torch.device = CPU,
             precision: str = "fp32") -> float:
    """Mean total loss over `dataset` with fixed noise, so values compare across iterations."""
    if dataset is None or len(dataset) == 0:
        return float("nan")
    policy.eval()
    gen = torch.Generator().manual_seed(seed + 12345)
    total, count = 0.0, 0
    for start in range(0, len(dataset), batch_size):
        batch = default_collate([dataset[i] for i in range(start, min(start + batch_size, len(dataset)))])
        n = batch["target_pos"].shape[0]
        with autocast(device, precision):
            total += policy.compute_loss(to_device(batch, device), gen)["total"].item() * n
        count += n
    policy.train()
    return total / count


def _truncate_log(path: Path, iteration: int) -> None:
    """After a resume, drop log rows newer than the checkpoint (they will be redone)."""
    if not path.exists():
        return
    with path.open() as f:
        rows = [r for r in csv.DictReader(f) if int(r["iteration"]) <= iteration]
    atomic_write_csv(path, LOG_FIELDS, rows)  # a kill mid-rewrite must not lose the rows before the checkpoint


def train(cfg: ExperimentConfig, train_set, val_set, out_dir, shape: PolicyShape, callback=None,
          progress: bool = True) -> dict:
    """Train (or resume from out_dir/last.pt) the policy of `cfg`; returns summary figures.

    On runtime.device; under torchrun (WORLD_SIZE > 1) with DistributedDataParallel: rank r trains on rows
    [r B/W, (r+1) B/W) of every global batch of B = train.batch_size and of its noise, gradients are averaged, so
    a step is one process's step on the whole batch up to float sums; rank 0 alone validates and writes.
    Datasets yield single samples in the mindmap/data/sample.py schema. workspace is the task box
    (xmin, ymin, zmin, xmax, ymax, zmax) in world metres. `callback(iteration, losses)` runs
    after every optimiser step (the tests use it to simulate a kill). Writes out_dir/{best.pt,
    last.pt, config.json, log.csv}. With train.ema_decay > 0, validation and both checkpoints' `model` are the
    weights' moving average (what evaluation loads); last.pt also holds the live weights to resume from.
    """
    from tqdm import tqdm

    out = Path(out_dir)
    world = current_world()
    total_iters, bs = cfg.train.iterations, cfg.train.batch_size
    if bs % world.size:
        raise ConfigError(f"train.batch_size={bs}: expected a multiple of the {world.size} training processes")
    share = bs // world.size
    device = prepare(cfg.runtime, world.local_rank, world.size)
    out.mkdir(parents=True, exist_ok=True)
    init_group(world, device)
    threads = cfg.train.num_threads
    reproducible_numerics(max(1, threads // world.size) if device.type == "cpu" else threads)  # ranks share a CPU
    torch.manual_seed(cfg.seed)
    policy = build_policy(cfg, shape).to(device)
    optimizer, scheduler = make_optimizer(policy, cfg)
    noise_gen = torch.Generator().manual_seed(cfg.seed + 1)
    meta = shape.as_meta()
    iteration, best_val, best_iteration, elapsed_before = 0, float("inf"), -1, 0.0
    log_path = out / "log.csv"
    state = None
    if (out / "last.pt").exists():
        state = load_checkpoint(out / "last.pt")
        # only what training depends on must match (eval-only fields, e.g. the sampler, may differ)
        if stage_hash(from_dict(state["config"]), "train") != stage_hash(cfg, "train") or \
                PolicyShape.from_meta(state["meta"]) != shape:
            raise ConfigError(f"{out / 'last.pt'} was written by a different config; use another --out")
        policy.load_state_dict(state.get("live_model", state["model"]))  # "model" is the average under EMA
        optimizer.load_state_dict(state["optimizer"])
        scheduler.load_state_dict(state["scheduler"])
        _restore_rng(state["rng"], noise_gen)
        iteration, best_val, best_iteration = state["iteration"], state["best_val"], state["best_iteration"]
        elapsed_before = state["elapsed_s"]
        if world.is_main:
            _truncate_log(log_path, iteration)
            console.info(f"resuming from {out / 'last.pt'} at iteration {iteration}")
    elif cfg.train.init_from:
        init_weights(policy, Path(cfg.train.init_from), shape)
    average = WeightAverage(policy, cfg.train.ema_decay) if cfg.train.ema_decay else None
    if average is not None and state is not None:
        average.average.load_state_dict(state["model"])
        average.updates = state["ema_updates"]
    evaluated = average.average if average is not None else policy  # what validation, best.pt and last.pt hold
    model = DistributedDataParallel(policy, device_ids=[device] if device.type == "cuda" else None) \
        if world.size > 1 else policy
    as_run = replace(cfg, runtime=replace(cfg.runtime, device=str(device), nproc_per_node=world.size))  # as it ran
    if world.is_main:
        save_config(as_run, out)
        console.info(describe_parameters(policy) + f" on {device_name(device)}, {world.size} process(es)")

    def checkpoint(path: Path, full: bool):
        state = dict(model=evaluated.state_dict(), config=to_dict(as_run), meta=meta, iteration=iteration,
                     best_val=best_val, best_iteration=best_iteration, elapsed_s=elapsed_before + time.time() - start)
        if full:
            state.update(optimizer=optimizer.state_dict(), scheduler=scheduler.state_dict(), rng=_rng_state(noise_gen))
            if average is not None:
                state.update(live_model=policy.state_dict(), ema_updates=average.updates)
        save_checkpoint(state, path)

    start = time.time()
    log_file = log_path.open("a", newline="") if world.is_main else open(os.devnull, "w")
    writer = csv.DictWriter(log_file, LOG_FIELDS, lineterminator="\n")  # the line ends atomic_write_csv uses
    if world.is_main and log_file.tell() == 0:
        writer.writeheader()
    losses, val, ran, resumed_at = {}, float("nan"), 0, iteration
    bar = tqdm(total=total_iters, initial=iteration, dynamic_ncols=True, desc="train",
               disable=not (world.is_main and console.show_progress(progress)))
    policy.train()
    rows = slice(world.rank * share, (world.rank + 1) * share)  # this rank's rows of each global batch
    try:
        while iteration < total_iters:
            idx = batch_indices(cfg.seed, iteration, bs, len(train_set))[rows]
            batch = to_device(default_collate([train_set[i] for i in idx]), device)
            noise = {k: v[rows] for k, v in policy.draw_training_noise(bs, noise_gen).items()}
            if cfg.train.augment_shift:  # drawn after the noise, so runs without it draw what they always drew
                batch = shift_scene(batch, draw_shifts(bs, cfg.train.augment_shift, noise_gen)[rows])
            with autocast(device, cfg.runtime.precision):
                losses = model(batch, noise)
            optimizer.zero_grad(set_to_none=True)
            losses["total"].backward()
            optimizer.step()
            if average is not None:
                average.update(policy)
            lr = scheduler.get_last_lr()[0]
            scheduler.step()
            iteration += 1
            losses = mean_over_ranks(losses, world)
            row = {k: f"{v.item():.6g}" for k, v in losses.items()}
            val = float("nan")
            if world.is_main and (iteration % cfg.train.val_every == 0 or iteration == total_iters):
                val = validate(evaluated, val_set, bs, cfg.seed, device, cfg.runtime.precision)
                if not val >= best_val or best_iteration < 0:  # NaN (no validation set): keep the latest
                    best_val, best_iteration = val, iteration
                    checkpoint(out / "best.pt", full=False)
                checkpoint(out / "last.pt", full=True)
                row["val_total"] = f"{val:.6g}"
            writer.writerow(dict(row, iteration=iteration, lr=f"{lr:.6g}",
                                 elapsed_s=f"{elapsed_before + time.time() - start:.1f}"))
            ran += 1
            bar.update(1)
            bar.set_postfix(loss=f"{losses['total'].item():.3f}", best_val=f"{best_val:.3f}")
            if callback is not None:
                callback(iteration, losses)
    finally:
        bar.close()
        log_file.close()
    seconds = time.time() - start
    return dict(iterations=iteration, best_val_loss=best_val, best_iteration=best_iteration,
                device=device_name(device), precision=cfg.runtime.precision, world_size=world.size,
                final_train_loss=losses["total"].item() if losses else float("nan"),
                final_val_loss=val, seconds=seconds, it_per_s=ran / seconds if seconds > 0 else float("nan"),
                total_seconds=elapsed_before + seconds,  # with the attempts before a resume
                resumed_at=resumed_at,  # the iteration of last.pt this attempt resumed from (0: a fresh start)
                num_parameters=parameter_count(policy))


def init_weights(policy: Policy, source: Path, shape: PolicyShape) -> None:
    """Load the model weights of `source` (a checkpoint dir's best.pt, or a .pt file) into `policy`."""
    path = source / "best.pt" if source.is_dir() else source
    if not path.is_file():
        raise ConfigError(f"train.init_from={str(source)!r}: no checkpoint there (expected a dir with best.pt or a .pt)")
    state = load_checkpoint(path)
    if PolicyShape.from_meta(state["meta"]) != shape:
        raise ConfigError(f"train.init_from={str(source)!r}: trained for {state['meta']}, this run needs {shape.as_meta()}")
    try:
        policy.load_state_dict(state["model"])
    except RuntimeError as error:
        raise ConfigError(f"train.init_from={str(source)!r}: a different model architecture ({error})") from None
    console.info(f"initialised from {path} (trained {state['iteration']} iterations)")


SUMMARY = "train_summary.json"  # rank 0's summary for the launching process; removed once read


def train_on(cfg: ExperimentConfig, data_dir: Path, out: Path, progress: bool = True) -> dict:
    """train() on the dataset in `data_dir` (its train and validation episodes) into `out`."""
    return train(cfg, KeyposeDataset(data_dir, "train", cfg.train.val_fraction),
                 KeyposeDataset(data_dir, "val", cfg.train.val_fraction), out,
                 PolicyShape.from_meta(load_meta(data_dir)), progress=progress)


def launch(cfg: ExperimentConfig, data_dir: Path, out: Path) -> dict:
    """train_on in cfg.runtime.nproc_per_node processes under torchrun; returns rank 0's summary."""
    prepare(cfg.runtime, 0, cfg.runtime.nproc_per_node)  # a device the ranks cannot share fails here, by name
    request = out / "train_request.json"  # the config as the ranks read it (a command line would be too long)
    atomic_write_text(request, to_json(cfg))
    (out / SUMMARY).unlink(missing_ok=True)
    run_torchrun(cfg.runtime.nproc_per_node, __name__, [str(request), str(data_dir), str(out)])
    summary = json.loads((out / SUMMARY).read_text())
    (out / SUMMARY).unlink()
    request.unlink()
    return summary


def main(argv: list[str]) -> int:
    request, data_dir, out = (Path(a) for a in argv)
    summary = train_on(load_config(request), data_dir, out)
    if current_world().is_main:
        atomic_write_text(out / SUMMARY, json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
