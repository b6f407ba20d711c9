"""Fixed-size random subsets of featurized vertices: the policy's reconstruction tokens."""
from __future__ import annotations

import numpy as np


def sample_vertices(verts, feats, n: int, rng_or_seed=None):
    """Pick `n` of the N vertices at random without replacement (seeded), zero-padding when N < n.

    verts (N,3), feats (N,F); rng_or_seed: a numpy Generator or an int seed. Returns xyz (n,3)
    float32, feat (n,F) float32 and mask (n,) bool (True for real vertices, which come first).
    """
    verts, feats = np.asarray(verts), np.asarray(feats)
    if verts.ndim != 2 or verts.shape[1] != 3:
        raise ValueError(f"verts: expected shape (N, 3), got {verts.shape}")
    if feats.ndim != 2 or len(feats) != len(verts):
        raise ValueError(f"feats: expected shape ({len(verts)}, F), got {feats.shape}")
    if int(n) != n or n < 0:
        raise ValueError(f"n: expected a non-negative int, got {n!r}")
    rng = rng_or_seed if isinstance(rng_or_seed, np.random.Generator) else np.random.default_rng(rng_or_seed)
    take = min(int(n), len(verts))
    pick = rng.choice(len(verts), size=take, replace=False)
    xyz = np.zeros((n, 3), np.float32)
    feat = np.zeros((n, feats.shape[1]), np.float32)
    mask = np.zeros(n, bool)
    xyz[:take], feat[:take], mask[:take] = verts[pick], feats[pick], True
    return xyz, feat, mask
