"""A dataset of the validation demos' decision frames only (the frames on which a keypose was reached,
which closed-loop evaluation decides on), in an existing dataset's PCA basis, for experiments/studies/sampler_check/sampler_check.py.

    .venv/bin/python experiments/studies/phase_check/build_decision_set.py runs/dataset/<dir> runs/demos/<dir> OUT_DIR
"""
import shutil
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

from mindmap.config_io import load_config
from mindmap.data.demo_file import list_episodes, read_episode
from mindmap.stages.dataset import build_dataset, split_episodes


def main() -> None:
    dataset, demos, out = (Path(a) for a in sys.argv[1:4])
    cfg = load_config(dataset)
    cfg = replace(cfg, reconstruction=replace(cfg.reconstruction, sample_stride=10**6, keep_decision_frames=True))
    paths = {read_episode(p).seed: p for p in list_episodes(demos)}
    _, val = split_episodes(list(paths), cfg.train.val_fraction)
    with tempfile.TemporaryDirectory() as tmp:
        for seed in val:
            (Path(tmp) / paths[seed].name).symlink_to(paths[seed].resolve())
        partial = out.with_name(out.name + ".partial")
        partial.mkdir(parents=True, exist_ok=True)
        shutil.copy(dataset / "pca.npz", partial / "pca.npz")  # the checkpoint's basis, not one refit on 10 demos
        build_dataset(cfg, Path(tmp), out)
    print(f"wrote {out}: decision frames of validation seeds {val}")


if __name__ == "__main__":  # dataset workers are spawned processes that re-import this file
    main()
