"""mindmap/reproducible.py: the same numbers however the process was started."""
import json
import os
import subprocess
import sys

import pytest

# numpy imported before mindmap starts OpenBLAS before mindmap has set OMP_NUM_THREADS=1: one thread per
# core, and a float32 matmul (the PCA of every feature) then sums in another order
SCRIPT = """
import hashlib, json, sys
if sys.argv[1] == "numpy_first":
    import numpy
import mindmap
import numpy as np
from threadpoolctl import threadpool_info
if sys.argv[2] == "fixed":
    from mindmap.reproducible import reproducible_numerics
    reproducible_numerics(1)
a = np.random.default_rng(1).standard_normal((512, 384)).astype(np.float32)
b = np.random.default_rng(2).standard_normal((384, 64)).astype(np.float32)
blas = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
print(json.dumps({"product": hashlib.sha256((a @ b).tobytes()).hexdigest(), "blas_threads": blas}))
"""


def _run(order: str, mode: str) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}  # as a fresh shell has it
    done = subprocess.run([sys.executable, "-c", SCRIPT, order, mode], capture_output=True, text=True,
                          check=True, env=env)
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_numpy_blas_is_pinned_to_one_thread_whatever_the_import_order():
    first, last = _run("numpy_first", "fixed"), _run("mindmap_first", "fixed")
    assert first["blas_threads"] == last["blas_threads"] == [1]
    assert first["product"] == last["product"]


CORES = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


@pytest.mark.skipif(CORES < 2, reason="one core: OpenBLAS starts with one thread anyway")
def test_without_the_pin_import_order_changes_the_blas_thread_count():
    """The cause the pin removes (why the CLI and a script importing numpy first ran different episodes)."""
    first, last = _run("numpy_first", "unfixed"), _run("mindmap_first", "unfixed")
    assert last["blas_threads"] == [1] and first["blas_threads"][0] > 1
