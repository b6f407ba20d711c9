"""Bad input ends in one clear line and exit code 2 (or a recorded failed run), never in a cache or a results
directory that looks finished: each case here was found by trying it."""
import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mindmap.config import ConfigError
from mindmap.variants import build_config

ROOT = Path(__file__).resolve().parent.parent


def cli(module, *args, cwd=None, **kwargs):
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, cwd=cwd,
                          timeout=900, **kwargs)


def files_under(path: Path) -> list[Path]:
    return sorted(p for p in Path(path).rglob("*") if p.is_file()) if Path(path).exists() else []


# ---------------------------------------------------------------- counts and sizes

@pytest.mark.parametrize("override, message", [
    ("eval.episodes=-3", "eval.episodes=-3: expected a whole number in [1, 500000]"),
    ("train.iterations=-5", "train.iterations=-5: expected a whole number >= 1"),
    ("task.num_demos=0", "task.num_demos=0: expected a whole number >= 1"),
    ("reconstruction.blend_alpha=0", "reconstruction.blend_alpha=0.0: expected a number in (0, 1]"),
    ("model.num_heads=7", "model.embedding_dim=60: expected a multiple of model.num_heads=7"),
    ("diffusion.inference_steps=500", "diffusion.inference_steps=500: expected at most diffusion.train_steps=100"),
    ("train.val_fraction=1.5", "train.val_fraction=1.5: expected a number in [0, 0.9]"),
])
def test_every_count_and_size_has_a_range_checked_where_configs_are_built(override, message):
    with pytest.raises(ConfigError) as err:
        build_config("mug_in_drawer", overrides=[override])
    assert str(err.value) == message
    with pytest.raises(ConfigError, match="seed=-1: expected a whole number >= 0"):
        build_config("mug_in_drawer", seed=-1)


def test_out_of_range_counts_exit_2_on_every_cli_and_write_nothing(tmp_path):
    cache, out = tmp_path / "cache", tmp_path / "out"
    sweep = ["ablations", "--preset", "smoke", "--tasks", "cube_stacking", "--variants", "mindmap",
             "--cache", str(cache), "--out", str(out)]
    for extra, message in ((["--seeds", "0", "--set", "eval.episodes=-3"], "eval.episodes=-3"),
                           (["--seeds", "-1"], "seed=-1")):
        result = cli("mindmap.sweep", *sweep, *extra)
        assert result.returncode == 2 and message in result.stderr and "Traceback" not in result.stderr
    result = cli("mindmap.evaluate", "--actor", "idle", "--preset", "smoke", "--episodes", "-2")
    assert result.returncode == 2 and "eval.episodes=-2: expected a whole number in [1, 500000]" in result.stderr
    result = cli("mindmap.demos", "--task", "cube_stacking", "--preset", "smoke", "--num", "-1",
                 "--out", str(tmp_path / "demos"))
    assert result.returncode == 2 and "task.num_demos=-1" in result.stderr
    result = cli("mindmap.train", "--task", "cube_stacking", "--preset", "smoke", "--cache", str(cache),
                 "--set", "train.iterations=-5")
    assert result.returncode == 2 and "train.iterations=-5" in result.stderr
    assert files_under(tmp_path) == []


# ---------------------------------------------------------------- sweep files

@pytest.mark.parametrize("text, message", [
    ('{"variants": ["mindmap"], "tasks": ["mug_in_dra', "not valid JSON at line 1, column"),
    ('{"variants": "mindmap", "tasks": ["mug_in_drawer"], "seeds": [0]}',
     "'variants' is \"mindmap\"; expected a non-empty list of names"),
    ('{"variants": ["mindmap"], "tasks": ["mug_in_drawer"], "seeds": ["0"]}',
     "'seeds' is [\"0\"]; expected a non-empty list of whole numbers"),
    ('["mindmap"]', "expected a JSON object"),
])
def test_a_bad_sweep_file_says_what_is_wrong_and_where(tmp_path, capsys, text, message):
    from mindmap.sweep import main
    path = tmp_path / "mine.json"
    path.write_text(text)
    assert main([str(path), "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert f"sweep file {path}" in err and message in err


# ---------------------------------------------------------------- launchers

def test_launcher_options_are_checked_in_a_dry_run_and_slurm_without_sbatch_writes_nothing(tmp_path, capsys):
    from mindmap.sweep import main
    assert main(["ablations", "--dry-run", "--launcher", "slurm", "--launcher-opt", "gpus=1"]) == 2
    assert "gpus=1" in capsys.readouterr().err
    env = dict(os.environ, PATH=str(Path(sys.executable).parent))  # python, but no sbatch
    result = cli("mindmap.sweep", "ablations", "--preset", "smoke", "--seeds", "0", "--launcher", "slurm",
                 "--out", str(tmp_path / "out"), "--cache", str(tmp_path / "cache"), env=env)
    assert result.returncode == 2 and "sbatch not found" in result.stderr, result.stderr
    assert not (tmp_path / "out").exists() and not (tmp_path / "cache").exists()


# ---------------------------------------------------------------- checkpoints

def _checkpoint(tmp_path) -> Path:
    import torch

    from mindmap.policy.checkpoint import save_checkpoint
    path = tmp_path / "best.pt"
    save_checkpoint({"model": {"w": torch.arange(20000, dtype=torch.float32)}, "meta": {}}, path)
    return path


@pytest.mark.parametrize("damage", ["truncate", "flip_tensor_byte", "flip_pickle_byte"])
def test_a_corrupt_checkpoint_is_named_and_called_corrupt(tmp_path, damage):
    from mindmap.errors import CorruptFileError
    from mindmap.policy.checkpoint import load_checkpoint
    path = _checkpoint(tmp_path)
    assert load_checkpoint(path)["model"]["w"][-1] == 19999
    data = bytearray(path.read_bytes())
    if damage == "truncate":
        data = data[:len(data) // 2]
    else:  # torch.load alone reads a flipped tensor byte without complaint
        data[len(data) // 2 if damage == "flip_tensor_byte" else 100] ^= 0x10
    path.write_bytes(bytes(data))
    with pytest.raises(CorruptFileError, match=f"{path}: corrupt checkpoint"):
        load_checkpoint(path)


def test_evaluate_with_a_corrupt_checkpoint_exits_2_naming_the_file(tmp_path):
    import shutil
    shipped = ROOT / "pretrained" / "mug_in_drawer-diffuser_actor-s0"
    checkpoint = tmp_path / "ckpt"
    shutil.copytree(shipped, checkpoint)
    data = bytearray((checkpoint / "best.pt").read_bytes())
    data[len(data) // 2] ^= 0x01
    (checkpoint / "best.pt").write_bytes(bytes(data))
    result = cli("mindmap.evaluate", "--checkpoint", str(checkpoint), "--episodes", "1")
    assert result.returncode == 2 and f"{checkpoint / 'best.pt'}: corrupt checkpoint" in result.stderr
    assert "Traceback" not in result.stderr


# ---------------------------------------------------------------- the reconstruction's inputs

def test_a_wrong_shaped_depth_is_reported_as_depth():
    from mindmap.config import ReconstructionConfig
    from mindmap.reconstruction.tsdf import FeatureTSDF
    tsdf = FeatureTSDF(ReconstructionConfig(), feature_dim=4)
    k = np.array([[60.0, 0, 32], [0, 60.0, 32], [0, 0, 1]])
    with pytest.raises(ValueError, match=r"depth and rgb differ in size: depth \(64, 63\), rgb \(64, 64, 3\)"):
        tsdf.integrate(np.ones((64, 63), np.float32), np.zeros((64, 64, 3), np.uint8),
                       np.zeros((8, 8, 4), np.float32), k, np.eye(4))


# ---------------------------------------------------------------- demos on disk (a damaged demo: test_pipeline.py)

@pytest.mark.slow
def test_a_full_disk_while_writing_demos_is_a_failed_run_with_no_temporary_files(tmp_path):
    """A file-size limit makes every write past 1 MB fail with EFBIG, as a full disk fails with ENOSPC: HDF5 used
    to crash the process there (exit -11) and leave a .h5.tmp behind."""
    def limit_file_size():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # get the error from write(), not a signal
        resource.setrlimit(resource.RLIMIT_FSIZE, (1_000_000, 1_000_000))
    result = subprocess.run(
        [sys.executable, "-m", "mindmap.sweep", "ablations", "--preset", "smoke", "--tasks", "cube_stacking",
         "--variants", "no_vfm", "--seeds", "0", "--cache", str(tmp_path / "cache"), "--out", str(tmp_path / "out")],
        capture_output=True, text=True, timeout=900, preexec_fn=limit_file_size,
        env=dict(os.environ, MINDMAP_WORKERS="1"))
    assert result.returncode == 1, result.stderr[-2000:]
    with open(tmp_path / "out" / "runs.csv") as f:
        import csv
        (row,) = list(csv.DictReader(f))
    assert row["status"] == "failed" and "File too large" in row["error"] and "episode_0000000.h5" in row["error"]
    leftovers = [p for p in files_under(tmp_path) if p.name.endswith(".tmp")]
    assert leftovers == [] and not list((tmp_path / "cache").rglob("DONE.json"))
