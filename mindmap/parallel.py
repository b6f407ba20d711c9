"""Worker processes for the stages made of independent episodes (demos, dataset): how many, and the pool.

Every worker is a spawned process that imports mindmap afresh, so it runs one torch/OpenMP thread with the same
numerics as a single process: an episode's output does not depend on which process made it (tested per stage).
"""
from __future__ import annotations

import multiprocessing
import os
from collections import deque
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from typing import Callable, Iterable, Iterator

from mindmap.config import ConfigError

WORKERS_ENV = "MINDMAP_WORKERS"


def default_workers() -> int:
    """$MINDMAP_WORKERS, else the usable cores, at most 4 (each worker holds a simulator or a vision model, ~1 GB)."""
    value = os.environ.get(WORKERS_ENV, "")
    if value and not (value.isdigit() and int(value) >= 1):
        raise ConfigError(f"{WORKERS_ENV}={value!r}: expected a whole number >= 1")
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1  # macOS
    return int(value) if value else min(4, cores)


class InlineExecutor(Executor):
    """The Executor interface in this process: a job runs when it is submitted (workers = 1)."""

    def __init__(self, initializer=None, initargs=()):
        if initializer is not None:
            initializer(*initargs)

    def submit(self, fn, /, *args, **kwargs) -> Future:
        future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except Exception as err:  # raised by result(), as from a process pool
            future.set_exception(err)
        return future


def episode_pool(workers: int, initializer=None, initargs=()) -> Executor:
    """`workers` spawned processes (spawn, not fork: a forked torch/OpenMP/EGL runtime can hang), or this one."""
    if workers <= 1:
        return InlineExecutor(initializer, initargs)
    return ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=initializer, initargs=initargs)


def in_order(pool: Executor, fn: Callable, items: Iterable, workers: int) -> Iterator:
    """fn(item) for every item, yielded in the items' order, with workers + 1 jobs in flight (one queued, so a
    worker rarely waits): a consumer that stops early (enough demos) wastes at most that many, none with one worker."""
    ahead = 1 if workers <= 1 else workers + 1
    pending: deque[Future] = deque()
    for item in items:
        pending.append(pool.submit(fn, item))
        if len(pending) >= ahead:
            yield pending.popleft().result()
    while pending:
        yield pending.popleft().result()
