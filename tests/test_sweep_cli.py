"""The sweep CLI as a user calls it: dry runs, counts, and exit code 2 on bad input."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mindmap.sweep import main


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "mindmap.sweep", *args], capture_output=True, text=True)


def test_dry_run_counts(capsys):
    assert main(["ablations", "--dry-run"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-1].startswith("24 runs") and len(lines) == 26  # a line a run, where they stand, the count
    assert main(["paper", "--dry-run", "--preset", "smoke"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-1].startswith("36 runs")
    assert main(["paper", "--dry-run", "--tasks", "drill_in_box", "--seeds", "5"]) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith("3 runs")


def test_cpu_sweep_is_the_two_stage_protocol_by_default(capsys):
    """--preset cpu warm-starts 9000 iterations from the preset's 3000 (the published two-stage protocol); a run
    that already starts from a checkpoint (as the earlier two-command protocol.sh gave one) is not warm-started
    twice."""
    from mindmap.cache import stage_dir, stage_hash
    from mindmap.variants import build_config
    first = stage_dir(build_config("mug_in_drawer", "mindmap", preset="cpu"), Path("runs"), "train")
    protocol = ["train.iterations=9000", f"train.init_from={first}"]
    expected = stage_hash(build_config("mug_in_drawer", "mindmap", preset="cpu", overrides=protocol), "eval")
    one_run = ["paper", "--dry-run", "--preset", "cpu", "--tasks", "mug_in_drawer", "--variants", "mindmap", "--seeds", "0"]
    for extra in ([], ["--warm-start", "9000"], ["--set", protocol[0], "--set", protocol[1]]):
        assert main(one_run + extra) == 0
        assert capsys.readouterr().out.splitlines()[0].endswith(f"hash={expected}")
    assert main(one_run + ["--warm-start", "0"]) == 0  # one stage: the preset's 3000 iterations
    one_stage = stage_hash(build_config("mug_in_drawer", "mindmap", preset="cpu"), "eval")
    assert capsys.readouterr().out.splitlines()[0].endswith(f"hash={one_stage}")


def test_cpu_cube_stacking_trains_48000_iterations_as_the_published_runs():
    """cube_stacking's cpu schedule is 3000 + 9000 + 12000 + 24000, each stage warm-started from the one before:
    the directories of the published seed-1 runs (results/cube_48k, made stage by stage with --set), so a sweep
    evaluates those checkpoints instead of training new ones; the other tasks keep 3000 + 9000."""
    from mindmap.cache import stage_dir
    from mindmap.sweeps.warm_start import training_stages, warm_start_iterations
    from mindmap.variants import build_config, warm_start_schedule
    assert warm_start_schedule("cpu", "mug_in_drawer") == (9000,) and warm_start_schedule("smoke", "cube_stacking") == ()
    published = {"mindmap": ["d24a39de17b6", "b9069c5eda6f", "f613465a2301", "effae16ee375"],
                 "diffuser_actor": ["e3c316674c21", "09690ae74ee1", "9b1a71c2afc0", "11ec7f2bdaac"]}
    for variant, hashes in published.items():
        cfg = build_config("cube_stacking", variant, seed=1)
        stages = training_stages(cfg, warm_start_schedule("cpu", "cube_stacking"), Path("runs"))
        assert [c.train.iterations for c in stages] == [3000, 9000, 12000, 24000]
        assert [stage_dir(c, Path("runs"), "train").name for c in stages] == [
            f"cube_stacking-{variant}-s1-{h}" for h in hashes]
        assert warm_start_iterations(stages[-1]) == (24000, True)  # its history, also without the cache


def test_cpu_long_trains_one_stage_more_than_cpu_on_its_checkpoints():
    """cpu_long is cpu with a 12,000-iteration stage more (cube_stacking alike with cpu): its first stages are cpu's
    directories, so it starts from cpu's cached checkpoints, and its cube rows are cpu's."""
    from mindmap.cache import stage_dir, stage_hash
    from mindmap.sweeps.warm_start import training_stages
    from mindmap.variants import build_config, warm_start_schedule
    chains = {}
    for preset in ("cpu", "cpu_long"):
        cfg = build_config("mug_in_drawer", "mindmap", seed=1, preset=preset)
        chains[preset] = training_stages(cfg, warm_start_schedule(preset, "mug_in_drawer"), Path("runs"))
    assert [c.train.iterations for c in chains["cpu_long"]] == [3000, 9000, 12000]
    assert [stage_dir(c, Path("runs"), "train") for c in chains["cpu_long"][:2]] == [
        stage_dir(c, Path("runs"), "train") for c in chains["cpu"]]
    cube = [training_stages(build_config("cube_stacking", "mindmap", preset=p), warm_start_schedule(p, "cube_stacking"),
                            Path("runs"))[-1] for p in ("cpu", "cpu_long")]
    assert stage_hash(cube[0], "eval") == stage_hash(cube[1], "eval")


def test_dry_run_hashes_differ_per_run(capsys):
    main(["ablations", "--dry-run"])
    hashes = [line.split("hash=")[1] for line in capsys.readouterr().out.splitlines() if "hash=" in line]
    assert len(set(hashes)) == 24


@pytest.mark.parametrize("args, message", [
    (["ablations", "--dry-run", "--set", "train.iteratons=3"], "did you mean train.iterations"),
    (["ablations", "--dry-run", "--variants", "mindmapp"], "unknown variant 'mindmapp'"),
    (["ablations", "--dry-run", "--tasks", "cube"], "unknown task"),
    (["nosuchsweep", "--dry-run"], "unknown sweep"),
    (["ablations", "--dry-run", "--import", "no_such_module_xyz"], "no_such_module_xyz"),
])
def test_bad_input_exits_2_with_message(args, message, tmp_path):
    result = run_cli(*args, "--out", str(tmp_path / "out"))
    assert result.returncode == 2, result.stderr
    assert message in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "out").exists()  # nothing written


def test_help_documents_every_flag():
    out = run_cli("--help").stdout
    for flag in ("--preset", "--tasks", "--variants", "--seeds", "--set", "--import", "--out", "--dry-run",
                 "--launcher", "--jobs"):
        assert flag in out


def test_protocol_script_is_the_cpu_sweep_for_one_run(tmp_path):
    """experiments/protocol.sh SWEEP TASK VARIANT SEED plans the very run (same hash) the cpu sweep does."""
    root = Path(__file__).resolve().parent.parent
    script = root / "experiments" / "protocol.sh"
    done = subprocess.run(["bash", str(script), "paper", "mug_in_drawer"], capture_output=True, text=True)
    assert done.returncode == 2 and "usage:" in done.stderr
    env = {**os.environ, "PYTHON": sys.executable, "OUT": str(tmp_path / "out")}
    one = subprocess.run(["bash", str(script), "paper", "mug_in_drawer", "mindmap", "0", "--dry-run"], cwd=root,
                         env=env, capture_output=True, text=True)
    assert one.returncode == 0, one.stderr
    swept = run_cli("paper", "--preset", "cpu", "--tasks", "mug_in_drawer", "--variants", "mindmap", "--seeds", "0",
                    "--dry-run", "--out", env["OUT"])
    assert one.stdout == swept.stdout and "hash=" in one.stdout
    longer = subprocess.run(["bash", str(script), "paper", "mug_in_drawer", "mindmap", "0", "--dry-run"], cwd=root,
                            env={**env, "PRESET": "cpu_long"}, capture_output=True, text=True)
    swept = run_cli("paper", "--preset", "cpu_long", "--tasks", "mug_in_drawer", "--variants", "mindmap", "--seeds",
                    "0", "--dry-run", "--out", env["OUT"])
    assert longer.returncode == 0 and longer.stdout == swept.stdout != one.stdout


def test_a_finished_row_from_another_config_is_an_error_not_a_skip(tmp_path, capsys):
    """After a preset or --set change, skipping the old row would table another config's number."""
    from mindmap.cache import stage_hash
    from mindmap.report import append_run, remove_runs, run_row
    from mindmap.variants import build_config
    csv_path = tmp_path / "runs.csv"
    run = ["ablations", "--preset", "smoke", "--tasks", "cube_stacking", "--variants", "mindmap", "--seeds", "0",
           "--out", str(tmp_path)]
    times = {"train_time_s": 1.0, "eval_time_s": 1.0}
    append_run(csv_path, run_row("cube_stacking", "mindmap", 0, episodes=2, successes=1, config_hash="0123456789ab",
                                 **times))
    before = csv_path.read_text()
    assert main(run) == 2
    assert "another config (hash 0123456789ab" in capsys.readouterr().err and csv_path.read_text() == before
    same = stage_hash(build_config("cube_stacking", "mindmap", 0, preset="smoke"), "eval")
    remove_runs(csv_path, {("cube_stacking", "mindmap", 0)})  # the old row moved aside
    append_run(csv_path, run_row("cube_stacking", "mindmap", 0, episodes=2, successes=1, config_hash=same, **times))
    assert main(run) == 0 and "1 already finished, 0 to do" in capsys.readouterr().err


def test_a_run_another_sweep_finished_is_reused_only_from_a_directory_named_by_reuse_from(tmp_path, capsys):
    """The ablations' mindmap rows are the paper sweep's runs (same config hash): taken, not rerun, when
    --reuse-from names the paper sweep; a results directory beside --out is never read on its own."""
    from mindmap.cache import stage_dir, stage_hash
    from mindmap.report import append_run, read_runs, run_row
    from mindmap.sweeps.reuse import published_runs, reuse_published
    from mindmap.variants import build_config
    paper, ablations, cache = tmp_path / "results" / "paper", tmp_path / "results" / "ablations", tmp_path / "cache"
    cfg = build_config("cube_stacking", "mindmap", 0, preset="smoke")
    other = build_config("cube_stacking", "mindmap", 1, preset="smoke")
    name = stage_dir(cfg, cache, "eval").name
    append_run(paper / "runs.csv", run_row("cube_stacking", "mindmap", 0, episodes=2, successes=1, train_time_s=1.0,
                                           eval_time_s=1.0, config_hash=stage_hash(cfg, "eval"), git_commit="abc1234"))
    append_run(paper / "runs.csv", run_row("cube_stacking", "mindmap", 1, episodes=2, successes=0, train_time_s=1.0,
                                           eval_time_s=1.0, config_hash=stage_hash(other, "eval")))
    (paper / "episodes" / name).mkdir(parents=True)
    (paper / "episodes" / name / "episodes.csv").write_text("seed,success\n1,1\n2,0\n")
    (paper / "episodes" / name / "config.json").write_text("{}")
    published = published_runs([paper], ablations)
    assert reuse_published([cfg, other], published, ablations, cache) == [other]  # seed 1 has no archived episodes
    assert read_runs(ablations / "runs.csv") == read_runs(paper / "runs.csv")[:1]
    assert (ablations / "episodes" / name / "episodes.csv").read_text() == "seed,success\n1,1\n2,0\n"
    assert "reused from" in capsys.readouterr().err
    run = ["ablations", "--preset", "smoke", "--tasks", "cube_stacking", "--variants", "mindmap", "--seeds", "0",
           "--cache", str(cache)]
    assert main(run + ["--out", str(ablations)]) == 0 and "1 already finished, 0 to do" in capsys.readouterr().err
    # beside paper/, without --reuse-from: nothing is taken from it (--dry-run writes nothing, so plan only)
    from mindmap.sweep import build_parser
    args = build_parser().parse_args(run + ["--out", str(tmp_path / "results" / "mine")])
    assert args.reuse_from == [] and published_runs(args.reuse_from, tmp_path / "results" / "mine") == {}
    (tmp_path / "results" / "notes").mkdir()
    (tmp_path / "results" / "notes" / "runs.csv").write_text("task,variant,seed\n")  # not a runs.csv
    assert main(run + ["--out", str(tmp_path / "x"), "--reuse-from", str(tmp_path / "results" / "notes")]) == 2
    assert "--reuse-from" in capsys.readouterr().err and not (tmp_path / "x").exists()
    assert main(run + ["--dry-run", "--reuse-from", str(tmp_path / "nowhere")]) == 2
    assert "no runs.csv there" in capsys.readouterr().err
    assert "--reuse-from DIR" in build_parser().format_help() and "no other directory is read" in \
        " ".join(build_parser().format_help().split())


def test_training_history_is_found_from_the_protocols_hashes_when_the_cache_is_gone(tmp_path):
    from dataclasses import replace

    from mindmap.cache import stage_dir
    from mindmap.config_io import save_config
    from mindmap.sweeps.warm_start import training_stages, warm_start_iterations
    from mindmap.variants import build_config
    cache = tmp_path / "runs"  # never written: only the names in init_from survive, as in a results/ copy
    first, second = training_stages(build_config("mug_in_drawer", "mindmap", seed=1), (9000,), cache)
    longer = replace(second, train=replace(second.train, iterations=12000,
                                           init_from=str(stage_dir(second, cache, "train"))))
    assert warm_start_iterations(first) == (0, True)
    assert warm_start_iterations(second) == (3000, True)
    assert warm_start_iterations(longer) == (3000 + 9000, True)  # two stages back, neither directory there
    further = replace(longer, train=replace(longer.train, iterations=5, init_from=str(stage_dir(longer, cache, "train"))))
    assert warm_start_iterations(further) == (0, False)  # a stage the protocol does not make...
    archived = {stage_dir(c, cache, "train").name: c for c in (first, longer)}  # train dir name -> config
    assert warm_start_iterations(further, known=archived) == (12000 + 12000, True)  # ...but an archived run's
    renamed = replace(longer, train=replace(longer.train, init_from=str(cache / "train" / "mug_in_drawer-mindmap-s1-x")))
    assert warm_start_iterations(renamed) == (0, False)  # no protocol stage hashes to that name
    other = replace(first, train=replace(first.train, iterations=1234))  # a first stage the preset does not make
    assert warm_start_iterations(replace(second, train=replace(second.train, init_from=str(
        stage_dir(other, cache, "train"))))) == (0, False)
    stage_dir(other, cache, "train").mkdir(parents=True)
    save_config(other, stage_dir(other, cache, "train"))  # with its config.json there, that is what counts
    assert warm_start_iterations(replace(second, train=replace(second.train, init_from=str(
        stage_dir(other, cache, "train") / "best.pt")))) == (1234, True)


def test_a_sweep_with_its_cache_elsewhere_gives_the_published_rows_hashes(tmp_path, capsys):
    """Warm-started stages name the stage before by its directory, not by where the cache lies: published rows
    (made with --cache runs) match a run whose cache is anywhere else."""
    import csv
    with open(Path(__file__).resolve().parent.parent / "results" / "paper" / "runs.csv") as f:
        published = {(r["task"], r["variant"], r["seed"]): r["config_hash"] for r in csv.DictReader(f)}
    for cache in ("runs", str(tmp_path / "shared" / "cache"), "../elsewhere"):
        assert main(["paper", "--preset", "cpu", "--tasks", "mug_in_drawer", "cube_stacking", "--seeds", "1",
                     "--cache", cache, "--dry-run"]) == 0
        lines = capsys.readouterr().out.splitlines()[:-2]  # without where they stand and the count
        assert len(lines) == 6
        for line in lines:
            (task, variant, seed), hashed = line.split()[:3], line.split()[-1]
            assert hashed == f"hash={published[(task, variant, seed.split('=')[1])]}", (cache, line)


def test_a_published_table_refuses_rows_from_uncommitted_code(tmp_path, monkeypatch, capsys):
    from mindmap import pipeline
    from mindmap.sweeps.definition import PUBLISHED_DIR
    monkeypatch.setattr(pipeline, "loaded_commit", lambda: "abc1234-dirty")
    run = ["ablations", "--preset", "smoke", "--seeds", "0", "--cache", str(tmp_path / "cache")]
    target = PUBLISHED_DIR / "not-a-table-test"
    assert main(run + ["--out", str(target)]) == 2 and not target.exists()
    assert "published table and the code has uncommitted changes (abc1234-dirty)" in capsys.readouterr().err
    monkeypatch.setenv("PATH", "")  # both runs below stop at the next check (no sbatch), past the dirty one
    for extra in (["--out", str(target), "--allow-dirty"], ["--out", str(tmp_path / "mine")]):
        assert main(run + extra + ["--launcher", "slurm"]) == 2
        assert "sbatch not found" in capsys.readouterr().err
    assert not target.exists()


def test_a_published_table_refuses_dev_split_rows(tmp_path, monkeypatch, capsys):
    """Protocol choices are made on the dev episodes; a published table holds the test episodes only."""
    from mindmap import pipeline
    from mindmap.sweeps.definition import PUBLISHED_DIR, default_out_dir
    monkeypatch.setattr(pipeline, "loaded_commit", lambda: "abc1234")
    run = ["ablations", "--preset", "smoke", "--seeds", "0", "--cache", str(tmp_path / "cache"), "--set",
           "eval.split=dev"]
    target = PUBLISHED_DIR / "not-a-table-test"
    assert main(run + ["--out", str(target)]) == 2 and not target.exists()
    assert "holds test-split rows only" in capsys.readouterr().err
    assert default_out_dir("paper", "cpu", tmp_path, "dev").name == "paper-cpu-dev"
    assert default_out_dir("paper", "cpu", tmp_path).name == "paper-cpu"


def test_dry_run_says_where_each_run_stands(tmp_path, capsys):
    """Finished in --out, to copy from --reuse-from (only with its episodes archived), or to run with the stages
    the cache holds: a finished demo set, trained stages, an evaluation's episodes so far."""
    from mindmap.cache import DONE, stage_dir, stage_hash
    from mindmap.checksums import MANIFEST
    from mindmap.report import append_run, run_row
    from mindmap.sweeps.warm_start import training_stages
    from mindmap.variants import build_config, warm_start_schedule
    cache, out, other = tmp_path / "cache", tmp_path / "out", tmp_path / "other"
    schedule = warm_start_schedule("cpu", "mug_in_drawer")
    chains = [training_stages(build_config("mug_in_drawer", "mindmap", seed=s), schedule, cache) for s in range(5)]
    runs = [chain[-1] for chain in chains]

    def row(cfg):
        return run_row(cfg.task.name, cfg.variant, cfg.seed, episodes=2, successes=1, train_time_s=1.0,
                       eval_time_s=1.0, config_hash=stage_hash(cfg, "eval"), git_commit="c")
    append_run(out / "runs.csv", row(runs[0]))
    append_run(out / "runs.csv", {**row(runs[4]), "config_hash": ""})  # hashless: skipped by the sweep, so finished
    append_run(other / "runs.csv", row(runs[1]))
    (other / "episodes" / stage_dir(runs[1], cache, "eval").name).mkdir(parents=True)
    (other / "episodes" / stage_dir(runs[1], cache, "eval").name / "episodes.csv").write_text("x")
    append_run(other / "runs.csv", row(runs[2]))  # no episodes archived: not copied, so run
    for stage, marker in (("demos", DONE), ("dataset", MANIFEST)):
        stage_dir(runs[3], cache, stage).mkdir(parents=True)
        (stage_dir(runs[3], cache, stage) / marker).write_text("{}")
    stage_dir(chains[3][0], cache, "train").mkdir(parents=True)
    (stage_dir(chains[3][0], cache, "train") / DONE).write_text("{}")
    evaluation = stage_dir(runs[3], cache, "eval")
    evaluation.mkdir(parents=True)
    (evaluation / "episodes.csv").write_text("seed,success,steps,decisions,wall_s,failure_reason\n"
                                             "1000000,True,10,2,1.0,\n1000001,False,500,40,9.0,not_picked\n")
    assert main(["paper", "--dry-run", "--tasks", "mug_in_drawer", "--variants", "mindmap", "--seeds", "0", "1", "2",
                 "3", "4", "--cache", str(cache), "--out", str(out), "--reuse-from", str(other)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert "finished" in lines[0] and "to copy" in lines[1]
    assert "to run (cached: demos, dataset)  " in lines[2]  # seeds share demos and dataset, not trainings
    assert f"to run (cached: demos, dataset, train 1/2, eval 2/{runs[3].eval.episodes})" in lines[3]
    assert "finished" in lines[4]
    assert lines[-2] == f"{out}: 2 finished, 1 to copy, 2 to run" and lines[-1].startswith("5 runs")
