"""The stage cache: what each stage's hash covers, where its directory is, its lock and its DONE marker.

A run is demos -> dataset -> train -> eval, each stage cached under <cache>/<stage>/<name>-<hash>. A hash names
exactly the config parts its stage depends on (STAGE_DEPENDENCIES), so demos are shared by every variant of a task,
datasets by variants with the same data settings, and a stage whose DONE marker exists is never redone.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

from mindmap.atomic import atomic_write_text
from mindmap.config import ExperimentConfig
from mindmap.config_io import to_dict
from mindmap.errors import ConfigError
from mindmap.locks import exclusive_lock
from mindmap.tasks import task_versions

DONE = "DONE.json"  # a stage directory is finished when this file exists

# Bumped when the map built from the same config changes (2: far pixels are no longer integrated),
# so datasets, checkpoints and evaluations made with an older map are rebuilt, not reused.
RECONSTRUCTION_VERSION = 2

# Which config parts each cached stage depends on: a stage's hash changes only when these do.
STAGE_DEPENDENCIES = {
    "demos": ("task",),
    # history length is stored; the PCA is fit on the training split
    "dataset": ("task", "reconstruction", "features", "model.history", "model.external_camera",
                "model.external_without_robot", "model.external_grid_scale", "train.val_fraction"),
    "train": ("task", "reconstruction", "features", "model", "diffusion.train_steps", "diffusion.position_schedule",
              "diffusion.rotation_schedule", "train", "seed"),  # the sampler only matters at evaluation
    "eval": ("task", "reconstruction", "features", "model", "diffusion", "train", "eval", "seed"),
}

# Fields added after runs were cached and published, with their defaults: a config that keeps the default
# hashes as before the field existed, so caches and runs.csv rows stay valid (add new fields here).
LATER_FIELDS = {"model.external_without_robot": False, "reconstruction.keep_decision_frames": False,
                "model.external_grid_scale": 1, "features.append_colour": False, "task.grasp_depth": 0.0,
                "eval.split": "test", "train.ema_decay": 0.0,
                "train.augment_shift": 0.0}


def later_fields_set(cfg: ExperimentConfig) -> list[str]:
    """The LATER_FIELDS keys ("section.field") whose value in cfg is not their default."""
    return [key for key, default in LATER_FIELDS.items()
            if getattr(getattr(cfg, key.split(".")[0]), key.split(".")[1]) != default]


def canonical_init_from(value: str) -> str:
    """train.init_from as it enters hashes: a checkpoint in a cache's train/ directory is named by that stage
    directory's own name (<task>-<variant>-s<seed>-<hash>) under the default cache runs/, as the published rows
    were, so the same experiment hashes alike wherever its cache lives; any other path is kept as given."""
    path, file = Path(value), None
    if path.suffix == ".pt":
        path, file = path.parent, path.name
    if not value or path.parent.name != "train":
        return value
    return "/".join(["runs", "train", path.name] + ([file] if file else []))


def stage_hash(cfg: ExperimentConfig, stage: str, length: int = 12, task_version: int | None = None,
               success_version: int | None = None) -> str:
    """Stable content hash of exactly the config parts `stage` depends on (see STAGE_DEPENDENCIES).

    task_version and success_version (default: the task spec's current ones) hash as an older version would
    have, which tells which versions an existing cache directory was made with."""
    if stage not in STAGE_DEPENDENCIES:
        raise ConfigError(f"unknown stage {stage!r}; expected one of {', '.join(STAGE_DEPENDENCIES)}")
    data = to_dict(cfg)
    data["train"]["init_from"] = canonical_init_from(data["train"]["init_from"])
    for key in LATER_FIELDS.keys() - set(later_fields_set(cfg)):  # at their default, they leave old hashes as they were
        section, name = key.split(".")
        del data[section][name]
    payload = {}
    for part in STAGE_DEPENDENCIES[stage]:  # a whole section, a top-level field, or section.field
        section, _, name = part.partition(".")
        if name and name not in data[section]:
            continue
        payload[part] = data[section][name] if name else data[section]
    if any(part.startswith("reconstruction") for part in STAGE_DEPENDENCIES[stage]):
        payload["reconstruction_version"] = RECONSTRUCTION_VERSION
    current_task, current_success = task_versions(cfg.task.name)
    version = current_task if task_version is None else task_version
    if "task" in STAGE_DEPENDENCIES[stage] and version != 1:
        payload["task_version"] = version
    success = current_success if success_version is None else success_version
    if stage == "eval" and success != 1:
        payload["success_version"] = success
    blob = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(f"{stage}:{blob}".encode()).hexdigest()[:length]


def run_dir_name(task: str, variant: str, seed: int, config_hash: str) -> str:
    """A run's train or eval directory name; under results/<sweep>/episodes/ the eval one, from its runs.csv row."""
    return f"{task}-{variant}-s{seed}-{config_hash}"


def stage_dir(cfg: ExperimentConfig, root: Path, stage: str) -> Path:
    if stage in ("demos", "dataset"):
        return Path(root) / stage / f"{cfg.task.name}-{stage_hash(cfg, stage)}"
    return Path(root) / stage / run_dir_name(cfg.task.name, cfg.variant, cfg.seed, stage_hash(cfg, stage))


def stage_lock(out: Path):
    """Exclusive lock on `<cache>/locks/<stage>-<name>.lock`: variants of a task share its demos and dataset,
    and a sweep started twice (--jobs, a resubmitted job) runs the same trainings and evaluations, so runs in
    parallel would otherwise write the same directory at once; the second one waits, then finds it finished.
    Taken in the order eval -> train -> dataset -> demos, so two runs never wait on each other. Kept out of the
    stage folders, which tools list."""
    locks = out.parent.parent / "locks"
    locks.mkdir(parents=True, exist_ok=True)
    return exclusive_lock(locks / f"{out.parent.name}-{out.name}.lock")


def write_json(path: Path, data: dict) -> None:
    atomic_write_text(path, json.dumps(data, indent=2))


def read_done(out: Path) -> dict:
    """The DONE marker of a finished stage directory."""
    return json.loads((out / DONE).read_text())
