"""train(): determinism, exact resume after a kill, optimiser setup, checkpoints, CLI errors."""
import csv
from dataclasses import replace

import pytest
import torch
from fixtures.synthetic_samples import SyntheticDataset

from mindmap.data.sample import PolicyShape
from mindmap.policy.checkpoint import build_policy, load_policy
from mindmap.policy.ema import WeightAverage
from mindmap.data.augment import draw_shifts, shift_scene
from mindmap.stages.train import batch_indices, make_optimizer, train, validate
from mindmap.train import main
from mindmap.variants import build_config

torch.set_num_threads(1)
WS = (-0.45, -0.45, 0.78, 0.45, 0.45, 1.30)
C = 8


def tiny_cfg(iterations=8, val_every=3, **extra):
    sets = [f"train.iterations={iterations}", f"train.val_every={val_every}", "train.batch_size=3",
            "train.num_threads=1", "train.lr=1e-3", "model.num_branch_layers=1", f"features.dim={C}"]
    return build_config("cube_stacking", "mindmap", 0, "smoke", sets + [f"{k}={v}" for k, v in extra.items()])


def datasets():
    kwargs = dict(num_rgbd=10, num_mesh=20, workspace=WS)
    return SyntheticDataset(7, C, seed=0, **kwargs), SyntheticDataset(3, C, seed=1, **kwargs)


def run(cfg, out, callback=None):
    train_set, val_set = datasets()
    return train(cfg, train_set, val_set, out, PolicyShape(C, 1, False, WS), callback=callback, progress=False)


def weights(path):
    return torch.load(path, weights_only=False)["model"]


def assert_same_state(a, b):
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_batches_cover_each_epoch_once():
    seen = [i for it in range(7) for i in batch_indices(0, it, 3, 7)]  # 21 = three epochs of 7
    for epoch in range(3):
        assert sorted(seen[7 * epoch:7 * epoch + 7]) == list(range(7))
    assert batch_indices(0, 5, 3, 7) == batch_indices(0, 5, 3, 7) != batch_indices(1, 5, 3, 7)


def test_training_is_deterministic(tmp_path):
    cfg = tiny_cfg()
    a, b = run(cfg, tmp_path / "a"), run(cfg, tmp_path / "b")
    assert a["best_val_loss"] == b["best_val_loss"] and a["final_train_loss"] == b["final_train_loss"]
    assert_same_state(weights(tmp_path / "a" / "last.pt"), weights(tmp_path / "b" / "last.pt"))
    other = run(tiny_cfg(seed=1), tmp_path / "c")
    assert other["final_train_loss"] != a["final_train_loss"]


@pytest.mark.parametrize("extra", [{}, {"train.ema_decay": 0.9}, {"train.augment_shift": 0.05}])
def test_resume_after_kill_is_identical(tmp_path, extra):
    cfg = tiny_cfg(iterations=8, val_every=3, **extra)
    ema_decay = cfg.train.ema_decay
    run(cfg, tmp_path / "straight")

    class Killed(Exception):
        pass

    def kill_at_5(iteration, losses):  # last.pt was written at 3; 4 and 5 are lost and redone
        if iteration == 5:
            raise Killed

    with pytest.raises(Killed):
        run(cfg, tmp_path / "resumed", callback=kill_at_5)
    assert torch.load(tmp_path / "resumed" / "last.pt", weights_only=False)["iteration"] == 3
    summary = run(cfg, tmp_path / "resumed")
    assert summary["iterations"] == 8
    assert summary["total_seconds"] > summary["seconds"]  # the killed attempt's time counts too (its last.pt's)
    s, r = (torch.load(tmp_path / d / "last.pt", weights_only=False) for d in ("straight", "resumed"))
    assert_same_state(s["model"], r["model"])
    if ema_decay:
        assert_same_state(s["live_model"], r["live_model"])
        assert s["ema_updates"] == r["ema_updates"] == 8
    for ps, pr in zip(s["optimizer"]["state"].values(), r["optimizer"]["state"].values()):
        assert all(torch.equal(ps[k], pr[k]) for k in ps)
    assert s["best_val"] == r["best_val"] and s["best_iteration"] == r["best_iteration"]
    assert_same_state(weights(tmp_path / "straight" / "best.pt"), weights(tmp_path / "resumed" / "best.pt"))
    rows = {d: list(csv.DictReader((tmp_path / d / "log.csv").open())) for d in ("straight", "resumed")}
    assert [r["iteration"] for r in rows["resumed"]] == [str(i) for i in range(1, 9)]
    assert [r["total"] for r in rows["straight"]] == [r["total"] for r in rows["resumed"]]
    assert not list(tmp_path.rglob("*.tmp"))


def test_weight_average_follows_the_rule():
    live = torch.nn.BatchNorm1d(2)  # a parameter and buffers
    average = WeightAverage(live, 0.9)
    start = live.weight.detach().clone()
    with torch.no_grad():
        live.weight.fill_(3.0)
        live.running_mean.fill_(7.0)
    average.update(live)  # warm-up decay at update 0: 1/10
    expected = 0.1 * start + 0.9 * 3.0
    assert torch.allclose(average.average.weight, expected)
    assert torch.equal(average.average.running_mean, live.running_mean)
    for _ in range(200):
        average.update(live)
    assert average.current_decay() == 0.9 and torch.allclose(average.average.weight, torch.full((2,), 3.0))
    assert not any(p.requires_grad for p in average.average.parameters())
    with pytest.raises(ValueError, match="decay=1"):
        WeightAverage(live, 1.0)


def test_weight_average_is_what_checkpoints_hold(tmp_path):
    plain = run(tiny_cfg(iterations=6, val_every=3), tmp_path / "plain")
    averaged = run(tiny_cfg(iterations=6, val_every=3, **{"train.ema_decay": 0.5}), tmp_path / "ema")
    assert plain["final_train_loss"] == averaged["final_train_loss"]  # the average does not change training
    without, with_ema = (torch.load(tmp_path / d / "last.pt", weights_only=False) for d in ("plain", "ema"))
    assert_same_state(without["model"], with_ema["live_model"])
    assert any(not torch.equal(with_ema["model"][k], with_ema["live_model"][k]) for k in with_ema["model"])
    assert plain["best_val_loss"] != averaged["best_val_loss"]  # validation scores the average
    policy, _ = load_policy(tmp_path / "ema", "last")
    assert_same_state(policy.state_dict(), with_ema["model"])


def test_scene_shift_moves_every_point_by_its_row_offset():
    batch = dict(rgbd_xyz=torch.rand(2, 5, 3), history_pos=torch.rand(2, 3, 2, 3), target_pos=torch.rand(2, 2, 3),
                 rgbd_feat=torch.rand(2, 5, 4), target_rot6d=torch.rand(2, 2, 6))
    shifts = draw_shifts(2, 0.05, torch.Generator().manual_seed(0))
    assert shifts.shape == (2, 3) and shifts.abs().max() <= 0.05 and shifts.abs().min() > 0
    out = shift_scene(batch, shifts)
    assert torch.allclose(out["rgbd_xyz"] - batch["rgbd_xyz"], shifts[:, None].expand(2, 5, 3), atol=1e-6)
    moved = shifts[:, None, None].expand(2, 3, 2, 3)
    assert torch.allclose(out["history_pos"] - batch["history_pos"], moved, atol=1e-6)
    assert torch.allclose(out["target_pos"] - batch["target_pos"], shifts[:, None].expand(2, 2, 3), atol=1e-6)
    assert out["rgbd_feat"] is batch["rgbd_feat"] and out["target_rot6d"] is batch["target_rot6d"]


def test_scene_shift_changes_training_not_validation(tmp_path):
    run(tiny_cfg(iterations=3, val_every=3), tmp_path / "plain")
    shifted = run(tiny_cfg(iterations=3, val_every=3, **{"train.augment_shift": 0.05}), tmp_path / "shifted")
    first = [list(csv.DictReader((tmp_path / d / "log.csv").open()))[0]["total"] for d in ("plain", "shifted")]
    assert first[0] != first[1]  # the first step already sees shifted points
    policy, _ = load_policy(tmp_path / "shifted", "best")
    torch.manual_seed(0)
    assert validate(policy, datasets()[1], 3, 0) == pytest.approx(shifted["best_val_loss"], rel=1e-6)


def test_optimizer_groups_and_lr_decay():
    cfg = tiny_cfg(iterations=100)
    policy = build_policy(cfg, PolicyShape(C, 1, False, WS))
    optimizer, scheduler = make_optimizer(policy, cfg)
    decay, no_decay = optimizer.param_groups
    assert decay["weight_decay"] == cfg.train.weight_decay and no_decay["weight_decay"] == 0.0
    linear_weights = {id(m.weight) for m in policy.modules() if isinstance(m, torch.nn.Linear)}
    assert {id(p) for p in decay["params"]} == linear_weights
    norms = {id(p) for m in policy.modules() if isinstance(m, torch.nn.LayerNorm) for p in m.parameters()}
    names = {id(p): n for n, p in policy.named_parameters()}
    assert norms and norms <= {id(p) for p in no_decay["params"]}
    assert all(names[id(p)].endswith("weight") for p in decay["params"])
    assert any(names[id(p)].endswith("bias") for p in no_decay["params"])
    lrs = []
    for _ in range(100):
        lrs.append(scheduler.get_last_lr()[0])
        optimizer.step()
        scheduler.step()
    assert lrs[0] == cfg.train.lr
    assert lrs[75] == pytest.approx(cfg.train.lr_final_scale * cfg.train.lr) == lrs[99]
    assert lrs[37] == pytest.approx(cfg.train.lr * (1 - 0.5 * 37 / 75))


def test_checkpoints_and_load_policy(tmp_path, capsys):
    cfg = tiny_cfg(iterations=4, val_every=2)
    summary = run(cfg, tmp_path)
    assert "trainable parameters" in capsys.readouterr().err
    assert {p.name for p in tmp_path.iterdir()} == {"best.pt", "last.pt", "config.json", "log.csv"}
    assert summary["iterations"] == 4 and summary["num_parameters"] > 0
    policy, loaded = load_policy(tmp_path)
    assert replace(loaded, runtime=cfg.runtime) == cfg and not policy.training
    assert (loaded.runtime.device, loaded.runtime.nproc_per_node) == ("cpu", 1)  # as it ran
    batch = torch.utils.data.default_collate([datasets()[1][i] for i in range(2)])
    out = policy.sample(batch, torch.Generator().manual_seed(0))
    assert out["pos"].shape == (2, 1, 3) and torch.isfinite(out["pos"]).all()
    again = run(cfg, tmp_path)  # already finished: nothing to redo
    assert again["iterations"] == 4 and again["best_val_loss"] == summary["best_val_loss"]
    with pytest.raises(Exception, match="different config"):
        run(tiny_cfg(iterations=4, val_every=2, seed=3), tmp_path)


@pytest.mark.parametrize("argv", [["--task", "no_such_task"], ["--variant", "nope"],
                                  ["--set", "model.bogus=1"], ["--set", "train.iterations=abc"]])
def test_cli_config_errors_exit_2(argv, capsys):
    assert main(argv + ["--preset", "smoke"]) == 2
    message = capsys.readouterr().err.strip()
    assert message.startswith("error:") and "\n" not in message
