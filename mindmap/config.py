"""Experiment configuration: one frozen dataclass per stage, typed overrides, JSON, stage hashes.

Units: metres, seconds, radians unless a field name says otherwise.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import ClassVar, Literal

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


DEV_SEED_SHIFT = 500_000  # dev episode seeds start this far above the test seeds
DEMO_TRIES_PER_DEMO, DEMO_EXTRA_TRIES = 3, 10  # the demos stage gives up after 3 * num_demos + 10 seeds


def demo_seed_budget(num_demos: int) -> int:
    """How many seeds from task.demo_seed_offset the demos stage may try (a failing expert skips its seed)."""
    return DEMO_TRIES_PER_DEMO * num_demos + DEMO_EXTRA_TRIES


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
    """What the demonstrations are: the task, how many, and how they are recorded (the demos stage)."""
    name: str = "cube_stacking"      # a registered task: cube_stacking, mug_in_drawer, drill_in_box, stick_in_bin
    num_demos: int = 100              # successful expert demonstrations to record
    demo_seed_offset: int = 0         # demo episode i uses seed demo_seed_offset + i
    image_size: int = 128             # ego (and external) camera H = W in pixels
    record_every: int = 1             # record one frame every this many control steps (paper: every)
    max_steps: int = 500              # expert episode cap in control steps
    keypose_timeout: int = 40         # control steps before a keypose counts as reached anyway
    # humanoid side grasps (drill_in_box, stick_in_bin): the expert's pick slides this much further in along the
    # palm normal, metres (drill_in_box's default is in its task spec, mindmap.tasks)
    grasp_depth: float = 0.0

    SECTION: ClassVar[str] = "task"
    RANGES: ClassVar[dict] = {"num_demos": count(1), "demo_seed_offset": count(0), "image_size": count(8),
                             "record_every": count(1), "max_steps": count(1), "keypose_timeout": count(1),
                             "grasp_depth": Range(-0.1, 0.1)}

    def __post_init__(self):
        check_ranges(self)


@dataclass(frozen=True)
class ReconstructionConfig:
    """The featurized TSDF (the spatial memory) and the map tokens sampled from it (the dataset stage)."""
    voxel_size: float = 0.01          # metres
    truncation_voxels: int = 4        # truncation band = truncation_voxels * voxel_size
    blend_alpha: float = 1.0          # f <- alpha * measured + (1 - alpha) * f
    depth_min: float = 0.1            # metres; nearer pixels (gripper fingers) are dropped
    depth_max: float = 3.0            # metres
    feature_dtype: Literal["float16", "float32"] = "float16"  # storage of the feature voxel grid
    crop_to_workspace: bool = True    # keep only vertices inside the task's workspace box
    num_vertices: int = 2048          # reconstruction tokens sampled per timestamp
    sample_stride: int = 1            # dataset: a sample every this many recorded frames
    # ... plus every frame on which a keypose was reached: the states a closed-loop policy decides in
    # (with stride 2, 65 % of stick_in_bin's decision frames were never trained on; docs/findings.md, section 11)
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
    """The frozen vision features: which extractor, its input size, and the PCA reduction (the dataset stage)."""
    extractor: Literal["dinov2_vits14", "rgb", "radio"] = "dinov2_vits14"  # rgb: colour only (the no_vfm variant)
    input_size: int = 224             # pixels fed to the VFM (a multiple of its patch size)
    dim: int = 0                      # PCA channels before fusion; 0 keeps full features
    batch_size: int = 16              # images per extractor call
    append_colour: bool = False       # add each feature cell's mean RGB after the PCA (DINOv2 is colour-jitter trained)

    SECTION: ClassVar[str] = "features"
    RANGES: ClassVar[dict] = {"input_size": count(1), "dim": count(0), "batch_size": count(1)}

    def __post_init__(self):
        check_ranges(self)


@dataclass(frozen=True)
class ModelConfig:
    """The 3D Diffuser Actor-style denoiser and the token streams it reads (the train stage)."""
    # token streams: rgbd = the current ego RGB-D frame, mesh = the reconstruction (map) tokens
    inputs: Literal["rgbd", "mesh", "rgbd_and_mesh"] = "rgbd_and_mesh"
    external_camera: bool = False     # privileged_camera: add the external camera's RGB-D tokens
    external_without_robot: bool = False  # drop external tokens whose cell shows the robot (no arm shortcut)
    external_grid_scale: int = 1      # external token grid in multiples of the ego's (VFM input scale x input_size)
    embedding_dim: int = 120          # token width D of every attention layer
    num_heads: int = 8                # attention heads (embedding_dim must be a multiple)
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
    """The denoising schedules of training and the sampler of evaluation."""
    train_steps: int = 100            # diffusion timesteps T of training
    inference_steps: int = 100        # denoising steps per decision at evaluation
    sampler: Literal["ddpm", "ddim"] = "ddpm"  # evaluation only: ddpm (stochastic) or ddim (deterministic)
    # noise (beta) schedule of the position
    position_schedule: Literal["scaled_linear", "linear", "squaredcos_cap_v2"] = "scaled_linear"
    # noise (beta) schedule of the rotation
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
    """Optimisation (AdamW, linear LR decay), validation and warm starts (the train stage)."""
    iterations: int = 100_000         # optimiser steps of this training stage
    batch_size: int = 32              # samples per step
    lr: float = 1e-4                  # AdamW learning rate at the start
    weight_decay: float = 5e-4        # AdamW weight decay
    lr_decay_fraction: float = 0.75   # linear decay to lr_final_scale over this share of iterations
    lr_final_scale: float = 0.5       # the LR ends at lr * lr_final_scale
    val_every: int = 1000             # validate (and write best.pt / last.pt) every this many steps
    val_fraction: float = 0.1         # share of episodes held out for validation
    num_threads: int = 2              # torch intra-op threads (fixed: float sums depend on it)
    init_from: str = ""               # checkpoint dir (its best.pt) or .pt file whose weights start training;
                                      # the optimiser and LR schedule start fresh ("train further")
    # 0: off; else validate, keep and evaluate an exponential moving average of the weights with this decay
    # (mindmap/policy/ema.py); best.pt and last.pt hold the average as their model
    ema_decay: float = 0.0
    # 0: off; else metres: each training sample's points (scene, history, target) move by one offset uniform in
    # +-augment_shift per axis (mindmap/data/augment.py); validation is not shifted
    augment_shift: float = 0.0

    SECTION: ClassVar[str] = "train"
    RANGES: ClassVar[dict] = {"iterations": count(1), "batch_size": count(1), "lr": POSITIVE, "weight_decay": Range(0),
                             "lr_decay_fraction": FRACTION, "lr_final_scale": FRACTION, "val_every": count(1),
                             "val_fraction": Range(0, 0.9), "num_threads": count(1),
                             "ema_decay": Range(0, 0.9999), "augment_shift": Range(0, 0.5)}

    def __post_init__(self):
        check_ranges(self)


@dataclass(frozen=True)
class EvalConfig:
    """Closed-loop evaluation in the simulator (the eval stage)."""
    episodes: int = 100               # episodes per run (their seeds: EvalConfig.seeds())
    seed_offset: int = 1_000_000      # test seeds start here, dev seeds DEV_SEED_SHIFT above (all above demo seeds)
    # test: the published episodes, evaluated once per row; dev: other episodes, for choosing protocols and methods
    split: Literal["test", "dev"] = "test"
    integrate_every: int = 1          # integrate the ego frame every k control steps (match record_every)
    max_steps: int = 500              # closed-loop episode cap in control steps

    SECTION: ClassVar[str] = "eval"
    RANGES: ClassVar[dict] = {"episodes": Range(1, DEV_SEED_SHIFT, integer=True), "seed_offset": count(0),
                             "integrate_every": count(1), "max_steps": count(1)}

    def __post_init__(self):
        check_ranges(self)

    def seeds(self) -> list[int]:
        """The episode seeds of this split: test seed_offset + i, dev seed_offset + DEV_SEED_SHIFT + i; with
        episodes <= DEV_SEED_SHIFT the two never share a seed."""
        first = self.seed_offset + (DEV_SEED_SHIFT if self.split == "dev" else 0)
        return list(range(first, first + self.episodes))


@dataclass(frozen=True)
class RuntimeConfig:
    """Where and how a run computes, not what it computes: in no stage hash, recorded in config.json, DONE.json
    and the runs.csv row. On CPU at fp32 with one process the numbers are bit-identical to a run without it."""
    device: str = "auto"              # auto (CUDA when available), cpu, cuda or cuda:N; the TSDF stays on the CPU
    precision: Literal["fp32", "bf16"] = "fp32"  # bf16: autocast of the policy and the VFM (for CUDA; slower on CPU)
    nproc_per_node: int = 1           # training processes (DistributedDataParallel); a sweep launches torchrun
    eval_workers: int = 1             # simulator processes per evaluation, their decisions batched

    SECTION: ClassVar[str] = "runtime"
    RANGES: ClassVar[dict] = {"nproc_per_node": count(1), "eval_workers": count(1)}

    def __post_init__(self):
        check_ranges(self)
        if not DEVICE_PATTERN.fullmatch(self.device):
            raise ConfigError(f"runtime.device={self.device!r}: expected auto, cpu, cuda or cuda:N")


DEVICE_PATTERN = re.compile(r"auto|cpu|cuda(:\d+)?")


@dataclass(frozen=True)
class ExperimentConfig:
    """One run: a section per stage, where it computes (runtime), and the run's name (task, variant, seed)."""
    task: TaskConfig = field(default_factory=TaskConfig)
    reconstruction: ReconstructionConfig = field(default_factory=ReconstructionConfig)
    features: FeaturesConfig = field(default_factory=FeaturesConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    seed: int = 0                     # training seed (weights, batches, diffusion noise)
    variant: str = "mindmap"          # the registered variant that built this config (mindmap/variants.py)
    preset: str = "paper"             # the registered preset it started from: paper, cpu, cpu_long, smoke

    def __post_init__(self):
        if not count(0).allows(self.seed):
            raise ConfigError(f"seed={self.seed!r}: expected {count(0)}")
        last_demo_seed = self.task.demo_seed_offset + demo_seed_budget(self.task.num_demos) - 1
        if last_demo_seed >= self.eval.seed_offset:
            raise ConfigError(f"eval.seed_offset={self.eval.seed_offset}: expected above every demo seed "
                              f"(task.demo_seed_offset + {demo_seed_budget(self.task.num_demos)} tries = "
                              f"{last_demo_seed + 1}), so no episode is evaluated that a demo was made from")


SECTIONS = ("task", "reconstruction", "features", "model", "diffusion", "train", "eval", "runtime")
