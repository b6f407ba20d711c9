"""Test-wide settings: headless rendering and small thread pools (CI has 2 cores)."""
import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")
