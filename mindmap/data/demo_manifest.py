"""Per-demo manifest of a demo directory, and a diff of two manifests (which demos differ across machines).

    python tools/demo_manifest.py write --demos runs/demos/stick_in_bin-056e01a367bc --out manifest.csv
    python tools/demo_manifest.py compare OLD.csv NEW.csv

A sweep writes one for each demo set its runs used, results/<sweep>/demo_manifests/<demo dir>.csv, and
<demo dir>-<build digest>.csv beside it for another build of that set that differs (another machine's).

One CSV row per tried seed: a written demo (status "demo") with its frame, keypose and control-step counts
and two content hashes, or a seed whose expert failed (status "skipped", with the reason from skipped.json).
state_sha hashes the robot state and keypose arrays, image_sha the camera arrays (rgb, depth, masks, poses of
every camera); both are the first 16 hex digits of a sha256 over the raw array bytes, so they do not depend
on HDF5 compression or file timestamps. `compare` exits 0 when the manifests match, 1 when they differ.
"""
from __future__ import annotations

import csv
import functools
import hashlib
from pathlib import Path

import numpy as np

from mindmap.atomic import atomic_write_csv
from mindmap.data.demo_file import CAMERA_FIELDS, list_episodes, load_skipped, read_episode

COLUMNS = ("seed", "status", "frames", "keyposes", "last_step", "state_sha", "image_sha", "reason")
STATE_FIELDS = ("eef_pos", "eef_quat", "closedness", "head_yaw", "step",
                "kp_pos", "kp_quat", "kp_closedness", "kp_head_yaw", "reached_frame")


def _sha(arrays) -> str:
    digest = hashlib.sha256()
    for array in arrays:
        array = np.ascontiguousarray(array)
        digest.update(f"{array.dtype}{array.shape}".encode())  # shape and dtype count, not only the bytes
        digest.update(array.tobytes())
    return digest.hexdigest()[:16]


def demo_row(path: Path) -> dict:
    ep = read_episode(path)
    cameras = [c for c in (ep.ego, ep.external) if c is not None]
    return {"seed": ep.seed, "status": "demo", "frames": ep.num_frames, "keyposes": ep.num_keyposes,
            "last_step": int(ep.step[-1]), "state_sha": _sha(getattr(ep, f) for f in STATE_FIELDS),
            "image_sha": _sha(getattr(c, f) for c in cameras for f in CAMERA_FIELDS), "reason": ""}


def manifest_rows(demos: Path) -> list[dict]:
    """One row per demo file and per skipped seed of `demos`, sorted by seed."""
    paths = list_episodes(demos)
    if not paths:
        raise ValueError(f"{demos}: no episode_*.h5 files (expected a demo directory from mindmap.demos)")
    rows = [demo_row(p) for p in paths]
    rows += [{"seed": int(s), "status": "skipped", "frames": "", "keyposes": "", "last_step": "",
              "state_sha": "", "image_sha": "", "reason": reason} for s, reason in load_skipped(demos).items()]
    return sorted(rows, key=lambda r: int(r["seed"]))


def write_manifest(out: Path, rows) -> None:
    """Manifest `rows` (see manifest_rows) to `out` atomically, parent dirs made."""
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_csv(out, COLUMNS, rows)


def build_digest(rows) -> str:
    """8 hex digits over every row's seed, status and hashes: two builds of a demo set share it only if all match."""
    text = "\n".join(f"{r['seed']},{r['status']},{r['state_sha']},{r['image_sha']}" for r in rows)
    return hashlib.sha256(text.encode()).hexdigest()[:8]


@functools.lru_cache(maxsize=16)
def _rows_once(demos: str) -> tuple[dict, ...]:
    return tuple(manifest_rows(Path(demos)))  # a DONE demo set never changes, so once per process is enough


def archive_manifest(demos: Path, dest: Path) -> Path:
    """dest/<demo dir name>.csv for `demos`. Where that file holds another build of the same demo set (the same
    configs give other demos on another machine's CPU), dest/<demo dir name>-<build digest>.csv."""
    rows = _rows_once(str(demos))
    digest = build_digest(rows)
    out = Path(dest) / f"{Path(demos).name}.csv"
    if out.exists() and build_digest(read_manifest(out).values()) != digest:
        out = out.with_name(f"{out.stem}-{digest}.csv")
    if not out.exists():
        write_manifest(out, rows)
    return out


def read_manifest(path: Path) -> dict[int, dict]:
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    if not rows or set(COLUMNS) - set(rows[0]):
        raise ValueError(f"{path}: not a demo manifest (expected columns {', '.join(COLUMNS)})")
    return {int(r["seed"]): r for r in rows}


def differences(old: dict[int, dict], new: dict[int, dict]) -> list[str]:
    """One line per seed whose row differs: the columns that changed, old -> new."""
    lines = []
    for seed in sorted(old.keys() | new.keys()):
        if seed not in old or seed not in new:
            lines.append(f"seed {seed}: only in {'new' if seed in new else 'old'}")
            continue
        changed = [f"{c} {old[seed][c] or '-'} -> {new[seed][c] or '-'}" for c in COLUMNS[1:]
                   if old[seed][c] != new[seed][c]]
        if changed:
            lines.append(f"seed {seed}: " + "; ".join(changed))
    return lines
