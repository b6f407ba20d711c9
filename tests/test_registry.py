import pytest

from mindmap.registry import PRESETS, TASKS, VARIANTS, Registry, RegistryError
from mindmap.variants import build_config


def test_register_get_and_errors():
    reg = Registry("widget")
    reg.register("alpha")(1)
    assert reg.get("alpha") == 1 and reg.names() == ["alpha"] and "alpha" in reg
    with pytest.raises(RegistryError, match="unknown widget 'alpah'. Did you mean alpha"):
        reg.get("alpah")
    with pytest.raises(RegistryError, match="already registered"):
        reg.register("alpha")(2)


def test_builtin_names():
    import mindmap.tasks  # noqa: F401
    assert set(VARIANTS.names()) >= {"mindmap", "recon_only", "no_vfm", "feature_blending",
                                     "diffuser_actor", "privileged_camera"}
    assert set(PRESETS.names()) >= {"smoke", "cpu", "paper"}
    assert set(TASKS.names()) == {"cube_stacking", "mug_in_drawer", "drill_in_box", "stick_in_bin",
                                  "remember_color3", "remember_shape3"}  # the last two: the mikasa extra


def test_variants_change_what_they_claim():
    base = build_config("cube_stacking", "mindmap", preset="paper")
    assert base.model.inputs == "rgbd_and_mesh" and base.reconstruction.blend_alpha == 1.0
    assert build_config("cube_stacking", "recon_only", preset="paper").model.inputs == "mesh"
    assert build_config("cube_stacking", "no_vfm", preset="paper").features.extractor == "rgb"
    assert build_config("cube_stacking", "feature_blending", preset="paper").reconstruction.blend_alpha == 0.1
    da = build_config("cube_stacking", "diffuser_actor", preset="paper")
    assert da.model.inputs == "rgbd" and not da.model.external_camera
    pc = build_config("cube_stacking", "privileged_camera", preset="paper")
    assert pc.model.inputs == "rgbd" and pc.model.external_camera


def test_overrides_win_over_preset_and_variant():
    cfg = build_config("cube_stacking", "feature_blending", preset="smoke",
                       overrides=["reconstruction.blend_alpha=0.3", "train.iterations=9"])
    assert cfg.reconstruction.blend_alpha == 0.3 and cfg.train.iterations == 9


def test_unknown_task_and_preset():
    with pytest.raises(RegistryError, match="unknown task"):
        build_config("cube_stacker")
    with pytest.raises(RegistryError, match="unknown preset"):
        build_config(preset="huge")
