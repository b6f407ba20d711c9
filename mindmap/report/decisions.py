"""What a policy decided in a closed-loop episode: a PolicyActor that logs every decision, and a probe on the
attention of its first cross-attention layer (which tokens each decision looked at)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from mindmap.policy.model import token_streams
from mindmap.stages.evaluate import PolicyActor, checkpoint_config, make_actor


class AttentionProbe:
    """Forward hook on one MultiHeadAttention: keeps the last call's weights (B, H, Nq, Nk)."""

    def __init__(self, attn):
        self.attn, self.weights = attn, None
        attn.register_forward_hook(self._hook)

    def _hook(self, module, args, output):
        query, context, query_pos, context_pos, key_mask = (list(args) + [None])[:5]
        q = module.rotary.rotate(module._heads(module.q(query)), module.rotary(query_pos))
        k = module.rotary.rotate(module._heads(module.k(context)), module.rotary(context_pos))
        logits = q @ k.transpose(-1, -2) / module.head_dim ** 0.5
        if key_mask is not None:
            logits = logits.masked_fill(~key_mask[:, None, None, :], float("-inf"))
        self.weights = torch.softmax(logits, dim=-1)

    def token_weights(self) -> np.ndarray:
        """(Nk,) the last call's weight on each context token, mean over heads and then over the action queries."""
        return self.weights[0].float().mean(0).mean(0).cpu().numpy()


def context_tokens(cfg, batch: dict, workspace) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(xyz (N,3) world metres, stream name (N,), valid (N,) bool) of a decision's context tokens in the order the
    policy concatenates them (the order of the attention weights); valid: unmasked and inside the workspace box,
    as the policy drops the others too."""
    streams = token_streams(cfg.model)
    xyz = np.concatenate([batch[f"{s}_xyz"][0].numpy() for s in streams])
    names = np.concatenate([[s] * batch[f"{s}_xyz"].shape[1] for s in streams])
    box = np.asarray(workspace)
    valid = np.concatenate([batch[f"{s}_mask"][0].numpy() for s in streams])
    return xyz, names, valid & ((xyz >= box[:3]) & (xyz <= box[3:])).all(axis=1)


class DecisionLog(PolicyActor):
    """A PolicyActor that keeps, per decision of the current episode: ego RGB and its camera frame, the robot
    state, the keypose chosen, the control step, whether a hand held something and the memory cue's body positions
    (world metres); with a probe, also the attention weights over the tokens and the batch they came from."""

    def __init__(self, *args, probe: AttentionProbe | None = None, **kw):
        super().__init__(*args, **kw)
        self.probe, self.decisions = probe, []

    def reset(self, seed):
        self.decisions = []
        super().reset(seed)

    def choose_next(self):
        held = bool(self.env.robot_state().closedness.max() > 0.5)
        keypose = super().choose_next()
        frame, _ = self.latest
        record = dict(rgb=frame.rgb.copy(), frame=frame, state=self.env.robot_state(), keypose=keypose,
                      held=held, step=self.env.steps,
                      cue=np.array([self.env.body_pos(n) for n in self.env.cue_body_names()]))
        if self.probe is not None:
            record["weights"] = self.probe.token_weights()
            record["batch"] = self.last_batch
        self.decisions.append(record)
        return keypose


def load_actor(checkpoint: Path, overrides=(), probe: bool = True):
    """(config, env, DecisionLog) of a checkpoint, built as evaluation builds its actor; probe: record attention."""
    cfg = checkpoint_config(checkpoint, list(overrides))
    env, actor = make_actor(cfg, "policy", checkpoint, policy_actor=DecisionLog)  # as evaluation builds it
    if probe:
        actor.probe = AttentionProbe(actor.policy.model.cross_layers[0].attn)
    return cfg, env, actor
