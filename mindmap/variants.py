"""Built-in variants (the paper's ablations) and presets (run sizes), plus `build_config`.

A variant or preset is a function ExperimentConfig -> ExperimentConfig. Order of application:
defaults -> preset -> variant -> --set overrides, so an override always wins.
"""
from __future__ import annotations

from dataclasses import replace

import mindmap.tasks  # noqa: F401  registers the tasks
from mindmap.config import ConfigError, ExperimentConfig
from mindmap.config_io import apply_overrides
from mindmap.registry import PRESETS, TASKS, VARIANTS
from mindmap.tasks import task_config


def variant(name: str):
    """Register `fn(cfg) -> cfg` as variant `name` (usable from user modules via --import)."""
    return VARIANTS.register(name)


def preset(name: str):
    return PRESETS.register(name)


def _set(cfg: ExperimentConfig, section: str, **changes) -> ExperimentConfig:
    return replace(cfg, **{section: replace(getattr(cfg, section), **changes)})


# ---------------------------------------------------------------- variants

@variant("mindmap")
def mindmap(cfg):  # RGB-D tokens plus featurized reconstruction tokens (the method)
    return _set(cfg, "model", inputs="rgbd_and_mesh")


@variant("recon_only")
def recon_only(cfg):  # reconstruction tokens only, no RGB-D tokens
    return _set(cfg, "model", inputs="mesh")


@variant("no_vfm")
def no_vfm(cfg):  # raw RGB as the per-pixel feature instead of the vision model
    return _set(cfg, "features", extractor="rgb", dim=0)


@variant("feature_blending")
def feature_blending(cfg):  # EMA-blend voxel features instead of overwriting
    return _set(cfg, "reconstruction", blend_alpha=0.1)


@variant("diffuser_actor")
def diffuser_actor(cfg):  # 3D Diffuser Actor: current RGB-D view only, no memory
    return _set(cfg, "model", inputs="rgbd", external_camera=False)


@variant("privileged_camera")
def privileged_camera(cfg):  # 3D Diffuser Actor plus an external camera that always sees the scene
    return _set(diffuser_actor(cfg), "model", external_camera=True)


# ---------------------------------------------------------------- presets

@preset("paper")
def paper(cfg):  # the published hyperparameters and inputs (docs/reproducing.md)
    # 512 x 512 images and a 32 x 32 feature grid, as the reference (AM-RADIO at 512 px, patch 16): DINOv2's
    # patch 14 gives 32 x 32 at 448 px; full 384-d features (no PCA), 2048 map tokens, 100 demos, 100k x 32
    cfg = _set(cfg, "task", image_size=512)
    return _set(cfg, "features", input_size=448)


@preset("cpu")
def cpu(cfg):  # real results on a 2-core machine within hours
    # 100 demos, as the paper: on mug_in_drawer mindmap 23/50 against 11/50 with 20, diffuser_actor 0/50
    # (results/demos100)
    cfg = _set(cfg, "task", num_demos=100, image_size=128, record_every=2)
    cfg = _set(cfg, "features", input_size=126, dim=64)
    # 128 map tokens: 0.11 CPU-s per step (0.34 s at 512); on mug_in_drawer with 100 demos 23/50 as at 512, the
    # 9000-iteration stage in 28 min instead of 62 (results/paper-stride2, results/demos100)
    # every 2nd frame, plus every frame a keypose was reached on: 65 % of stick_in_bin's decision frames (55 % of
    # mug's) fell between the kept ones, and the policy failed its head scan there (docs/findings.md, section 11)
    cfg = _set(cfg, "reconstruction", num_vertices=128, sample_stride=2, keep_decision_frames=True)
    # one thread, because two threads on a shared 2-core box ran 5x slower
    cfg = _set(cfg, "model", embedding_dim=60, num_heads=4, num_history_layers=1,
               num_cross_layers=2, num_self_layers=2, num_branch_layers=1, fps_ratio=0.2)
    # DDPM, 25 of the 100 steps: with 100 "scaled_linear" steps alpha_bar(T) = 0.48, so sampling from pure noise
    # starts off the training distribution and deterministic DDIM never corrects it (results/sampler_check:
    # validation position error 4.5 cm for DDIM-10, 4.1 for DDIM-100, 2.3 for DDPM-100, 2.1 for DDPM-25)
    cfg = _set(cfg, "diffusion", sampler="ddpm", inference_steps=25)
    cfg = _set(cfg, "train", iterations=3000, batch_size=16, lr=3e-4, val_every=250, num_threads=1)
    return _set(cfg, "eval", episodes=50, integrate_every=2)  # integrate as often as demos record


# Sweeps with these presets train in stages by default (mindmap.sweep --warm-start): the preset's iterations, then
# each of these many more, warm-started from the stage before (its weights; a fresh AdamW and LR decay). The cpu
# tables were made so: 3000 iterations stopped while the loss still fell steeply, and the second stage restarts the
# learning-rate decay (docs/findings.md, section 11).
WARM_START_ITERATIONS = {"cpu": (9000,), "cpu_long": (9000, 12000)}
# Per task, where a task needs more. cube_stacking, two pick-and-places in one episode (the expert uses 426 of
# its 500 steps), 48,000 in all: at 12,000 and 24,000 no variant stacked a cube (0 of 150, 0 of 50), at 48,000
# mindmap 7/50 and diffuser_actor 0/50 (results/cube_48k; docs/findings.md, section 4); every variant trains alike.
TASK_WARM_START_ITERATIONS = {(preset, "cube_stacking"): (9000, 12000, 24000) for preset in ("cpu", "cpu_long")}


@preset("cpu_long")
def cpu_long(cfg):  # the cpu preset trained twice as long: 24,000 iterations (cube_stacking 48,000, as in cpu)
    # Its configs are cpu's, so every stage hash, cached stage and cube_stacking row is shared with cpu; only the
    # schedule above differs. On the dev episodes 24,000 iterations took mug_in_drawer mindmap from 63 to 86 % over
    # three seeds (diffuser_actor seed 0 12 to 34 %) and stick_in_bin mindmap seed 0 from 62 to 86 %
    # (diffuser_actor 16 %) (results/levers-dev; docs/findings.md, section 13).
    return cpu(cfg)


def warm_start_schedule(preset: str, task: str) -> tuple[int, ...]:
    """The iterations of each stage a sweep trains after the preset's own, in order; () for one stage."""
    return TASK_WARM_START_ITERATIONS.get((preset, task), WARM_START_ITERATIONS.get(preset, ()))


@preset("smoke")
def smoke(cfg):  # seconds to a few minutes: tests and a first look
    cfg = _set(cfg, "task", num_demos=2, image_size=64, record_every=2)
    cfg = _set(cfg, "features", extractor="rgb" if cfg.features.extractor == "radio" else cfg.features.extractor,
               input_size=56, dim=8, batch_size=8)
    cfg = _set(cfg, "reconstruction", num_vertices=64, sample_stride=4)
    cfg = _set(cfg, "model", embedding_dim=24, num_heads=2, num_history_layers=1,
               num_cross_layers=1, num_self_layers=1, num_branch_layers=1)
    cfg = _set(cfg, "diffusion", sampler="ddim", train_steps=20, inference_steps=4)
    cfg = _set(cfg, "train", iterations=4, batch_size=2, val_every=2, num_threads=1)
    return _set(cfg, "eval", episodes=2, integrate_every=2, max_steps=100)


def build_config(task: str = "cube_stacking", variant: str = "mindmap", seed: int = 0,
                 preset: str = "cpu", overrides: tuple[str, ...] | list[str] = ()) -> ExperimentConfig:
    """The config of one run: defaults -> preset -> variant -> overrides. Unknown names raise."""
    spec = TASKS.get(task)
    cfg = ExperimentConfig(seed=seed, variant=variant, preset=preset)
    cfg = replace(cfg, task=task_config(task))
    cfg = PRESETS.get(preset)(cfg)
    cfg = VARIANTS.get(variant)(cfg)
    cfg = apply_overrides(cfg, list(overrides))
    if cfg.task.grasp_depth and spec.num_eef == 1:  # the arm experts grasp from above: it would change nothing
        raise ConfigError(f"task.grasp_depth={cfg.task.grasp_depth}: only the humanoid side grasps use it "
                          f"(drill_in_box, stick_in_bin), not {task}")
    return cfg
