"""Open episode recordings in the rerun viewer (needs the viz extra: pip install -e ".[viz]").

    python -m mindmap.view runs/recordings                     # every .rrd there, in the native viewer
    python -m mindmap.view runs/recordings --web               # its web viewer: open the printed address
    python -m mindmap.view runs/demos/<dir> --save runs/recordings/demos   # demos -> .rrd files, no viewer

FILE_OR_DIR: .rrd recordings (from --record on mindmap.evaluate or mindmap.demos), demo files (.h5, made into
recordings here with --preset's features) or directories holding either. --save DIR writes the recordings to DIR
and opens no viewer.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from urllib.parse import quote

from mindmap.cli import add_config_arguments, entry_point, load_imports
from mindmap.errors import UsageError
from mindmap.report.recording import import_rerun

GRPC_PORT = 9876  # rerun's default


def collect_inputs(paths: list[Path]) -> tuple[list[Path], list[Path]]:
    """(recordings, demo files) named by `paths`, directories expanded (sorted, not recursive)."""
    recordings, demos = [], []
    for path in paths:
        if path.is_dir():
            recordings += sorted(path.glob("*.rrd"))
            demos += sorted(path.glob("*.h5"))
        elif path.suffix == ".rrd" and path.is_file():
            recordings.append(path)
        elif path.suffix == ".h5" and path.is_file():
            demos.append(path)
        else:
            raise UsageError(f"{path}: expected a .rrd recording, a demo .h5 file or a directory of them")
    if not recordings and not demos:
        raise UsageError(f"no .rrd recordings or demo .h5 files in {', '.join(map(str, paths))}")
    return recordings, demos


def viewer_command(files: list[Path], web: bool, port: int, grpc_port: int = GRPC_PORT) -> list[str]:
    """The rerun viewer (the binary that ships in rerun-sdk) on `files`; with `web` its web viewer on HTTP `port`,
    the recordings served to it over gRPC on `grpc_port`."""
    command = [sys.executable, "-m", "rerun"]
    if web:
        command += ["--serve-web", "--web-viewer-port", str(port), "--port", str(grpc_port)]
    return command + [str(f) for f in files]


def web_viewer_url(port: int, grpc_port: int = GRPC_PORT) -> str:
    """The address that opens the web viewer of viewer_command(web=True) on the recordings it serves."""
    return f"http://127.0.0.1:{port}?url=" + quote(f"rerun+http://127.0.0.1:{grpc_port}/relay", safe="")


@entry_point
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mindmap.view", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("paths", nargs="+", type=Path, metavar="FILE_OR_DIR")
    parser.add_argument("--web", action="store_true", help="serve the web viewer instead of opening a window")
    parser.add_argument("--port", type=int, default=9090, help="the web viewer's HTTP port (default 9090)")
    parser.add_argument("--save", type=Path, metavar="DIR", help="write the recordings to DIR; open no viewer")
    add_config_arguments(parser)
    args = parser.parse_args(argv)
    load_imports(args)
    import_rerun()
    recordings, demos = collect_inputs(args.paths)
    if args.save is None and not args.web and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise UsageError("no display here (DISPLAY and WAYLAND_DISPLAY are unset): use --web and open the printed "
                         "address in a browser, or --save DIR")
    if demos:
        from mindmap.report.recorders import record_demo
        from mindmap.variants import build_config
        out = args.save or Path(tempfile.mkdtemp(prefix="mindmap-view-"))
        for demo in demos:
            recordings.append(record_demo(demo, out, lambda task: build_config(task, preset=args.preset,
                                                                                overrides=args.overrides)))
            print(f"wrote {recordings[-1]}")
    if args.save is not None:
        args.save.mkdir(parents=True, exist_ok=True)
        for path in recordings:
            if path.parent.resolve() != args.save.resolve():
                shutil.copy2(path, args.save / path.name)
                print(f"wrote {args.save / path.name}")
        return 0
    if args.web:
        print(f"web viewer: {web_viewer_url(args.port)} (Ctrl-C stops it)", flush=True)
    return subprocess.call(viewer_command(recordings, args.web, args.port))


if __name__ == "__main__":
    sys.exit(main())
