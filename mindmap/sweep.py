"""Sweep CLI: every (task, variant, seed) of a sweep definition through demos -> dataset -> train -> eval.

    python -m mindmap.sweep ablations --preset smoke --seeds 0     # writes runs/results/ablations-smoke/
    python -m mindmap.sweep paper --preset cpu --seeds 0 1 2       # the published protocol, trained in stages
                                                                   # (variants.warm_start_schedule)
    python -m mindmap.sweep paper --preset cpu --out results/paper # add rows to the published Table 1

A sweep definition is a JSON file in experiments/ (or any path): {"variants", "tasks", "seeds"}.
Finished runs are rows in <out>/runs.csv (their per-episode rows in <out>/episodes/); a resumed sweep skips them.
With --reuse-from DIR, a run that DIR/runs.csv finished with the same config hash is copied (row and episodes)
instead of rerun; no other directory is ever read for rows.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Mapping

from mindmap import console
from mindmap.cli import add_config_arguments, entry_point, load_imports
from mindmap.config import ConfigError, ExperimentConfig, load_config, stage_hash, to_json
from mindmap.launchers import make_launcher
from mindmap.variants import TASK_WARM_START_ITERATIONS, WARM_START_ITERATIONS, build_config, warm_start_schedule

EXPERIMENTS_DIR = Path(__file__).resolve().parent.parent / "experiments"
PUBLISHED_DIR = Path(__file__).resolve().parent.parent / "results"  # the committed tables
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


def default_out_dir(sweep: str, preset: str, cache: Path) -> Path:
    """Beside the cache, never under results/: the published tables there change only when --out names them."""
    return Path(cache) / "results" / f"{sweep}-{preset}"


def plan_runs(args: argparse.Namespace) -> tuple[dict, list[ExperimentConfig]]:
    """All run configs of the sweep, validated up front so a bad name fails before any work."""
    sweep = load_sweep(args.sweep)
    tasks = args.tasks or sweep["tasks"]
    variants = args.variants or sweep["variants"]
    seeds = args.seeds if args.seeds is not None else sweep["seeds"]
    configs = [build_config(task=t, variant=v, seed=s, preset=args.preset, overrides=args.overrides)
               for t in tasks for v in variants for s in seeds]
    return sweep, configs


def warm_started(cfg: ExperimentConfig, iterations: int, cache: Path) -> ExperimentConfig:
    """The next stage of the published cpu protocol: `iterations` more, starting from `cfg`'s checkpoint
    (train.init_from: its weights only; fresh AdamW and LR schedule). The same config, so the same hash, as
    `--set train.iterations=N --set train.init_from=<cache>/train/<dir>`, which the rows before session 8 ran with."""
    from mindmap.pipeline import stage_dir
    return replace(cfg, train=replace(cfg.train, iterations=iterations, init_from=str(stage_dir(cfg, cache, "train"))))


def training_stages(cfg: ExperimentConfig, warm_start: tuple[int, ...], cache: Path) -> list[ExperimentConfig]:
    """The configs a run trains, in order: [cfg], then one stage per warm_start entry, each warm-started from the
    one before (a run that already starts from a checkpoint is a later stage itself: [cfg])."""
    stages = [cfg]
    for iterations in () if cfg.train.init_from else warm_start:
        stages.append(warm_started(stages[-1], iterations, cache))
    return stages


def earlier_stage(cfg: ExperimentConfig, known: Mapping[str, ExperimentConfig] | None = None) -> ExperimentConfig | None:
    """The config whose checkpoint cfg.train.init_from names (a train dir, or a .pt in one): its config.json when the
    directory is there, else `known`'s config of that directory name (train dir name -> config, e.g. of the runs
    archived in results/) or the one of the protocol's own stages of cfg (training_stages from the preset's first
    stage) whose train hash names the directory, so a run copied to results/ keeps its history on a machine without
    the cache; None for a run from scratch, or when none does."""
    from mindmap.pipeline import stage_dir
    source = cfg.train.init_from
    if not source:
        return None
    directory = Path(source).parent if source.endswith(".pt") else Path(source)
    if (directory / "config.json").is_file():
        return load_config(directory)
    if known and directory.name in known:
        return known[directory.name]
    try:
        preset_iterations = build_config(cfg.task.name, cfg.variant, cfg.seed, cfg.preset).train.iterations
    except ConfigError:  # a variant registered by an --import this process did not load
        return None
    first = replace(cfg, train=replace(cfg.train, iterations=preset_iterations, init_from=""))
    cache = directory.parent.parent  # <cache>/train/<dir>
    stages = training_stages(first, warm_start_schedule(cfg.preset, cfg.task.name), cache)
    return next((c for c in stages if stage_dir(c, cache, "train").name == directory.name), None)


def warm_start_iterations(cfg: ExperimentConfig, known: Mapping[str, ExperimentConfig] | None = None) -> tuple[int, bool]:
    """Iterations of the earlier stages whose weights `cfg` starts from (earlier_stage, followed back stage by
    stage), and whether the whole chain was found: (0, True) for a run from scratch."""
    total = 0
    while cfg.train.init_from:
        cfg = earlier_stage(cfg, known)
        if cfg is None:
            return total, False
        total += cfg.train.iterations
    return total, True


def _unique(items: list[str]) -> list[str]:
    return list(dict.fromkeys(items))


def _schedules_help() -> str:
    """The default stage schedules, written from variants' tables so the help cannot go stale."""
    presets = [f"--preset {p}: {' '.join(map(str, its))}" for p, its in WARM_START_ITERATIONS.items()]
    tasks = [f"{p} {t}: {' '.join(map(str, its))}" for (p, t), its in TASK_WARM_START_ITERATIONS.items()]
    return "; ".join(presets + tasks)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m mindmap.sweep", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sweep", help="sweep name in experiments/ (ablations, paper) or a path to a sweep .json")
    add_config_arguments(parser)
    parser.add_argument("--tasks", nargs="+", help="restrict to these tasks (default: the sweep's)")
    parser.add_argument("--variants", nargs="+", help="restrict to these variants (default: the sweep's)")
    parser.add_argument("--seeds", nargs="+", type=int, help="seeds to run (default: the sweep's, 0 1 2)")
    parser.add_argument("--out", type=Path, help="results directory (default <cache>/results/<sweep>-<preset>); "
                                                 "the published tables are results/paper and results/ablations")
    parser.add_argument("--cache", type=Path, default=Path("runs"),
                        help="where demos, datasets and checkpoints are cached by config hash (default runs/)")
    parser.add_argument("--reuse-from", type=Path, action="append", default=[], metavar="DIR",
                        help="repeatable: a run that DIR/runs.csv finished with the same config hash, and whose "
                             "episodes DIR/episodes/ holds, is copied into --out instead of rerun "
                             "(e.g. --reuse-from results/paper); without it no other directory is read")
    parser.add_argument("--launcher", default="local", help="local | slurm (default local)")
    parser.add_argument("--jobs", type=int, default=1, help="runs at a time (local processes or slurm array parallelism)")
    parser.add_argument("--launcher-opt", dest="launcher_options", action="append", default=[], metavar="KEY=VALUE",
                        help="slurm launcher option, repeatable: partition, timeout_min, cpus_per_task, "
                             "gpus_per_node, mem_gb, folder, cluster=local")
    parser.add_argument("--warm-start", type=int, nargs="+", metavar="ITERATIONS",
                        help="train each run in stages, as the published cpu tables: the preset's iterations, then "
                             "each ITERATIONS more warm-started from the stage before (the row is the last stage); "
                             f"default per preset and task ({_schedules_help()}), 0 = one stage")
    parser.add_argument("--allow-dirty", action="store_true",
                        help="write into a published table (under the repository's results/) although tracked code "
                             "has uncommitted changes; refused without it, since its rows could not be rebuilt")
    parser.add_argument("--dry-run", action="store_true", help="print one line per run and exit without work")
    return parser


@entry_point
def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    load_imports(args)
    sweep, configs = plan_runs(args)
    if args.warm_start not in (None, [0]) and min(args.warm_start) <= 0:
        raise ConfigError(f"--warm-start {' '.join(map(str, args.warm_start))}: expected iterations per stage "
                          "(positive numbers), or 0 alone for one stage")
    earlier, planned = {}, []  # earlier: a run's config JSON -> its earlier training stages' config JSON, in order
    for cfg in configs:
        schedule = warm_start_schedule(args.preset, cfg.task.name) if args.warm_start is None else \
            tuple(n for n in args.warm_start if n)  # [0]: one stage
        *before, last = training_stages(cfg, schedule, args.cache)
        earlier[to_json(last)] = tuple(to_json(c) for c in before)
        planned.append(last)
    configs = planned
    try:  # a bad launcher option fails here, also in a dry run, before anything is written
        launcher = make_launcher(args.launcher, jobs=args.jobs, options=args.launcher_options)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    for directory in args.reuse_from:
        if not (directory / "runs.csv").is_file():
            raise ConfigError(f"--reuse-from {directory}: no runs.csv there; expected a sweep's results directory")
    if args.dry_run:
        for cfg in configs:
            print(f"{cfg.task.name:15s} {cfg.variant:18s} seed={cfg.seed}  hash={stage_hash(cfg, 'eval')}")
        print(f"{len(configs)} runs ({sweep['name']}, preset {args.preset})")
        return 0
    return execute(sweep, configs, args, earlier, launcher)


def check_same_configs(configs: list[ExperimentConfig], done: dict, csv_path: Path) -> None:
    """A finished row counts only for the config that made it: after a preset or --set change, skipping it
    would put another config's number in the table (rows without a hash cannot be checked)."""
    for cfg in configs:
        made_with = done.get((cfg.task.name, cfg.variant, cfg.seed))
        if made_with and made_with != stage_hash(cfg, "eval"):
            raise ConfigError(f"{csv_path} already has {cfg.task.name} {cfg.variant} seed={cfg.seed} from another "
                              f"config (hash {made_with}, this one {stage_hash(cfg, 'eval')}): pass --out for a new "
                              "results directory, or move that row aside (tools/move_runs.py) to rerun it here")


def published_runs(sources: list[Path], out: Path) -> dict[str, tuple[dict, Path]]:
    """config hash -> (ok row, its results directory) over the runs.csv of the named `sources` (not `out`): a run
    of the same config finished by another sweep (the same hash means the same config, as in the cache)."""
    from mindmap import results
    found, own = {}, Path(out).resolve()
    for source in sources:
        csv_path = Path(source) / "runs.csv"
        if csv_path.parent.resolve() == own:
            continue
        try:
            rows = results.read_runs(csv_path)
        except ValueError as err:
            raise ConfigError(f"--reuse-from {source}: {err}") from None
        for row in rows:
            if row["status"] == "ok" and row["config_hash"]:
                found.setdefault(row["config_hash"], (row, csv_path.parent))
    return found


def reuse_published(todo: list[ExperimentConfig], published: dict[str, tuple[dict, Path]], out: Path,
                    cache: Path) -> list[ExperimentConfig]:
    """Copy into `out` the rows (and archived episodes) that `published` (published_runs) has for these configs;
    returns the configs still to run. Without an archive a row is not taken: no row goes without its episodes."""
    from mindmap import pipeline, results
    left = []
    for cfg in todo:
        row, source = published.get(stage_hash(cfg, "eval"), (None, None))
        name = pipeline.stage_dir(cfg, cache, "eval").name
        if row is None or not (source / "episodes" / name / "episodes.csv").is_file():
            left.append(cfg)
            continue
        pipeline.copy_run_files(source / "episodes" / name, out / "episodes" / name)
        results.append_run(out / "runs.csv", row)
        console.info(f"{cfg.task.name} {cfg.variant} seed={cfg.seed}: reused from {source} (same config hash)")
    return left


def execute(sweep: dict, configs: list[ExperimentConfig], args: argparse.Namespace,
            earlier: dict[str, tuple[str, ...]], launcher) -> int:
    from mindmap import pipeline, results  # heavy imports only when real work starts
    from mindmap.data.demo_manifest import archive_manifest
    commit = pipeline.loaded_commit()  # rows this process writes (failed runs included) carry the tree as it starts
    out = args.out or default_out_dir(sweep["name"], args.preset, args.cache)
    if commit.endswith("-dirty") and not args.allow_dirty and PUBLISHED_DIR in Path(out).resolve().parents:
        raise ConfigError(f"--out {out} is a published table and the code has uncommitted changes ({commit}): "
                          "commit them first (its rows name the commit they ran), or pass --allow-dirty")
    try:
        launcher.preflight()  # e.g. no sbatch on this machine: exit 2 before --out exists
    except ValueError as err:
        raise ConfigError(str(err)) from None
    if any(c.features.extractor == "dinov2_vits14" for c in configs):
        from mindmap.features.dinov2 import onnx_path
        onnx_path()  # its weights come in a wheel pip does not install with the project: say so before any work
    sweep_name = sweep["name"]
    variants, tasks = _unique([c.variant for c in configs]), _unique([c.task.name for c in configs])
    csv_path = out / "runs.csv"
    done = results.finished_keys(csv_path)
    check_same_configs(configs, done, csv_path)
    published = published_runs(args.reuse_from, out)  # read before anything is written
    out.mkdir(parents=True, exist_ok=True)
    todo = reuse_published([c for c in configs if (c.task.name, c.variant, c.seed) not in done], published,
                           out, args.cache)
    console.info(f"{sweep_name}: {len(configs)} runs, {len(configs) - len(todo)} already finished, {len(todo)} to do")
    by_json = {to_json(c): c for c in todo}
    jobs = [(cfg_json, str(args.cache), earlier[cfg_json]) for cfg_json in by_json]
    failures, start = [], time.time()
    for index, ((cfg_json, *_), outcome) in enumerate(launcher.run(pipeline.run_job, jobs), 1):
        cfg = by_json[cfg_json]
        if isinstance(outcome, BaseException):
            row = pipeline.failed_row(cfg, outcome)
            failures.append(row)
        else:
            row = outcome
            # before the row is written, so a kill never leaves a row without its episodes
            pipeline.archive_episodes(cfg, args.cache, out / "episodes")
            archive_manifest(pipeline.stage_dir(cfg, args.cache, "demos"), out / "demo_manifests")
        results.append_run(csv_path, row)
        elapsed = time.time() - start
        console.info(f"[{index}/{len(todo)}] {cfg.task.name} {cfg.variant} seed={cfg.seed}: {row['status']} "
              f"success={row['success_rate']} ({elapsed / 60:.1f} min elapsed, "
              f"~{elapsed / index * (len(todo) - index) / 60:.1f} min left)")
    # the table covers the whole sweep definition, so a run restricted by --variants/--tasks does not hide earlier rows
    results.write_outputs(csv_path, _unique(sweep["variants"] + variants), _unique(sweep["tasks"] + tasks))
    if failures:
        print(f"{len(failures)} run(s) failed:", file=sys.stderr)
        for row in failures:
            print(f"  {row['task']} {row['variant']} seed={row['seed']}: {row['error']}", file=sys.stderr)
        return 1
    print(f"results: {csv_path}, {out / 'table.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
