"""DistributedDataParallel training on CPU (gloo, 2 processes under torchrun) against one process."""
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from fixtures import ddp_train

from mindmap.config import ConfigError
from mindmap.policy.checkpoint import load_policy

FIXTURES = Path(__file__).parent / "fixtures"


def torchrun(nproc: int, out: Path, *args) -> int:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(FIXTURES.parent), str(FIXTURES.parent.parent)]))
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={nproc}",
               str(FIXTURES / "ddp_train.py"), str(out), *map(str, args)]
    return subprocess.run(command, env=env, capture_output=True, text=True, timeout=300).returncode


def losses(out: Path) -> list[float]:
    lines = (out / "log.csv").read_text().splitlines()
    column = lines[0].split(",").index("total")
    return [float(line.split(",")[column]) for line in lines[1:]]


def weights(path: Path) -> dict:
    return torch.load(path, weights_only=False)["model"]


@pytest.fixture(scope="module")
def two_processes(tmp_path_factory):
    out = tmp_path_factory.mktemp("ddp") / "two"
    assert torchrun(2, out) == 0
    return out


def test_two_processes_of_half_batches_match_one_process(two_processes, tmp_path):
    assert ddp_train.main(str(tmp_path)) == 0  # 1 process, batch 4
    one, two = losses(tmp_path), losses(two_processes)
    assert len(one) == len(two) == 8
    # the same global batch and noise; only float sums differ (1e-6 measured over 8 steps)
    assert two == pytest.approx(one, rel=1e-4)
    a, b = weights(tmp_path / "last.pt"), weights(two_processes / "last.pt")
    assert all(torch.allclose(a[k], b[k], atol=1e-4) for k in a)


def test_checkpoint_of_two_processes_loads_on_cpu_and_samples(two_processes):
    policy, cfg = load_policy(two_processes)
    assert (cfg.runtime.device, cfg.runtime.nproc_per_node) == ("cpu", 2)  # config.json says how it ran
    batch = torch.utils.data.default_collate([ddp_train.datasets()[1][i] for i in range(2)])
    out = policy.sample(batch, torch.Generator().manual_seed(0), steps=5)
    assert out["pos"].shape == (2, 1, 3) and torch.isfinite(out["pos"]).all()


def test_killed_two_process_training_resumes_to_the_same_weights(two_processes, tmp_path):
    assert torchrun(2, tmp_path, 3) != 0  # killed after iteration 3: last.pt holds iteration 2
    assert torch.load(tmp_path / "last.pt", weights_only=False)["iteration"] == 2
    assert torchrun(2, tmp_path) == 0
    assert losses(tmp_path) == losses(two_processes)
    a, b = weights(tmp_path / "last.pt"), weights(two_processes / "last.pt")
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_batch_not_divisible_by_processes_is_refused(tmp_path, monkeypatch):
    monkeypatch.setenv("WORLD_SIZE", "3")
    with pytest.raises(ConfigError, match="batch_size=4: expected a multiple of the 3 training processes"):
        ddp_train.main(str(tmp_path))
    assert not tmp_path.joinpath("log.csv").exists()
