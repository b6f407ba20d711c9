"""Launchers: the local one in-process and with 2 spawned processes, the slurm one through submitit's
local executor running real subprocess jobs; a failing job yields its exception, the others succeed."""
import json
import os
import sys
from pathlib import Path

import pytest

from mindmap.registry import LAUNCHERS
from mindmap.sweeps.launchers import LocalLauncher, RemoteTraceback, SlurmLauncher, SlurmOptions

TESTS_DIR = str(Path(__file__).resolve().parent)


def square(x):
    """A tiny job: x*x and the id of the process that ran it; negative x fails."""
    if x < 0:
        raise ValueError(f"negative input {x}")
    return x * x, os.getpid()


def collect(launcher, jobs):
    return dict(launcher.run(square, jobs))


def test_registered_by_name():
    assert LAUNCHERS.get("local") is LocalLauncher and LAUNCHERS.get("slurm") is SlurmLauncher


def test_local_sequential_in_process_failure_does_not_stop_the_rest():
    outcomes = list(LAUNCHERS.get("local")().run(square, [1, -2, 3]))
    assert [job for job, _ in outcomes] == [1, -2, 3]  # sequential: submission order
    assert outcomes[0][1] == (1, os.getpid()) and outcomes[2][1] == (9, os.getpid())
    assert isinstance(outcomes[1][1], ValueError) and "negative input -2" in str(outcomes[1][1])


def test_local_two_processes():
    outcomes = collect(LAUNCHERS.get("local")(jobs=2), [2, -1, 4])
    assert outcomes[2][0] == 4 and outcomes[4][0] == 16
    assert os.getpid() not in (outcomes[2][1], outcomes[4][1])  # ran in worker processes
    error = outcomes[-1]
    assert isinstance(error, ValueError) and "negative input -1" in str(error)
    assert isinstance(error.__cause__, RemoteTraceback) and "in square" in str(error.__cause__)


def test_local_rejects_bad_job_count():
    with pytest.raises(ValueError, match="jobs=0; expected an integer >= 1"):
        LocalLauncher(jobs=0)


def test_slurm_options_map_to_submitit_parameters():
    params = SlurmOptions(partition="gpu", timeout_min=30, gpus_per_node=1).executor_parameters()
    assert params == {"timeout_min": 30, "cpus_per_task": 2, "gpus_per_node": 1, "mem_gb": 16,
                      "slurm_partition": "gpu"}
    with pytest.raises(ValueError, match="mem_gb=0; expected an integer >= 1"):
        SlurmOptions(mem_gb=0)
    with pytest.raises(ValueError, match=r"unknown option 'partitoin'"):
        SlurmLauncher(partitoin="gpu")
    with pytest.raises(ValueError, match="cluster='pbs'"):
        SlurmLauncher(cluster="pbs")


def test_slurm_without_submitit_names_the_install_command(monkeypatch):
    monkeypatch.setitem(sys.modules, "submitit", None)  # makes `import submitit` raise ImportError
    with pytest.raises(ImportError, match=r"pip install -e \.\[slurm\]"):
        list(SlurmLauncher(cluster="local").run(square, [1]))


def test_slurm_launcher_through_submitit_local_executor(tmp_path, monkeypatch):
    pytest.importorskip("submitit", reason="submitit is not installed (pip install -e .[slurm])")
    # the job subprocesses unpickle `square` by reference, so they must be able to import this module
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([TESTS_DIR, os.environ.get("PYTHONPATH", "")]))
    launcher = LAUNCHERS.get("slurm")(folder=tmp_path / "%j", cluster="local", poll_s=0.2,
                                      timeout_min=5, cpus_per_task=1, mem_gb=1)
    outcomes = collect(launcher, [3, -5])
    assert outcomes[3][0] == 9 and outcomes[3][1] != os.getpid()  # ran in a real subprocess
    error = outcomes[-5]
    assert isinstance(error, ValueError) and "negative input -5" in str(error)  # the original type survives
    assert "in square" in str(error.__cause__)
    assert any(tmp_path.rglob("*_log.out"))  # submitit's own logs are where the launcher said


def test_make_launcher_from_cli_options():
    from mindmap.sweeps.launchers import make_launcher
    local = make_launcher("local", jobs=3)
    assert isinstance(local, LocalLauncher) and local.jobs == 3
    slurm = make_launcher("slurm", jobs=4, options=["partition=gpu", "timeout_min=90", "cluster=local"])
    policy = slurm.options["policy"]
    assert policy.partition == "gpu" and policy.timeout_min == 90 and slurm.array_parallelism == 4
    with pytest.raises(ValueError, match="timeout_min=soon.*expected int"):
        make_launcher("slurm", options=["timeout_min=soon"])
    with pytest.raises(ValueError, match="KEY one of folder"):
        make_launcher("slurm", options=["qos"])
    with pytest.raises(ValueError, match="gpus=1.*gpus_per_node.*data.KEY"):  # a misspelt key, with the known ones
        make_launcher("slurm", options=["gpus=1"])
    with pytest.raises(ValueError, match="'data.folder=x'"):  # only resources differ per group
        make_launcher("slurm", options=["data.folder=x"])
    assert slurm.folder == str(Path("runs").resolve() / "submitit")  # submitit names its files by job id inside


def test_per_group_resources_split_a_run_into_a_data_and_a_policy_job():
    from mindmap.sweeps.launchers import make_launcher
    same = make_launcher("slurm", options=["gpus_per_node=1", "account=lab"])
    assert not same.split_stages and same.options["data"] == same.options["policy"]
    assert same.options["data"].executor_parameters()["slurm_account"] == "lab"
    split = make_launcher("slurm", options=["gpus_per_node=1", "data.gpus_per_node=0", "data.cpus_per_task=16"])
    assert split.split_stages
    assert (split.options["data"].gpus_per_node, split.options["data"].cpus_per_task) == (0, 16)
    assert (split.options["policy"].gpus_per_node, split.options["policy"].cpus_per_task) == (1, 2)
    with pytest.raises(ValueError, match="takes no options"):
        make_launcher("local", options=["mem_gb=4"])


def test_slurm_cluster_without_sbatch_says_how_to_test_locally(monkeypatch):
    pytest.importorskip("submitit", reason="submitit is not installed (pip install -e .[slurm])")
    import shutil
    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(RuntimeError, match="sbatch not found.*cluster=local"):
        list(SlurmLauncher().run(square, [1]))


class NeedsTwoArgs(Exception):
    def __init__(self, a, b):  # pickles, but cannot be rebuilt from its args
        super().__init__(f"{a}-{b}")


def raise_unrebuildable(job):
    raise NeedsTwoArgs(job, "x")


def test_an_exception_that_cannot_travel_comes_back_as_job_error():
    from mindmap.sweeps.launchers import JobError
    [(job, error)] = list(LocalLauncher(jobs=2).run(raise_unrebuildable, [7]))
    assert job == 7 and isinstance(error, JobError) and "NeedsTwoArgs: 7-x" in str(error)


class FakeJob:
    def __init__(self, job_id):
        self.job_id = job_id


class FakeCluster:
    """A launcher with job ids whose jobs end as `ended` says ({job id: outcome}); the rest stay running."""
    tracks_jobs, split_stages, folder = True, False, "/submitit"

    def __init__(self, ended=None, first_id=0):
        self.ended, self.submitted, self.first_id = dict(ended or {}), [], first_id

    def submit(self, fn, jobs, group="policy", after=()):
        self.submitted += jobs
        return [self.attach(str(self.first_id + i)) for i in range(len(jobs))]

    def attach(self, job_id, folder=None):
        return FakeJob(job_id)

    def wait(self, handles, block=True, cancel_on_close=True):
        for key, job in list(handles.items()):
            if job.job_id in self.ended:
                yield key, self.ended[job.job_id]


def test_a_sweep_follows_its_submitted_jobs_and_submits_only_what_failed(tmp_path):
    from mindmap.config_io import to_json
    from mindmap.sweeps import ledger
    from mindmap.sweeps.execute import cluster_outcomes
    from mindmap.sweeps.launchers import SlurmJobError
    from mindmap.variants import build_config
    job = (to_json(build_config("cube_stacking", preset="smoke")), str(tmp_path / "cache"), ())
    run = lambda launcher, detach: list(cluster_outcomes(launcher, [job], tmp_path, tmp_path, detach))  # noqa: E731
    first = FakeCluster()
    assert run(first, detach=True) == [] and len(first.submitted) == 1  # detached: submitted, nothing waited for
    (entry,) = ledger.submissions(tmp_path)
    assert entry.job_id == "0" and entry.config == job[0] and entry.cache == str(tmp_path.resolve())
    (written,) = (tmp_path / ledger.LEDGER_DIR).glob("*.json")  # one written before 2026-12-24 also held "sweep"
    written.write_text(json.dumps(dict(json.loads(written.read_text()), sweep={"name": "s"})))
    assert ledger.submissions(tmp_path) == [entry]
    running = FakeCluster()
    assert run(running, detach=True) == [] and running.submitted == []  # still running: followed, not resubmitted
    cancelled = SlurmJobError("slurm job 0 ended CANCELLED by 0 without a result")
    again = FakeCluster(ended={"0": cancelled}, first_id=1)
    assert run(again, detach=True) == [(job[0], cancelled)]  # the failure is recorded,
    assert len(again.submitted) == 1 and ledger.submissions(tmp_path)[0].job_id == "1"  # and the run submitted anew
    finished = FakeCluster(ended={"1": {"status": "ok"}})
    assert run(finished, detach=False) == [(job[0], {"status": "ok"})] and finished.submitted == []


def test_the_sweep_checks_gpu_requests_and_detach_before_submitting(capsys):
    from mindmap.sweep import main
    dry = ["ablations", "--preset", "smoke", "--dry-run", "--launcher", "slurm"]
    assert main(dry + ["--nproc-per-node", "2", "--device", "cuda"]) == 2  # torchrun on 2 GPUs, a job with none
    assert "policy.gpus_per_node=2" in capsys.readouterr().err
    assert main(dry + ["--nproc-per-node", "2", "--device", "cuda", "--launcher-opt", "policy.gpus_per_node=2"]) == 0
    assert main(dry + ["--nproc-per-node", "2", "--device", "cpu"]) == 0  # gloo ranks need no GPU
    assert main(["ablations", "--preset", "smoke", "--dry-run", "--detach"]) == 2  # local jobs end with the driver
    assert "--detach" in capsys.readouterr().err
