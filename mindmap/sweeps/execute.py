"""Run a planned sweep: skip finished rows, reuse published ones, launch the rest, write runs.csv and table.md."""
from __future__ import annotations

import sys
import time
from pathlib import Path

from mindmap import console, pipeline
from mindmap.cache import stage_dir
from mindmap.config import ExperimentConfig
from mindmap.config_io import to_json
from mindmap.data.demo_manifest import archive_manifest
from mindmap.errors import ConfigError
from mindmap.features.dinov2 import onnx_path
from mindmap.report import append_run, finished_keys, read_runs, write_outputs
from mindmap.sweeps.definition import PUBLISHED_DIR, default_out_dir, table_order
from mindmap.sweeps.reuse import check_same_configs, published_runs, reuse_published


def execute(sweep: dict, configs: list[ExperimentConfig], args,
            earlier: dict[str, tuple[str, ...]], launcher) -> int:
    commit = pipeline.loaded_commit()  # rows this process writes (failed runs included) carry the tree as it starts
    out = args.out or default_out_dir(sweep["name"], args.preset, args.cache, configs[0].eval.split)
    into_published = PUBLISHED_DIR in Path(out).resolve().parents
    if into_published and any(c.eval.split != "test" for c in configs):
        raise ConfigError(f"--out {out} is a published table: it holds test-split rows only (eval.split=test); "
                          "write dev-split runs elsewhere (the default --out does)")
    if commit.endswith("-dirty") and not args.allow_dirty and into_published:
        raise ConfigError(f"--out {out} is a published table and the code has uncommitted changes ({commit}): "
                          "commit them first (its rows name the commit they ran), or pass --allow-dirty")
    try:
        launcher.preflight()  # e.g. no sbatch on this machine: exit 2 before --out exists
    except ValueError as err:
        raise ConfigError(str(err)) from None
    if any(c.features.extractor == "dinov2_vits14" for c in configs):
        onnx_path()  # its weights come in a wheel pip does not install with the project: say so before any work
    sweep_name = sweep["name"]
    csv_path = out / "runs.csv"
    done = finished_keys(csv_path)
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
            archive_manifest(stage_dir(cfg, args.cache, "demos"), out / "demo_manifests")
        append_run(csv_path, row)
        elapsed = time.time() - start
        console.info(f"[{index}/{len(todo)}] {cfg.task.name} {cfg.variant} seed={cfg.seed}: {row['status']} "
              f"success={row['success_rate']} ({elapsed / 60:.1f} min elapsed, "
              f"~{elapsed / index * (len(todo) - index) / 60:.1f} min left)")
    # the table covers the whole sweep definition, so a run restricted by --variants/--tasks does not hide earlier rows
    write_outputs(csv_path, *table_order(sweep, read_runs(csv_path)))
    if failures:
        print(f"{len(failures)} run(s) failed:", file=sys.stderr)
        for row in failures:
            print(f"  {row['task']} {row['variant']} seed={row['seed']}: {row['error']}", file=sys.stderr)
        return 1
    print(f"results: {csv_path}, {out / 'table.md'}")
    return 0
