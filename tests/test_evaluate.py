"""The evaluation harness checked with actors whose outcome we know: the scripted expert succeeds
through the same loop the policy uses, and a pose-holding actor never does."""
import pytest
from fixtures.stand_ins import HoldStill

from mindmap.config import ConfigError
from mindmap.config_io import save_config
from mindmap.evaluate import main
from mindmap.stages.evaluate import checkpoint_config, evaluate
from mindmap.variants import build_config


@pytest.mark.slow
def test_expert_succeeds_and_idle_fails_through_the_harness(tmp_path):
    cfg = build_config("cube_stacking", preset="smoke", overrides=["eval.max_steps=500"])  # a full expert episode
    expert = evaluate(cfg, "expert", episodes=2, out_csv=tmp_path / "expert.csv", progress=False)
    assert sum(r.success for r in expert) >= 1, expert  # the expert succeeds on ~92 % of seeds
    assert all(r.decisions >= 5 and r.steps > 0 for r in expert)
    idle = evaluate(build_config("cube_stacking", preset="smoke", overrides=["eval.max_steps=60"]), "idle",
                    episodes=1, progress=False)
    assert not idle[0].success and idle[0].failure_reason and idle[0].steps == 60
    header = (tmp_path / "expert.csv").read_text().splitlines()[0]
    assert header == "seed,success,steps,decisions,wall_s,failure_reason"


def test_checkpoint_settings_cannot_be_overridden(tmp_path):
    save_config(build_config("mug_in_drawer", preset="smoke"), tmp_path)
    assert checkpoint_config(tmp_path, ["eval.episodes=3", "diffusion.inference_steps=2"]).eval.episodes == 3
    for bad in ("features.extractor=rgb", "reconstruction.voxel_size=0.02", "model.inputs=mesh"):
        with pytest.raises(ConfigError, match="evaluation must build tokens as training did"):
            checkpoint_config(tmp_path, [bad])
    assert main(["--checkpoint", str(tmp_path), "--set", "features.extractor=rgb"]) == 2
    assert main(["--checkpoint", str(tmp_path), "--task", "cube_stacking"]) == 2
    assert main(["--checkpoint", str(tmp_path / "nope")]) == 2  # not a train stage: one line, no traceback


def test_killed_evaluation_resumes_from_its_finished_episodes(tmp_path, monkeypatch):
    import mindmap.stages.evaluate as ev
    cfg = build_config("cube_stacking", preset="smoke", overrides=["eval.max_steps=20"])
    out = tmp_path / "episodes.csv"
    calls = []
    real = ev.run_episode

    def dies_on_third(env, actor, seed, cfg):
        calls.append(seed)
        if len(calls) == 3:
            raise KeyboardInterrupt  # the kill arrives during the third episode
        return real(env, actor, seed, cfg)

    monkeypatch.setattr(ev, "run_episode", dies_on_third)
    with pytest.raises(KeyboardInterrupt):
        evaluate(cfg, "idle", episodes=4, out_csv=out, progress=False)
    assert [r.seed for r in ev.read_episodes_csv(out)] == [cfg.eval.seed_offset, cfg.eval.seed_offset + 1]
    monkeypatch.setattr(ev, "run_episode", real)
    calls.clear()
    monkeypatch.setattr(ev, "run_episode", lambda *a: calls.append(a[2]) or real(*a))
    results = evaluate(cfg, "idle", episodes=4, out_csv=out, progress=False, resume=True)
    assert calls == [cfg.eval.seed_offset + 2, cfg.eval.seed_offset + 3]  # only the missing seeds ran
    assert [r.seed for r in results] == [cfg.eval.seed_offset + i for i in range(4)]
    assert ev.read_episodes_csv(out) == results and all(r.steps == 20 for r in results)


@pytest.mark.parametrize("variant, integrates", [("mindmap", True), ("diffuser_actor", False)])
def test_policy_actor_builds_a_map_only_when_the_policy_reads_it(variant, integrates):
    """A memory-less policy sees only the decision frame, so evaluation skips the map entirely."""
    from mindmap.stages.evaluate import PolicyActor
    from mindmap.tasks import get_task
    cfg = build_config("cube_stacking", variant, preset="smoke", overrides=["features.extractor=rgb"])
    env = get_task("cube_stacking").make_env(cfg.task)
    seen = []
    try:
        env.reset(0)
        actor = PolicyActor(env, cfg, HoldStill(env, lambda batch: seen.append(sorted(k for k in batch
                                                                                    if k.endswith("_xyz")))))
        calls = []
        actor.tokens.integrate = lambda *a: calls.append(a)
        actor.reset(0)
        for step in range(1, 5):
            env.step_toward(env.robot_state())
            actor.on_step(step)
        actor.choose_next()
    finally:
        env.close()
    assert bool(calls) == integrates
    assert ("mesh_xyz" in seen[0]) == integrates and "rgbd_xyz" in seen[0]
