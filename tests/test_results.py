"""runs.csv mechanics (atomic, crash-safe, validated), statistics, table.md, success.png, paper comparison."""
import math
import os
import re
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from fixtures.scripts import load_script

from mindmap import atomic, report
from mindmap.report import COLUMNS, aggregate, append_run, finished_keys, read_runs, run_row, wilson_interval
from mindmap.results import main as results_main

ROOT = Path(__file__).resolve().parent.parent


def ok(task, variant, seed, successes, episodes=10):
    return run_row(task, variant, seed, episodes=episodes, successes=successes, train_time_s=1.0,
                   eval_time_s=2.0, config_hash="h", git_commit="c")


def failed(task, variant, seed, error="RuntimeError: out of memory"):
    return run_row(task, variant, seed, error=error, config_hash="h", git_commit="c")


HAND_MADE = [  # mindmap: 2 seeds on cube, 1 on mug; recon_only: cube only, its mug run failed
    ok("cube_stacking", "mindmap", 0, 4), ok("cube_stacking", "mindmap", 1, 6),
    ok("mug_in_drawer", "mindmap", 0, 9),
    ok("cube_stacking", "recon_only", 0, 2), failed("mug_in_drawer", "recon_only", 0),
]


def typed(rows):
    return [report.validate_row(r) for r in rows]


# ---------------------------------------------------------------- runs.csv

def test_append_and_read_round_trip_typed(tmp_path):
    path = tmp_path / "sweep" / "runs.csv"
    for row in HAND_MADE:
        append_run(path, row)
    rows = read_runs(path)
    assert [report.run_key(r) for r in rows] == [report.run_key(r) for r in HAND_MADE]
    assert rows[0]["seed"] == 0 and rows[0]["episodes"] == 10 and rows[0]["success_rate"] == pytest.approx(0.4)
    assert rows[-1]["status"] == "failed" and rows[-1]["episodes"] is None and "out of memory" in rows[-1]["error"]
    assert path.read_text().splitlines()[0] == ",".join(COLUMNS)
    assert not list(path.parent.glob("*.tmp"))


def test_finished_keys_skip_ok_and_failed_rows_are_replaced(tmp_path):
    path = tmp_path / "runs.csv"
    for row in HAND_MADE:
        append_run(path, row)
    assert ("mug_in_drawer", "recon_only", 0) not in finished_keys(path)
    assert ("cube_stacking", "mindmap", 1) in finished_keys(path) and len(finished_keys(path)) == 4
    append_run(path, ok("mug_in_drawer", "recon_only", 0, 7))  # the retry of the failed run
    rows = read_runs(path)
    assert len(rows) == 5 and ("mug_in_drawer", "recon_only", 0) in finished_keys(path)
    assert [r["successes"] for r in rows if r["variant"] == "recon_only" and r["task"] == "mug_in_drawer"] == [7]
    assert finished_keys(tmp_path / "absent.csv") == {} and read_runs(tmp_path / "absent.csv") == []


def test_a_finished_run_of_another_config_is_not_replaced(tmp_path):
    path = tmp_path / "runs.csv"
    append_run(path, ok("mug_in_drawer", "mindmap", 0, 9))
    other = dict(ok("mug_in_drawer", "mindmap", 0, 4), config_hash="h2")  # two sweeps' --set into one --out
    with pytest.raises(ValueError, match="already has mug_in_drawer mindmap seed=0 from another config"):
        append_run(path, other)
    assert [r["successes"] for r in read_runs(path)] == [9]
    append_run(path, ok("mug_in_drawer", "mindmap", 0, 8))  # the same config written again replaces its row
    assert [r["successes"] for r in read_runs(path)] == [8]


@pytest.mark.parametrize("change, message", [
    ({"sucess_rate": 0.5}, "unknown columns ['sucess_rate']"),
    ({"git_commit": None, "_drop": "git_commit"}, "missing columns ['git_commit']"),
    ({"status": "done"}, "status 'done'; allowed: ok, failed"),
    ({"successes": 11}, "expected 0 <= successes <= episodes"),
    ({"seed": "one"}, "seed='one'; expected an integer"),
    ({"error": "boom"}, "must be empty when ok"),
    ({"success_rate": 0.9}, "success_rate=0.9 but successes/episodes=0.600000"),
])
def test_append_run_validates_columns_and_values(tmp_path, change, message):
    path = tmp_path / "runs.csv"
    append_run(path, HAND_MADE[0])
    before = path.read_bytes()
    row = dict(HAND_MADE[1], **{k: v for k, v in change.items() if k != "_drop"})
    row.pop(change.get("_drop", "-"), None)
    with pytest.raises(ValueError, match=re.escape(message)):
        append_run(path, row)
    assert path.read_bytes() == before


def test_rows_say_their_split_and_files_from_before_splits_read_as_test_rows(tmp_path):
    path = tmp_path / "runs.csv"
    append_run(path, run_row("mug_in_drawer", "mindmap", 0, split="dev", episodes=4, successes=1, train_time_s=1.0,
                             eval_time_s=1.0, config_hash="h", git_commit="c"))
    assert read_runs(path)[0]["split"] == "dev" and path.read_text().startswith("task,variant,seed,split,")
    with pytest.raises(ValueError, match="split 'val'; allowed: test, dev"):
        append_run(path, dict(ok("cube_stacking", "mindmap", 0, 4), split="val"))
    legacy = tmp_path / "legacy.csv"
    header = ",".join(report.COLUMNS[:report.COLUMNS.index("error") + 1])
    legacy.write_text(header.replace("split,", "") + "\nmug_in_drawer,mindmap,0,50,38,0.76,1.0,2.0,h,c,ok,\n")
    assert read_runs(legacy)[0]["split"] == "test"


def test_rows_say_where_they_ran_and_older_files_read_as_one_cpu_process(tmp_path):
    path = tmp_path / "runs.csv"
    append_run(path, run_row("mug_in_drawer", "mindmap", 0, episodes=4, successes=1, train_time_s=1.0,
                             eval_time_s=1.0, config_hash="h", git_commit="c", device="cuda:0 (NVIDIA H100)",
                             world_size=2, eval_workers=4))
    row = read_runs(path)[0]
    assert (row["device"], row["world_size"], row["eval_workers"]) == ("cuda:0 (NVIDIA H100)", 2, 4)
    older = tmp_path / "older.csv"
    older.write_text(",".join(report.COLUMNS[:report.COLUMNS.index("error") + 1])
                     + "\nmug_in_drawer,mindmap,0,test,50,38,0.76,1.0,2.0,h,c,ok,\n")
    row = read_runs(older)[0]
    assert (row["device"], row["world_size"], row["eval_workers"]) == ("cpu", 1, 1)


def test_failed_row_needs_an_error(tmp_path):
    with pytest.raises(ValueError, match="non-empty error"):
        append_run(tmp_path / "runs.csv", dict(failed("t", "v", 0), error=""))


def test_read_runs_rejects_a_foreign_header(tmp_path):
    path = tmp_path / "runs.csv"
    path.write_text("task,variant,seed\ncube,mindmap,0\n")
    with pytest.raises(ValueError, match="is not the runs.csv schema"):
        read_runs(path)


def test_crash_between_tmp_write_and_replace_keeps_the_original(tmp_path, monkeypatch):
    path = tmp_path / "runs.csv"
    for row in HAND_MADE[:3]:
        append_run(path, row)
    before = path.read_bytes()

    def crash(src, dst):
        assert Path(src).read_bytes().count(b"\n") == 5  # the tmp file was complete: header + 4 rows
        raise OSError("simulated crash before os.replace")

    monkeypatch.setattr(atomic.os, "replace", crash)
    with pytest.raises(OSError, match="simulated crash"):
        append_run(path, HAND_MADE[3])
    assert path.read_bytes() == before and len(read_runs(path)) == 3
    assert not list(tmp_path.glob(".runs.csv.*.tmp"))


def test_kill_mid_sweep_loses_nothing_finished(tmp_path):
    """SIGKILL a writer appending as fast as it can: the CSV parses and holds every reported row."""
    path = tmp_path / "runs.csv"
    script = textwrap.dedent(f"""
        import sys
        from mindmap.report import append_run, run_row
        for seed in range(100000):
            append_run({str(path)!r}, run_row("cube_stacking", "mindmap", seed, episodes=10, successes=seed % 11,
                                              train_time_s=1.0, eval_time_s=1.0, config_hash="h", git_commit="c"))
            print(seed, flush=True)
    """)
    writer = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    reported = []
    for line in writer.stdout:
        reported.append(int(line))
        if len(reported) >= 40:
            break
    os.kill(writer.pid, signal.SIGKILL)
    writer.wait()
    reported += [int(line) for line in writer.stdout.read().split()]  # lines already printed before the kill
    rows = read_runs(path)
    seeds = [r["seed"] for r in rows]
    assert seeds == list(range(len(seeds)))  # complete rows, no duplicates, in order
    assert set(reported) <= set(seeds)
    append_run(path, ok("mug_in_drawer", "mindmap", 0, 5))  # the resumed sweep writes on, cleaning tmp files
    assert len(read_runs(path)) == len(seeds) + 1 and not list(tmp_path.glob(".runs.csv.*.tmp"))


# ---------------------------------------------------------------- statistics

def test_wilson_interval_known_values():
    # hand-computed: z = 1.96, z^2/n = 0.38416 for n = 10
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.277540), abs=1e-5)
    assert wilson_interval(10, 10) == pytest.approx((0.722460, 1.0), abs=1e-5)
    assert wilson_interval(5, 10) == pytest.approx((0.236590, 0.763410), abs=1e-5)
    assert wilson_interval(10, 20) == pytest.approx((0.299294, 0.700706), abs=1e-5)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError, match="0 <= successes <= n"):
        wilson_interval(11, 10)


def test_aggregate_means_spreads_and_order():
    table = aggregate(typed(HAND_MADE))
    assert table.variants == ["mindmap", "recon_only"] and table.tasks == ["cube_stacking", "mug_in_drawer"]
    cube = table.cells[("mindmap", "cube_stacking")]
    assert cube.mean == pytest.approx(0.5) and cube.spread == pytest.approx(math.sqrt(0.02))
    assert (cube.successes, cube.episodes) == (10, 20) and cube.wilson == pytest.approx(wilson_interval(10, 20))
    mug = table.cells[("mindmap", "mug_in_drawer")]
    assert mug.mean == pytest.approx(0.9) and mug.spread is None  # one seed: no spread
    assert table.average["mindmap"].mean == pytest.approx(0.7)  # mean of task means, not pooled 19/30
    assert table.average["mindmap"].wilson is None  # 20 and 10 episodes: pooling them is no interval for 0.7
    assert "[" not in report.format_cell(table.average["mindmap"])
    assert table.average_tasks == {"mindmap": 2, "recon_only": 1}
    assert table.cells[("recon_only", "mug_in_drawer")].failed == 1
    assert not table.cells[("recon_only", "mug_in_drawer")].has_data
    ordered = aggregate(typed(HAND_MADE), variants=["recon_only", "mindmap"], tasks=["mug_in_drawer"])
    assert ordered.variants == ["recon_only", "mindmap"] and ordered.tasks == ["mug_in_drawer"]


def test_average_spread_is_over_per_seed_averages():
    rows = typed([ok("a", "v", 0, 2), ok("a", "v", 1, 4), ok("b", "v", 0, 6), ok("b", "v", 1, 10)])
    average = aggregate(rows).average["v"]
    assert average.mean == pytest.approx(0.55)
    assert average.spread == pytest.approx(report.sample_std([0.4, 0.7]))  # seed 0: (.2+.6)/2, seed 1: (.4+1)/2


MUG_MINDMAP, MUG_BLENDING = [(38, 50), (32, 50), (21, 50)], [(40, 50), (43, 50), (34, 50)]  # results/paper, ablations


def test_seed_interval_is_wider_than_pooled_when_seeds_differ_and_binomial_for_one_seed():
    from mindmap.report.stats import seed_interval
    lo, hi = seed_interval([MUG_MINDMAP])
    wilson = report.wilson_interval(91, 150)
    assert lo < wilson[0] and hi > wilson[1]  # seeds 76 / 64 / 42 %: their spread is the uncertainty
    assert seed_interval([MUG_MINDMAP]) == (lo, hi)  # the same numbers on every run
    one = seed_interval([[(25, 50)]])
    assert one[0] == pytest.approx(0.36, abs=0.03) and one[1] == pytest.approx(0.64, abs=0.03)  # a binomial's
    same = seed_interval([[(25, 50)]] * 2)  # two tasks resampled on their own: the mean of two narrows it
    assert same[1] - same[0] < one[1] - one[0]
    with pytest.raises(ValueError, match="episodes > 0"):
        seed_interval([[(1, 0)]])


def test_seed_difference_uses_the_seeds_as_units():
    from scipy.stats import ttest_ind

    from mindmap.report.stats import seed_difference
    test = seed_difference([MUG_BLENDING], [MUG_MINDMAP])
    assert test["difference"] == pytest.approx((117 - 91) / 150)
    rates = ([s / n for s, n in MUG_BLENDING], [s / n for s, n in MUG_MINDMAP])
    assert test["welch_p"] == pytest.approx(ttest_ind(*rates, equal_var=False).pvalue) == pytest.approx(0.22, abs=0.01)
    lo, hi = test["interval"]
    assert lo < 0 < test["difference"] < hi  # pooled Fisher says p = 0.002; over three seeds it is not clear
    strong = seed_difference([MUG_MINDMAP], [[(6, 50), (8, 50), (3, 50)]])  # mindmap against diffuser_actor
    assert strong["interval"][0] > 0.25 and strong["welch_p"] < 0.05
    assert seed_difference([[(5, 10)]], [[(1, 10)]])["welch_p"] is None  # one seed each: no seed-level test
    with pytest.raises(ValueError, match=r"as many seeds in every task, got \[2, 1\]"):
        seed_difference([[(5, 10), (6, 10)], [(1, 10)]], [[(1, 10), (2, 10)], [(3, 10), (4, 10)]])


def test_seed_tests_leaves_out_the_average_of_a_partial_table(tmp_path, capsys):
    tool = load_script(ROOT / "tools" / "seed_tests.py")
    rows = [ok("cube_stacking", v, s, n) for v, n in (("mindmap", 6), ("diffuser_actor", 1)) for s in (0, 1)]
    rows += [ok("mug_in_drawer", "mindmap", s, 8) for s in (0, 1)] + [ok("mug_in_drawer", "diffuser_actor", 0, 3)]
    for row in rows:  # the baseline's mug cell has one seed of two: a sweep still running
        append_run(tmp_path / "runs.csv", row)
    assert tool.main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| diffuser_actor | Cube Stacking | 1/10 / 1/10 | 6/10 / 6/10 | -50 |" in out
    assert "| diffuser_actor | average |" not in out
    assert "No average for diffuser_actor: its tasks' cells have different numbers of seeds." in out
    (tmp_path / "runs.csv").unlink()
    tasks = ("cube_stacking", "mug_in_drawer", "drill_in_box")
    for row in [ok(t, v, s, 5) for t in tasks for v in ("mindmap", "recon_only") for s in (0, 1)
                if (t, v) != ("drill_in_box", "recon_only")]:  # recon_only without its drill cell
        append_run(tmp_path / "runs.csv", row)
    assert tool.main([str(tmp_path)]) == 0
    assert "| recon_only | average (2/3 tasks) |" in capsys.readouterr().out


# ---------------------------------------------------------------- table.md, success.png, CLI

def test_table_md_cells_missing_and_failed(tmp_path):
    path = report.write_table_md(typed(HAND_MADE), tmp_path / "table.md")
    text = path.read_text()
    lines = text.splitlines()
    assert lines[0] == "| variant | average | Cube Stacking | Mug in Drawer |"
    assert lines[2].startswith("| mindmap | 70 % {52-85} |")  # one common seed: no spread; 20 and 10 episodes: no Wilson
    assert "| 50 % ± 14 [30-70] {25-75} | 90 % [60-98] {70-100} |" in lines[2]
    assert lines[3] == "| recon_only | 20 % [6-51] {0-50} (1/2 tasks) | 20 % [6-51] {0-50} | – (1 failed) |"
    assert "Failed runs: 1" in text and "- recon_only / mug_in_drawer / seed 0: RuntimeError: out of memory" in text
    assert "Wilson" in text and "Seeds per cell: 1-2; episodes per seed: 10." in text


def test_table_md_shows_dash_for_a_run_never_made(tmp_path):
    text = report.table_markdown(typed(HAND_MADE[:3]), variants=["mindmap", "no_vfm"])
    assert "| no_vfm | – | – | – |" in text and "Failed runs" not in text


def test_plot_success_writes_a_png(tmp_path):
    path = report.plot_success(typed(HAND_MADE), tmp_path / "success.png")
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000


def test_plot_legend_keeps_each_variants_colour_when_one_has_no_run(tmp_path, monkeypatch):
    from matplotlib.colors import to_hex
    figures = []
    monkeypatch.setattr(report.plots, "save_figure", lambda fig, path: figures.append(fig) or Path(path))
    report.plot_success(typed(HAND_MADE), tmp_path / "success.png", variants=["mindmap", "no_vfm", "recon_only"])
    legend = figures[0].axes[0].get_legend()
    labels = [text.get_text() for text in legend.get_texts()]
    colours = [to_hex(handle.get_facecolor()) for handle in legend.legend_handles]
    assert labels == ["mindmap", "no_vfm", "recon_only"]  # no_vfm has no run and draws no bar
    assert len(set(colours)) == 3


def test_cli_rewrites_table_and_plot_beside_the_csv(tmp_path, capsys):
    path = tmp_path / "ablations" / "runs.csv"
    for row in HAND_MADE:
        append_run(path, row)
    assert results_main([str(path)]) == 0
    assert (path.parent / "table.md").read_text().startswith("## ablations")
    assert (path.parent / "success.png").stat().st_size > 0
    assert "| recon_only |" in capsys.readouterr().out
    assert results_main([str(tmp_path / "nope.csv")]) == 2
    assert "no such file" in capsys.readouterr().err


# ---------------------------------------------------------------- tools/reproduce_paper_table.py

def write_csv(path, rows):
    for row in rows:
        append_run(path, row)


def test_reproduce_paper_table_from_csvs(tmp_path, capsys):
    tool = load_script(ROOT / "tools" / "reproduce_paper_table.py")
    write_csv(tmp_path / "paper" / "runs.csv", [
        ok("cube_stacking", "mindmap", 0, 5), ok("mug_in_drawer", "mindmap", 0, 9),
        ok("drill_in_box", "mindmap", 0, 7), ok("stick_in_bin", "mindmap", 0, 9),
        ok("cube_stacking", "diffuser_actor", 0, 0), failed("mug_in_drawer", "diffuser_actor", 0)])
    write_csv(tmp_path / "ablations" / "runs.csv", [
        ok("cube_stacking", "mindmap", 0, 4), ok("mug_in_drawer", "mindmap", 0, 10),
        ok("cube_stacking", "recon_only", 0, 3)])
    write_csv(tmp_path / "paper-success1" / "runs.csv", [  # an older success rule: only runs not yet remade
        ok("drill_in_box", "mindmap", 0, 10), ok("stick_in_bin", "diffuser_actor", 0, 2),
        ok("stick_in_bin", "mindmap", 1, 3)])
    out = tmp_path / "paper_comparison.md"
    assert tool.main(["--from", str(tmp_path), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert out.read_text() == text
    table1, table2 = text.split("## Table 1")[1].split("## Table 2")
    # ours beside the published numbers
    assert "| mindmap | 68 % {51-82} (humanoid 65 %) | 76 % (humanoid 80 %) | 50 % [24-76] {20-80} | 47 % |" in table1
    assert "| GR00T N1 | not runnable here | – (humanoid 54 %) | n/a | – |" in table1
    assert "no offline weights" in table1 and "~2B" in table1
    assert "diffuser_actor × Mug in Drawer (1 failed)" in table1 and "privileged_camera (all tasks)" in table1
    assert ("paper-success1/runs.csv: diffuser_actor × Stick in Bin (seeds 0), mindmap × Stick in Bin (seeds 1): "
            "upper bounds, counted before") in table1
    assert "| 70 % [40-89] {40-100} | 78 % |" in table1  # drill: the current 7/10, not the superseded 10/10
    assert "| 60 % ± 42 [39-78] {15-100} | 82 % |" in table1  # stick: seed 0's 9/10 and the superseded seed 1's 3/10
    assert "| – | 21 % | 20 % [6-51] {0-50} | 14 % |" in table1  # stick: the superseded DA run fills the gap
    assert "| mindmap (baseline) | 70 % [" in table2 and "| 40 % [17-69] {10-70} | 47 % |" in table2
    assert "| reconstruction only | 30 % [11-60] {0-60} (1/2 tasks) | 63 % |" in table2
    assert "| 31 % |" in table2 and "| 98 % |" in table2 and "no_vfm (all tasks)" in table2


def test_reproduce_paper_table_runs_the_sweeps_without_from(tmp_path, monkeypatch, capsys):
    tool = load_script(ROOT / "tools" / "reproduce_paper_table.py")
    calls = []

    class FakeSweep:  # stands in for mindmap.sweep: writes one row where --out points
        @staticmethod
        def main(argv):
            calls.append(argv)
            out = Path(argv[argv.index("--out") + 1])
            write_csv(out / "runs.csv", [ok("cube_stacking", "mindmap", 0, 6)])
            return 1 if argv[0] == "ablations" else 0

    import mindmap
    monkeypatch.setitem(sys.modules, "mindmap.sweep", FakeSweep)
    monkeypatch.setattr(mindmap, "sweep", FakeSweep, raising=False)
    code = tool.main(["--preset", "smoke", "--results", str(tmp_path), "--jobs", "2"])
    assert code == 1  # a failed sweep makes the script fail too, after printing what there is
    assert [c[:3] for c in calls] == [["paper", "--preset", "smoke"], ["ablations", "--preset", "smoke"]]
    assert calls[0][-2:] == ["--jobs", "2"] and (tmp_path / "paper-smoke" / "runs.csv").exists()
    assert "| mindmap | 60 % [31-83] {30-90} (1/4 tasks) |" in capsys.readouterr().out


def test_plot_training_draws_a_warm_started_stage_after_its_parent(tmp_path):
    from dataclasses import replace

    from mindmap.config_io import save_config
    from mindmap.variants import build_config
    tool = load_script(ROOT / "tools" / "plot_training.py")
    cfg = build_config("mug_in_drawer", preset="smoke")
    first, second = tmp_path / "first", tmp_path / "second"
    first.mkdir(), second.mkdir()
    save_config(replace(cfg, train=replace(cfg.train, iterations=3000)), first)
    save_config(replace(cfg, train=replace(cfg.train, iterations=9000, init_from=str(first))), second)
    assert tool.warm_start_offset(first) == 0
    assert tool.warm_start_offset(second) == 3000
    assert tool.main([str(first), "--labels", "a", "b", "--out", str(tmp_path / "x.png")]) == 2


def test_git_commit_is_dirty_for_code_changes_but_not_for_results(tmp_path):
    import subprocess

    from mindmap.report import git_commit
    (tmp_path / "results").mkdir()
    (tmp_path / "code.py").write_text("x = 1\n")
    (tmp_path / "results" / "runs.csv").write_text("task\n")
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@t", "-C", str(tmp_path)]
    subprocess.run(git + ["init", "-q"], check=True)
    subprocess.run(git + ["add", "."], check=True)
    subprocess.run(git + ["commit", "-qm", "first"], check=True)
    head = git_commit(tmp_path)
    assert len(head) >= 7 and not head.endswith("-dirty")
    (tmp_path / "results" / "runs.csv").write_text("task\nmug\n")  # a sweep wrote a row
    assert git_commit(tmp_path) == head
    (tmp_path / "code.py").write_text("x = 2\n")
    assert git_commit(tmp_path) == head + "-dirty"


# ---------------------------------------------------------------- tools/paired_episodes.py

def test_paired_episodes_counts_the_discordant_episodes_per_seed(tmp_path, capsys):
    from mindmap.stages.evaluate import EpisodeResult, write_episodes_csv
    tool = load_script(ROOT / "tools" / "paired_episodes.py")
    wins = {"a": {0: [1, 1, 0, 0, 1], 1: [0, 0, 0, 1, 1]}, "b": {0: [1, 1, 1, 1, 0], 1: [1, 1, 0, 1, 1]}}
    for setting, by_seed in wins.items():
        for seed, outcomes in by_seed.items():
            name = f"mug_in_drawer-mindmap-s{seed}-h{setting}"
            episodes = [EpisodeResult(100 + i, bool(w), 10, 2, 1.0, "" if w else "dropped_object")
                        for i, w in enumerate(outcomes)]
            (tmp_path / setting / "episodes" / name).mkdir(parents=True)
            write_episodes_csv(episodes, tmp_path / setting / "episodes" / name / "episodes.csv")
            append_run(tmp_path / setting / "runs.csv", run_row(
                "mug_in_drawer", "mindmap", seed, split="dev", episodes=5, successes=sum(outcomes),
                train_time_s=1.0, eval_time_s=1.0, config_hash=f"h{setting}", git_commit="c"))
    assert tool.main([str(tmp_path / "a"), str(tmp_path / "b")]) == 0
    out = capsys.readouterr().out
    assert "| mug_in_drawer | mindmap | 0 | 3/5 | 4/5 | 1 | 2 | 1 |" in out  # episodes 2, 3 only B; 4 only A
    assert "| mug_in_drawer | mindmap | 1 | 2/5 | 4/5 | 0 | 2 | 0.5 |" in out
    assert "mug_in_drawer mindmap, B - A over 2 seed(s): +30.0 points; pooled episodes only A 1, only B 4" in out
    assert "paired t-test" in out
    assert tool.main([str(tmp_path / "a"), str(tmp_path / "missing")]) == 2
    assert "no runs.csv" in capsys.readouterr().err


# ---------------------------------------------------------------- tools/rollout_strip.py

def _rollout_strip():
    return load_script(ROOT / "tools" / "rollout_strip.py")


def test_rollout_strip_projects_world_points_with_opencv_axes(tmp_path):
    import types

    import matplotlib.image
    import numpy as np
    tool = _rollout_strip()
    cam_to_world = np.eye(4)
    cam_to_world[:3, 3] = [0.0, 0.0, -1.0]  # camera 1 m behind the world origin, looking along +z
    frame = types.SimpleNamespace(cam_to_world=cam_to_world, intrinsics=np.array([[100.0, 0, 32], [0, 100.0, 32],
                                                                                  [0, 0, 1]]))
    assert tool.project(frame, np.zeros(3)) == pytest.approx((31.5, 31.5))  # the principal point, pixel centres
    assert tool.project(frame, np.array([0.1, 0.05, 0.0])) == pytest.approx((41.5, 36.5))  # x right, y down
    assert tool.project(frame, np.array([0.0, 0.0, -2.0])) is None  # behind the camera

    keypose = types.SimpleNamespace(pos=np.zeros((1, 3)), closedness=np.ones(1))
    decisions = [dict(rgb=np.zeros((64, 64, 3), np.uint8), frame=frame, keypose=keypose, step=i) for i in range(10)]
    widths = []
    for columns in (3, 10):
        tool.draw([("seed 0: success", decisions)], tmp_path / f"{columns}.png", "t", max_cols=columns)
        widths.append(matplotlib.image.imread(tmp_path / f"{columns}.png").shape[1])
    assert widths[1] > widths[0]  # --columns draws more of the episode
    assert tool.main(["--checkpoint", str(tmp_path), "--out", str(tmp_path / "x.png"), "--columns", "0"]) == 2
    assert not (tmp_path / "x.png").exists()


# ---------------------------------------------------------------- mindmap/data/demo_manifest.py

def test_demo_manifest_finds_the_demo_that_differs(tmp_path, capsys):
    import json
    import shutil

    from test_demo_file import _episode

    from mindmap.data import demo_manifest
    tool = load_script(ROOT / "tools" / "demo_manifest.py")
    from mindmap.data.demo_file import episode_filename, write_episode
    for name, bump in (("a", 0.0), ("b", 1e-6)):
        for seed in (0, 1):
            ep = _episode(seed=seed)
            if seed == 1:
                ep.ego.depth[2, 0, 0] += bump  # one pixel of one frame: the image hash sees it, not the state
            write_episode(tmp_path / name / episode_filename(seed), ep)
    (tmp_path / "b" / "skipped.json").write_text(json.dumps({"2": "stick dropped"}))
    for name in ("a", "b"):
        assert tool.main(["write", "--demos", str(tmp_path / name), "--out", str(tmp_path / f"{name}.csv")]) == 0
    rows = tool.read_manifest(tmp_path / "b.csv")
    assert rows[0]["frames"] == "5" and rows[0]["keyposes"] == "3" and rows[0]["last_step"] == "8"
    assert rows[2]["status"] == "skipped" and rows[2]["reason"] == "stick dropped"
    capsys.readouterr()
    assert tool.main(["compare", str(tmp_path / "a.csv"), str(tmp_path / "a.csv")]) == 0
    assert tool.main(["compare", str(tmp_path / "a.csv"), str(tmp_path / "b.csv")]) == 1
    lines = capsys.readouterr().out.splitlines()[-2:]
    assert lines[0].startswith("seed 1: image_sha ") and "state_sha" not in lines[0], lines
    assert lines[1] == "seed 2: only in new"
    # a sweep archives each build of a demo set once: the same build again adds nothing, another one its own file
    first = demo_manifest.archive_manifest(tmp_path / "a", tmp_path / "archive")
    assert first.name == "a.csv" and demo_manifest.archive_manifest(tmp_path / "a", tmp_path / "archive") == first
    shutil.copytree(tmp_path / "b", tmp_path / "other" / "a")  # b's demos under a's name: another build of "a"
    second = demo_manifest.archive_manifest(tmp_path / "other" / "a", tmp_path / "archive")
    assert second.name == f"a-{demo_manifest.build_digest(demo_manifest.read_manifest(second).values())}.csv" and first.exists()
    assert sorted(p.name for p in (tmp_path / "archive").iterdir()) == sorted([first.name, second.name])
    # bad input: exit 2, nothing written
    assert tool.main(["write", "--demos", str(tmp_path / "none"), "--out", str(tmp_path / "c.csv")]) == 2
    assert tool.main(["compare", str(tmp_path / "a.csv"), str(tmp_path / "b" / "skipped.json")]) == 2
    assert not (tmp_path / "c.csv").exists()
