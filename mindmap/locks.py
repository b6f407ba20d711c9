"""Advisory file locks: a stage directory or a runs.csv is written by one process at a time."""
from __future__ import annotations

import contextlib
from pathlib import Path


@contextlib.contextmanager
def exclusive_lock(path: str | Path):
    """Hold an exclusive advisory lock on the file `path` (created if missing) while the block runs.

    Where locking is unsupported (Windows, some NFS mounts) this degrades to no lock rather than failing
    the caller. Yields whether the lock is held.
    """
    try:
        import fcntl
    except ImportError:
        yield False
        return
    with open(path, "a") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX)
        except OSError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
