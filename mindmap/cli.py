"""Arguments every CLI shares (--preset, --set, --import, -q, -v) and the exit-code-2 error boundary."""
from __future__ import annotations

import argparse
import functools
import os
import sys
import traceback
from typing import Callable

from mindmap import console
from mindmap.errors import UsageError
from mindmap.registry import RegistryError, import_user_module
from mindmap.variants import TASK_WARM_START_ITERATIONS, WARM_START_ITERATIONS

USAGE_ERRORS = (UsageError, RegistryError)


def add_verbosity_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_mutually_exclusive_group()
    group.add_argument("-q", "--quiet", action="store_const", dest="verbosity", const=console.QUIET,
                       help="no progress bars or messages, only results and errors")
    group.add_argument("-v", "--verbose", action="store_const", dest="verbosity", const=console.VERBOSE,
                       help="also the simulator's own log lines and full tracebacks")


def add_config_arguments(parser: argparse.ArgumentParser, default_preset: str = "cpu") -> None:
    parser.add_argument("--preset", default=default_preset,
                        help=f"run size: smoke | cpu | cpu_long | paper (or a registered one; default {default_preset})")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                        help="config override, repeatable, e.g. --set train.iterations=500")
    parser.add_argument("--import", dest="imports", action="append", default=[], metavar="MODULE_OR_PATH",
                        help="import a module or .py file first, so its @variant(...) functions register")
    add_verbosity_arguments(parser)


def add_runtime_arguments(parser: argparse.ArgumentParser, training: bool, evaluation: bool) -> None:
    """--device (and --precision, --nproc-per-node, --eval-workers where they apply): runtime.* overrides, checked
    by the config like any --set."""
    def runtime(field: str):
        return lambda value: f"runtime.{field}={value}"
    parser.add_argument("--device", dest="overrides", action="append", type=runtime("device"), metavar="DEVICE",
                        help="auto (CUDA when available, the default) | cpu | cuda | cuda:N")
    parser.add_argument("--precision", dest="overrides", action="append", type=runtime("precision"),
                        metavar="fp32|bf16", help="bf16: autocast of the policy and the VFM (default fp32)")
    if training:
        parser.add_argument("--nproc-per-node", dest="overrides", action="append", type=runtime("nproc_per_node"),
                            metavar="N", help="train with N processes (DistributedDataParallel, via torchrun)")
    if evaluation:
        parser.add_argument("--eval-workers", dest="overrides", action="append", type=runtime("eval_workers"),
                            metavar="W", help="W simulator processes per evaluation, their decisions batched")


def add_warm_start_argument(parser: argparse.ArgumentParser, what: str) -> None:
    defaults = [f"--preset {p}: {' '.join(map(str, its))}" for p, its in WARM_START_ITERATIONS.items()]
    defaults += [f"{p} {t}: {' '.join(map(str, its))}" for (p, t), its in TASK_WARM_START_ITERATIONS.items()]
    parser.add_argument("--warm-start", type=int, nargs="+", metavar="ITERATIONS",
                        help=f"train {what} in stages, as the published cpu tables: the preset's iterations, then "
                             "each ITERATIONS more warm-started from the stage before (the last stage counts); "
                             f"default per preset and task ({'; '.join(defaults)}), 0 = one stage")


def load_imports(args: argparse.Namespace) -> None:
    """Apply the shared arguments: the verbosity, then the --import modules."""
    apply_verbosity(args)
    for spec in getattr(args, "imports", []):
        import_user_module(spec)


def apply_verbosity(args: argparse.Namespace) -> None:
    if getattr(args, "verbosity", None) is not None:
        console.set_verbosity(args.verbosity)


def entry_point(main: Callable[..., int]) -> Callable[..., int]:
    """Decorate a CLI's main(argv): bad input prints one line and returns 2, an OSError (a full disk, a missing
    file) one line and returns 1; neither a traceback (-v shows it)."""
    @functools.wraps(main)
    def wrapped(argv: list[str] | None = None) -> int:
        try:
            return main(argv) or 0
        except USAGE_ERRORS as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        except BrokenPipeError:  # the reader went away (`| head`): stop quietly, as a Unix tool does
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            return 1
        except OSError as err:
            if console.verbosity() >= console.VERBOSE:
                traceback.print_exc()
            print(f"error: {err}", file=sys.stderr)
            return 1
    return wrapped
