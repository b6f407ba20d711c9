"""Sweeps on a real Slurm (tools/local_slurm.sh start): sbatch job arrays with per-group resources, a job cancelled
with scancel, a job requeued as a preemption would, and a driver that detaches and collects later.

Without a running Slurm these tests skip and say why; with MINDMAP_REQUIRE_SLURM=1 (as .ci/run sets) they fail
instead, so CI cannot pass without having run them."""
import csv
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mindmap import pipeline
from mindmap.cache import DONE, stage_dir
from mindmap.variants import build_config

pytest.importorskip("submitit")

# rgb features and one short episode: the tests are about the jobs, not the policy
RUN = ["--variants", "mindmap", "--seeds", "0", "--preset", "smoke", "--set", "eval.max_steps=40",
       "--set", "eval.episodes=1", "--set", "features.extractor=rgb"]
ON_SLURM = ["--launcher", "slurm", "--launcher-opt", "poll_s=1", "--launcher-opt", "mem_gb=2",
            "--launcher-opt", "timeout_min=20"]
LONGER_TRAINING = ["--set", "train.iterations=200", "--set", "train.val_every=5"]  # a checkpoint every 5 steps


def slurm_problem() -> str | None:
    """Why no Slurm cluster answers here, or None when one does."""
    if shutil.which("sbatch") is None:
        return "sbatch not found"
    try:
        states = subprocess.run(["sinfo", "-h", "-o", "%t"], capture_output=True, text=True, timeout=20)
    except subprocess.TimeoutExpired:
        return "sinfo did not answer in 20 s"
    if states.returncode != 0 or not {"idle", "mix", "alloc"} & set(states.stdout.split()):
        return f"no node up (sinfo: {(states.stdout + states.stderr).strip()!r})"
    return None


@pytest.fixture(scope="module")
def slurm():
    problem = slurm_problem()
    if problem:
        message = f"no running Slurm ({problem}); start one with `tools/local_slurm.sh start` (needs root)"
        if os.environ.get("MINDMAP_REQUIRE_SLURM") == "1":
            pytest.fail(message)
        pytest.skip(message)


@pytest.fixture(scope="module")
def shared_demos(tmp_path_factory):
    cfg = build_config("cube_stacking", preset="smoke")
    return cfg, pipeline.demos_stage(cfg, tmp_path_factory.mktemp("slurm_demos"), progress=False)


def new_cache(root: Path, shared_demos) -> Path:
    cfg, demos = shared_demos
    shutil.copytree(demos, stage_dir(cfg, root / "cache", "demos"))
    return root / "cache"


def sweep(root: Path, *args):
    cmd = [sys.executable, "-m", "mindmap.sweep", "ablations", "--tasks", "cube_stacking",
           "--cache", str(root / "cache"), "--out", str(root / "out"), *RUN, *args]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=root, timeout=600)


def collect(root: Path, *args):
    return subprocess.run([sys.executable, "-m", "mindmap.sweep", "collect", "--out", str(root / "out"), *args],
                          capture_output=True, text=True, cwd=root, timeout=600)


def rows(root: Path) -> list[dict]:
    with open(root / "out" / "runs.csv", newline="") as f:
        return list(csv.DictReader(f))


def submitted_job(root: Path) -> str:
    (path,) = (root / "out" / "submitted").glob("*.json")
    return json.loads(path.read_text())["job_id"]


def sacct(job_id: str, *fields: str, duplicates: bool = False) -> list[list[str]]:
    cmd = ["sacct", "-n", "-P", "-X", "-j", job_id, "-o", ",".join(fields)] + (["--duplicates"] if duplicates else [])
    return [line.split("|") for line in subprocess.check_output(cmd, text=True).splitlines() if line]


def wait_for(condition, what: str, timeout: float = 240):
    deadline = time.time() + timeout
    while not condition():
        if time.time() > deadline:
            raise AssertionError(f"gave up after {timeout:.0f} s waiting for {what}")
        time.sleep(0.5)


def train_dir(root: Path) -> Path:
    return next((root / "cache" / "train").iterdir())


def log(result) -> str:
    return result.stdout[-3000:] + result.stderr[-3000:]


TIMING = {"train_time_s", "eval_time_s", "wall_s"}


def episode_rows(run_dir: Path) -> list[dict]:
    with open(run_dir / "episodes.csv", newline="") as f:
        return [{k: v for k, v in row.items() if k not in TIMING} for row in csv.DictReader(f)]


def test_a_sweep_on_slurm_writes_the_rows_the_local_launcher_writes(tmp_path, slurm, shared_demos):
    started = time.strftime("%Y-%m-%dT%H:%M:%S")
    local, cluster = tmp_path / "local", tmp_path / "slurm"
    for root in (local, cluster):
        new_cache(root, shared_demos)
    assert (result := sweep(local)).returncode == 0, log(result)
    # per-group resources: the dataset gets a data job, the training and evaluation a policy job after it
    result = sweep(cluster, *ON_SLURM, "--launcher-opt", "data.cpus_per_task=1", "--launcher-opt",
                   "policy.cpus_per_task=2")
    assert result.returncode == 0, log(result)
    assert "submitted 1 data job(s)" in result.stderr and "submitted 1 policy job(s)" in result.stderr
    drop = lambda table: [{k: v for k, v in row.items() if k not in TIMING} for row in table]  # noqa: E731
    assert drop(rows(cluster)) == drop(rows(local)) and rows(cluster)[0]["status"] == "ok"
    (episodes,) = (cluster / "out" / "episodes").iterdir()
    assert episode_rows(episodes) == episode_rows(local / "out" / "episodes" / episodes.name)
    jobs = {}  # the jobs this test submitted, by name
    for line in subprocess.check_output(["sacct", "-n", "-P", "-X", "-o", "JobID,JobName,State,Start,End,AllocCPUS",
                                         "-S", started], text=True).splitlines():
        job_id, name, state, start, end, cpus = line.split("|")
        jobs[name] = (job_id, state, start, end, cpus)
    assert jobs["mindmap-data"][1] == jobs["mindmap-policy"][1] == "COMPLETED"
    assert (jobs["mindmap-data"][4], jobs["mindmap-policy"][4]) == ("1", "2")  # each group got what it asked
    assert jobs["mindmap-policy"][2] >= jobs["mindmap-data"][3]  # the policy job waited for the data job
    assert not (cluster / "out" / "submitted").exists() or not any((cluster / "out" / "submitted").iterdir())


def test_a_cancelled_job_is_recorded_with_slurms_state_and_resumes_on_the_next_submission(tmp_path, slurm,
                                                                                         shared_demos):
    new_cache(tmp_path, shared_demos)
    result = sweep(tmp_path, *ON_SLURM, *LONGER_TRAINING, "--detach")
    assert result.returncode == 0 and "collect --out" in result.stderr, log(result)
    job_id = submitted_job(tmp_path)
    wait_for(lambda: (tmp_path / "cache" / "train").is_dir() and (train_dir(tmp_path) / "last.pt").is_file(),
             "the first checkpoint")
    subprocess.run(["scancel", job_id], check=True)
    result = collect(tmp_path, "--wait")
    assert result.returncode == 1, log(result)
    (row,) = rows(tmp_path)
    assert row["status"] == "failed" and f"slurm job {job_id} ended CANCELLED" in row["error"], row
    assert not (train_dir(tmp_path) / DONE).exists()
    result = sweep(tmp_path, *ON_SLURM, *LONGER_TRAINING)  # the same command again: submits the failed run anew
    assert result.returncode == 0, log(result)
    (row,) = rows(tmp_path)
    assert row["status"] == "ok"
    done = json.loads((train_dir(tmp_path) / DONE).read_text())
    assert done["iterations"] == 200 and 5 <= done["resumed_at"] < 200  # from the cancelled job's last checkpoint


def test_a_requeued_job_resumes_from_its_last_checkpoint_and_collect_submits_nothing(tmp_path, slurm, shared_demos):
    new_cache(tmp_path, shared_demos)
    result = sweep(tmp_path, *ON_SLURM, *LONGER_TRAINING, "--detach")
    assert result.returncode == 0, log(result)
    job_id = submitted_job(tmp_path)
    result = sweep(tmp_path, *ON_SLURM, *LONGER_TRAINING, "--detach")  # again while it runs: follows, not submits
    assert result.returncode == 0 and "following 1 run(s) submitted before; submitting 0" in result.stderr, log(result)
    assert submitted_job(tmp_path) == job_id
    wait_for(lambda: (tmp_path / "cache" / "train").is_dir() and (train_dir(tmp_path) / "last.pt").is_file(),
             "the first checkpoint")
    subprocess.run(["scontrol", "requeue", job_id], check=True)  # what a preemption with requeue does
    result = collect(tmp_path, "--wait")
    assert result.returncode == 0, log(result)
    (row,) = rows(tmp_path)
    assert row["status"] == "ok"
    done = json.loads((train_dir(tmp_path) / DONE).read_text())
    assert done["iterations"] == 200 and 5 <= done["resumed_at"] < 200
    states = [state for (state,) in sacct(job_id, "State", duplicates=True)]
    assert states[0] == "REQUEUED" and states[-1] == "COMPLETED", states
    assert "no submitted runs waiting" in collect(tmp_path).stdout
