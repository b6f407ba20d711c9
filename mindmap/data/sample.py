"""The training sample: what the dataset builder stores per timestamp and the policy consumes.

A sample is a dict of tensors with these keys (batched: a leading B dimension). Points are world
metres; C is the feature dimension of the run (after PCA, if any); E end effectors; K history.
- rgbd_xyz (Nr,3) float32, rgbd_feat (Nr,C) float32, rgbd_mask (Nr,) bool   ego-camera tokens
- mesh_xyz (Nm,3) float32, mesh_feat (Nm,C) float32, mesh_mask (Nm,) bool   reconstruction tokens
- ext_xyz (Ne,3), ext_feat (Ne,C), ext_mask (Ne,)      external-camera tokens (privileged_camera only)
- history_pos (K,E,3), history_rot6d (K,E,6), history_closedness (K,E), history_head_yaw (K,)
- target_pos (E,3), target_rot6d (E,6), target_closedness (E,), target_head_yaw () float32
rot6d = the first two columns of the world-frame rotation matrix, concatenated (column 0, then 1).
History index K-1 is the most recent keypose; padding repeats the oldest.
"""
from __future__ import annotations

from dataclasses import dataclass

TOKEN_STREAMS = {"rgbd": "rgbd", "mesh": "mesh", "external": "ext"}
ACTION_KEYS = ("pos", "rot6d", "closedness", "head_yaw")


@dataclass(frozen=True)
class PolicyShape:
    """What a dataset tells the policy beside its samples; a checkpoint keeps it (as its `meta` dict) to rebuild
    the network."""
    feature_dim: int                 # C, channels of every token's feature
    num_eef: int                     # E, end effectors (arm 1, humanoid 2)
    has_head: bool                   # head yaw is part of state and action
    workspace: tuple[float, ...]     # (xmin, ymin, zmin, xmax, ymax, zmax), world metres

    @classmethod
    def from_meta(cls, meta: dict) -> PolicyShape:
        """From a dataset's meta.json or a checkpoint's meta (extra keys are ignored)."""
        return cls(int(meta["feature_dim"]), int(meta["num_eef"]), bool(meta["has_head"]),
                   tuple(float(v) for v in meta["workspace"]))

    def as_meta(self) -> dict:
        return dict(feature_dim=self.feature_dim, num_eef=self.num_eef, has_head=self.has_head,
                    workspace=tuple(self.workspace))
