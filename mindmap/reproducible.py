"""One switch for bit-reproducible numerics on CPU, called by training, dataset building and evaluation.

Two process-level settings changed closed-loop episodes although config, checkpoint and seed were the same
(docs/findings.md, section 9):
- torch's oneDNN (mkldnn) kernels make results depend on the heap layout (31 against 29 decisions when the
  script around the policy only kept a list of arrays). Off; DINOv2 and a policy step are no slower.
- numpy's OpenBLAS sums differently with 1 and 2 threads, and takes its thread count from OMP_NUM_THREADS
  when numpy is first imported: `mindmap` sets that to 1, so `import numpy` before `import mindmap` gave 2
  threads, other PCA features on the first frame, and a 213-step episode where the CLI ran 203. Pinned to 1.
The torch thread count also changes float sums, so it is fixed when given.
"""
from __future__ import annotations


def reproducible_numerics(torch_threads: int | None = None) -> None:
    """Turn oneDNN off, run numpy's BLAS on one thread and, if given, fix torch's intra-op thread count."""
    import numpy  # noqa: F401  (threadpoolctl only sees BLAS libraries that are loaded)
    import torch
    from threadpoolctl import threadpool_limits
    torch.backends.mkldnn.enabled = False
    threadpool_limits(1, user_api="blas")  # not a context: the limit holds for the rest of the process
    if torch_threads is not None:
        torch.set_num_threads(torch_threads)  # after the BLAS limit, in case a loaded MKL counts as BLAS
