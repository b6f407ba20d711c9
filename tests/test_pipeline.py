"""The whole chain demos -> dataset -> train -> eval through the sweep CLI at smoke size: the same
code path as the real sweep, plus kill-and-resume and a failing run."""
import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from mindmap import pipeline
from mindmap.cache import DONE, stage_dir
from mindmap.variants import build_config

TINY = ["--preset", "smoke", "--set", "eval.max_steps=40", "--set", "eval.episodes=1"]


@pytest.fixture(scope="module")
def shared_demos(tmp_path_factory):
    """Smoke demos made once; every test's cache starts with a copy (demos are the slow stage)."""
    cfg = build_config("cube_stacking", preset="smoke")
    return cfg, pipeline.demos_stage(cfg, tmp_path_factory.mktemp("shared_cache"), progress=False)


@pytest.fixture()
def cache(tmp_path, shared_demos):
    cfg, demos = shared_demos
    shutil.copytree(demos, stage_dir(cfg, tmp_path / "cache", "demos"))
    return tmp_path / "cache"


def sweep(tmp_path, *args, **kwargs):
    cmd = [sys.executable, "-m", "mindmap.sweep", "ablations", "--tasks", "cube_stacking",
           "--cache", str(tmp_path / "cache"), "--out", str(tmp_path / "out"), *TINY, *args]
    return subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=900, **kwargs)


def rows(tmp_path):
    with open(tmp_path / "out" / "runs.csv", newline="") as f:
        return list(csv.DictReader(f))


def done_files(tmp_path):
    return {p: p.stat().st_mtime_ns for p in (tmp_path / "cache").rglob("DONE.json")}


@pytest.mark.slow
def test_a_sweep_trains_under_torchrun_and_evaluates_in_workers_and_its_row_says_so(tmp_path, cache):
    result = sweep(tmp_path, "--variants", "mindmap", "--seeds", "0", "--set", "eval.episodes=2", "--device", "cpu",
                   "--nproc-per-node", "2", "--eval-workers", "2")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    (row,) = rows(tmp_path)
    assert (row["status"], row["episodes"], row["device"], row["world_size"], row["eval_workers"]) == (
        "ok", "2", "cpu", "2", "2")
    train_dir, eval_dir = (next(p for p in (cache / stage).iterdir() if p.is_dir()) for stage in ("train", "eval"))
    assert json.loads((train_dir / "config.json").read_text())["runtime"]["nproc_per_node"] == 2
    assert json.loads((eval_dir / DONE).read_text())["eval_workers"] == 2
    assert {p.name for p in train_dir.iterdir()} == {"best.pt", "last.pt", "config.json", "log.csv", "pca.npz", DONE}


@pytest.mark.slow
def test_smoke_sweep_end_to_end_then_resume(tmp_path, cache):
    result = sweep(tmp_path, "--variants", "mindmap", "diffuser_actor", "--seeds", "0")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    table = rows(tmp_path)
    assert [(r["variant"], r["status"]) for r in table] == [("mindmap", "ok"), ("diffuser_actor", "ok")]
    assert all(int(r["episodes"]) == 1 for r in table)
    out = tmp_path / "out"
    table_md = (out / "table.md").read_text()
    assert "Cube Stacking" in table_md and "| diffuser_actor |" in table_md and (out / "success.png").stat().st_size > 1000
    cache = tmp_path / "cache"
    assert len(list((cache / "demos").iterdir())) == 1  # demos shared by both variants
    for stage in ("train", "eval"):
        assert len([p for p in (cache / stage).iterdir() if p.is_dir()]) == 2
    archived = sorted(p.name for p in (out / "episodes").iterdir())  # results/ keeps the per-episode rows
    assert archived == sorted(p.name for p in (cache / "eval").iterdir() if p.is_dir())
    assert all((out / "episodes" / name / "episodes.csv").read_bytes() == (cache / "eval" / name / "episodes.csv").read_bytes()
               for name in archived)
    demos = next((cache / "demos").iterdir())  # and the demo set's per-demo manifest
    manifest = (out / "demo_manifests" / f"{demos.name}.csv").read_text().splitlines()
    assert manifest[0].startswith("seed,status,frames") and len(manifest) == 1 + len(list(demos.glob("*.h5")))
    ckpt = next((cache / "train").iterdir())
    for name in ("best.pt", "last.pt", "config.json"):
        assert (ckpt / name).is_file()
    # a second invocation finds everything finished and redoes nothing
    before = done_files(tmp_path)
    again = sweep(tmp_path, "--variants", "mindmap", "diffuser_actor", "--seeds", "0")
    assert again.returncode == 0 and "2 already finished, 0 to do" in again.stderr
    assert done_files(tmp_path) == before and len(rows(tmp_path)) == 2


@pytest.mark.slow
def test_warm_start_sweep_trains_its_stages_in_order(tmp_path, cache):
    """--warm-start N M trains the preset's iterations, then N more from that checkpoint, then M more from that one:
    the row's config is the one made by hand with --set train.iterations=M --set train.init_from=<second stage>."""
    from mindmap.cache import stage_hash
    result = sweep(tmp_path, "--variants", "diffuser_actor", "--seeds", "0", "--warm-start", "3", "2")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    overrides = [TINY[i + 1] for i in range(2, len(TINY), 2)]
    stages = [build_config("cube_stacking", "diffuser_actor", preset="smoke", overrides=overrides)]
    for iterations in (3, 2):
        before = stage_dir(stages[-1], cache, "train")
        stages.append(build_config("cube_stacking", "diffuser_actor", preset="smoke", overrides=overrides + [
            f"train.iterations={iterations}", f"train.init_from={before}"]))
    assert stages[0].train.iterations == 4
    assert all((stage_dir(c, cache, "train") / "DONE.json").is_file() for c in stages)
    assert [r["config_hash"] for r in rows(tmp_path)] == [stage_hash(stages[-1], "eval")]
    # the row's training time is its three stages', and stages.json names each stage with its commit
    walls = [json.loads((stage_dir(c, cache, "train") / "DONE.json").read_text())["wall_s"] for c in stages]
    assert float(rows(tmp_path)[0]["train_time_s"]) == pytest.approx(sum(walls), abs=0.2)
    run = stage_dir(stages[-1], cache, "eval").name
    provenance = json.loads((tmp_path / "out" / "episodes" / run / "stages.json").read_text())
    assert [s["dir"] for s in provenance["train"]] == [stage_dir(c, cache, "train").name for c in reversed(stages)]
    assert provenance["demos"]["git_commit"] == provenance["eval"]["git_commit"] == rows(tmp_path)[0]["git_commit"]
    for bad in (["-1"], ["0", "5"]):
        assert sweep(tmp_path, "--warm-start", *bad, "--dry-run").returncode == 2


@pytest.mark.slow
def test_kill_mid_sweep_then_resume(tmp_path, cache):
    cmd = [sys.executable, "-m", "mindmap.sweep", "ablations", "--tasks", "cube_stacking", "--variants",
           "mindmap", "--seeds", "0", "1", "--cache", str(tmp_path / "cache"), "--out", str(tmp_path / "out"),
           *TINY, "--set", "features.extractor=rgb"]
    proc = subprocess.Popen(cmd, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    deadline = time.time() + 600
    try:  # kill as soon as the first run's row is in the CSV: the second run is then mid-flight
        while time.time() < deadline and proc.poll() is None:
            if (tmp_path / "out" / "runs.csv").is_file():
                break
            time.sleep(0.5)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    first = rows(tmp_path)
    assert [(r["seed"], r["status"]) for r in first] == [("0", "ok")]
    finished = done_files(tmp_path)
    resumed = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert resumed.returncode == 0, resumed.stdout[-3000:] + resumed.stderr[-3000:]
    assert "1 already finished, 1 to do" in resumed.stderr
    assert [(r["seed"], r["status"]) for r in rows(tmp_path)] == [("0", "ok"), ("1", "ok")]
    after = done_files(tmp_path)
    assert all(after[p] == t for p, t in finished.items())  # nothing finished was redone


@pytest.mark.slow
def test_failing_run_is_recorded_and_others_continue(tmp_path, cache):
    (tmp_path / "broken.py").write_text(textwrap.dedent('''
        from dataclasses import replace
        from mindmap.variants import variant

        @variant("broken_input_size")
        def broken(cfg):  # not a multiple of the 14-pixel patch: the dataset stage must fail
            return replace(cfg, features=replace(cfg.features, extractor="dinov2_vits14", input_size=57))
    '''))
    result = sweep(tmp_path, "--import", "broken.py", "--variants", "broken_input_size", "mindmap",
                   "--seeds", "0")
    assert result.returncode == 1
    assert "1 run(s) failed" in result.stderr and "input_size=57" in result.stderr
    status = {r["variant"]: r for r in rows(tmp_path)}
    assert status["broken_input_size"]["status"] == "failed" and "input_size" in status["broken_input_size"]["error"]
    assert status["mindmap"]["status"] == "ok"


@pytest.mark.slow
def test_sweep_through_submitit_local_executor(tmp_path, cache):
    """The slurm launcher path (submitit), with submitit's local executor running the real job."""
    pytest.importorskip("submitit")
    result = sweep(tmp_path, "--variants", "mindmap", "--seeds", "0", "--set", "features.extractor=rgb",
                   "--launcher", "slurm", "--launcher-opt", "cluster=local",
                   "--launcher-opt", f"folder={tmp_path / 'submitit'}")
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert [(r["variant"], r["status"], r["episodes"]) for r in rows(tmp_path)] == [("mindmap", "ok", "1")]
    assert any((tmp_path / "submitit").rglob("*.out"))  # the job really ran under submitit


def test_policy_episodes_do_not_depend_on_the_episodes_before_them(cache):
    """Resume relies on it: episode k run alone equals episode k run after others (smoke policy)."""
    from mindmap.stages.evaluate import evaluate
    overrides = ["features.extractor=rgb", "eval.max_steps=40"]
    cfg = build_config("cube_stacking", "diffuser_actor", preset="smoke", overrides=overrides)
    checkpoint = pipeline.train_stage(cfg, cache, progress=False)
    both = evaluate(cfg, "policy", checkpoint, episodes=2, progress=False)
    later = build_config("cube_stacking", "diffuser_actor", preset="smoke",
                         overrides=overrides + [f"eval.seed_offset={cfg.eval.seed_offset + 1}"])
    alone = evaluate(later, "policy", checkpoint, episodes=1, progress=False)
    strip = lambda r: (r.seed, r.success, r.steps, r.decisions, r.failure_reason)  # noqa: E731
    assert strip(alone[0]) == strip(both[1])
    import torch  # the switches that make real-size episodes independent of heap and import order
    from threadpoolctl import threadpool_info
    assert not torch.backends.mkldnn.enabled and torch.get_num_threads() == cfg.train.num_threads
    assert {i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"} == {1}


def test_parallel_runs_of_one_task_build_its_shared_demos_once(tmp_path, monkeypatch):
    """Two variants in parallel (--jobs 2) need the same demos: the second waits for the first, then reuses."""
    import threading
    calls = []

    def slow_generate(cfg, out, progress=True):
        calls.append(out)
        time.sleep(0.3)  # long enough for the other thread to arrive before DONE.json exists
        return []  # the demo files made: none here

    monkeypatch.setattr(pipeline, "generate_demos", slow_generate)
    cfg = build_config("cube_stacking", preset="smoke")
    threads = [threading.Thread(target=pipeline.demos_stage, args=(cfg, tmp_path, False)) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(calls) == 1 and (calls[0] / DONE).is_file()  # without the lock: 2


@pytest.mark.parametrize("stage", ["train", "eval"])
def test_a_run_started_twice_trains_and_evaluates_once(tmp_path, monkeypatch, stage):
    """The same run in two processes at once (a sweep started twice, a resubmitted job): the second waits on
    the stage's lock and then finds the stage finished, instead of writing the same directory beside the first."""
    import threading
    calls = []

    def slow(*args, **kwargs):  # a stand-in stage: long enough for the other thread to arrive first
        calls.append(stage)
        time.sleep(0.3)
        if stage == "train":
            (Path(args[2]) / "best.pt").touch()  # train_on(cfg, data_dir, out_dir, ...) leaves a checkpoint
        return [] if stage == "eval" else {"total_seconds": 0.3}  # what train() returns that the stage reads

    cfg = build_config("cube_stacking", preset="smoke")
    if stage == "train":
        monkeypatch.setattr(pipeline, "dataset_stage", lambda *a: tmp_path)
        monkeypatch.setattr(pipeline, "train_on", slow)
        run = pipeline.train_stage
    else:
        monkeypatch.setattr(pipeline, "train_stage", lambda *a: tmp_path)
        monkeypatch.setattr(pipeline, "evaluate", slow)
        run = pipeline.eval_stage
    threads = [threading.Thread(target=run, args=(cfg, tmp_path, False)) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert calls == [stage]  # without the lock: [stage, stage]
    assert (stage_dir(cfg, tmp_path, stage) / DONE).is_file()


@pytest.mark.slow
@pytest.mark.parametrize("manifest", [True, False])  # False: a demo set finished before manifests existed
def test_a_damaged_demo_is_named_and_rebuilt_from_its_seed(tmp_path, cache, manifest):
    from mindmap.checksums import MANIFEST
    from mindmap.data.demo_file import list_episodes, read_episode
    from mindmap.errors import CorruptFileError
    cfg = build_config("cube_stacking", preset="smoke")
    demos = stage_dir(cfg, cache, "demos")
    if not manifest:
        (demos / MANIFEST).unlink()
    victim = list_episodes(demos)[0]
    intact = victim.read_bytes()
    victim.write_bytes(intact[:len(intact) // 2])
    with pytest.raises(CorruptFileError, match=f"{victim}: not a readable demo file"):
        read_episode(victim)
    assert pipeline.demos_stage(cfg, cache, progress=False) == demos
    assert victim.read_bytes() == intact  # the same seed made again: demos replay on one machine
    assert (demos / MANIFEST).is_file() and (demos / DONE).is_file()
