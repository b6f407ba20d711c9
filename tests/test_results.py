"""runs.csv mechanics (atomic, crash-safe, validated), statistics, table.md, success.png, paper comparison."""
import importlib.util
import math
import os
import re
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from mindmap import atomic, results
from mindmap.results import COLUMNS, aggregate, append_run, finished_keys, read_runs, run_row, wilson_interval

ROOT = Path(__file__).resolve().parent.parent


def load_tool(name: str = "reproduce_paper_table", folder: Path = ROOT / "tools"):
    """The script folder/name.py as a module (the tools are scripts, not a package)."""
    spec = importlib.util.spec_from_file_location(name, folder / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while being defined
    spec.loader.exec_module(module)
    return module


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
    return [results.validate_row(r) for r in rows]


# ---------------------------------------------------------------- runs.csv

def test_append_and_read_round_trip_typed(tmp_path):
    path = tmp_path / "sweep" / "runs.csv"
    for row in HAND_MADE:
        append_run(path, row)
    rows = read_runs(path)
    assert [results.run_key(r) for r in rows] == [results.run_key(r) for r in HAND_MADE]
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
        from mindmap.results import append_run, run_row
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
    assert "[" not in results.format_cell(table.average["mindmap"])
    assert table.average_tasks == {"mindmap": 2, "recon_only": 1}
    assert table.cells[("recon_only", "mug_in_drawer")].failed == 1
    assert not table.cells[("recon_only", "mug_in_drawer")].has_data
    ordered = aggregate(typed(HAND_MADE), variants=["recon_only", "mindmap"], tasks=["mug_in_drawer"])
    assert ordered.variants == ["recon_only", "mindmap"] and ordered.tasks == ["mug_in_drawer"]


def test_average_spread_is_over_per_seed_averages():
    rows = typed([ok("a", "v", 0, 2), ok("a", "v", 1, 4), ok("b", "v", 0, 6), ok("b", "v", 1, 10)])
    average = aggregate(rows).average["v"]
    assert average.mean == pytest.approx(0.55)
    assert average.spread == pytest.approx(results.sample_std([0.4, 0.7]))  # seed 0: (.2+.6)/2, seed 1: (.4+1)/2


# ---------------------------------------------------------------- table.md, success.png, CLI

def test_table_md_cells_missing_and_failed(tmp_path):
    path = results.write_table_md(typed(HAND_MADE), tmp_path / "table.md")
    text = path.read_text()
    lines = text.splitlines()
    assert lines[0] == "| variant | average | Cube Stacking | Mug in Drawer |"
    assert lines[2].startswith("| mindmap | 70 % |")  # one common seed: no spread; 20 and 10 episodes: no interval
    assert "| 50 % ± 14 [30-70] | 90 % [60-98] |" in lines[2]
    assert lines[3] == "| recon_only | 20 % [6-51] (1/2 tasks) | 20 % [6-51] | – (1 failed) |"
    assert "Failed runs: 1" in text and "- recon_only / mug_in_drawer / seed 0: RuntimeError: out of memory" in text
    assert "Wilson" in text and "Seeds per cell: 1-2; episodes per seed: 10." in text


def test_table_md_shows_dash_for_a_run_never_made(tmp_path):
    text = results.table_markdown(typed(HAND_MADE[:3]), variants=["mindmap", "no_vfm"])
    assert "| no_vfm | – | – | – |" in text and "Failed runs" not in text


def test_plot_success_writes_a_png(tmp_path):
    path = results.plot_success(typed(HAND_MADE), tmp_path / "success.png")
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000


def test_plot_legend_keeps_each_variants_colour_when_one_has_no_run(tmp_path, monkeypatch):
    from matplotlib.colors import to_hex
    figures = []
    monkeypatch.setattr(results, "save_figure", lambda fig, path: figures.append(fig) or Path(path))
    results.plot_success(typed(HAND_MADE), tmp_path / "success.png", variants=["mindmap", "no_vfm", "recon_only"])
    legend = figures[0].axes[0].get_legend()
    labels = [text.get_text() for text in legend.get_texts()]
    colours = [to_hex(handle.get_facecolor()) for handle in legend.legend_handles]
    assert labels == ["mindmap", "no_vfm", "recon_only"]  # no_vfm has no run and draws no bar
    assert len(set(colours)) == 3


def test_cli_rewrites_table_and_plot_beside_the_csv(tmp_path, capsys):
    path = tmp_path / "ablations" / "runs.csv"
    for row in HAND_MADE:
        append_run(path, row)
    assert results.main([str(path)]) == 0
    assert (path.parent / "table.md").read_text().startswith("## ablations")
    assert (path.parent / "success.png").stat().st_size > 0
    assert "| recon_only |" in capsys.readouterr().out
    assert results.main([str(tmp_path / "nope.csv")]) == 2
    assert "no such file" in capsys.readouterr().err


# ---------------------------------------------------------------- tools/reproduce_paper_table.py

def write_csv(path, rows):
    for row in rows:
        append_run(path, row)


def test_reproduce_paper_table_from_csvs(tmp_path, capsys):
    tool = load_tool()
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
    assert "| mindmap | 68 % (humanoid 65 %) | 76 % (humanoid 80 %) | 50 % [24-76] | 47 % |" in table1
    assert "| GR00T N1 | not runnable here | – (humanoid 54 %) | n/a | – |" in table1
    assert "no offline weights" in table1 and "~2B" in table1
    assert "diffuser_actor × Mug in Drawer (1 failed)" in table1 and "privileged_camera (all tasks)" in table1
    assert ("paper-success1/runs.csv: diffuser_actor × Stick in Bin (seeds 0), mindmap × Stick in Bin (seeds 1): "
            "upper bounds, counted before") in table1
    assert "| 70 % [40-89] | 78 % |" in table1  # drill: the current 7/10, not the superseded 10/10
    assert "| 60 % ± 42 [39-78] | 82 % |" in table1  # stick: seed 0's 9/10 and the superseded seed 1's 3/10
    assert "| – | 21 % | 20 % [6-51] | 14 % |" in table1  # stick: the superseded DA run fills the gap
    assert "| mindmap (baseline) | 70 % [" in table2 and "| 40 % [17-69] | 47 % |" in table2
    assert "| reconstruction only | 30 % [11-60] (1/2 tasks) | 63 % |" in table2
    assert "| 31 % |" in table2 and "| 98 % |" in table2 and "no_vfm (all tasks)" in table2


def test_reproduce_paper_table_runs_the_sweeps_without_from(tmp_path, monkeypatch, capsys):
    tool = load_tool()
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
    assert "| mindmap | 60 % [31-83] (1/4 tasks) |" in capsys.readouterr().out


# ---------------------------------------------------------------- tools/failure_table.py

def test_failure_table_counts_reasons_per_run(tmp_path):
    from dataclasses import replace

    from mindmap.config import save_config
    from mindmap.evaluate import EpisodeResult, write_episodes_csv
    from mindmap.variants import build_config
    tool = load_tool("failure_table")
    from mindmap.config import TASK_VERSIONS, stage_hash
    mug = build_config("mug_in_drawer", "diffuser_actor", seed=2, preset="smoke",
                       overrides=["reconstruction.keep_decision_frames=true"])
    stick = build_config("stick_in_bin", "mindmap", preset="smoke")
    first_stage, first_stage_iterations = tmp_path / "train" / "mug-first", mug.train.iterations  # mug's first stage
    first_stage.mkdir(parents=True)
    save_config(mug, first_stage)
    mug = replace(mug, train=replace(mug.train, iterations=7, init_from=str(first_stage)))
    stick = replace(stick, train=replace(stick.train, init_from=str(tmp_path / "train" / "gone")))  # cache lost
    assert TASK_VERSIONS["stick_in_bin"] == 2
    runs = {f"mug-{stage_hash(mug, 'eval')}": mug, "mug-renamed": mug,  # a name no version hashes to: "?"
            f"stick-{stage_hash(stick, 'eval', task_version=1, success_version=1)}": stick}  # before both v2
    episodes = [EpisodeResult(0, True, 90, 8, 1.0, ""), EpisodeResult(1, False, 500, 20, 1.0, "not_picked"),
                EpisodeResult(2, False, 300, 12, 1.0, "not_picked"), EpisodeResult(3, False, 200, 9, 1.0, "wrong_target")]
    cache, results = tmp_path / "cache", tmp_path / "results"
    homes = {"mug-renamed": [results / "paper" / "episodes"],  # only a sweep's copy survives: still counted
             f"stick-{stage_hash(stick, 'eval', task_version=1, success_version=1)}": [cache / "eval",
                                                                                       results / "paper" / "episodes"]}
    for name, cfg in runs.items():
        for home in homes.get(name, [cache / "eval"]):  # a run in the cache and in results/ is one row
            (home / name).mkdir(parents=True)
            save_config(cfg, home / name)
            write_episodes_csv(episodes, home / name / "episodes.csv")
    lines = tool.failure_table(cache, results).splitlines()
    assert lines[0] == ("| task | variant | seed | task v | demos | map tokens | options | iterations | episodes "
                        "| success | not_picked | wrong_target |")
    mug_row = ("| mug_in_drawer | diffuser_actor | 2 | {} | 2 | - | keep_decision_frames | "
               f"{7 + first_stage_iterations} |")
    assert lines[2:] == [
        mug_row.format(1) + " 4 | 1 (25 %) | 2 | 1 |",
        mug_row.format("?") + " 4 | 1 (25 %) | 2 | 1 |",
        f"| stick_in_bin | mindmap | 0 | 1, success 1 | 2 | {stick.reconstruction.num_vertices} | - | {stick.train.iterations}+? "
        "| 4 | 1 (25 %) | 2 | 1 |"]
    assert tool.main(["--cache", str(tmp_path / "nowhere"), "--results", str(tmp_path / "nowhere")]) == 2


# ---------------------------------------------------------------- tools/move_runs.py

def test_move_runs_takes_rows_and_their_episodes_along(tmp_path, capsys):
    tool = load_tool("move_runs")
    src, dst = tmp_path / "paper", tmp_path / "paper-success1"
    write_csv(src / "runs.csv", [ok("drill_in_box", "mindmap", 0, 5), ok("mug_in_drawer", "mindmap", 0, 9),
                                 ok("drill_in_box", "diffuser_actor", 1, 2)])
    name = f"drill_in_box-mindmap-s0-{read_runs(src / 'runs.csv')[0]['config_hash']}"
    (src / "episodes" / name).mkdir(parents=True)
    (src / "episodes" / name / "episodes.csv").write_text("seed\n")
    assert tool.main([str(src), str(dst), "--tasks", "drill_in_box", "--variants", "mindmap"]) == 0
    assert [(r["task"], r["variant"]) for r in read_runs(src / "runs.csv")] == [
        ("mug_in_drawer", "mindmap"), ("drill_in_box", "diffuser_actor")]
    assert [(r["task"], r["successes"]) for r in read_runs(dst / "runs.csv")] == [("drill_in_box", 5)]
    assert (dst / "episodes" / name / "episodes.csv").is_file() and not (src / "episodes" / name).exists()
    assert "50 %" in (dst / "table.md").read_text() and "50 %" not in (src / "table.md").read_text()  # 5 of 10
    assert tool.main([str(src), str(dst), "--tasks", "stick_in_bin"]) == 2
    assert "no row of" in capsys.readouterr().err
    assert tool.main([str(tmp_path / "nowhere"), str(dst), "--tasks", "drill_in_box"]) == 2


# ---------------------------------------------------------------- tools/sampler_check.py

def test_sampler_check_measures_the_acting_hand_and_names_phases():
    import torch
    tool = load_tool("sampler_check")
    history_pos = torch.zeros(3, 3, 2, 3)
    target_pos = torch.zeros(3, 2, 3)
    target_pos[1, 0, 0] = 0.1  # sample 1: the right hand (0) moves, the left stays
    history_closed = torch.zeros(3, 3, 2)
    history_closed[0, -1, 1] = 1.0  # sample 0: the left hand (1) holds and lets go
    target_closed = torch.zeros(3, 2)
    target_closed[2, 1] = 1.0  # sample 2: the left hand closes
    batch = dict(history_pos=history_pos, target_pos=target_pos, history_closedness=history_closed,
                 target_closedness=target_closed, history_head_yaw=torch.zeros(3, 3),
                 target_head_yaw=torch.tensor([0.0, 0.0, 0.0]))
    eef = tool.acting_eef(batch)
    assert eef.tolist() == [1, 0, 1]
    assert tool.phase_of(batch, eef) == ["release", "reach", "grasp"]
    batch["target_head_yaw"] = torch.tensor([0.0, 1.4, 0.0])  # the head turns in sample 1
    assert tool.phase_of(batch, eef) == ["release", "look", "grasp"]


def test_sampler_check_step_covered_is_the_fraction_of_the_demonstrated_move():
    import math

    import torch
    tool = load_tool("sampler_check")
    history_pos = torch.zeros(3, 2, 2, 3)
    target_pos = torch.zeros(3, 2, 3)
    target_pos[:2, 1] = torch.tensor([0.0, 0.1, 0.0])  # samples 0, 1: the left hand moves 10 cm along +y
    target_pos[2, 1] = torch.tensor([0.0, 0.01, 0.0])   # sample 2: a 1 cm move, too short to measure
    sampled = target_pos.clone()
    sampled[0, 1] = torch.tensor([0.03, 0.05, 0.0])      # half way along the move (the sideways 3 cm do not count)
    batch = dict(history_pos=history_pos, target_pos=target_pos)
    covered = tool.step_covered(sampled, batch, torch.tensor([1, 1, 1]))
    assert covered[:2].tolist() == pytest.approx([0.5, 1.0])
    assert math.isnan(covered[2])


def test_sampler_check_rotation_error_is_the_geodesic_angle_in_degrees():
    import math

    import torch
    from mindmap.policy.geometry import matrix_to_rot6d
    tool = load_tool("sampler_check")

    def about_z(deg):
        c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
        return torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    down = torch.tensor([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]], dtype=torch.float64)  # a top-down hand
    target = matrix_to_rot6d(torch.stack([down, about_z(30) @ down]))
    sampled = matrix_to_rot6d(torch.stack([about_z(40) @ down, about_z(30) @ down]))
    assert tool.rotation_error(sampled, target).tolist() == pytest.approx([40.0, 0.0], abs=1e-4)


# ---------------------------------------------------------------- tools/diagnose_drops.py

def _diagnose_drops():
    tool = load_tool("diagnose_drops")
    return tool


def test_grasp_end_labels():
    tool = _diagnose_drops()
    end = lambda held, closed, bin_index, at_end=False: tool.GraspEnd(held, at_end, closed, (0.0, 0.0, 0.9),
                                                                      bin_index, target=1)
    assert tool.label(end(False, False, None)) == "never_held"
    assert tool.label(end(True, True, None, at_end=True)) == "held_at_end"
    assert tool.label(end(True, True, 1)) == "slipped"  # closed gripper: lost, wherever it was
    assert tool.label(end(True, False, 1)) == "opened_over_target"
    assert tool.label(end(True, False, 0)) == "opened_over_other_bin"
    assert tool.label(end(True, False, None)) == "opened_elsewhere"
    rows = [{"seed": 1, "logged_reason": "dropped_object", "replayed_reason": "still_held", "grasp_end": "held_at_end",
             "held_steps": 90, "expert_held_steps": 130}]
    text = tool.markdown(rows, "t")
    assert "0 ended with the logged failure reason" in text and "| still_held | 0 | 1 | 0 | 0 | 0 | 0 |" in text


@pytest.mark.slow
# until config.SUCCESS_VERSIONS 2, drill_in_box "succeeded" here with the expert's closed hand still on the drill
@pytest.mark.parametrize("task", ["mug_in_drawer", "stick_in_bin", "drill_in_box"])
def test_grasp_tracer_follows_the_expert_to_the_target_bin(task):
    from mindmap.evaluate import ExpertActor, run_episode
    from mindmap.sim import get_task
    from mindmap.variants import build_config
    tool = _diagnose_drops()
    cfg = build_config(task, preset="smoke", overrides=["eval.max_steps=700"])
    env = get_task(task).make_env(cfg.task)
    try:
        tracer = tool.GraspTracer(ExpertActor(env), env, margin=0.0, probe=tool.PROBES[task]())
        result = run_episode(env, tracer, 3, cfg)
        end = tracer.result()
    finally:
        env.close()
    assert result.success, result
    assert tool.label(end) == "opened_over_target", end
    assert end.miss_cm < 10, end  # the grasp ended over the target's inner footprint
    dx, dy = (a - b for a, b in zip(end.object_xyz[:2], end.target_xy))  # miss_cm is measured from target_xy
    assert math.hypot(dx, dy) * 100 == pytest.approx(end.miss_cm, abs=0.2), end
    assert 30 < end.held_steps < result.steps, end  # grasped for the carry only
    assert tool.main(["--checkpoint", "x", "--episodes", "/nowhere.csv", "--out", "/tmp/x.md"]) == 2


# ---------------------------------------------------------------- tools/grasp_check.py

@pytest.mark.slow
def test_grasp_check_measures_how_far_from_the_experts_grasp_a_hand_closes():
    """The expert's own closing keypose is 0 cm from the reference; the same keypose shifted 3 cm in world x is
    3 cm off, all in dx; an actor that never closes is recorded as such; the episode stops after the grasp."""
    from dataclasses import replace
    from mindmap.evaluate import ExpertActor, IdleActor, run_episode
    from mindmap.sim import get_task
    from mindmap.variants import build_config
    tool = load_tool("grasp_check")

    class Shifted(ExpertActor):  # moves only the hand that closes, only on the closing keypose
        def choose_next(self):
            keypose = super().choose_next()
            if self.expert.phase == "grasp" and keypose.closedness.max() > 0.5:
                pos = keypose.pos.copy()
                pos[keypose.closedness > 0.5] += [0.03, 0.0, 0.0]
                keypose = replace(keypose, pos=pos)
            return keypose

    cfg = build_config("drill_in_box", preset="smoke")
    env = get_task("drill_in_box").make_env(cfg.task)
    try:
        records = {}
        for name, actor in (("expert", ExpertActor(env)), ("shifted", Shifted(env)), ("idle", IdleActor(env))):
            recorder = tool.GraspRecorder(actor, env, max_decisions=12)
            result = run_episode(env, recorder, 3, cfg)
            records[name] = (recorder.record, result)
    finally:
        env.close()
    expert, result = records["expert"]
    assert expert.decision == result.decisions and expert.arm == expert.expert_arm, expert  # the last decision closed
    assert expert.target_cm == 0.0 and expert.rot_deg == 0.0 and expert.moved_cm == 0.0 and expert.reached_cm < 1.0
    assert result.steps < 300 and not result.success  # stopped at the grasp, long before the expert's ~400 steps
    shifted = records["shifted"][0]
    assert shifted.target_cm == pytest.approx(3.0, abs=0.1) and shifted.dx_cm == pytest.approx(3.0, abs=0.1), shifted
    assert abs(shifted.dy_cm) < 0.1 and abs(shifted.dz_cm) < 0.1 and shifted.reached_cm > 2.0, shifted
    # the expert closes where its hand already is; the shifted keypose moves the hand 3 cm to close
    assert expert.hand_cm < 1.0 and expert.step_cm < 1.0, expert
    assert shifted.hand_cm < 1.0 and shifted.step_cm == pytest.approx(3.0, abs=1.0), shifted
    idle, result = records["idle"]
    assert idle.decision == 0 and math.isnan(idle.target_cm) and result.decisions == 12
    rows = [{"logged": "success", **vars(expert)}, {"logged": "not_picked", **vars(shifted)},
            {"logged": "not_picked", **vars(idle)}]
    text = tool.markdown(rows, "t")
    assert "| not_picked | 2 | 1 | 0 | 3.0 / 3.0 |" in text and "| success | 1 | 0 | 0 | 0.0 / 0.0 |" in text
    assert tool.main(["--checkpoint", "x", "--episodes", "/nowhere.csv", "--out", "/tmp/x.md"]) == 2


def test_plot_training_draws_a_warm_started_stage_after_its_parent(tmp_path):
    from dataclasses import replace
    from mindmap.config import save_config
    from mindmap.variants import build_config
    tool = load_tool("plot_training")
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
    from mindmap.results import git_commit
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


# ---------------------------------------------------------------- tools/feature_stability.py

def test_feature_stability_measures_how_far_blending_smooths_map_features():
    """A static synthetic table seen from four poses, every frame a decision: with the colours the same in every
    frame no voxel's feature changes (much less than two voxels' differ); with new colours each frame, EMA voxels
    change less than overwritten ones, in every region; the grasp region counts only the pairs up to the grasp."""
    from dataclasses import replace
    import numpy as np
    from mindmap.data.demo_file import CameraSeries, Episode
    from mindmap.data.tokens import TokenBuilder
    from mindmap.reconstruction.synthetic import intrinsics_matrix, orbit_poses, render, table_scene
    from mindmap.sim import get_task
    from mindmap.variants import build_config
    tool = load_tool("feature_stability")
    k, poses, scene = intrinsics_matrix(56, 56), orbit_poses(4, radius=0.5, height=0.4), table_scene()
    depth = np.stack([render(scene, k, pose, 56, 56)[0] for pose in poses])
    task = replace(get_task("mug_in_drawer"), workspace=(-1.0, -1.0, -0.1, 1.0, 1.0, 1.0))
    cfg = build_config("mug_in_drawer", "no_vfm", 0, preset="smoke")  # raw RGB features: colour is the feature

    def changes(rgb):
        cam = CameraSeries(rgb=rgb, depth=depth, intrinsics=np.stack([k] * 4), cam_to_world=np.stack(poses),
                           robot_mask=np.zeros(depth.shape, bool), cue_mask=np.zeros(depth.shape, bool))
        z = np.zeros((4, 1, 3), np.float32)
        ep = Episode(task="mug_in_drawer", seed=0, success=True, num_eef=1, has_head=False, ego=cam, external=None,
                     eef_pos=z, eef_quat=np.zeros((4, 1, 4), np.float32), closedness=z[..., 0], head_yaw=z[:, 0, 0],
                     step=np.arange(4), kp_pos=z, kp_quat=np.zeros((4, 1, 4), np.float32), kp_closedness=z[..., 0],
                     kp_head_yaw=z[:, 0, 0], reached_frame=np.arange(4), kp_phase=["start", "grasp", "lift", "place"])
        plain = TokenBuilder(cfg, task)
        blended = replace(cfg, reconstruction=replace(cfg.reconstruction, blend_alpha=0.1))
        builders = {"overwrite": plain, "ema": TokenBuilder(blended, task, extractor=plain.extractor)}
        return tool.decision_changes(builders, ep, 500, np.random.default_rng(0))

    rng = np.random.default_rng(1)
    surface = np.stack([render(scene, k, pose, 56, 56)[1] for pose in poses]) + 1  # 0: no hit
    painted = changes(rng.integers(40, 220, (surface.max() + 1, 3), dtype=np.uint8)[surface])  # colour per surface
    lit = np.broadcast_to(rng.integers(40, 220, (4, 1, 1, 3), dtype=np.uint8), (4, 56, 56, 3))
    noisy = changes(np.ascontiguousarray(lit))  # the whole scene another colour in every frame
    whole, grasp = painted["whole map"], painted["under the grasp, 6 cm"]
    assert all(len(v) > 500 for v in whole.values())  # 500 probes, three decision pairs
    assert all(0 < len(v) <= 500 for v in grasp.values())  # the table around the origin, one pair: 0 -> 1
    assert set(painted) == {"whole map", "under the grasp, 6 cm", "under the place, 6 cm"}
    assert whole["overwrite"].mean() < 0.2 * noisy["whole map"]["overwrite"].mean()  # the view moved it
    assert whole["overwrite"].mean() < 0.5 * whole[tool.REFERENCE].mean()  # one surface's voxel vs two surfaces'
    for region in noisy.values():
        assert region["ema"].mean() < 0.5 * region["overwrite"].mean()


# ---------------------------------------------------------------- results/cube_swap/swap_test.py

def _swap_test_module():
    tool = load_tool("swap_test", ROOT / "results" / "cube_swap")
    return tool


def test_swap_test_classes_a_grasp_by_colour_or_place():
    tool = _swap_test_module()
    red_here, green_here, blue_here = (0, "red", 1.0, 4, None), (0, "green", 1.0, 4, None), (2, "blue", 1.0, 4, None)
    green_there = (1, "green", 1.0, 4, None)
    assert tool.classify(green_here, green_there) == "colour"   # another place, the same colour
    assert tool.classify(red_here, green_here) == "place"       # the same place, the other colour
    assert tool.classify(blue_here, blue_here) == "blue"
    assert tool.classify(red_here, blue_here) == "other"
    assert tool.classify(red_here, (0, "green", 7.0, 4, None)) == "far" and tool.classify(None, red_here) == "far"


@pytest.mark.slow
def test_swap_test_sees_the_expert_follow_the_colour():
    """The expert grasps green wherever it is: in the exchanged scene at red's old place, so "colour"."""
    from mindmap.evaluate import ExpertActor
    from mindmap.sim import get_task
    from mindmap.sim.arm.cube_stacking import ORDER
    from mindmap.variants import build_config
    tool = _swap_test_module()
    cfg = build_config("cube_stacking", preset="smoke")
    env = get_task("cube_stacking").make_env(cfg.task)
    try:
        recorder = tool.FirstGrasp(ExpertActor(env), env, 8)
        normal, swapped = (tool.first_grasp(env, recorder, 5, cfg, order) for order in (ORDER, tool.SWAPPED))
    finally:
        env.close()
    assert normal[1] == swapped[1] == "green" and normal[0] == 1 and swapped[0] == 0, (normal, swapped)
    assert max(normal[2], swapped[2]) < 1.0 and tool.classify(normal, swapped) == "colour"


# ---------------------------------------------------------------- tools/rollout_strip.py

def _rollout_strip():
    return load_tool("rollout_strip")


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

    from mindmap.data import demo_manifest as tool
    from mindmap.data.demo_file import episode_filename, write_episode
    from test_demo_file import _episode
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
    first = tool.archive_manifest(tmp_path / "a", tmp_path / "archive")
    assert first.name == "a.csv" and tool.archive_manifest(tmp_path / "a", tmp_path / "archive") == first
    shutil.copytree(tmp_path / "b", tmp_path / "other" / "a")  # b's demos under a's name: another build of "a"
    second = tool.archive_manifest(tmp_path / "other" / "a", tmp_path / "archive")
    assert second.name == f"a-{tool.build_digest(tool.read_manifest(second).values())}.csv" and first.exists()
    assert sorted(p.name for p in (tmp_path / "archive").iterdir()) == sorted([first.name, second.name])
    # bad input: exit 2, nothing written
    assert tool.main(["write", "--demos", str(tmp_path / "none"), "--out", str(tmp_path / "c.csv")]) == 2
    assert tool.main(["compare", str(tmp_path / "a.csv"), str(tmp_path / "b" / "skipped.json")]) == 2
    assert not (tmp_path / "c.csv").exists()
