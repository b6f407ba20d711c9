"""What goes into an episode's recording (mindmap.report.recording): a closed-loop evaluation episode, through a
wrapper around its actor, and a demonstration, from its demo file."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from mindmap.data.demo_file import read_episode
from mindmap.data.tokens import TokenBuilder
from mindmap.reconstruction.export import pca_colors
from mindmap.report.decisions import AttentionProbe, context_tokens
from mindmap.report.recording import EpisodeRecording, import_rerun
from mindmap.stages.evaluate import PolicyActor
from mindmap.tasks import get_task
from mindmap.tasks.api import CameraFrame
from mindmap.tasks.check_memory import cue_in_view

APPLICATION = "mindmap"
STREAM_ENTITIES = {"mesh": "map", "rgbd": "camera", "ext": "external"}  # token stream -> world/tokens/<entity>


def episode_name(cfg, actor: str, seed: int) -> str:
    who = f"{cfg.variant}-s{cfg.seed}" if actor == "policy" else actor
    return f"{cfg.task.name}-{who}-ep{seed}"


class RecordedActor:
    """An evaluation actor (policy, expert or idle) whose every episode is recorded to `out_dir`/<name>.rrd.

    It logs the robot at every control step and each frame the actor observed (a policy's own frames; for the
    expert and idle actors, one rendered every eval.integrate_every steps); at each decision of a policy, the map,
    its tokens with the first cross-attention layer's weights, and the chosen keypose. finish(result) ends the file."""

    def __init__(self, actor, env, cfg, out_dir: Path, actor_name: str):
        self.actor, self.env, self.cfg, self.out_dir, self.actor_name = actor, env, cfg, Path(out_dir), actor_name
        self.is_policy = isinstance(actor, PolicyActor)
        model = getattr(getattr(actor, "policy", None), "model", None)  # a stand-in or remote policy has none
        self.probe = AttentionProbe(model.cross_layers[0].attn) if self.is_policy and model is not None else None
        self.recording: EpisodeRecording | None = None

    def reset(self, seed):
        self.close()
        self.frame_step = -1
        name = episode_name(self.cfg, self.actor_name, seed)
        self.recording = EpisodeRecording(self.out_dir / f"{name}.rrd", APPLICATION, name, self.env.spec.num_eef,
                                          self.env.spec.workspace, self.is_policy and "ext" in self.actor.streams,
                                          self.cfg.reconstruction.depth_max)
        self.actor.reset(seed)
        self._step(0)

    def on_step(self, step):
        self.actor.on_step(step)
        self._step(step)

    def _step(self, step: int) -> None:
        state = self.env.robot_state()
        self.recording.robot(step, state.pos, state.closedness)
        if self.is_policy:
            if self.actor.latest is not None and self.actor.latest_step == step:
                self._frame(step, self.actor.latest[0])
        elif step % self.cfg.eval.integrate_every == 0:
            self._frame(step, self.env.render_ego())

    def _frame(self, step: int, frame: CameraFrame) -> None:
        if step == self.frame_step:
            return
        self.frame_step = step
        self.recording.camera(step, "ego_camera", frame)
        cue = np.array([self.env.body_pos(n) for n in self.env.cue_body_names()]).reshape(-1, 3)
        self.recording.cue(step, cue, cue_in_view(frame.cue_mask))

    def choose_next(self):
        keypose = self.actor.choose_next()
        step = self.env.steps
        if self.is_policy:
            self._frame(step, self.actor.latest[0])  # a policy also observes when it decides
            self._decision(step)
        if keypose is not None:
            self.recording.keypose(step, "policy" if self.is_policy else self.actor_name, keypose.pos, keypose.quat,
                                   keypose.closedness)
        return keypose

    def _decision(self, step: int) -> None:
        rec, actor = self.recording, self.actor
        if actor.uses_memory:
            verts, feats, rgb = actor.tokens.last_vertices  # the map this decision's tokens were sampled from
            rec.reconstruction(step, verts, rgb, pca_colors(feats))
        if "ext" in actor.streams:
            rec.camera(step, "external_camera", self.env.render_external())
        xyz, names, valid = context_tokens(self.cfg, actor.last_batch, self.env.spec.workspace)
        weights = self.probe.token_weights() if self.probe is not None else None
        for stream, entity in STREAM_ENTITIES.items():
            if stream in actor.streams:
                keep = valid & (names == stream)
                rec.tokens(step, entity, xyz[keep], None if weights is None else weights[keep])
        if weights is not None and actor.uses_memory:
            rec.attention_share(step, weights[valid & (names == "mesh")].sum() / max(weights[valid].sum(), 1e-12))

    def finish(self, result) -> Path:
        """End the episode's recording with its outcome; returns the .rrd path."""
        outcome = "success" if result.success else f"failure: {result.failure_reason}"
        who = {"variant": self.cfg.variant, "training seed": self.cfg.seed} if self.is_policy else {}
        self.recording.outcome(self.env.steps, f"{outcome} after {result.steps} steps, {result.decisions} decisions",
                               {"task": self.cfg.task.name, "actor": self.actor_name, **who,
                                "episode seed": result.seed})
        path, self.recording = self.recording.close(), None
        return path

    def close(self) -> None:
        """Drop the partial recording of an episode that did not finish."""
        if self.recording is not None:
            self.recording.abandon()
            self.recording = None


def recorder_for(cfg, actor_name: str, out_dir: Path):
    """evaluate(..., record_with=) for recordings into `out_dir`; a missing viz extra is an error now, before any
    policy loads."""
    import_rerun()
    return lambda actor, env: RecordedActor(actor, env, cfg, out_dir, actor_name)


def series_frame(series, t: int) -> CameraFrame:
    """Frame t of a demo file's CameraSeries as a CameraFrame."""
    return CameraFrame(series.rgb[t], series.depth[t], series.intrinsics[t], series.cam_to_world[t],
                       series.robot_mask[t], series.cue_mask[t])


def record_demo(demo: Path, out_dir: Path, config_for) -> Path:
    """A demo file as out_dir/<task>-demo-<seed>.rrd: its frames (ego and external), robot states, the cue, and at
    each decision (a keypose reached) the map fused so far, with the features and reconstruction of
    config_for(task) (an ExperimentConfig), and the expert's next keypose."""
    episode = read_episode(demo)
    cfg = config_for(episode.task)
    spec = get_task(episode.task)
    name = f"{episode.task}-demo-{episode.seed}"
    rec = EpisodeRecording(Path(out_dir) / f"{name}.rrd", APPLICATION, name, spec.num_eef, spec.workspace,
                           episode.external is not None, cfg.reconstruction.depth_max)
    try:
        builder = TokenBuilder(cfg, spec)
        feats = builder.features(episode.ego.rgb)
        decided_at = {int(f): k + 1 for k, f in enumerate(episode.reached_frame[:-1])}  # frame -> next keypose
        for t in range(episode.num_frames):
            step, frame = int(episode.step[t]), series_frame(episode.ego, t)
            rec.robot(step, episode.eef_pos[t], episode.closedness[t])
            rec.camera(step, "ego_camera", frame)
            rec.cue(step, np.zeros((0, 3)), cue_in_view(frame.cue_mask))
            if episode.external is not None:
                rec.camera(step, "external_camera", series_frame(episode.external, t))
            builder.integrate(frame.rgb, frame.depth, frame.intrinsics, frame.cam_to_world, frame.robot_mask, feats[t])
            if t in decided_at:
                k = decided_at[t]
                verts, vert_feats, rgb = builder.recon.featurized_vertices(with_rgb=True)
                rec.reconstruction(step, verts, rgb, pca_colors(vert_feats))
                rec.keypose(step, "expert", episode.kp_pos[k], episode.kp_quat[k], episode.kp_closedness[k])
        rec.outcome(int(episode.step[-1]), f"demonstration: {'success' if episode.success else 'failure'}, "
                                            f"{episode.num_keyposes} keyposes",
                    {"task": episode.task, "actor": "scripted expert", "episode seed": episode.seed,
                     "frames": episode.num_frames})
    except BaseException:
        rec.abandon()
        raise
    return rec.close()
