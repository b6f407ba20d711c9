"""Where each run of a planned sweep stands, for --dry-run: finished in --out, to be copied from --reuse-from, or
to run, with the stages the cache already holds (the sweep resumes after them)."""
from __future__ import annotations

from pathlib import Path

from mindmap.cache import DONE, stage_dir
from mindmap.checksums import MANIFEST
from mindmap.config import ExperimentConfig
from mindmap.stages.evaluate import read_episodes_csv
from mindmap.sweeps.reuse import other_config_hash, reusable


def run_state(stages: list[ExperimentConfig], done: dict, published: dict, cache: Path) -> str:
    """stages: the run's training stages, its evaluated config last; done: finished_keys of --out's runs.csv."""
    cfg = stages[-1]
    if (cfg.task.name, cfg.variant, cfg.seed) in done:  # the sweep skips it, hashless or not
        made_with = other_config_hash(cfg, done)
        return f"another config's row ({made_with})" if made_with else "finished"
    if reusable(cfg, published, cache)[0] is not None:
        return "to copy"
    finished_marker = {"demos": DONE, "dataset": MANIFEST}  # a dataset writes its manifest last
    cached = [stage for stage, marker in finished_marker.items() if (stage_dir(cfg, cache, stage) / marker).is_file()]
    trained = sum((stage_dir(c, cache, "train") / DONE).is_file() for c in stages)
    if trained:
        cached.append(f"train {trained}/{len(stages)}")
    evaluation = stage_dir(cfg, cache, "eval")
    if (evaluation / DONE).is_file():
        cached.append("eval")
    elif (evaluation / "episodes.csv").is_file():  # an evaluation under way resumes at its next episode
        cached.append(f"eval {len(read_episodes_csv(evaluation / 'episodes.csv'))}/{cfg.eval.episodes}")
    return "to run" + (f" (cached: {', '.join(cached)})" if cached else "")
