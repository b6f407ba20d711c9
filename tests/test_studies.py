"""The study scripts under experiments/studies/: each measures what its README says, on tiny inputs."""
import math
from pathlib import Path

import pytest
from fixtures.scripts import load_script
from fixtures.stand_ins import HoldStill

from mindmap.report import append_run, read_runs, run_row

ROOT = Path(__file__).resolve().parent.parent
STUDIES = ROOT / "experiments" / "studies"


def ok(task, variant, seed, successes, episodes=10):
    return run_row(task, variant, seed, episodes=episodes, successes=successes, train_time_s=1.0,
                   eval_time_s=2.0, config_hash="h", git_commit="c")


def write_csv(path, rows):
    for row in rows:
        append_run(path, row)


# ---------------------------------------------------------------- failure_table

def test_failure_table_counts_reasons_per_run(tmp_path):
    from dataclasses import replace

    from mindmap.config_io import save_config
    from mindmap.stages.evaluate import EpisodeResult, write_episodes_csv
    from mindmap.variants import build_config
    tool = load_script(STUDIES / "failure_table" / "failure_table.py")
    from mindmap.cache import stage_hash
    from mindmap.tasks import task_versions
    mug = build_config("mug_in_drawer", "diffuser_actor", seed=2, preset="smoke",
                       overrides=["reconstruction.keep_decision_frames=true"])
    stick = build_config("stick_in_bin", "mindmap", preset="smoke")
    first_stage, first_stage_iterations = tmp_path / "train" / "mug-first", mug.train.iterations  # mug's first stage
    first_stage.mkdir(parents=True)
    save_config(mug, first_stage)
    mug = replace(mug, train=replace(mug.train, iterations=7, init_from=str(first_stage)))
    stick = replace(stick, train=replace(stick.train, init_from=str(tmp_path / "train" / "gone")))  # cache lost
    assert task_versions("stick_in_bin")[0] == 2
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


# ---------------------------------------------------------------- move_runs

def test_move_runs_takes_rows_and_their_episodes_along(tmp_path, capsys):
    tool = load_script(STUDIES / "success_check" / "move_runs.py")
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


# ---------------------------------------------------------------- sampler_check

def test_sampler_check_measures_the_acting_hand_and_names_phases():
    import torch
    tool = load_script(STUDIES / "sampler_check" / "sampler_check.py")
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
    tool = load_script(STUDIES / "sampler_check" / "sampler_check.py")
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
    tool = load_script(STUDIES / "sampler_check" / "sampler_check.py")

    def about_z(deg):
        c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
        return torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    down = torch.tensor([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]], dtype=torch.float64)  # a top-down hand
    target = matrix_to_rot6d(torch.stack([down, about_z(30) @ down]))
    sampled = matrix_to_rot6d(torch.stack([about_z(40) @ down, about_z(30) @ down]))
    assert tool.rotation_error(sampled, target).tolist() == pytest.approx([40.0, 0.0], abs=1e-4)


# ---------------------------------------------------------------- diagnose_drops

def _diagnose_drops():
    tool = load_script(STUDIES / "drops" / "diagnose_drops.py")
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
# until drill_in_box's success_version 2, drill_in_box "succeeded" here with the expert's closed hand still on the drill
@pytest.mark.parametrize("task", ["mug_in_drawer", "stick_in_bin", "drill_in_box"])
def test_grasp_tracer_follows_the_expert_to_the_target_bin(task):
    from mindmap.stages.evaluate import ExpertActor, run_episode
    from mindmap.tasks import get_task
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


# ---------------------------------------------------------------- grasp_check

@pytest.mark.slow
def test_grasp_check_measures_how_far_from_the_experts_grasp_a_hand_closes():
    """The expert's own closing keypose is 0 cm from the reference; the same keypose shifted 3 cm in world x is
    3 cm off, all in dx; an actor that never closes is recorded as such; the episode stops after the grasp."""
    from dataclasses import replace

    from mindmap.stages.evaluate import ExpertActor, IdleActor, run_episode
    from mindmap.tasks import get_task
    from mindmap.variants import build_config
    tool = load_script(STUDIES / "grasp_check" / "grasp_check.py")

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


# ---------------------------------------------------------------- feature_stability

def test_feature_stability_measures_how_far_blending_smooths_map_features():
    """A static synthetic table seen from four poses, every frame a decision: with the colours the same in every
    frame no voxel's feature changes (much less than two voxels' differ); with new colours each frame, EMA voxels
    change less than overwritten ones, in every region; the grasp region counts only the pairs up to the grasp."""
    from dataclasses import replace

    import numpy as np
    from fixtures.synthetic_scene import intrinsics_matrix, orbit_poses, render, table_scene

    from mindmap.data.demo_file import CameraSeries, Episode
    from mindmap.data.tokens import TokenBuilder
    from mindmap.tasks import get_task
    from mindmap.variants import build_config
    tool = load_script(STUDIES / "feature_stability" / "feature_stability.py")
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


# ---------------------------------------------------------------- cube_swap

def _swap_test_module():
    tool = load_script(STUDIES / "cube_swap" / "swap_test.py")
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
    from mindmap.stages.evaluate import ExpertActor
    from mindmap.tasks import get_task
    from mindmap.tasks.arm.cube_stacking import ORDER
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


# ---------------------------------------------------------------- evaluation variants

from mindmap.config_io import save_config  # noqa: E402
from mindmap.variants import build_config  # noqa: E402


def test_blend_cross_eval_changes_only_the_maps_update_rule(tmp_path, monkeypatch):
    """blend_cross_eval.py evaluates a checkpoint with reconstruction.blend_alpha replaced and nothing else."""
    from dataclasses import replace
    tool = load_script(STUDIES / "blend_cross" / "blend_cross_eval.py")
    trained = build_config("mug_in_drawer", "mindmap", 1, preset="smoke")
    save_config(trained, tmp_path)
    seen = []
    monkeypatch.setattr(tool, "evaluate", lambda cfg, actor, ckpt, n, out, resume: seen.append((cfg, n, resume)) or [])
    assert tool.main(["--checkpoint", str(tmp_path), "--blend-alpha", "0.1", "--episodes", "3",
                      "--out", str(tmp_path / "e.csv")]) == 0
    cfg, n, resume = seen[0]
    assert cfg.reconstruction.blend_alpha == 0.1 and n == 3 and resume
    assert cfg == replace(trained, reconstruction=replace(trained.reconstruction, blend_alpha=0.1))
    for bad in (["--blend-alpha", "0"], ["--blend-alpha", "1.5"], ["--blend-alpha", "0.1", "--checkpoint", "/nope"]):
        args = ["--checkpoint", str(tmp_path), "--out", str(tmp_path / "e.csv"), *bad]
        assert tool.main(args) == 2
    assert len(seen) == 1 and not (tmp_path / "e.csv").exists()


def test_frozen_external_eval_renders_the_external_camera_once_per_episode(tmp_path):
    """frozen_external_eval.py: the external tokens of the first decision are reused, and a fresh episode
    renders them anew; a checkpoint without an external camera is refused."""

    import numpy as np
    import torch

    from mindmap.tasks import get_task
    tool = load_script(STUDIES / "privileged_frozen" / "frozen_external_eval.py")
    cfg = build_config("cube_stacking", "privileged_camera", preset="smoke", overrides=["features.extractor=rgb"])
    env = get_task("cube_stacking").make_env(cfg.task)
    seen = []
    renders = []
    real_render = env.render_external
    env.render_external = lambda: renders.append(1) or real_render()
    try:
        actor = tool.FrozenExternalActor(env, cfg, HoldStill(env, lambda batch: seen.append(batch["ext_feat"].clone())))
        for seed in (0, 1):
            env.reset(seed)
            actor.reset(seed)
            for _ in range(3):
                actor.choose_next()
                env.step_toward(env.robot_state())
    finally:
        env.close()
    assert len(renders) == 2 and len(seen) == 6  # one render per episode, three decisions each
    assert all(torch.equal(seen[0], s) for s in seen[1:3]) and all(torch.equal(seen[3], s) for s in seen[4:])
    assert not np.allclose(seen[0].numpy(), seen[3].numpy())  # the second episode's scene, not the first's
    save_config(build_config("mug_in_drawer", "mindmap", preset="smoke"), tmp_path)
    assert tool.main(["--checkpoint", str(tmp_path), "--out", str(tmp_path / "e.csv")]) == 2
    assert not (tmp_path / "e.csv").exists()
