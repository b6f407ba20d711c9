"""Sweep definitions: experiments/<name>.json ({"variants", "tasks", "seeds"}) planned into run configs."""
from __future__ import annotations

import json
from pathlib import Path

from mindmap.config import ExperimentConfig
from mindmap.errors import ConfigError
from mindmap.registry import PRESETS
from mindmap.variants import build_config

EXPERIMENTS_DIR = Path(__file__).resolve().parents[2] / "experiments"
PUBLISHED_DIR = Path(__file__).resolve().parents[2] / "results"  # the committed tables
SWEEP_KEYS = {"variants": (str, "names", ["mindmap"]), "tasks": (str, "names", ["mug_in_drawer"]),
              "seeds": (int, "whole numbers", [0, 1, 2])}  # key: (item type, in words, an example)


def load_sweep(name_or_path: str) -> dict:
    """Read a sweep definition by name (experiments/<name>.json) or path."""
    path = Path(name_or_path)
    if not path.suffix:
        path = EXPERIMENTS_DIR / f"{name_or_path}.json"
    if not path.is_file():
        known = sorted(p.stem for p in EXPERIMENTS_DIR.glob("*.json"))
        raise ConfigError(f"unknown sweep {name_or_path!r}; known: {', '.join(known)} (or a path to a .json file)")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ConfigError(f"sweep file {path}: not valid JSON at line {err.lineno}, column {err.colno}: {err.msg}; "
                          'expected {"variants": [...], "tasks": [...], "seeds": [...]}') from None
    if not isinstance(data, dict):
        raise ConfigError(f"sweep file {path}: expected a JSON object with keys variants, tasks, seeds")
    missing = {"variants", "tasks", "seeds"} - set(data)
    if missing:
        raise ConfigError(f"sweep file {path}: missing keys {sorted(missing)}")
    for key, (kind, what, example) in SWEEP_KEYS.items():
        value = data[key]
        if not isinstance(value, list) or not value or not all(isinstance(v, kind) and not isinstance(v, bool)
                                                               for v in value):
            raise ConfigError(f"sweep file {path}: {key!r} is {json.dumps(value)}; expected a non-empty list of "
                              f"{what}, e.g. {json.dumps(example)}")
    return {"name": path.stem, **data}


def default_out_dir(sweep: str, preset: str, cache: Path, split: str = "test") -> Path:
    """Beside the cache, never under results/: the published tables there change only when --out names them.
    Dev-split runs get their own directory (<sweep>-<preset>-dev)."""
    return Path(cache) / "results" / (f"{sweep}-{preset}" + ("-dev" if split == "dev" else ""))


def plan_runs(sweep: dict, preset: str, overrides: list[str], tasks=None, variants=None,
              seeds=None) -> list[ExperimentConfig]:
    """All run configs of `sweep` (restricted to the given tasks, variants, seeds), validated up front so a bad
    name fails before any work."""
    tasks, variants = tasks or sweep["tasks"], variants or sweep["variants"]
    seeds = seeds if seeds is not None else sweep["seeds"]
    return [build_config(task=t, variant=v, seed=s, preset=preset, overrides=overrides)
            for t in tasks for v in variants for s in seeds]


def named_sweep(directory: str | Path) -> tuple[str, str | None]:
    """(sweep, preset) a results directory is named for: results/paper -> ("paper", None), the cpu tables;
    results/paper-cpu_long -> ("paper", "cpu_long"); a name whose part after its first "-" is no registered preset
    (paper-stride2) is a name of its own."""
    name, _, preset = Path(directory).name.partition("-")
    return (name, preset) if preset in PRESETS else (Path(directory).name, None)


def table_order(sweep: dict | str | Path, rows: list[dict]) -> tuple[list[str] | None, list[str] | None]:
    """(variants, tasks) for a table: the sweep definition's order (given, or the one a results directory is named
    after: results/paper or results/paper-<a registered preset> -> paper.json), then any others in order of
    appearance; (None, None) when no sweep definition has that name."""
    if not isinstance(sweep, dict):
        try:
            sweep = load_sweep(named_sweep(sweep)[0])
        except ConfigError:
            return None, None
    return (list(dict.fromkeys(sweep["variants"] + [r["variant"] for r in rows])),
            list(dict.fromkeys(sweep["tasks"] + [r["task"] for r in rows])))
