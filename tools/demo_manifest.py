"""Write the per-demo manifest of a demo directory, or compare two (which demos differ across machines).

    python tools/demo_manifest.py write --demos runs/demos/stick_in_bin-056e01a367bc --out manifest.csv
    python tools/demo_manifest.py compare OLD.csv NEW.csv

`compare` exits 0 when the manifests match, 1 when they differ (see mindmap.data.demo_manifest).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mindmap.cli import add_verbosity_arguments, apply_verbosity
from mindmap.data.demo_manifest import differences, manifest_rows, read_manifest, write_manifest


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    write = sub.add_parser("write", help="manifest of one demo directory")
    write.add_argument("--demos", type=Path, required=True)
    write.add_argument("--out", type=Path, required=True)
    compare = sub.add_parser("compare", help="seeds whose rows differ between two manifests")
    compare.add_argument("old", type=Path)
    compare.add_argument("new", type=Path)
    add_verbosity_arguments(parser)
    args = parser.parse_args(argv)
    apply_verbosity(args)
    try:
        if args.command == "write":
            rows = manifest_rows(args.demos)
            write_manifest(args.out, rows)
            demos = sum(r["status"] == "demo" for r in rows)
            print(f"{args.out}: {demos} demos, {len(rows) - demos} skipped seeds, "
                  f"{sum(int(r['frames']) for r in rows if r['status'] == 'demo')} frames")
            return 0
        lines = differences(read_manifest(args.old), read_manifest(args.new))
    except (OSError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print("\n".join(lines) if lines else "identical")
    return 1 if lines else 0


if __name__ == "__main__":
    sys.exit(main())
