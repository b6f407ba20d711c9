"""Rows a sweep does not rerun: its own finished rows (same config hash only) and those of --reuse-from dirs."""
from __future__ import annotations

from pathlib import Path

from mindmap import console
from mindmap.cache import stage_dir, stage_hash
from mindmap.config import ExperimentConfig
from mindmap.errors import ConfigError
from mindmap.pipeline import copy_run_files
from mindmap.report.store import append_run, read_runs


def other_config_hash(cfg: ExperimentConfig, done: dict) -> str:
    """The config hash of cfg's finished row when another config made it, else "" (none, the same config, or a
    row without a hash, which cannot be checked); done: finished_keys of a runs.csv."""
    made_with = done.get((cfg.task.name, cfg.variant, cfg.seed))
    return made_with if made_with and made_with != stage_hash(cfg, "eval") else ""


def check_same_configs(configs: list[ExperimentConfig], done: dict, csv_path: Path) -> None:
    """A finished row counts only for the config that made it: after a preset or --set change, skipping it
    would put another config's number in the table."""
    for cfg in configs:
        made_with = other_config_hash(cfg, done)
        if made_with:
            raise ConfigError(f"{csv_path} already has {cfg.task.name} {cfg.variant} seed={cfg.seed} from another "
                              f"config (hash {made_with}, this one {stage_hash(cfg, 'eval')}): pass --out for a new "
                              "results directory, or move that row aside to rerun it here")


def published_runs(sources: list[Path], out: Path) -> dict[str, tuple[dict, Path]]:
    """config hash -> (ok row, its results directory) over the runs.csv of the named `sources` (not `out`): a run
    of the same config finished by another sweep (the same hash means the same config, as in the cache)."""
    found, own = {}, Path(out).resolve()
    for source in sources:
        csv_path = Path(source) / "runs.csv"
        if csv_path.parent.resolve() == own:
            continue
        try:
            rows = read_runs(csv_path)
        except ValueError as err:
            raise ConfigError(f"--reuse-from {source}: {err}") from None
        for row in rows:
            if row["status"] == "ok" and row["config_hash"]:
                found.setdefault(row["config_hash"], (row, csv_path.parent))
    return found


def reusable(cfg: ExperimentConfig, published: dict[str, tuple[dict, Path]], cache: Path) -> tuple:
    """(row, its results directory) that `published` holds for cfg with its episodes archived, else (None, None)."""
    row, source = published.get(stage_hash(cfg, "eval"), (None, None))
    if row is None or not (source / "episodes" / stage_dir(cfg, cache, "eval").name / "episodes.csv").is_file():
        return None, None
    return row, source


def reuse_published(todo: list[ExperimentConfig], published: dict[str, tuple[dict, Path]], out: Path,
                    cache: Path) -> list[ExperimentConfig]:
    """Copy into `out` the rows (and archived episodes) that `published` (published_runs) has for these configs;
    returns the configs still to run. Without an archive a row is not taken: no row goes without its episodes."""
    left = []
    for cfg in todo:
        row, source = reusable(cfg, published, cache)
        if row is None:
            left.append(cfg)
            continue
        name = stage_dir(cfg, cache, "eval").name
        copy_run_files(source / "episodes" / name, out / "episodes" / name)
        append_run(out / "runs.csv", row)
        console.info(f"{cfg.task.name} {cfg.variant} seed={cfg.seed}: reused from {source} (same config hash)")
    return left
