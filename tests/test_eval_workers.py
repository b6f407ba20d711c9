"""Evaluation in simulator worker processes with batched decisions (runtime.eval_workers) against the serial path."""
from dataclasses import replace

import pytest
import torch
from fixtures.eval_workers import FEATURES, fake_worker
from fixtures.synthetic_samples import SyntheticDataset

from mindmap.config_io import save_config, to_dict
from mindmap.data.sample import PolicyShape
from mindmap.decision_server import serve
from mindmap.features import make_extractor
from mindmap.policy.checkpoint import build_policy, save_checkpoint
from mindmap.stages.evaluate import evaluate
from mindmap.tasks import get_task
from mindmap.variants import build_config


def test_workers_get_their_features_and_a_dead_worker_fails_only_its_episode():
    results, deaths = [], []
    serve(fake_worker, ((1000002,),), 2, list(range(1000000, 1000006)), None, make_extractor(FEATURES),
          torch.device("cpu"), "fp32", results.append, lambda seed, reason, wall: deaths.append((seed, reason)))
    assert deaths == [(1000002, "worker died (exit code 7)")]
    assert sorted(r.seed for r in results) == [1000000, 1000001, 1000003, 1000004, 1000005]  # the run went on
    assert all(r.success for r in results)  # each worker's features are the ones it would compute itself


def test_workers_that_keep_dying_end_the_evaluation_instead_of_failing_every_episode():
    seeds = list(range(1000000, 1000006))
    with pytest.raises(RuntimeError, match="3 evaluation workers in a row died"):
        serve(fake_worker, (tuple(seeds),), 1, seeds, None, None, torch.device("cpu"), "fp32",
              lambda result: None, lambda *died: None)


def test_a_batch_of_decisions_matches_each_decision_alone():
    cfg = build_config("cube_stacking", preset="smoke", overrides=["features.dim=8", "model.num_branch_layers=1"])
    torch.manual_seed(0)
    policy = build_policy(cfg, PolicyShape(8, 1, False, get_task("cube_stacking").workspace)).eval()
    samples = SyntheticDataset(3, 8, seed=0, num_rgbd=10, num_mesh=20)
    alone = [policy.sample(torch.utils.data.default_collate([samples[i]]), torch.Generator().manual_seed(i),
                           steps=10) for i in range(3)]
    batch = torch.utils.data.default_collate([samples[i] for i in range(3)])
    together = policy.sample(batch, [torch.Generator().manual_seed(i) for i in range(3)], steps=10)
    for i in range(3):  # each row drew its own episode's noise: only float sums differ
        assert torch.allclose(together["pos"][i], alone[i]["pos"][0], atol=1e-5)
        assert torch.allclose(together["quat"][i], alone[i]["quat"][0], atol=1e-5)


@pytest.fixture(scope="module")
def untrained_checkpoint(tmp_path_factory):
    """An untrained policy for colour features on smoke cube_stacking, as a train stage directory."""
    out = tmp_path_factory.mktemp("checkpoint")
    cfg = build_config("cube_stacking", preset="smoke", overrides=[
        "features.extractor=rgb", "features.dim=0", "diffusion.inference_steps=3", "eval.max_steps=30"])
    shape = PolicyShape(3, 1, False, get_task("cube_stacking").workspace)
    torch.manual_seed(0)
    save_checkpoint(dict(model=build_policy(cfg, shape).state_dict(), config=to_dict(cfg), meta=shape.as_meta(),
                         iteration=0), out / "best.pt")
    save_config(cfg, out)
    return cfg, out


def test_policy_evaluation_in_two_workers_runs_the_serial_episodes(untrained_checkpoint, tmp_path):
    cfg, checkpoint = untrained_checkpoint
    serial = evaluate(cfg, "policy", checkpoint, episodes=3, progress=False)
    workers = replace(cfg, runtime=replace(cfg.runtime, eval_workers=2))
    batched = evaluate(workers, "policy", checkpoint, episodes=3, out_csv=tmp_path / "episodes.csv", progress=False)
    key = [(r.seed, r.success, r.steps, r.decisions, r.failure_reason) for r in serial]
    assert [(r.seed, r.success, r.steps, r.decisions, r.failure_reason) for r in batched] == key
    assert (tmp_path / "episodes.csv").read_text().count("\n") == 4  # header + the 3 episodes, in seed order
