"""Staged training (the published cpu protocol): a run trains the preset's iterations, then further stages each
warm-started from the one before (variants.warm_start_schedule); the row is the last stage's."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Mapping

from mindmap.cache import stage_dir
from mindmap.config import ExperimentConfig
from mindmap.config_io import load_config
from mindmap.errors import ConfigError
from mindmap.variants import build_config, warm_start_schedule


def warm_started(cfg: ExperimentConfig, iterations: int, cache: Path) -> ExperimentConfig:
    """The next stage of the published cpu protocol: `iterations` more, starting from `cfg`'s checkpoint
    (train.init_from: its weights only; fresh AdamW and LR schedule). The same config, so the same hash, as
    `--set train.iterations=N --set train.init_from=<cache>/train/<dir>`, which the earliest published rows ran with."""
    return replace(cfg, train=replace(cfg.train, iterations=iterations, init_from=str(stage_dir(cfg, cache, "train"))))


def training_stages(cfg: ExperimentConfig, warm_start: tuple[int, ...], cache: Path) -> list[ExperimentConfig]:
    """The configs a run trains, in order: [cfg], then one stage per warm_start entry, each warm-started from the
    one before (a run that already starts from a checkpoint is a later stage itself: [cfg])."""
    stages = [cfg]
    for iterations in () if cfg.train.init_from else warm_start:
        stages.append(warm_started(stages[-1], iterations, cache))
    return stages


def earlier_stage(cfg: ExperimentConfig, known: Mapping[str, ExperimentConfig] | None = None) -> ExperimentConfig | None:
    """The config whose checkpoint cfg.train.init_from names (a train dir, or a .pt in one): its config.json when the
    directory is there, else `known`'s config of that directory name (train dir name -> config, e.g. of the runs
    archived in results/) or the one of the protocol's own stages of cfg (training_stages from the preset's first
    stage) whose train hash names the directory, so a run copied to results/ keeps its history on a machine without
    the cache; None for a run from scratch, or when none does."""
    source = cfg.train.init_from
    if not source:
        return None
    directory = Path(source).parent if source.endswith(".pt") else Path(source)
    if (directory / "config.json").is_file():
        return load_config(directory)
    if known and directory.name in known:
        return known[directory.name]
    try:
        preset_iterations = build_config(cfg.task.name, cfg.variant, cfg.seed, cfg.preset).train.iterations
    except ConfigError:  # a variant registered by an --import this process did not load
        return None
    first = replace(cfg, train=replace(cfg.train, iterations=preset_iterations, init_from=""))
    cache = directory.parent.parent  # <cache>/train/<dir>
    stages = training_stages(first, warm_start_schedule(cfg.preset, cfg.task.name), cache)
    return next((c for c in stages if stage_dir(c, cache, "train").name == directory.name), None)


def warm_start_iterations(cfg: ExperimentConfig, known: Mapping[str, ExperimentConfig] | None = None) -> tuple[int, bool]:
    """Iterations of the earlier stages whose weights `cfg` starts from (earlier_stage, followed back stage by
    stage), and whether the whole chain was found: (0, True) for a run from scratch."""
    total = 0
    while cfg.train.init_from:
        cfg = earlier_stage(cfg, known)
        if cfg is None:
            return total, False
        total += cfg.train.iterations
    return total, True


def stage_schedule(warm_start: list[int] | None, preset: str, task: str) -> tuple[int, ...]:
    """The iterations of each warm-started stage after the first: --warm-start's (0 alone: none), or by default
    the preset's and task's (variants.warm_start_schedule)."""
    if warm_start is None:
        return warm_start_schedule(preset, task)
    if warm_start != [0] and min(warm_start) <= 0:
        raise ConfigError(f"--warm-start {' '.join(map(str, warm_start))}: expected iterations per stage "
                          "(positive numbers), or 0 alone for one stage")
    return tuple(n for n in warm_start if n)
