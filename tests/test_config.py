import typing
from pathlib import Path

import pytest

from mindmap.cache import STAGE_DEPENDENCIES, stage_hash
from mindmap.config import ConfigError, ExperimentConfig
from mindmap.config_io import apply_overrides, from_json, load_config, parse_value, save_config, to_json
from mindmap.variants import build_config


def test_overrides_parse_against_annotations():
    cfg = apply_overrides(ExperimentConfig(), [
        "train.iterations=500", "train.lr=3e-4", "reconstruction.crop_to_workspace=false",
        "features.extractor=rgb", "model.inputs=mesh", "seed=7", "task.name=mug_in_drawer"])
    assert cfg.train.iterations == 500 and isinstance(cfg.train.iterations, int)
    assert cfg.train.lr == pytest.approx(3e-4)
    assert cfg.reconstruction.crop_to_workspace is False
    assert cfg.features.extractor == "rgb" and cfg.model.inputs == "mesh"
    assert cfg.seed == 7 and cfg.task.name == "mug_in_drawer"


@pytest.mark.parametrize("override, message", [
    ("train.iteratons=5", "did you mean train.iterations"),
    ("train.iterations=abc", "train.iterations='abc': expected int"),
    ("train.lr=fast", "expected float"),
    ("reconstruction.crop_to_workspace=maybe", "expected a bool"),
    ("features.extractor=clip", "expected one of dinov2_vits14, rgb, radio"),
    ("model", "expected section.field=value"),
    ("nonsense.key=1", "unknown config key"),
])
def test_bad_overrides_name_the_field(override, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace("[", r"\[")):
        apply_overrides(ExperimentConfig(), [override])


def test_tuple_override():
    assert parse_value("(0.1, -2, 3)", tuple[float, ...], "box") == (0.1, -2.0, 3.0)
    with pytest.raises(ConfigError, match="expected a tuple of 2"):
        parse_value("1,2,3", tuple[float, float], "box")


def test_json_round_trip(tmp_path):
    cfg = build_config("mug_in_drawer", "feature_blending", seed=2, preset="smoke")
    assert from_json(to_json(cfg)) == cfg
    save_config(cfg, tmp_path)
    assert load_config(tmp_path) == cfg
    with pytest.raises(ConfigError, match="unknown config key"):
        from_json('{"bogus": 1}')


def test_stage_hash_stable_and_local():
    a = build_config("cube_stacking", "mindmap", seed=0, preset="cpu")
    b = build_config("cube_stacking", "mindmap", seed=0, preset="cpu")
    assert all(stage_hash(a, s) == stage_hash(b, s) for s in ("demos", "dataset", "train", "eval"))
    # a model change leaves demos and dataset caches valid, but changes training
    c = apply_overrides(a, ["model.embedding_dim=64"])
    assert stage_hash(c, "demos") == stage_hash(a, "demos")
    assert stage_hash(c, "dataset") == stage_hash(a, "dataset")
    assert stage_hash(c, "train") != stage_hash(a, "train")
    # an eval change touches only eval
    d = apply_overrides(a, ["eval.episodes=3"])
    assert [stage_hash(d, s) == stage_hash(a, s) for s in ("demos", "dataset", "train", "eval")] == [True] * 3 + [False]
    # a reconstruction change invalidates the dataset but not the demos
    e = apply_overrides(a, ["reconstruction.blend_alpha=0.5"])
    assert stage_hash(e, "demos") == stage_hash(a, "demos") and stage_hash(e, "dataset") != stage_hash(a, "dataset")


def test_hash_is_a_known_constant():
    """Pinned values: a change to the hashing scheme would orphan every cache and every published row. The mug
    ones are those of the published Table 1 run (results/paper/runs.csv and its demo manifest's directory)."""
    from mindmap.sweeps.warm_start import training_stages
    cfg = ExperimentConfig()
    assert {s: stage_hash(cfg, s) for s in STAGE_DEPENDENCIES} == {
        "demos": "c45121a62d25", "dataset": "b76ac16cfa48", "train": "3eaf126647a9", "eval": "85de0f05bd13"}
    assert stage_hash(from_json(to_json(cfg)), "eval") == "85de0f05bd13"
    mug = build_config("mug_in_drawer", "mindmap", 0, "cpu")
    assert stage_hash(mug, "demos") == "8d583f4cff96" and stage_hash(mug, "dataset") == "a032c7a0e3c3"
    *_, published = training_stages(mug, (9000,), Path("runs"))
    assert stage_hash(published, "eval") == "1f880dff2fd7"


def _set_spec(monkeypatch, task: str, **changes) -> None:
    """Replace a registered task spec's fields (version, success_version, defaults) for one test."""
    from dataclasses import replace

    from mindmap.registry import TASKS
    monkeypatch.setitem(TASKS._items, task, replace(TASKS.get(task), **changes))


def test_task_version_remakes_only_that_tasks_caches(monkeypatch):
    stages = ("demos", "dataset", "train", "eval")
    cube, mug = (build_config(t, "mindmap", seed=0, preset="cpu") for t in ("cube_stacking", "mug_in_drawer"))
    assert stage_hash(cube, "demos", task_version=1) != stage_hash(cube, "demos")  # cube_stacking is at version 2
    _set_spec(monkeypatch, "cube_stacking", version=1)  # version 1 is the unversioned hash
    unversioned = [stage_hash(cube, s) for s in stages]
    mug_hashes = [stage_hash(mug, s) for s in stages]
    assert [stage_hash(cube, s, task_version=1) for s in stages] == unversioned
    _set_spec(monkeypatch, "cube_stacking", version=3)
    assert all(a != b for a, b in zip([stage_hash(cube, s) for s in stages], unversioned))
    assert [stage_hash(mug, s) for s in stages] == mug_hashes


def test_success_version_redoes_only_that_tasks_evaluations(monkeypatch):
    """A new success rule changes the eval hash and no other: demos, datasets and checkpoints are reused."""
    from mindmap.tasks import task_versions
    drill, mug = (build_config(t, "mindmap", seed=0, preset="cpu") for t in ("drill_in_box", "mug_in_drawer"))
    assert task_versions("drill_in_box")[1] == 2 and task_versions("mug_in_drawer")[1] == 1
    current = {s: stage_hash(drill, s) for s in ("demos", "dataset", "train", "eval")}
    assert stage_hash(drill, "eval", success_version=1) != current["eval"]
    _set_spec(monkeypatch, "drill_in_box", success_version=1)  # version 1 is the unversioned hash
    assert stage_hash(drill, "eval") == stage_hash(drill, "eval", success_version=1)
    assert {s: stage_hash(drill, s) for s in ("demos", "dataset", "train")} == {
        s: h for s, h in current.items() if s != "eval"}
    assert stage_hash(mug, "eval", success_version=1) == stage_hash(mug, "eval")


def test_a_later_field_at_its_default_leaves_every_stage_hash_as_before():
    """Caches and runs.csv rows made before the field existed stay valid; a non-default value is a new run."""
    from dataclasses import replace

    from mindmap.cache import LATER_FIELDS, STAGE_DEPENDENCIES, stage_hash
    from mindmap.variants import build_config
    cfg = build_config("mug_in_drawer", "privileged_camera", preset="cpu")
    for key in LATER_FIELDS:
        section, name = key.split(".")
        value = getattr(getattr(cfg, section), name)  # a preset may set the field already
        if isinstance(value, str):  # a Literal: its other allowed value
            flipped = next(v for v in typing.get_args(typing.get_type_hints(type(getattr(cfg, section)))[name]) if v != value)
        else:
            flipped = (not value) if isinstance(value, bool) else value + 1 if isinstance(value, int) else value + 0.01
        changed = replace(cfg, **{section: replace(getattr(cfg, section), **{name: flipped})})
        for stage, parts in STAGE_DEPENDENCIES.items():
            depends = any(p == key or p == section for p in parts)
            assert (stage_hash(changed, stage) != stage_hash(cfg, stage)) == depends, (key, stage)


def test_task_defaults_set_a_tasks_own_values_and_hash_as_the_same_override():
    """drill_in_box's deeper grasp is its default: the same config (and cache) as `--set task.grasp_depth=0.025`
    was before, and `--set task.grasp_depth=0` is the v2 grasp again; other tasks keep the dataclass default."""
    from mindmap.config import TaskConfig
    from mindmap.tasks import get_task, task_config
    assert task_config("drill_in_box").grasp_depth == get_task("drill_in_box").defaults["grasp_depth"] == 0.025
    assert task_config("stick_in_bin") == TaskConfig(name="stick_in_bin")
    drill = build_config("drill_in_box", "mindmap", seed=1, preset="cpu")
    explicit = build_config("drill_in_box", "mindmap", seed=1, preset="cpu", overrides=["task.grasp_depth=0.025"])
    v2 = build_config("drill_in_box", "mindmap", seed=1, preset="cpu", overrides=["task.grasp_depth=0"])
    assert drill == explicit and v2.task.grasp_depth == 0.0
    assert stage_hash(drill, "demos") == stage_hash(explicit, "demos") != stage_hash(v2, "demos")
    assert stage_hash(drill, "demos") == "503309f06a07"  # Table 1's drill demos (results/paper): a change orphans them
    assert build_config("stick_in_bin", preset="cpu").task.grasp_depth == 0.0


def test_dev_episodes_are_neither_test_nor_demo_episodes():
    """eval.split=dev draws other episode seeds (EvalConfig.seeds) and hashes as another evaluation only; no
    config can evaluate on a seed the demos stage may record."""
    from mindmap.config import DEV_SEED_SHIFT, demo_seed_budget
    for preset in ("paper", "cpu", "smoke"):
        test = build_config("mug_in_drawer", "mindmap", preset=preset)
        dev = build_config("mug_in_drawer", "mindmap", preset=preset, overrides=["eval.split=dev"])
        demos = set(range(test.task.demo_seed_offset, test.task.demo_seed_offset + demo_seed_budget(test.task.num_demos)))
        assert len(dev.eval.seeds()) == len(test.eval.seeds()) == test.eval.episodes
        assert not set(dev.eval.seeds()) & set(test.eval.seeds()) and not (set(dev.eval.seeds()) | set(test.eval.seeds())) & demos
        assert dev.eval.seeds()[0] == test.eval.seed_offset + DEV_SEED_SHIFT
        assert [stage_hash(dev, s) == stage_hash(test, s) for s in ("demos", "dataset", "train", "eval")] == [True] * 3 + [False]
    with pytest.raises(ConfigError, match="expected above every demo seed"):
        build_config("mug_in_drawer", "mindmap", preset="cpu", overrides=["eval.seed_offset=300"])
    with pytest.raises(ConfigError, match=r"eval.episodes=500001: expected a whole number in \[1, 500000\]"):
        build_config("mug_in_drawer", "mindmap", preset="cpu", overrides=["eval.episodes=500001"])
