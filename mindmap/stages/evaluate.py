"""Closed-loop evaluation: a fresh FeatureTSDF per episode, the policy picks each next keypose, the same keypose
executor as the experts moves the robot (CLI: python -m mindmap.evaluate).

Actors: `policy` (a checkpoint), `expert` (the scripted expert, checks the harness and the task),
`idle` (holds the start pose: a no-memory sanity baseline that must score 0).
"""
from __future__ import annotations

import csv
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from mindmap import console
from mindmap.atomic import atomic_write_csv
from mindmap.config import ConfigError, ExperimentConfig, RuntimeConfig
from mindmap.config_io import apply_overrides, from_json, load_config, to_json
from mindmap.data.tokens import TokenBuilder, keypose_arrays
from mindmap.decision_server import RemoteExtractor, RemotePolicy, serve, worker_loop
from mindmap.device import CPU, autocast, prepare, to_device
from mindmap.features import make_extractor
from mindmap.features.pca import PCA
from mindmap.policy.checkpoint import load_policy
from mindmap.policy.model import token_streams
from mindmap.reproducible import reproducible_numerics
from mindmap.tasks import get_task
from mindmap.tasks.api import Keypose
from mindmap.tasks.executor import execute_keypose


@dataclass
class EpisodeResult:
    seed: int
    success: bool
    steps: int
    decisions: int
    wall_s: float
    failure_reason: str


class IdleActor:
    """Commands the start pose forever: no perception, no memory. Any success would be a harness bug."""

    def __init__(self, env):
        self.env = env

    def reset(self, seed):
        self.start = self.env.robot_state()

    def on_step(self, step):
        pass

    def choose_next(self):
        return self.start


class ExpertActor:
    def __init__(self, env):
        self.env = env

    def reset(self, seed):
        self.expert = get_task(self.env.spec.name).make_expert(self.env)

    def on_step(self, step):
        pass

    def choose_next(self):
        return self.expert.next_keypose()


class PolicyActor:
    """Integrates ego frames into the episode's map and samples keyposes from a trained policy.

    A policy without reconstruction tokens (model.inputs "rgbd") sees only the frame at each
    decision, so only that frame is rendered and featurized (the map would be unused).
    """

    def __init__(self, env, cfg: ExperimentConfig, policy, pca=None, extractor=None,
                 device: torch.device = CPU):
        self.env, self.cfg, self.policy, self.device = env, cfg, policy, device
        self.tokens = TokenBuilder(cfg, env.spec, pca, extractor)
        self.generator = torch.Generator()
        self.streams = token_streams(cfg.model)  # build only what the policy reads: mesh extraction is costly
        self.uses_memory = "mesh" in self.streams

    def reset(self, seed):
        # noise and token sampling depend on (run seed, episode seed) only: a resumed evaluation
        # reproduces the episodes an uninterrupted one would have run
        self.generator.manual_seed(int(np.random.SeedSequence([self.cfg.seed, seed]).generate_state(1)[0]))
        self.tokens.reset()
        self.rng = np.random.default_rng([seed, 0])
        self.history = [self.env.robot_state()]   # keypose 0 is the start pose, as in the demos
        self.latest, self.latest_step = None, -1
        self.on_step(0)

    def on_step(self, step):
        if self.uses_memory and step % self.cfg.eval.integrate_every == 0:
            self._observe(step)

    def _observe(self, step):
        frame = self.env.render_ego()
        feats = self.tokens.features(frame.rgb[None])[0]
        if self.uses_memory:
            self.tokens.integrate(frame.rgb, frame.depth, frame.intrinsics, frame.cam_to_world, frame.robot_mask, feats)
        self.latest, self.latest_step = (frame, feats), step

    def _batch(self) -> dict:
        frame, feats = self.latest
        streams = {}
        if "rgbd" in self.streams:
            streams["rgbd"] = self.tokens.camera_tokens(frame.depth, frame.intrinsics, frame.cam_to_world, feats)
        if self.uses_memory:
            streams["mesh"] = self.tokens.mesh_tokens(self.rng)
        if "ext" in self.streams:
            streams["ext"] = self.external_stream()
        batch = {}
        for name, (xyz, feat, mask) in streams.items():
            batch.update({f"{name}_xyz": xyz, f"{name}_feat": feat, f"{name}_mask": mask})
        k = self.cfg.model.history
        recent = ([self.history[0]] * k + self.history)[-k:]   # pad by repeating the oldest
        hist = keypose_arrays(np.stack([h.pos for h in recent]), np.stack([h.quat for h in recent]),
                              np.stack([h.closedness for h in recent]), np.array([h.head_yaw for h in recent]))
        batch.update({f"history_{key}": value for key, value in hist.items()})
        self.last_batch = {key: torch.as_tensor(np.asarray(v, dtype=bool if key.endswith("mask") else np.float32))[None]
                           for key, v in batch.items()}  # kept on the host: recorders and probes read it
        return self.last_batch

    def external_stream(self) -> tuple:
        """(xyz, features, mask) tokens of the privileged external camera's view now."""
        ext = self.env.render_external()
        return self.tokens.external_tokens(ext.rgb, ext.depth, ext.intrinsics, ext.cam_to_world, ext.robot_mask)

    def choose_next(self):
        if self.latest_step != self.env.steps:  # the demos also record a frame whenever a keypose ends
            self._observe(self.env.steps)
        with torch.inference_mode(), autocast(self.device, self.cfg.runtime.precision):
            # the eval config's sampler and steps, not the checkpoint's
            out = self.policy.sample(to_device(self._batch(), self.device), generator=self.generator,
                                     sampler=self.cfg.diffusion.sampler, steps=self.cfg.diffusion.inference_steps)
        out = {key: value.float().cpu() for key, value in out.items()}
        keypose = Keypose(pos=out["pos"][0].numpy().astype(np.float64), quat=out["quat"][0].numpy().astype(np.float64),
                          closedness=(out["closedness"][0].numpy() > 0.5).astype(np.float64),
                          head_yaw=float(out["head_yaw"][0]) if self.env.spec.has_head else 0.0)
        self.history.append(keypose)
        return keypose


def run_episode(env, actor, seed: int, cfg: ExperimentConfig) -> EpisodeResult:
    """One closed-loop episode: decide, execute to the keypose (or the timeout), repeat until success,
    the actor gives up (None), or the step cap: eval.max_steps, or the task's own episode length (env.step_limit,
    e.g. a benchmark's) when that is shorter."""
    start = time.perf_counter()
    env.reset(seed)
    actor.reset(seed)
    steps = decisions = 0
    success = False
    max_steps = min(cfg.eval.max_steps, getattr(env, "step_limit", None) or cfg.eval.max_steps)
    while steps < max_steps:
        target = actor.choose_next()
        if target is None:
            break
        decisions += 1
        budget = min(cfg.task.keypose_timeout, max_steps - steps)
        used = execute_keypose(env, target, budget, on_step=actor.on_step)  # on_step gets env.steps
        if used == 0:  # an already-reached target still costs a step: a repeated pose cannot loop forever
            env.step_toward(target)
            actor.on_step(env.steps)
            used = 1
        steps += used
        if env.success():
            success = True
            break
    reason = "" if success else (env.failure_reason() or "timeout")
    return EpisodeResult(seed, success, steps, decisions, time.perf_counter() - start, reason)


def evaluate(cfg: ExperimentConfig, actor: str = "policy", checkpoint: Path | None = None,
             episodes: int | None = None, out_csv: Path | None = None, progress: bool = True,
             resume: bool = False, policy_actor=None, record_with=None) -> list[EpisodeResult]:
    """Evaluate over the held-out seeds of eval.split (EvalConfig.seeds()), in seed order.

    Each finished episode is written to `out_csv` at once (atomically, all rows so far), so a
    killed evaluation loses at most the episodes in progress; with resume=True the episodes
    already in `out_csv` are kept and only the missing seeds are run. `policy_actor` replaces
    PolicyActor by a subclass (a diagnostic in tools/). With runtime.eval_workers W > 1, W simulator
    processes run the episodes and this one batches their VFM and policy calls (mindmap.decision_server).
    `record_with(actor, env)` wraps the actor in a recorder (mindmap.report.recorders.recorder_for: each episode
    run also becomes a rerun recording), in this process; its finish(result) ends an episode, close() the last.
    """
    n = episodes if episodes is not None else cfg.eval.episodes
    if n < 1:
        raise ConfigError(f"episodes={n}: expected at least 1")
    seeds = replace(cfg.eval, episodes=n).seeds()
    prepare(cfg.runtime)  # a device that is not there is an error before any episode, for every actor
    done = {r.seed: r for r in read_episodes_csv(out_csv)} if resume and out_csv and Path(out_csv).is_file() else {}
    todo = [seed for seed in seeds if seed not in done]

    def finished(result: EpisodeResult) -> None:
        done[result.seed] = result
        if out_csv is not None:
            write_episodes_csv([done[s] for s in seeds if s in done], Path(out_csv))

    if todo and cfg.runtime.eval_workers > 1:
        if policy_actor is not None or record_with is not None:
            raise ConfigError(f"runtime.eval_workers={cfg.runtime.eval_workers}: a recording or a PolicyActor subclass "
                              "(a diagnostic) runs in this process: use runtime.eval_workers=1")
        evaluate_in_workers(cfg, actor, checkpoint, todo, finished, progress)
    elif todo:
        env, agent = make_actor(cfg, actor, checkpoint, policy_actor)
        if record_with is not None:
            agent = record_with(agent, env)
        try:
            for seed in tqdm(todo, desc=f"eval {cfg.task.name} {actor}", disable=not console.show_progress(progress)):
                result = run_episode(env, agent, seed, cfg)
                if record_with is not None:
                    agent.finish(result)
                finished(result)
        finally:
            if record_with is not None:
                agent.close()
            env.close()
    results = [done[s] for s in seeds]
    if out_csv is not None and not todo:  # nothing ran: still leave exactly these seeds' rows
        write_episodes_csv(results, Path(out_csv))
    return results


ACTORS = ("policy", "expert", "idle")


def check_actor(actor: str) -> None:
    if actor not in ACTORS:
        raise ConfigError(f"actor {actor!r}: expected one of {', '.join(ACTORS)}")


def make_actor(cfg: ExperimentConfig, actor: str, checkpoint: Path | None, policy_actor=None):
    """(env, actor) for `actor` in policy / expert / idle. A policy actor is `policy_actor` (a PolicyActor
    subclass, e.g. a recorder in tools/) or PolicyActor, with the checkpoint's policy and PCA."""
    check_actor(actor)
    env = get_task(cfg.task.name).make_env(cfg.task)
    if actor == "expert":
        return env, ExpertActor(env)
    if actor == "idle":
        return env, IdleActor(env)
    reproducible_numerics(cfg.train.num_threads)  # the sweep's thread count: the CLI and replays rerun its episodes
    device = prepare(cfg.runtime)
    policy = load_policy(checkpoint)[0].to(device)
    return env, (policy_actor or PolicyActor)(env, cfg, policy, load_pca(checkpoint), device=device)


def load_pca(checkpoint: Path) -> PCA | None:
    """The checkpoint's feature reduction (pca.npz beside best.pt), None when its features are not reduced."""
    path = Path(checkpoint) / "pca.npz"
    return PCA.load(path) if path.is_file() else None


def evaluate_in_workers(cfg: ExperimentConfig, actor: str, checkpoint: Path | None, seeds: list[int],
                        finished, progress: bool) -> None:
    """The episodes of `seeds` on runtime.eval_workers simulator processes; the policy runs here, on runtime.device,
    one batched call for all the workers waiting on it, and so does the VFM on a GPU. On the CPU each worker runs its
    own VFM: the workers' cores then featurize in parallel, where a batch would gain little (DINOv2 gives the same
    features at any batch size there). finished(result) per episode."""
    check_actor(actor)
    reproducible_numerics(cfg.train.num_threads)
    device, policy, extractor = prepare(cfg.runtime), None, None
    if actor == "policy":
        policy = load_policy(checkpoint)[0].to(device)
        if device.type != "cpu":
            extractor = make_extractor(cfg.features, device, cfg.runtime.precision)
    spec = (extractor.name, extractor.stride, extractor.dim) if extractor else None
    bar = tqdm(total=len(seeds), desc=f"eval {cfg.task.name} {actor} x{cfg.runtime.eval_workers}",
               disable=not console.show_progress(progress))

    def on_result(result: EpisodeResult) -> None:
        finished(result)
        bar.update(1)

    def died(seed: int, reason: str, wall_s: float) -> None:
        on_result(EpisodeResult(seed, False, 0, 0, wall_s, reason))

    try:
        serve(episode_worker, (to_json(cfg), actor, str(checkpoint) if checkpoint else "", spec),
              cfg.runtime.eval_workers, seeds, policy, extractor, device, cfg.runtime.precision, on_result, died)
    finally:
        bar.close()


def episode_worker(conn, cfg_json: str, actor: str, checkpoint: str, extractor_spec) -> None:
    """A spawned simulator process of evaluate_in_workers: its env, map and token sampling, with the VFM and the
    policy answered by the server (mindmap.decision_server)."""
    cfg = from_json(cfg_json)
    reproducible_numerics(1)
    env = get_task(cfg.task.name).make_env(cfg.task)
    try:
        if actor == "policy":
            extractor = RemoteExtractor(conn, cfg.features, *extractor_spec) if extractor_spec else None  # else its own
            agent = PolicyActor(env, cfg, RemotePolicy(conn), load_pca(Path(checkpoint)), extractor)
        else:
            agent = ExpertActor(env) if actor == "expert" else IdleActor(env)
        worker_loop(conn, lambda seed: run_episode(env, agent, seed, cfg))
    finally:
        env.close()


FIELDS = list(EpisodeResult.__annotations__)


def write_episodes_csv(results: list[EpisodeResult], path: Path) -> None:
    atomic_write_csv(path, FIELDS, (asdict(r) for r in results))


def failure_counts(results: list[EpisodeResult]) -> dict[str, int]:
    """{failure reason: episodes}, over the failed episodes, in reason order."""
    reasons = sorted({r.failure_reason for r in results if not r.success})
    return {k: sum(not r.success and r.failure_reason == k for r in results) for k in reasons}


def read_episodes_csv(path: Path) -> list[EpisodeResult]:
    with open(path, newline="") as f:
        return [EpisodeResult(int(r["seed"]), r["success"] == "True", int(r["steps"]), int(r["decisions"]),
                              float(r["wall_s"]), r["failure_reason"]) for r in csv.DictReader(f)]


def checkpoint_config(checkpoint: Path, overrides: list[str]) -> ExperimentConfig:
    """The checkpoint's own config with overrides. The map and tokens must be built exactly as for
    training, so changing features, reconstruction or model fields is an error (sampler and eval
    fields may change)."""
    if not (Path(checkpoint) / "config.json").is_file():
        raise ConfigError(f"--checkpoint {checkpoint}: no config.json there (a train stage directory is needed)")
    trained = replace(load_config(checkpoint), runtime=RuntimeConfig())  # where it trained is not where it runs
    cfg = apply_overrides(trained, overrides)
    for section in ("features", "reconstruction", "model"):
        if getattr(cfg, section) != getattr(trained, section):
            raise ConfigError(f"overrides change {section}.* of the checkpoint (trained with "
                              f"{getattr(trained, section)}); evaluation must build tokens as training did")
    return cfg
