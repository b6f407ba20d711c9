"""Episode recordings (the viz extra): written by evaluation and from demos, read back with rerun's own reader, and
opened by python -m mindmap.view. Without rerun-sdk these tests skip; with MINDMAP_REQUIRE_VIZ=1 (as .ci/run sets)
they fail instead, so CI cannot skip them."""
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mindmap.errors import MissingDependencyError
from mindmap.report import recording
from mindmap.report.recorders import recorder_for
from mindmap.stages import evaluate as ev
from mindmap.stages.evaluate import checkpoint_config, evaluate
from mindmap.tasks import get_task
from mindmap.tasks.check_memory import cue_in_view
from mindmap.variants import build_config

PRETRAINED = Path(__file__).resolve().parent.parent / "pretrained" / "mug_in_drawer-mindmap-s0"


@pytest.fixture
def rr():
    try:
        import rerun
    except ImportError:
        if os.environ.get("MINDMAP_REQUIRE_VIZ") == "1":
            pytest.fail("MINDMAP_REQUIRE_VIZ=1 but rerun-sdk is not installed (bash tools/setup.sh viz)")
        pytest.skip("rerun-sdk is not installed: pip install -e '.[viz]'")
    return rerun


def read_back(rr, path: Path) -> tuple[dict, dict]:
    """({entity: {component: [(step, value), ...]}}, the file's recording entry) with rerun's own reader."""
    reader = rr.chunk.RrdReader(path)
    (entry,) = reader.recordings()
    assert reader.blueprints(), "the viewer layout travels in the file"
    entities: dict = {}
    for chunk in reader.store().stream():
        batch = chunk.to_record_batch()
        steps = batch.column("step").to_pylist() if "step" in batch.schema.names else [None] * batch.num_rows
        for name in batch.schema.names:
            if name not in ("step", "rerun.controls.RowId"):
                rows = entities.setdefault(chunk.entity_path, {}).setdefault(name, [])
                rows += list(zip(steps, batch.column(name).to_pylist()))
    for components in entities.values():
        for rows in components.values():
            rows.sort(key=lambda r: -1 if r[0] is None else r[0])
    return entities, entry


def test_an_evaluation_episode_is_recorded_in_world_metres_with_what_the_policy_read(rr, tmp_path):
    cfg = checkpoint_config(PRETRAINED, ["eval.max_steps=40"])
    (result,) = evaluate(cfg, episodes=1, checkpoint=PRETRAINED, record_with=recorder_for(cfg, "policy", tmp_path),
                         progress=False)
    (unrecorded,) = evaluate(cfg, episodes=1, checkpoint=PRETRAINED, progress=False)
    assert replace(result, wall_s=0) == replace(unrecorded, wall_s=0)  # recording changes nothing in the episode
    path = tmp_path / f"mug_in_drawer-mindmap-s0-ep{result.seed}.rrd"
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # no partial file left beside it
    entities, entry = read_back(rr, path)
    assert (entry.application_id, entry.recording_id) == ("mindmap", path.stem)
    for entity in ("/world", "/world/ego_camera", "/world/ego_camera/rgb", "/world/ego_camera/depth",
                   "/world/ego_camera/cue", "/world/map/rgb", "/world/map/features", "/world/tokens/map",
                   "/world/tokens/camera", "/world/keypose/policy", "/world/keypose/policy/hand", "/world/eef/path",
                   "/world/eef/now", "/world/cue", "/plots/gripper/hand", "/plots/cue_in_view",
                   "/plots/attention_on_map", "/episode"):
        assert entity in entities, entity
    assert not any(e.startswith("/world/external_camera") for e in entities)  # mindmap reads no external camera
    assert entities["/world"]["ViewCoordinates:xyz"]  # right-handed, z up: the project's world

    # the camera is the ego camera at reset, camera -> world with OpenCV axes (RDF)
    env = get_task("mug_in_drawer").make_env(cfg.task)
    try:
        env.reset(result.seed)
        first = env.render_ego()
    finally:
        env.close()
    camera = entities["/world/ego_camera"]
    step0, translation = camera["Transform3D:translation"][0]
    assert step0 == 0 and np.allclose(translation[0], first.cam_to_world[:3, 3], atol=1e-5)
    assert np.allclose(np.reshape(camera["Transform3D:mat3x3"][0][1][0], (3, 3), order="F"),
                       first.cam_to_world[:3, :3], atol=1e-5)
    assert np.allclose(np.reshape(camera["Pinhole:image_from_camera"][0][1][0], (3, 3), order="F"),
                       first.intrinsics, atol=1e-4)
    assert camera["Pinhole:camera_xyz"][0][1] == [rr.ViewCoordinates.RDF.as_arrow_array().to_pylist()[0]]

    # one keypose and one token set per decision; attention weights are shares of the first cross-attention
    decisions = entities["/world/keypose/policy"]["Points3D:positions"]
    assert len(decisions) == result.decisions >= 2
    tokens = entities["/world/tokens/map"]
    assert [s for s, _ in tokens["attention"]] == [s for s, _ in decisions]
    for (_, weights), (_, xyz) in zip(tokens["attention"], tokens["Points3D:positions"]):
        assert len(weights) == len(xyz) > 0 and min(weights) >= 0 and sum(weights) <= 1 + 1e-5
        box = np.asarray(get_task("mug_in_drawer").workspace)
        assert ((np.asarray(xyz) >= box[:3] - 1e-6) & (np.asarray(xyz) <= box[3:] + 1e-6)).all()
    assert all(0 < share <= 1 for _, (share,) in entities["/plots/attention_on_map"]["Scalars:scalars"])

    # the robot at every control step, the ego frame every eval.integrate_every steps, the outcome at the end
    assert [s for s, _ in entities["/world/eef/now"]["Points3D:positions"]] == list(range(result.steps + 1))
    frame_steps = [s for s, _ in entities["/world/ego_camera/rgb"]["Image:buffer"]]
    assert set(range(0, result.steps + 1, cfg.eval.integrate_every)) <= set(frame_steps)
    ((end, (text,)),) = entities["/episode"]["TextDocument:text"]
    assert end == result.steps and f"failure: {result.failure_reason}" in text and str(result.seed) in text


@pytest.mark.slow
def test_a_demo_recording_holds_its_frames_cue_and_the_experts_keyposes(rr, tmp_path):
    from mindmap.data.demo_file import read_episode
    from mindmap.report.recorders import record_demo
    from mindmap.stages.demos import generate_demos
    cfg = build_config("cube_stacking", preset="smoke", overrides=["features.extractor=rgb", "features.dim=0"])
    (demo,) = generate_demos(cfg, tmp_path / "demos", num=1, progress=False, workers=1)
    path = record_demo(demo, tmp_path / "rec", lambda task: cfg)
    episode = read_episode(demo)
    entities, _ = read_back(rr, path)
    assert [s for s, _ in entities["/world/ego_camera/rgb"]["Image:buffer"]] == episode.step.tolist()
    assert "/world/external_camera/rgb" in entities  # demos keep the external camera
    in_view = [bool(v) for _, (v,) in entities["/plots/cue_in_view"]["Scalars:scalars"]]
    assert in_view == [cue_in_view(m) for m in episode.ego.cue_mask] and any(in_view) and not all(in_view)
    expert = entities["/world/keypose/expert"]["Points3D:positions"]
    assert len(expert) == episode.num_keyposes - 1
    assert np.allclose([xyz[0] for _, xyz in expert], episode.kp_pos[1:, 0], atol=1e-6)
    assert len(entities["/world/map/rgb"]["Points3D:positions"]) == len(expert)


def test_an_interrupted_episode_leaves_no_recording_and_the_idle_actor_records(rr, tmp_path, monkeypatch):
    cfg = build_config("cube_stacking", preset="smoke", overrides=["eval.max_steps=6"])
    real = ev.run_episode

    def dies(env, actor, seed, cfg):
        env.reset(seed)
        actor.reset(seed)  # the recording has begun
        raise KeyboardInterrupt

    monkeypatch.setattr(ev, "run_episode", dies)
    with pytest.raises(KeyboardInterrupt):
        evaluate(cfg, "idle", episodes=1, record_with=recorder_for(cfg, "idle", tmp_path / "rec"), progress=False)
    assert list((tmp_path / "rec").iterdir()) == []  # neither a .rrd nor its hidden partial
    monkeypatch.setattr(ev, "run_episode", real)
    (result,) = evaluate(cfg, "idle", episodes=1, record_with=recorder_for(cfg, "idle", tmp_path / "rec"),
                         progress=False)
    entities, _ = read_back(rr, tmp_path / "rec" / f"cube_stacking-idle-ep{result.seed}.rrd")
    assert [s for s, _ in entities["/world/ego_camera/rgb"]["Image:buffer"]] == [0, 2, 4, 6]
    assert len(entities["/world/keypose/idle"]["Points3D:positions"]) == result.decisions


def test_view_opens_saves_and_refuses_bad_input(rr, tmp_path, monkeypatch, capsys):
    from mindmap import view
    cfg = build_config("cube_stacking", preset="smoke", overrides=["eval.max_steps=4"])
    (result,) = evaluate(cfg, "idle", episodes=1, record_with=recorder_for(cfg, "idle", tmp_path / "rec"),
                         progress=False)
    (rrd,) = (tmp_path / "rec").glob("*.rrd")
    assert view.main([str(tmp_path / "rec"), "--save", str(tmp_path / "saved")]) == 0
    assert (tmp_path / "saved" / rrd.name).read_bytes() == rrd.read_bytes()
    (tmp_path / "notes.txt").write_text("x")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    for bad, says in (([str(tmp_path / "nope.rrd")], "expected a .rrd recording"),
                      ([str(tmp_path / "notes.txt")], "expected a .rrd recording"),
                      ([str(tmp_path)], "no .rrd recordings"),
                      ([str(rrd)], "no display here")):
        assert view.main(bad) == 2, bad
        assert says in capsys.readouterr().err
    calls = []
    monkeypatch.setattr(view.subprocess, "call", lambda command: calls.append(command) or 0)
    assert view.main([str(rrd), "--web", "--port", "9100"]) == 0
    assert calls[0][1:] == ["-m", "rerun", "--serve-web", "--web-viewer-port", "9100", "--port", "9876", str(rrd)]
    assert "http://127.0.0.1:9100?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Frelay" in capsys.readouterr().out


def test_without_rerun_recording_is_a_clear_error(tmp_path, monkeypatch, capsys):
    import sys

    from mindmap.evaluate import main
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun now raises ImportError
    with pytest.raises(MissingDependencyError, match=r'pip install -e "\.\[viz\]"'):
        recording.import_rerun()
    assert main(["--actor", "idle", "--preset", "smoke", "--episodes", "1", "--record", str(tmp_path / "r")]) == 2
    assert "rerun-sdk" in capsys.readouterr().err and not (tmp_path / "r").exists()
