"""Check that a published table follows from its evidence: every row has its episodes and agrees with them, the
seeds and episode seeds are the protocol's, a cell's runs differ only in their seed, every config hash is the one
the protocol builds, and table.md and paper_comparison.md regenerate byte for byte.

    python -m mindmap.results verify results/paper results/ablations
"""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from mindmap.cache import run_dir_name, stage_hash
from mindmap.config import RuntimeConfig
from mindmap.config_io import load_config, to_dict
from mindmap.errors import ConfigError
from mindmap.registry import RegistryError
from mindmap.report.paper import CPU_PRESET, comparison_for, comparison_name
from mindmap.report.store import read_runs, run_key
from mindmap.report.tables import table_markdown
from mindmap.stages.evaluate import read_episodes_csv
from mindmap.sweeps.definition import named_sweep, table_order
from mindmap.sweeps.warm_start import stage_schedule, training_stages
from mindmap.variants import build_config

PROTOCOL_SEEDS = (0, 1, 2)


def protocol_preset(directory: Path) -> str:
    """The preset a published directory holds: the one its name says (results/paper-cpu_long), else cpu."""
    return named_sweep(directory)[1] or CPU_PRESET


def protocol_config(row: dict, preset: str):
    """The config the published protocol runs for this row: the preset, trained in its warm-started stages."""
    cfg = build_config(row["task"], row["variant"], row["seed"], preset)
    return training_stages(cfg, stage_schedule(None, preset, row["task"]), Path("runs"))[-1]


def _without_seed(cfg) -> dict:
    """The config with what differs between seeds of one cell by design removed: the seed, the earlier stage's
    directory (named by seed and hash), and where it ran (runtime, in no stage hash: cpu where it resolved auto)."""
    return to_dict(replace(cfg, seed=0, train=replace(cfg.train, init_from=""), runtime=RuntimeConfig()))


def check_rows(directory: Path) -> list[str]:
    """One line per problem found in directory/runs.csv against directory/episodes/ (the protocol: the preset its
    name says, results/paper-<preset>, else cpu)."""
    problems, cells, preset = [], {}, protocol_preset(directory)
    rows = read_runs(directory / "runs.csv")
    keys = [run_key(r) for r in rows]
    if len(set(keys)) != len(keys):
        problems.append(f"{directory}/runs.csv: a run appears twice")
    for row in rows:
        name = run_dir_name(row["task"], row["variant"], row["seed"], row["config_hash"])
        where = f"{directory.name}/{name}"
        if row["status"] != "ok":
            problems.append(f"{where}: status {row['status']} ({row['error'][:80]})")
            continue
        if row["split"] != "test":
            problems.append(f"{where}: split {row['split']}; a published table holds test rows only")
        if row["seed"] not in PROTOCOL_SEEDS:
            problems.append(f"{where}: seed {row['seed']}, the protocol's are {PROTOCOL_SEEDS}")
        try:
            protocol = protocol_config(row, preset)
        except (ConfigError, RegistryError) as err:
            problems.append(f"{where}: no protocol config ({err})")
            protocol = None
        if protocol is not None and stage_hash(protocol, "eval") != row["config_hash"]:
            problems.append(f"{where}: config_hash {row['config_hash']}, the protocol builds "
                            f"{stage_hash(protocol, 'eval')}")
        run_dir = directory / "episodes" / name
        if not (run_dir / "episodes.csv").is_file():
            problems.append(f"{where}: no episodes (episodes/{name}/episodes.csv)")
            continue
        episodes = read_episodes_csv(run_dir / "episodes.csv")
        successes = sum(e.success for e in episodes)
        if (len(episodes), successes) != (row["episodes"], row["successes"]):
            problems.append(f"{where}: runs.csv says {row['successes']}/{row['episodes']}, its episodes "
                            f"{successes}/{len(episodes)}")
        cfg = load_config(run_dir)
        made = stage_hash(cfg, "eval")
        if made != row["config_hash"]:
            problems.append(f"{where}: its config.json hashes to {made}, not {row['config_hash']}")
        elif run_dir_name(cfg.task.name, cfg.variant, cfg.seed, made) != name:
            problems.append(f"{where}: its config.json is of another run "
                            f"({run_dir_name(cfg.task.name, cfg.variant, cfg.seed, made)})")
        wanted = (protocol or cfg).eval.seeds()  # the protocol's test episodes
        if [e.seed for e in episodes] != wanted or cfg.eval.seeds() != wanted:
            problems.append(f"{where}: its episodes are not the test episodes, seeds {wanted[0]}-{wanted[-1]}")
        cells.setdefault((row["task"], row["variant"]), []).append((row["seed"], _without_seed(cfg)))
    for (task, variant), runs in cells.items():
        if any(data != runs[0][1] for _, data in runs[1:]):
            problems.append(f"{directory.name}/{task}/{variant}: its seeds' configs differ in more than the seed")
    return problems


def check_table(directory: Path) -> list[str]:
    """table.md must be what the sweep writes from runs.csv (rows and columns in its definition's order)."""
    path = directory / "table.md"
    if not path.is_file():
        return [f"{directory}: no table.md"]
    rows = read_runs(directory / "runs.csv")
    text = path.read_text(encoding="utf-8")
    fresh = table_markdown(rows, *table_order(directory, rows), title=directory.name)
    return [] if fresh == text else [f"{path}: differs from what runs.csv gives (python -m mindmap.results "
                                     f"{directory / 'runs.csv'} rewrites it)"]


def check_comparison(root: Path, preset: str) -> list[str]:
    """root/paper_comparison[-<preset>].md must be what tools/reproduce_paper_table.py writes from root's rows."""
    path = root / comparison_name(preset)
    if not path.is_file():
        return []
    fresh = comparison_for(root, preset)
    return [] if fresh == path.read_text(encoding="utf-8") else [
        f"{path}: differs from what the rows give (tools/reproduce_paper_table.py --from {root} --preset {preset} "
        f"--out {path})"]


def verify(directories: list[Path]) -> list[str]:
    """Every problem in the directories' rows and tables, and in the paper comparison of their common parent."""
    problems = []
    for directory in directories:
        if not (directory / "runs.csv").is_file():
            raise ConfigError(f"{directory}: no runs.csv; expected a published results directory")
        problems += check_rows(directory) + check_table(directory)
    for root, preset in dict.fromkeys((Path(d).parent, protocol_preset(d)) for d in directories):
        problems += check_comparison(root, preset)
    return problems
