"""MANIFEST.json: the size and CRC-32 of every file of a finished stage directory, so a later run finds a file
that was truncated or changed on disk instead of trusting DONE.json."""
from __future__ import annotations

import json
import zlib
from pathlib import Path

from mindmap.atomic import atomic_write_text

MANIFEST = "MANIFEST.json"


def crc32(path: Path) -> int:
    value = 0
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            value = zlib.crc32(block, value)
    return value


def write_manifest(directory: Path, names: list[str] | None = None) -> None:
    """Record `names` (default: every file in `directory` but the manifest) with their size and CRC-32."""
    directory = Path(directory)
    names = sorted(names if names is not None else (p.name for p in directory.iterdir()
                                                    if p.is_file() and p.name != MANIFEST))
    entries = {name: ((directory / name).stat().st_size, crc32(directory / name)) for name in names}
    atomic_write_text(directory / MANIFEST, json.dumps(entries, indent=1))


def damaged_files(directory: Path) -> list[str] | None:
    """The manifest's files that are missing or differ in size or CRC-32; None when there is no readable manifest."""
    directory = Path(directory)
    try:
        entries = json.loads((directory / MANIFEST).read_text())
        return [name for name, (size, crc) in entries.items()
                if not (directory / name).is_file() or (directory / name).stat().st_size != size
                or crc32(directory / name) != crc]
    except (ValueError, OSError, TypeError):
        return None
