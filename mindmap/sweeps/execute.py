"""Run a planned sweep: skip finished rows, reuse published ones, launch the rest, write runs.csv and table.md."""
from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Iterator

from mindmap import console, pipeline
from mindmap.cache import DONE, run_dir_name, stage_dir, stage_hash
from mindmap.config import ExperimentConfig
from mindmap.config_io import from_json, to_json
from mindmap.data.demo_manifest import archive_manifest
from mindmap.errors import ConfigError
from mindmap.features.dinov2 import onnx_path
from mindmap.report import append_run, finished_keys, read_runs, write_outputs
from mindmap.sweeps import ledger
from mindmap.sweeps.definition import PUBLISHED_DIR, table_order
from mindmap.sweeps.reuse import check_same_configs, published_runs, reuse_published


def execute(sweep: dict, configs: list[ExperimentConfig], args,
            earlier: dict[str, tuple[str, ...]], launcher, out: Path) -> int:
    commit = pipeline.loaded_commit()  # rows this process writes (failed runs included) carry the tree as it starts
    into_published = PUBLISHED_DIR in Path(out).resolve().parents
    if into_published and any(c.eval.split != "test" for c in configs):
        raise ConfigError(f"--out {out} is a published table: it holds test-split rows only (eval.split=test); "
                          "write dev-split runs elsewhere (the default --out does)")
    if commit.endswith("-dirty") and not args.allow_dirty and into_published:
        raise ConfigError(f"--out {out} is a published table and the code has uncommitted changes ({commit}): "
                          "commit them first (its rows name the commit they ran), or pass --allow-dirty")
    try:
        launcher.preflight()  # e.g. no sbatch on this machine: exit 2 before --out exists
    except ValueError as err:
        raise ConfigError(str(err)) from None
    if any(c.features.extractor == "dinov2_vits14" for c in configs):
        onnx_path()  # its weights come in a wheel pip does not install with the project: say so before any work
    csv_path = out / "runs.csv"
    done = finished_keys(csv_path)
    check_same_configs(configs, done, csv_path)
    published = published_runs(args.reuse_from, out)  # read before anything is written
    out.mkdir(parents=True, exist_ok=True)
    todo = reuse_published([c for c in configs if (c.task.name, c.variant, c.seed) not in done], published,
                           out, args.cache)
    console.info(f"{sweep['name']}: {len(configs)} runs, {len(configs) - len(todo)} already finished, "
                 f"{len(todo)} to do")
    runs = {to_json(c): (c, args.cache) for c in todo}
    jobs = [(cfg_json, str(args.cache), earlier[cfg_json]) for cfg_json in runs]
    if hasattr(launcher, "submit"):  # a cluster: jobs have ids, may outlive this process, and can run detached
        outcomes = cluster_outcomes(launcher, jobs, out, args.cache, args.detach)
    else:
        outcomes = ((job[0], outcome) for job, outcome in launcher.run(pipeline.run_job, jobs))
    failures = record_outcomes(outcomes, runs, out)
    # every row of runs.csv, in the order `python -m mindmap.results` gives (a definition's where --out is named after
    # one, e.g. results/paper), so a run restricted by --variants/--tasks hides no earlier row and verify agrees
    write_outputs(csv_path, *table_order(out, read_runs(csv_path)))
    if failures:
        return 1
    pending = ledger.submissions(out)
    if pending:
        print(f"{len(pending)} run(s) submitted and not finished; gather them with "
              f"python -m mindmap.sweep collect --out {out}")
    else:
        print(f"results: {csv_path}, {out / 'table.md'}")
    return 0


def run_name(cfg: ExperimentConfig) -> str:
    return run_dir_name(cfg.task.name, cfg.variant, cfg.seed, stage_hash(cfg, "eval"))


def record_outcome(cfg: ExperimentConfig, outcome, out: Path, cache: Path) -> dict:
    """Write one run's row (a failure's too) into out/runs.csv, its episodes first, then forget its job."""
    if isinstance(outcome, BaseException):
        row = pipeline.failed_row(cfg, outcome)
    else:
        row = outcome
        # before the row is written, so a kill never leaves a row without its episodes
        pipeline.archive_episodes(cfg, cache, out / "episodes")
        archive_manifest(stage_dir(cfg, cache, "demos"), out / "demo_manifests")
    append_run(out / "runs.csv", row)  # UsageError (exit 2) if another sweep wrote another config's row meanwhile
    ledger.forget(out, run_name(cfg))
    return row


def record_outcomes(outcomes: Iterator, runs: dict[str, tuple[ExperimentConfig, Path]], out: Path) -> list[dict]:
    """Record (config JSON, outcome) pairs as they come, runs[config JSON] naming the run's config and stage cache,
    with progress; returns the failed rows (also printed)."""
    failures, start, total = [], time.time(), len(runs)
    for index, (cfg_json, outcome) in enumerate(outcomes, 1):
        cfg, cache = runs[cfg_json]
        row = record_outcome(cfg, outcome, out, cache)
        if row["status"] != "ok":
            failures.append(row)
        elapsed = time.time() - start
        left = f", ~{elapsed / index * (total - index) / 60:.1f} min left" if index < total else ""
        console.info(f"[{index}/{total}] {cfg.task.name} {cfg.variant} seed={cfg.seed}: {row['status']} "
                     f"success={row['success_rate']} ({elapsed / 60:.1f} min elapsed{left})")
    if failures:
        print(f"{len(failures)} run(s) failed:", file=sys.stderr)
        for row in failures:
            print(f"  {row['task']} {row['variant']} seed={row['seed']}: {row['error']}", file=sys.stderr)
    return failures


def cluster_outcomes(launcher, jobs: list[tuple], out: Path, cache: Path,
                     detach: bool) -> Iterator[tuple[str, object]]:
    """(config JSON, outcome) of every job, on a launcher with job ids. A run submitted before (out/submitted/)
    is followed, not submitted again, unless its job has ended in failure: that failure is recorded and the run
    submitted anew. With detach, yields only what has ended by now and leaves the rest running."""
    follow = launcher.tracks_jobs  # a job that outlives this process can be found again by its id
    before = {s.config: s for s in ledger.submissions(out)} if follow else {}
    handles = {job[0]: launcher.attach(before[job[0]].job_id, before[job[0]].folder) for job in jobs
               if job[0] in before}
    finished = set()
    for cfg_json, outcome in launcher.wait(dict(handles), block=False):  # ended since: recorded; failed: again
        yield cfg_json, outcome
        del handles[cfg_json]
        if not isinstance(outcome, BaseException):
            finished.add(cfg_json)
    fresh = [job for job in jobs if job[0] not in handles and job[0] not in finished]
    if handles:
        console.info(f"following {len(handles)} run(s) submitted before; submitting {len(fresh)}")
    for job, handle in zip(fresh, submit_runs(launcher, fresh)):
        if follow:
            ledger.record(out, ledger.Submission(run=run_name(from_json(job[0])), job_id=handle.job_id,
                                                 folder=launcher.folder, config=job[0],
                                                 cache=str(Path(cache).resolve())))
        handles[job[0]] = handle
    if detach:
        console.info(f"{len(handles)} run(s) on the cluster; gather them with "
                     f"python -m mindmap.sweep collect --out {out} (or this command again)")
        return
    yield from launcher.wait(handles)


def submit_runs(launcher, jobs: list[tuple]) -> list:
    """Submit the runs' jobs (returns their submitit jobs); with per-group resources (data.*/policy.*) each dataset
    not yet built gets a data job first, which the run jobs start after."""
    after = []
    if launcher.split_stages and jobs:
        data = {}
        for cfg_json, root, earlier_json in jobs:
            for stage_json in (*earlier_json, cfg_json):
                directory = stage_dir(from_json(stage_json), Path(root), "dataset")
                if not (directory / DONE).is_file():
                    data.setdefault(directory, (stage_json, root))
        after = [job.job_id for job in launcher.submit(pipeline.prepare_job, list(data.values()), group="data")]
    return launcher.submit(pipeline.run_job, jobs, group="policy", after=after)


def collect(out: Path, wait: bool = False) -> int:
    """`python -m mindmap.sweep collect --out DIR`: write the rows of the runs out/submitted/ names whose jobs
    have ended (with wait, once all have), never submitting anything; exit 1 when one of them failed."""
    from mindmap.sweeps.launchers import SlurmLauncher  # only Slurm jobs outlive the driver that submitted them
    submitted = ledger.submissions(out)
    if not submitted:
        print(f"{out}: no submitted runs waiting to be collected")
        return 0
    launcher = SlurmLauncher()
    try:
        launcher.preflight()
    except ValueError as err:
        raise ConfigError(str(err)) from None
    done = finished_keys(out / "runs.csv")
    runs, handles = {}, {}
    for submission in submitted:
        cfg = from_json(submission.config)
        if done.get((cfg.task.name, cfg.variant, cfg.seed)) == stage_hash(cfg, "eval"):
            ledger.forget(out, submission.run)  # its row was written; the driver stopped before forgetting it
            continue
        runs[submission.config] = (cfg, Path(submission.cache))
        handles[submission.config] = launcher.attach(submission.job_id, submission.folder)
    failures = record_outcomes(launcher.wait(handles, block=wait, cancel_on_close=False), runs, out)
    write_outputs(out / "runs.csv", *table_order(out, read_runs(out / "runs.csv")))
    waiting = ledger.submissions(out)
    for submission in waiting:
        print(f"  {submission.run}: job {submission.job_id} {handles[submission.config].state}")
    print(f"{out}: {len(handles) - len(waiting)} run(s) collected, {len(waiting)} still queued or running")
    return 1 if failures else 0
