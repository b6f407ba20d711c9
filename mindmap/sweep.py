"""Sweep CLI: every (task, variant, seed) of a sweep definition through demos -> dataset -> train -> eval.

    python -m mindmap.sweep ablations --preset smoke --seeds 0     # writes runs/results/ablations-smoke/
    python -m mindmap.sweep paper --preset cpu --seeds 0 1 2       # the published protocol, trained in stages
                                                                   # (variants.warm_start_schedule)
    python -m mindmap.sweep paper --preset cpu --out results/paper # add rows to the published Table 1

A sweep definition is a JSON file in experiments/ (or any path): {"variants", "tasks", "seeds"}.
Finished runs are rows in <out>/runs.csv (their per-episode rows in <out>/episodes/); a resumed sweep skips them.
With --reuse-from DIR, a run that DIR/runs.csv finished with the same config hash is copied (row and episodes)
instead of rerun; no other directory is ever read for rows.

On Slurm, --detach submits and returns; the same command again, or

    python -m mindmap.sweep collect --out DIR [--wait]

writes the rows of the jobs that have ended, without submitting anything twice.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mindmap.cache import stage_hash
from mindmap.cli import add_config_arguments, add_runtime_arguments, add_warm_start_argument, entry_point, load_imports
from mindmap.config_io import to_json
from mindmap.errors import ConfigError
from mindmap.report import finished_keys
from mindmap.sweeps.definition import default_out_dir, load_sweep, plan_runs
from mindmap.sweeps.execute import collect, execute
from mindmap.sweeps.launchers import make_launcher
from mindmap.sweeps.progress import run_state
from mindmap.sweeps.reuse import published_runs
from mindmap.sweeps.warm_start import stage_schedule, training_stages


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m mindmap.sweep", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sweep", help="sweep name in experiments/ (ablations, paper) or a path to a sweep .json")
    add_config_arguments(parser)
    add_runtime_arguments(parser, training=True, evaluation=True)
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
                        help="slurm launcher option, repeatable: partition, account, qos, constraint, "
                             "timeout_min, cpus_per_task, gpus_per_node, mem_gb (each also as data.KEY for demos "
                             "and dataset, or policy.KEY for train and evaluate), folder, cluster=local")
    parser.add_argument("--detach", action="store_true",
                        help="slurm: submit and return; gather rows later with `collect --out DIR` or this command")
    add_warm_start_argument(parser, "each run")
    parser.add_argument("--allow-dirty", action="store_true",
                        help="write into a published table (under the repository's results/) although tracked code "
                             "has uncommitted changes; refused without it, since its rows could not be rebuilt")
    parser.add_argument("--dry-run", action="store_true",
                        help="print one line per run, where it stands (finished, to copy, to run with the stages "
                             "cached) and exit without work")
    return parser


def build_collect_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m mindmap.sweep collect",
                                     description="Write the runs.csv rows of a sweep's Slurm jobs that have ended "
                                                 "(DIR/submitted/ names them); submits nothing.")
    parser.add_argument("--out", type=Path, required=True, help="the sweep's results directory")
    parser.add_argument("--wait", action="store_true", help="wait until every submitted job has ended")
    return parser


def check_gpu_request(configs, launcher) -> None:
    """Training under torchrun on CUDA needs as many GPUs in its job as processes: say so before submitting."""
    options = getattr(launcher, "options", {}).get("policy")
    for cfg in configs if options else ():
        nproc, device = cfg.runtime.nproc_per_node, cfg.runtime.device
        if nproc > 1 and device != "cpu" and options.gpus_per_node < nproc:
            raise ConfigError(f"--nproc-per-node {nproc} with --device {device} trains on {nproc} GPUs, but each "
                              f"job asks for gpus_per_node={options.gpus_per_node}: pass --launcher-opt "
                              f"policy.gpus_per_node={nproc} (or gpus_per_node={nproc}), or --device cpu")


@entry_point
def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["collect"]:
        args = build_collect_parser().parse_args(argv[1:])
        return collect(args.out, wait=args.wait)
    args = build_parser().parse_args(argv)
    load_imports(args)
    sweep = load_sweep(args.sweep)
    configs = plan_runs(sweep, args.preset, args.overrides, args.tasks, args.variants, args.seeds)
    chains = [training_stages(cfg, stage_schedule(args.warm_start, args.preset, cfg.task.name), args.cache)
              for cfg in configs]
    configs = [chain[-1] for chain in chains]
    # a run's config JSON -> its earlier training stages' config JSON, in order
    earlier = {to_json(chain[-1]): tuple(to_json(c) for c in chain[:-1]) for chain in chains}
    try:  # a bad launcher option fails here, also in a dry run, before anything is written
        launcher = make_launcher(args.launcher, jobs=args.jobs, options=args.launcher_options, cache=args.cache)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    if args.detach and not getattr(launcher, "tracks_jobs", False):
        raise ConfigError("--detach leaves jobs running after this command returns, which only a Slurm cluster "
                          "does: use it with --launcher slurm (not cluster=local)")
    check_gpu_request(configs, launcher)
    for directory in args.reuse_from:
        if not (directory / "runs.csv").is_file():
            raise ConfigError(f"--reuse-from {directory}: no runs.csv there; expected a sweep's results directory")
    out = args.out or default_out_dir(sweep["name"], args.preset, args.cache, configs[0].eval.split)
    if args.dry_run:
        done, published = finished_keys(out / "runs.csv"), published_runs(args.reuse_from, out)
        states = [run_state(chain, done, published, args.cache) for chain in chains]
        for cfg, state in zip(configs, states):
            print(f"{cfg.task.name:15s} {cfg.variant:18s} seed={cfg.seed}  {state:44s}  hash={stage_hash(cfg, 'eval')}")
        counts = {s: sum(x.startswith(s) for x in states) for s in ("finished", "to copy", "to run")}
        print(f"{out}: " + ", ".join(f"{n} {s}" for s, n in counts.items() if n))
        print(f"{len(configs)} runs ({sweep['name']}, preset {args.preset})")
        return 0
    return execute(sweep, configs, args, earlier, launcher, out)


if __name__ == "__main__":
    sys.exit(main())
