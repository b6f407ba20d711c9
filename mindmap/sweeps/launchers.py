"""Launchers: run `fn(job)` for every job, here or on a cluster, and yield outcomes as jobs finish.

One interface for all of them:

    launcher = LAUNCHERS.get("local")(jobs=2)          # or LAUNCHERS.get("slurm")(partition="gpu", ...)
    for job, outcome in launcher.run(fn, jobs):
        if isinstance(outcome, BaseException): ...     # that job failed; the others go on
        else: ...                                      # fn(job)'s return value

`fn` must be a picklable module-level function and every job a picklable argument; `fn` is called
with the job as its only argument. An exception in a job is yielded as the outcome, never raised;
when it happened in another process, its remote traceback text is attached as `__cause__`
(a `RemoteTraceback`). Closing the generator early (Ctrl-C, break) cancels jobs not yet finished.

The slurm launcher also splits run() into submit() (job handles with ids), attach() (a handle from an id that an
earlier process submitted) and wait(), which the sweep uses to detach and to collect later (mindmap.sweeps.ledger).
"""
from __future__ import annotations

import concurrent.futures
import multiprocessing
import pickle
import shutil
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from mindmap.registry import LAUNCHERS

Outcome = Any  # fn's return value, or the BaseException the job raised


class RemoteTraceback(Exception):
    """The formatted traceback of an exception raised in another process (set as its __cause__)."""

    def __str__(self) -> str:
        return self.args[0]


class JobError(RuntimeError):
    """A job's exception that could not be pickled back; carries its type name, message and traceback."""


@dataclass(frozen=True)
class _Failure:
    """What a worker returns instead of raising, so the original exception type survives the trip."""
    exception: BaseException
    traceback: str


def call_capturing(fn: Callable, job: Any) -> Any:
    """Worker side: fn(job), or a _Failure holding its exception and traceback text."""
    try:
        return fn(job)
    except (Exception, SystemExit) as err:  # a job's sys.exit() is its failure, not the worker's
        text = traceback.format_exc()
        try:
            pickle.loads(pickle.dumps(err))  # some exceptions pickle but cannot be rebuilt
        except Exception:  # then send its type name and message instead
            err = JobError(f"{type(err).__name__}: {err}")
        return _Failure(err, text)


def _unwrap(value: Any) -> Outcome:
    """Caller side: turn a _Failure back into its exception with the remote traceback as cause."""
    if isinstance(value, _Failure):
        value.exception.__cause__ = RemoteTraceback(value.traceback)
        return value.exception
    return value


# ---------------------------------------------------------------- local

@LAUNCHERS.register("local")
class LocalLauncher:
    """Run jobs on this machine: in-process one after another (jobs=1), or in `jobs` spawned processes."""

    def __init__(self, jobs: int = 1):
        if not isinstance(jobs, int) or jobs < 1:
            raise ValueError(f"local launcher: jobs={jobs!r}; expected an integer >= 1")
        self.jobs = jobs

    def preflight(self) -> None:
        """Nothing to check: this machine runs the jobs."""

    def run(self, fn: Callable, jobs: Sequence[Any]) -> Iterator[tuple[Any, Outcome]]:
        """Yield (job, fn(job) or its exception) for every job, in completion order."""
        if self.jobs == 1:
            yield from self._run_sequential(fn, jobs)
        else:
            yield from self._run_pool(fn, jobs)

    @staticmethod
    def _run_sequential(fn: Callable, jobs: Sequence[Any]) -> Iterator[tuple[Any, Outcome]]:
        for job in jobs:
            try:
                outcome = fn(job)
            except (Exception, SystemExit) as err:  # KeyboardInterrupt still stops the sweep
                outcome = err
            yield job, outcome

    def _run_pool(self, fn: Callable, jobs: Sequence[Any]) -> Iterator[tuple[Any, Outcome]]:
        # spawn, not fork: torch/OpenMP/MuJoCo-GL state does not survive a fork safely
        context = multiprocessing.get_context("spawn")
        pool = concurrent.futures.ProcessPoolExecutor(max_workers=min(self.jobs, max(1, len(jobs))),
                                                      mp_context=context)
        try:
            futures = {pool.submit(call_capturing, fn, job): job for job in jobs}
            for future in concurrent.futures.as_completed(futures):
                try:
                    outcome = _unwrap(future.result())
                except Exception as err:  # the worker itself died (e.g. killed for memory)
                    outcome = err
                yield futures[future], outcome
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


# ---------------------------------------------------------------- slurm (submitit)

STAGE_GROUPS = ("data", "policy")  # data: demos + dataset (simulator, TSDF, VFM); policy: training + evaluation


@dataclass(frozen=True)
class SlurmOptions:
    """Resources of one job, passed to submitit's update_parameters (the slurm_ keys only matter on Slurm)."""
    partition: str | None = None
    account: str | None = None
    qos: str | None = None
    constraint: str | None = None
    timeout_min: int = 24 * 60
    cpus_per_task: int = 2
    gpus_per_node: int = 0
    mem_gb: int = 16

    def __post_init__(self):
        for name in ("timeout_min", "cpus_per_task", "mem_gb"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"slurm launcher: {name}={value!r}; expected an integer >= 1")
        if not isinstance(self.gpus_per_node, int) or self.gpus_per_node < 0:
            raise ValueError(f"slurm launcher: gpus_per_node={self.gpus_per_node!r}; expected an integer >= 0")

    def executor_parameters(self) -> dict:
        params = {"timeout_min": self.timeout_min, "cpus_per_task": self.cpus_per_task,
                  "gpus_per_node": self.gpus_per_node, "mem_gb": self.mem_gb}
        for name in ("partition", "account", "qos", "constraint"):
            if getattr(self, name):  # the slurm_ prefix: other executors ignore it
                params[f"slurm_{name}"] = getattr(self, name)
        return params


OPTION_FIELDS = tuple(SlurmOptions.__dataclass_fields__)


class SlurmJobError(RuntimeError):
    """A job that ended without a result (cancelled, timed out, out of memory, node failure): Slurm's state."""


def _import_submitit():
    try:
        import submitit
    except ImportError:
        raise ImportError("the slurm launcher needs submitit, which is not installed: "
                          "pip install -e .[slurm]") from None
    return submitit


@LAUNCHERS.register("slurm")
class SlurmLauncher:
    """Submit jobs through submitit.AutoExecutor: a Slurm job array, or local subprocesses with cluster="local".

    folder: where submitit keeps its pickles and logs (files are named by job id inside it).
    cluster: "slurm" (default) requires sbatch; "local" runs real subprocesses on this machine
        (submitit's LocalExecutor: every job at once, for testing the whole path without a cluster);
        None lets submitit pick (Slurm when available, else local).
    array_parallelism: at most this many array tasks run at once on the cluster.
    poll_s: seconds between completion checks (one sacct call each on Slurm); default 30 on a cluster, 1 locally.
    extra_parameters: more update_parameters keys, e.g. {"slurm_exclude": "node3"}.
    The remaining keyword arguments are SlurmOptions fields for every job, or, prefixed "data." or "policy.",
    for one group of stages only (e.g. policy.gpus_per_node=1): a run then becomes a data job and a policy job.
    """

    def __init__(self, folder: str | Path = "runs/submitit", cluster: str | None = "slurm",
                 array_parallelism: int = 64, poll_s: float | None = None, extra_parameters: dict | None = None,
                 name: str = "mindmap", **options):
        if cluster not in (None, "slurm", "local"):
            raise ValueError(f"slurm launcher: cluster={cluster!r}; expected None, 'slurm' or 'local'")
        common, groups = {}, {group: {} for group in STAGE_GROUPS}
        for key, value in options.items():
            group, _, field = key.rpartition(".")
            if field not in OPTION_FIELDS or (group and group not in STAGE_GROUPS):
                raise ValueError(f"slurm launcher: unknown option {key!r}; allowed: folder, cluster, "
                                 f"array_parallelism, poll_s, extra_parameters, name, {', '.join(OPTION_FIELDS)}, "
                                 f"each of these also as data.KEY or policy.KEY")
            (groups[group] if group else common)[field] = value
        self.split_stages = any(groups.values())  # a separate data job only when its resources differ
        self.options = {group: SlurmOptions(**{**common, **groups[group]}) for group in STAGE_GROUPS}
        self.folder, self.cluster, self.name = str(folder), cluster, name
        self.array_parallelism = array_parallelism
        self.poll_s = poll_s if poll_s is not None else (1.0 if cluster == "local" else 30.0)
        self.extra_parameters = dict(extra_parameters or {})

    @property
    def tracks_jobs(self) -> bool:
        """Whether a job outlives this process and can be found again by its id (a real cluster, not local)."""
        return self.cluster == "slurm"

    def preflight(self) -> None:
        """ValueError when jobs cannot be submitted from here (no submitit, or no sbatch for a real cluster)."""
        try:
            _import_submitit()
        except ImportError as err:
            raise ValueError(str(err)) from None
        if self.cluster == "slurm" and shutil.which("sbatch") is None:
            raise ValueError("slurm launcher: sbatch not found on PATH; run the sweep on a Slurm login node, "
                             "or pass --launcher-opt cluster=local to run the same jobs as local subprocesses")

    def make_executor(self, group: str = "policy", after: Sequence[str] = ()):
        """The configured submitit executor for a group of stages, its jobs starting once `after` have ended."""
        submitit = _import_submitit()  # ImportError with the install command first
        try:
            self.preflight()
        except ValueError as err:
            raise RuntimeError(str(err)) from None
        executor = submitit.AutoExecutor(folder=self.folder, cluster=self.cluster)
        extra = dict(self.extra_parameters)
        if after:  # afterany: a run whose data job failed rebuilds (and reports) it itself, under the stage lock
            extra["slurm_additional_parameters"] = {**extra.get("slurm_additional_parameters", {}),
                                                    "dependency": "afterany:" + ":".join(after)}
        executor.update_parameters(name=f"{self.name}-{group}", slurm_array_parallelism=self.array_parallelism,
                                   **self.options[group].executor_parameters(), **extra)
        return executor

    def submit(self, fn: Callable, jobs: Sequence[Any], group: str = "policy", after: Sequence[str] = ()) -> list:
        """Submit fn(job) for every job as one array; returns their submitit jobs in order (.job_id: the id)."""
        if not jobs:
            return []
        executor = self.make_executor(group, after)
        submitted = executor.map_array(call_capturing, [fn] * len(jobs), list(jobs))
        print(f"submitted {len(jobs)} {group} job(s) to {executor.cluster}; logs in {self.folder}", file=sys.stderr)
        return submitted

    def attach(self, job_id: str, folder: str | None = None):
        """The Slurm job of an id that a process before this one submitted, its files in folder (default this
        launcher's). Local jobs cannot be found again: only the process that started them can follow them."""
        return _import_submitit().SlurmJob(folder=folder or self.folder, job_id=job_id)

    def wait(self, handles: dict, block: bool = True, cancel_on_close: bool = True) -> Iterator[tuple[Any, Outcome]]:
        """Yield (key, outcome) for each {key: submitit job} as it ends; without block, only those ended now.
        Closing the generator early cancels those still pending (unless cancel_on_close is False)."""
        pending = dict(handles)
        try:
            while pending:
                next(iter(pending.values())).get_info(mode="force")  # one sacct call refreshes every job
                for key in [k for k, job in pending.items() if job.done()]:
                    yield key, self._outcome(pending.pop(key))
                if not block:
                    return
                if pending:
                    time.sleep(self.poll_s)
        finally:
            if block and cancel_on_close:
                for job in pending.values():  # closed early: do not leave orphaned jobs behind
                    try:
                        job.cancel(check=False)
                    except Exception:  # cancelling is best effort; the sweep can resume anyway
                        pass

    def run(self, fn: Callable, jobs: Sequence[Any]) -> Iterator[tuple[Any, Outcome]]:
        """Submit all jobs as one array, then yield (job, outcome) as each finishes."""
        jobs = list(jobs)
        handles = dict(enumerate(self.submit(fn, jobs)))
        for index, outcome in self.wait(handles):
            yield jobs[index], outcome

    @staticmethod
    def _outcome(job) -> Outcome:
        submitit = _import_submitit()
        try:
            return _unwrap(job.result())
        except submitit.core.utils.UncompletedJobError:  # ended without a result: say what Slurm says it ended as
            return SlurmJobError(f"slurm job {job.job_id} ended {job.state} without a result; "
                                 f"its log: {job.paths.stderr}")
        except Exception as err:  # a result file that cannot be read
            return err


# ---------------------------------------------------------------- from the command line

_OPTION_TYPES = {"folder": str, "cluster": str, "array_parallelism": int, "poll_s": float, "name": str,
                 "partition": str, "account": str, "qos": str, "constraint": str,
                 "timeout_min": int, "cpus_per_task": int, "gpus_per_node": int, "mem_gb": int}


def parse_launcher_options(items: Sequence[str]) -> dict:
    """`["partition=gpu", "policy.gpus_per_node=1"]` -> typed keyword arguments for the slurm launcher."""
    options = {}
    for item in items:
        key, sep, text = item.partition("=")
        group, _, field = key.rpartition(".")
        known = field in _OPTION_TYPES and (not group or (group in STAGE_GROUPS and field in OPTION_FIELDS))
        if not sep or not known:
            raise ValueError(f"launcher option {item!r}: expected KEY=VALUE with KEY one of "
                             f"{', '.join(_OPTION_TYPES)}; the resources ({', '.join(OPTION_FIELDS)}) also as "
                             f"data.KEY (demos, dataset) or policy.KEY (train, evaluate)")
        try:
            options[key] = _OPTION_TYPES[field](text)
        except ValueError:
            raise ValueError(f"launcher option {item!r}: expected {_OPTION_TYPES[field].__name__}") from None
    return options


def make_launcher(name: str, jobs: int = 1, options: Sequence[str] = (), cache: str | Path = "runs"):
    """The launcher a sweep CLI asks for: `--launcher NAME --jobs N --launcher-opt KEY=VALUE ...`.

    local: jobs processes (no options). slurm: options are SlurmLauncher keywords; jobs > 1 caps
    how many array tasks run at once (array_parallelism) unless that option is given; submitit's files go
    to <cache>/submitit unless folder= is given.
    """
    launcher_cls = LAUNCHERS.get(name)
    kwargs = parse_launcher_options(options)
    if launcher_cls is LocalLauncher:
        if kwargs:
            raise ValueError(f"the local launcher takes no options (got {sorted(kwargs)}); use --jobs N")
        return LocalLauncher(jobs=jobs)
    if launcher_cls is SlurmLauncher:
        kwargs.setdefault("folder", str(Path(cache).resolve() / "submitit"))
        if jobs > 1:
            kwargs.setdefault("array_parallelism", jobs)
    return launcher_cls(**kwargs)
