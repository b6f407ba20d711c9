"""Evaluation with W simulator processes: each runs episodes, this process runs the policy (and, on a GPU, the VFM)
for all of them; on the CPU each worker featurizes its own frames (mindmap.stages.evaluate.evaluate_in_workers).

A worker's actor holds a RemoteExtractor and a RemotePolicy: instead of computing, they send a request and wait.
Whenever the server is free it answers every request that has arrived, with one VFM call per input size and one
policy sampling call, on runtime.device. It never waits for a batch to fill, so the simulators run while it
computes, and the more workers, the larger the batches that gather meanwhile (continuous batching).

Each episode keeps its own noise generator (its state travels with the request), so it draws the same noise as in
the serial evaluation. Results differ from it only by a batch's float sums: 0 for DINOv2 on the CPU, 6e-8 m on a
decision, which the closed loop can still amplify into another outcome (docs/scaling.md). A worker that dies (a
simulator crash, the OOM killer) fails its episode with that reason and a new worker takes the next one; three
deaths in a row end the evaluation with an error (workers that cannot run at all must not look like failed
episodes).

Messages: worker -> server ("features", input_size, rgb) | ("decide", batch, generator state, sampler, steps) |
("result", EpisodeResult) | ("error", traceback); server -> worker: a seed, None (stop), features, or
(keypose arrays, generator state).
"""
from __future__ import annotations

import multiprocessing
import time
import traceback
from collections import deque
from multiprocessing.connection import Connection, wait
from typing import Callable

import numpy as np
import torch

from mindmap.config import FeaturesConfig
from mindmap.device import autocast
from mindmap.features.base import FeatureExtractor
from mindmap.images import check_rgb


class RemoteExtractor(FeatureExtractor):
    """A FeatureExtractor (name, stride, dim of the server's) whose features the server computes."""

    def __init__(self, conn: Connection, cfg: FeaturesConfig, name: str, stride: int, dim: int):
        self.name, self.stride, self.dim = name, stride, dim
        super().__init__(cfg)
        self.conn = conn

    def extract(self, rgb: np.ndarray) -> np.ndarray:
        check_rgb(rgb, batched=True)
        self.conn.send(("features", self.input_size, np.ascontiguousarray(rgb)))
        return self.conn.recv()


class RemotePolicy:
    """Policy.sample, answered by the server in a batch with the other workers' decisions."""

    def __init__(self, conn: Connection):
        self.conn = conn

    def sample(self, batch: dict, generator: torch.Generator, sampler: str, steps: int) -> dict:
        self.conn.send(("decide", {k: v.numpy() for k, v in batch.items()}, generator.get_state(), sampler, steps))
        out, state = self.conn.recv()
        generator.set_state(state)
        return {k: torch.from_numpy(v) for k, v in out.items()}


def worker_loop(conn: Connection, run_episode: Callable) -> None:
    """A worker's life: run_episode(seed) for each seed received until None; an exception ends the evaluation
    (sent to the server with its traceback), as it would in the serial path."""
    while (seed := conn.recv()) is not None:
        try:
            result = run_episode(seed)
        except Exception:
            conn.send(("error", traceback.format_exc()))
            return
        conn.send(("result", result))


MAX_DEATHS_IN_A_ROW = 3


class Worker:
    def __init__(self, context, target: Callable, args: tuple):
        self.conn, child = context.Pipe()
        self.process = context.Process(target=target, args=(child, *args), daemon=True)
        self.process.start()
        child.close()
        self.seed, self.started, self.request = None, 0.0, None


def serve(target: Callable, args: tuple, workers: int, seeds: list[int], policy, extractor: FeatureExtractor | None,
          device: torch.device, precision: str, on_result: Callable, died: Callable) -> None:
    """Run `seeds` on `workers` spawned processes target(conn, *args) (each ends in worker_loop), answering their
    requests in batches; on_result(result) for each finished episode, died(seed, reason, wall_s) for one whose
    worker died."""
    context = multiprocessing.get_context("spawn")  # a forked torch/OpenMP/EGL runtime can hang
    queue, pool = deque(seeds), [Worker(context, target, args) for _ in range(min(workers, len(seeds)))]
    deaths_in_a_row = 0  # workers that keep dying (a broken install, no GL) are the evaluation's failure
    extractors = {extractor.input_size: extractor} if extractor is not None else {}  # none for an expert
    try:
        while queue or any(w.seed is not None for w in pool):
            for worker in pool:
                if worker.seed is None and queue:
                    worker.seed, worker.started = queue.popleft(), time.perf_counter()
                    worker.conn.send(worker.seed)
            computing = [w for w in pool if w.seed is not None and w.request is None]
            pending = any(w.request is not None for w in pool)
            if computing:  # what has arrived; block only when nothing waits to be answered
                for conn in wait([w.conn for w in computing], timeout=0 if pending else None):
                    worker = next(w for w in computing if w.conn is conn)
                    try:
                        message = conn.recv()
                    except (EOFError, ConnectionResetError):
                        worker.process.join(timeout=10)
                        reason = f"worker died (exit code {worker.process.exitcode})"
                        deaths_in_a_row += 1
                        if deaths_in_a_row >= MAX_DEATHS_IN_A_ROW:
                            raise RuntimeError(f"{deaths_in_a_row} evaluation workers in a row died ({reason}), "
                                               f"the last on seed {worker.seed}: not an episode's failure") from None
                        died(worker.seed, reason, time.perf_counter() - worker.started)
                        pool[pool.index(worker)] = Worker(context, target, args)
                        continue
                    if message[0] == "result":
                        on_result(message[1])
                        worker.seed, deaths_in_a_row = None, 0
                    elif message[0] == "error":
                        raise RuntimeError(f"evaluation worker failed on seed {worker.seed}:\n{message[1]}")
                    else:
                        worker.request = message
            waiting = [w for w in pool if w.request is not None]
            answer_features([w for w in waiting if w.request[0] == "features"], extractors)
            answer_decisions([w for w in waiting if w.request[0] == "decide"], policy, device, precision)
            for worker in waiting:
                worker.request = None
    finally:  # idle workers stop on None; one still in an episode (an error ended the evaluation) is stopped
        for worker in pool:
            if worker.seed is None and worker.process.is_alive():
                worker.conn.send(None)
            else:
                worker.process.terminate()
        for worker in pool:
            worker.process.join(timeout=30)


def answer_features(waiting: list[Worker], extractors: dict[int, FeatureExtractor]) -> None:
    """One VFM call per input size over every waiting worker's frames."""
    for size in sorted({w.request[1] for w in waiting}):
        group = [w for w in waiting if w.request[1] == size]
        if size not in extractors:
            extractors[size] = next(iter(extractors.values())).resized(size)
        frames = [w.request[2] for w in group]
        features = extractors[size].extract(np.concatenate(frames))
        for worker, part in zip(group, np.split(features, np.cumsum([len(f) for f in frames])[:-1])):
            worker.conn.send(part)


def answer_decisions(waiting: list[Worker], policy, device: torch.device, precision: str) -> None:
    """One policy sampling call per (sampler, steps) over every waiting worker's decision, each row with its
    episode's generator."""
    for key in sorted({w.request[3:] for w in waiting}):
        group = [w for w in waiting if w.request[3:] == key]
        batch = {name: torch.from_numpy(np.concatenate([w.request[1][name] for w in group])).to(device)
                 for name in group[0].request[1]}
        generators = [torch.Generator().set_state(w.request[2]) for w in group]
        with torch.inference_mode(), autocast(device, precision):
            out = policy.sample(batch, generator=generators, sampler=key[0], steps=key[1])
        out = {name: value.float().cpu().numpy() for name, value in out.items()}
        for row, (worker, generator) in enumerate(zip(group, generators)):
            worker.conn.send(({name: value[row:row + 1] for name, value in out.items()}, generator.get_state()))
