"""runtime.device and the runtime section: resolved and checked, in no stage hash, and the CPU path unchanged."""
from dataclasses import replace

import pytest
import torch

from mindmap.cache import STAGE_DEPENDENCIES, stage_hash
from mindmap.config import ConfigError, RuntimeConfig
from mindmap.device import autocast, device_name, prepare, resolve_device
from mindmap.evaluate import main as evaluate_main
from mindmap.variants import build_config

NO_CUDA = not torch.cuda.is_available()


def test_runtime_fields_are_checked_with_what_is_allowed():
    for bad, message in [(dict(device="cudax"), "expected auto, cpu, cuda or cuda:N"),
                         (dict(eval_workers=0), "runtime.eval_workers=0: expected a whole number >= 1"),
                         (dict(nproc_per_node=-1), "runtime.nproc_per_node=-1")]:
        with pytest.raises(ConfigError, match=message):
            RuntimeConfig(**bad)
    with pytest.raises(ConfigError, match="expected one of fp32, bf16"):
        build_config(overrides=["runtime.precision=fp16"])


def test_where_a_run_computes_enters_no_stage_hash():
    cfg = build_config("mug_in_drawer", preset="cpu")
    other = replace(cfg, runtime=RuntimeConfig(device="cuda:3", precision="bf16", nproc_per_node=4, eval_workers=8))
    assert all(stage_hash(cfg, stage) == stage_hash(other, stage) for stage in STAGE_DEPENDENCIES)


@pytest.mark.skipif(not NO_CUDA, reason="checks the refusal on a machine without CUDA")
def test_cuda_without_cuda_is_a_clear_error_and_exit_2(capsys):
    assert resolve_device("auto") == torch.device("cpu") and device_name(resolve_device("cpu")) == "cpu"
    with pytest.raises(ConfigError, match="runtime.device=cuda: this torch has no CUDA device"):
        resolve_device("cuda")
    assert evaluate_main(["--actor", "idle", "--preset", "smoke", "--device", "cuda:1"]) == 2
    assert "no CUDA device" in capsys.readouterr().err


def test_autocast_is_off_at_fp32_and_bf16_when_asked():
    x = torch.ones(2, 2)
    with autocast(torch.device("cpu"), "fp32"):
        assert (x @ x).dtype == torch.float32
    with autocast(torch.device("cpu"), "bf16"):
        assert (x @ x).dtype == torch.bfloat16


def test_several_training_processes_need_one_gpu_each(monkeypatch):
    """Checked before any CUDA call, so a CPU machine can test it with CUDA pretended."""
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    for device in ("cuda", "cuda:0"):
        with pytest.raises(ConfigError, match="at most one process per GPU \\(1 here\\)"):
            prepare(RuntimeConfig(device=device), 0, 2)
