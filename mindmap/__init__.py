"""mindmap-repro: spatial memory in deep feature maps for 3D action policies, on robosuite/MuJoCo."""
import os

# One OpenMP thread unless the user says otherwise: on 2 cores open3d's integrate ran 2x slower with 2 threads,
# and up to 50x slower when another process competed for the cores (OpenMP spin-waits). Must precede open3d/torch.
os.environ.setdefault("OMP_NUM_THREADS", "1")
