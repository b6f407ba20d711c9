"""One switch for bit-reproducible torch on CPU, called by training, dataset building and evaluation.

oneDNN (mkldnn) kernels make results depend on the process's heap layout: with it on, the same
checkpoint and episode seed gave a different closed-loop mug episode when the script around it only
kept a list of arrays (31 against 29 decisions), and 9 of 33 replayed episodes ended differently.
With it off, three differently-built scripts gave the same episodes; DINOv2 and a policy step are
no slower (results/ANALYSIS.md, session 4). The thread count also changes float sums, so it is fixed.
Not yet enough: processes that hold different data can still produce different episodes (an evaluation
inside the sweep against a fresh one; results/ANALYSIS.md, session 4).
"""
from __future__ import annotations


def reproducible_torch(threads: int | None = None) -> None:
    """Turn oneDNN off and, if given, fix torch's intra-op thread count."""
    import torch
    torch.backends.mkldnn.enabled = False
    if threads is not None:
        torch.set_num_threads(threads)
