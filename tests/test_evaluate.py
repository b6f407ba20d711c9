"""The evaluation harness checked with actors whose outcome we know: the scripted expert succeeds
through the same loop the policy uses, and a pose-holding actor never does."""
import pytest

from mindmap.config import ConfigError, save_config
from mindmap.evaluate import checkpoint_config, evaluate, main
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
