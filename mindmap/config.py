"""Experiment configuration: one frozen dataclass per stage, typed overrides, JSON, stage hashes.

Units: metres, seconds, radians unless a field name says otherwise.
"""
from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import typing
from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import ClassVar, Literal

from mindmap.atomic import atomic_write_text
from mindmap.errors import ConfigError


@dataclass(frozen=True)
class Range:
    """The values a number field allows: low <= value (low < value when low_open) and value <= high."""
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    integer: bool = False

    def allows(self, value) -> bool:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or (self.integer and not isinstance(value, int)):
            return False
        if value != value or value in (float("inf"), float("-inf")):
            return False
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        return self.high is None or value <= self.high

    def __str__(self) -> str:
        kind = "a whole number" if self.integer else "a number"
        if self.low is not None and self.high is not None:
            return f"{kind} in {'(' if self.low_open else '['}{self.low:g}, {self.high:g}]"
        if self.low is not None:
            return f"{kind} {'>' if self.low_open else '>='} {self.low:g}"
        return f"{kind} <= {self.high:g}" if self.high is not None else kind


def count(low: int = 1) -> Range:
    return Range(low=low, integer=True)


POSITIVE = Range(low=0, low_open=True)
FRACTION = Range(low=0, high=1)                  # [0, 1]
OPEN_FRACTION = Range(low=0, high=1, low_open=True)  # (0, 1]


def check_ranges(obj) -> None:
    """ConfigError naming `section.field`, its value and the allowed range, for the first field out of range."""
    for name, allowed in obj.RANGES.items():
        value = getattr(obj, name)
        if not allowed.allows(value):
            raise ConfigError(f"{obj.SECTION}.{name}={value!r}: expected {allowed}")


@dataclass(frozen=True)
class TaskConfig:
    name: str = "cube_stacking"
    num_demos: int = 100              # successful expert demonstrations to record
    demo_seed_offset: int = 0         # demo episode i uses seed demo_seed_offset + i
    image_size: int = 128             # ego (and external) camera H = W in pixels
    record_every: int = 1             # record one frame every this many control steps (paper: every)
    max_steps: int = 500              # expert episode cap in control steps
    keypose_timeout: int = 40         # control steps before a keypose counts as reached anyway
    # humanoid side grasps (drill_in_box, stick_in_bin): the expert's pick slides this much further in along the
    # palm normal, metres (drill_in_box's default is in TASK_DEFAULTS)
    grasp_depth: float = 0.0

    SECTION: ClassVar[str] = "task"
    RANGES: ClassVar[dict] = {"num_demos": count(1), "demo_seed_offset": count(0), "image_size": count(8),
                             "record_every": count(1), "max_steps": count(1), "keypose_timeout": count(1),
                             "grasp_depth": Range(-0.1, 0.1)}

    def __post_init__(self):
        check_ranges(self)


@dataclass(frozen=True)
class ReconstructionConfig:
    voxel_size: float = 0.01          # metres
    truncation_voxels: int = 4        # truncation band = truncation_voxels * voxel_size
    blend_alpha: float = 1.0          # f <- alpha * measured + (1 - alpha) * f
    depth_min: float = 0.1            # metres; nearer pixels (gripper fingers) are dropped
    depth_max: float = 3.0            # metres
    feature_dtype: Literal["float16", "float32"] = "float16"
    crop_to_workspace: bool = True
    num_vertices: int = 2048          # reconstruction tokens sampled per timestamp
    sample_stride: int = 1            # dataset: a sample every this many recorded frames
    # ... plus every frame on which a keypose was reached: the states a closed-loop policy decides in
    # (with stride 2, 65 % of stick_in_bin's decision frames were never trained on; results/ANALYSIS.md)
    keep_decision_frames: bool = False

    SECTION: ClassVar[str] = "reconstruction"
    RANGES: ClassVar[dict] = {"voxel_size": Range(0, 1, low_open=True), "truncation_voxels": count(1),
                             "blend_alpha": OPEN_FRACTION, "depth_min": Range(0), "depth_max": POSITIVE,
                             "num_vertices": count(1), "sample_stride": count(1)}

    def __post_init__(self):
        check_ranges(self)
        if self.depth_max <= self.depth_min:
            raise ConfigError(f"reconstruction.depth_max={self.depth_max}: expected more than depth_min={self.depth_min}")


@dataclass(frozen=True)
class FeaturesConfig:
    extractor: Literal["dinov2_vits14", "rgb", "radio"] = "dinov2_vits14"
    input_size: int = 224             # pixels fed to the VFM (a multiple of its patch size)
    dim: int = 0                      # PCA channels before fusion; 0 keeps full features
    batch_size: int = 16
    append_colour: bool = False       # add each feature cell's mean RGB after the PCA (DINOv2 is colour-jitter trained)

    SECTION: ClassVar[str] = "features"
    RANGES: ClassVar[dict] = {"input_size": count(1), "dim": count(0), "batch_size": count(1)}

    def __post_init__(self):
        check_ranges(self)


@dataclass(frozen=True)
class ModelConfig:
    inputs: Literal["rgbd", "mesh", "rgbd_and_mesh"] = "rgbd_and_mesh"
    external_camera: bool = False     # privileged_camera: add the external camera's RGB-D tokens
    external_without_robot: bool = False  # drop external tokens whose cell shows the robot (no arm shortcut)
    external_grid_scale: int = 1      # external token grid in multiples of the ego's (VFM input scale x input_size)
    embedding_dim: int = 120
    num_heads: int = 8
    history: int = 3                  # K past keyposes as proprioception
    num_history_layers: int = 3       # gripper-history cross-attention layers
    num_cross_layers: int = 2         # action -> context cross-attention layers
    num_self_layers: int = 4          # self-attention over action + sampled context
    fps_ratio: float = 0.2            # farthest point sampling keeps this fraction of context
    num_branch_layers: int = 2        # self-attention layers in each of the position and rotation branches

    SECTION: ClassVar[str] = "model"
    RANGES: ClassVar[dict] = {"external_grid_scale": count(1), "embedding_dim": count(1), "num_heads": count(1),
                             "history": count(1), "num_history_layers": count(0), "num_cross_layers": count(0),
                             "num_self_layers": count(0), "fps_ratio": OPEN_FRACTION, "num_branch_layers": count(0)}

    def __post_init__(self):
        check_ranges(self)
        if self.embedding_dim % self.num_heads:
            raise ConfigError(f"model.embedding_dim={self.embedding_dim}: expected a multiple of model.num_heads={self.num_heads}")


@dataclass(frozen=True)
class DiffusionConfig:
    train_steps: int = 100
    inference_steps: int = 100
    sampler: Literal["ddpm", "ddim"] = "ddpm"
    position_schedule: Literal["scaled_linear", "linear", "squaredcos_cap_v2"] = "scaled_linear"
    rotation_schedule: Literal["scaled_linear", "linear", "squaredcos_cap_v2"] = "squaredcos_cap_v2"

    SECTION: ClassVar[str] = "diffusion"
    RANGES: ClassVar[dict] = {"train_steps": count(1), "inference_steps": count(1)}

    def __post_init__(self):
        check_ranges(self)
        if self.inference_steps > self.train_steps:
            raise ConfigError(f"diffusion.inference_steps={self.inference_steps}: expected at most "
                              f"diffusion.train_steps={self.train_steps}")


@dataclass(frozen=True)
class TrainConfig:
    iterations: int = 100_000
    batch_size: int = 32
    lr: float = 1e-4
    weight_decay: float = 5e-4
    lr_decay_fraction: float = 0.75   # linear decay to lr_final_scale over this share of iterations
    lr_final_scale: float = 0.5
    val_every: int = 1000
    val_fraction: float = 0.1         # share of episodes held out for validation
    num_threads: int = 2
    init_from: str = ""               # checkpoint dir (its best.pt) or .pt file whose weights start training;
                                      # the optimiser and LR schedule start fresh ("train further")

    SECTION: ClassVar[str] = "train"
    RANGES: ClassVar[dict] = {"iterations": count(1), "batch_size": count(1), "lr": POSITIVE, "weight_decay": Range(0),
                             "lr_decay_fraction": FRACTION, "lr_final_scale": FRACTION, "val_every": count(1),
                             "val_fraction": Range(0, 0.9), "num_threads": count(1)}

    def __post_init__(self):
        check_ranges(self)


@dataclass(frozen=True)
class EvalConfig:
    episodes: int = 100
    seed_offset: int = 1_000_000      # eval seeds start here: disjoint from demo seeds by construction
    integrate_every: int = 1          # integrate the ego frame every k control steps (match record_every)
    max_steps: int = 500              # closed-loop episode cap in control steps

    SECTION: ClassVar[str] = "eval"
    RANGES: ClassVar[dict] = {"episodes": count(1), "seed_offset": count(0), "integrate_every": count(1),
                             "max_steps": count(1)}

    def __post_init__(self):
        check_ranges(self)


@dataclass(frozen=True)
class ExperimentConfig:
    task: TaskConfig = field(default_factory=TaskConfig)
    reconstruction: ReconstructionConfig = field(default_factory=ReconstructionConfig)
    features: FeaturesConfig = field(default_factory=FeaturesConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    seed: int = 0
    variant: str = "mindmap"
    preset: str = "paper"

    def __post_init__(self):
        if not count(0).allows(self.seed):
            raise ConfigError(f"seed={self.seed!r}: expected {count(0)}")


SECTIONS = ("task", "reconstruction", "features", "model", "diffusion", "train", "eval")

# Bumped when the map built from the same config changes (2: far pixels are no longer integrated),
# so datasets, checkpoints and evaluations made with an older map are rebuilt, not reused.
RECONSTRUCTION_VERSION = 2

# Bumped per task when its scene, physics or expert changes, so its demos and everything built from them
# are remade. A task absent here is version 1 and adds nothing to the hash (caches made before this existed stay valid).
TASK_VERSIONS: dict[str, int] = {"drill_in_box": 2,    # 2: the drill is released 3 cm above the box floor
                                  "cube_stacking": 2,  # 2: a cube is released 12 mm above the stack
                                  "stick_in_bin": 2}   # 2: the pick aims 2.5 cm behind the stick's axis

# Per task, TaskConfig values other than the dataclass defaults (which saved configs without the field load with).
# drill_in_box: its v2 expert grasp fails 8 of 8 seeds 2 cm short of it and the policies close 1.4-2.1 cm short;
# 2.5 cm deeper it holds from 2 cm short to 2 cm deeper (results/grasp_tolerance/drill_in_box-*palm_normal.md).
# Table 1's drill rows use it since session 26 (results/ANALYSIS.md); `--set task.grasp_depth=0` is the v2 grasp.
TASK_DEFAULTS: dict[str, dict] = {"drill_in_box": {"grasp_depth": 0.025}}

# Bumped per task when its success rule changes: only evaluations are redone (demos, datasets and checkpoints
# keep their hashes, since the experts' demos end with the hands open either way). Absent = version 1.
SUCCESS_VERSIONS: dict[str, int] = {"drill_in_box": 2,  # 2: a hand commanded closed and touching the object
                                    "stick_in_bin": 2}  # holds it too (robosuite's grasp check misses GR1 holds)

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
                "model.external_grid_scale": 1, "features.append_colour": False, "task.grasp_depth": 0.0}


def task_config(name: str) -> TaskConfig:
    """The TaskConfig of task `name`: the dataclass defaults, then its TASK_DEFAULTS."""
    return replace(TaskConfig(name=name), **TASK_DEFAULTS.get(name, {}))


def later_fields_set(cfg: ExperimentConfig) -> list[str]:
    """The LATER_FIELDS keys ("section.field") whose value in cfg is not their default."""
    return [key for key, default in LATER_FIELDS.items()
            if getattr(getattr(cfg, key.split(".")[0]), key.split(".")[1]) != default]

# ---------------------------------------------------------------- overrides

def _all_keys(cfg: ExperimentConfig) -> list[str]:
    keys = []
    for f in fields(cfg):
        value = getattr(cfg, f.name)
        if is_dataclass(value):
            keys += [f"{f.name}.{g.name}" for g in fields(value)]
        else:
            keys.append(f.name)
    return keys


def _type_hints(obj) -> dict:
    return typing.get_type_hints(type(obj))


def parse_value(text: str, annotation, key: str):
    """Parse `text` as `annotation` (int, float, bool, str, Literal, tuple[...]); ConfigError names `key`."""
    origin = typing.get_origin(annotation)
    if origin is Literal:
        choices = typing.get_args(annotation)
        if text not in [str(c) for c in choices]:
            raise ConfigError(f"{key}={text!r}: expected one of {', '.join(map(str, choices))}")
        return next(c for c in choices if str(c) == text)
    if origin is tuple:
        args = typing.get_args(annotation)
        item_type = args[0] if args else str
        parts = [p for p in text.strip("()[] ").split(",") if p.strip()]
        if args and args[-1] is not Ellipsis and len(parts) != len(args):
            raise ConfigError(f"{key}={text!r}: expected a tuple of {len(args)} values")
        return tuple(parse_value(p.strip(), item_type, key) for p in parts)
    if annotation is bool:
        lowered = text.lower()
        if lowered in ("1", "true", "yes", "on"):
            return True
        if lowered in ("0", "false", "no", "off"):
            return False
        raise ConfigError(f"{key}={text!r}: expected a bool (true/false)")
    if annotation in (int, float):
        try:
            value = annotation(text.replace("_", "")) if annotation is int else float(text)
        except ValueError:
            raise ConfigError(f"{key}={text!r}: expected {annotation.__name__}") from None
        if annotation is float and value != value:
            raise ConfigError(f"{key}={text!r}: expected a finite float")
        return value
    if annotation is str:
        return text
    raise ConfigError(f"{key}: cannot parse values of type {annotation}")


def apply_overrides(cfg: ExperimentConfig, overrides: list[str] | tuple[str, ...]) -> ExperimentConfig:
    """Apply `section.field=value` (or top-level `field=value`) strings, validated against annotations."""
    valid = _all_keys(cfg)
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r}: expected section.field=value")
        key, text = item.split("=", 1)
        key = key.strip()
        if key not in valid:
            close = difflib.get_close_matches(key, valid, n=3, cutoff=0.5)
            hint = f"; did you mean {', '.join(close)}?" if close else f"; valid keys: {', '.join(valid)}"
            raise ConfigError(f"unknown config key {key!r}{hint}")
        if "." in key:
            section, name = key.split(".", 1)
            sub = getattr(cfg, section)
            value = parse_value(text.strip(), _type_hints(sub)[name], key)
            cfg = replace(cfg, **{section: replace(sub, **{name: value})})
        else:
            cfg = replace(cfg, **{key: parse_value(text.strip(), _type_hints(cfg)[key], key)})
    return cfg


# ---------------------------------------------------------------- JSON and hashing

def to_dict(cfg: ExperimentConfig) -> dict:
    return dataclasses.asdict(cfg)


def from_dict(data: dict) -> ExperimentConfig:
    """Inverse of to_dict; unknown keys fail like unknown overrides (no silent drops)."""
    kwargs = {}
    hints = _type_hints(ExperimentConfig())
    for key, value in data.items():
        if key not in hints:
            raise ConfigError(f"unknown config key {key!r} in JSON")
        if is_dataclass(hints[key]):
            cls = hints[key]
            sub_hints = typing.get_type_hints(cls)
            unknown = set(value) - set(sub_hints)
            if unknown:
                raise ConfigError(f"unknown config keys {sorted(unknown)} in section {key!r}")
            kwargs[key] = cls(**{k: tuple(v) if typing.get_origin(sub_hints[k]) is tuple else v
                                 for k, v in value.items()})
        else:
            kwargs[key] = value
    return ExperimentConfig(**kwargs)


def to_json(cfg: ExperimentConfig) -> str:
    return json.dumps(to_dict(cfg), indent=2, sort_keys=True)


def from_json(text: str) -> ExperimentConfig:
    return from_dict(json.loads(text))


def save_config(cfg: ExperimentConfig, directory: str | Path) -> Path:
    """Write `config.json` into `directory` atomically."""
    path = Path(directory) / "config.json"
    atomic_write_text(path, to_json(cfg))
    return path


def load_config(path: str | Path) -> ExperimentConfig:
    path = Path(path)
    return from_json((path / "config.json" if path.is_dir() else path).read_text())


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

    task_version and success_version (default: TASK_VERSIONS' and SUCCESS_VERSIONS' current ones) hash as an
    older version would have, which tells which versions an existing cache directory was made with."""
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
    version = TASK_VERSIONS.get(cfg.task.name, 1) if task_version is None else task_version
    if "task" in STAGE_DEPENDENCIES[stage] and version != 1:
        payload["task_version"] = version
    success = SUCCESS_VERSIONS.get(cfg.task.name, 1) if success_version is None else success_version
    if stage == "eval" and success != 1:
        payload["success_version"] = success
    blob = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(f"{stage}:{blob}".encode()).hexdigest()[:length]
