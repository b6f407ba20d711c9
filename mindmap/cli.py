"""Arguments every CLI shares (--preset, --set, --import) and the exit-code-2 error boundary."""
from __future__ import annotations

import argparse
import functools
import sys
from typing import Callable

from mindmap.config import ConfigError
from mindmap.registry import RegistryError, import_user_module

USAGE_ERRORS = (ConfigError, RegistryError)


def add_config_arguments(parser: argparse.ArgumentParser, default_preset: str = "cpu") -> None:
    parser.add_argument("--preset", default=default_preset,
                        help=f"run size: smoke | cpu | paper (or a registered one; default {default_preset})")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.FIELD=VALUE",
                        help="config override, repeatable, e.g. --set train.iterations=500")
    parser.add_argument("--import", dest="imports", action="append", default=[], metavar="MODULE_OR_PATH",
                        help="import a module or .py file first, so its @variant(...) functions register")


def load_imports(args: argparse.Namespace) -> None:
    for spec in args.imports:
        import_user_module(spec)


def entry_point(main: Callable[..., int]) -> Callable[..., int]:
    """Decorate a CLI's main(argv): a usage error prints one line and returns 2, not a traceback."""
    @functools.wraps(main)
    def wrapped(argv: list[str] | None = None) -> int:
        try:
            return main(argv) or 0
        except USAGE_ERRORS as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
    return wrapped
