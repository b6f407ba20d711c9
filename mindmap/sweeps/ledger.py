"""Submitted cluster jobs of a results directory: <out>/submitted/<run>.json, one per run whose row is not yet in
runs.csv. Written as a run's job is submitted and removed once its row is written, so a sweep driver that went
away loses nothing: `python -m mindmap.sweep collect --out DIR`, or the same sweep command again, finds the jobs
by their ids instead of submitting them twice."""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

from mindmap.atomic import atomic_write_text

LEDGER_DIR = "submitted"


@dataclass(frozen=True)
class Submission:
    """One submitted run: its job, where submitit keeps that job's files, and what collecting it needs."""
    run: str  # <task>-<variant>-s<seed>-<eval hash>, as its episodes directory is named
    job_id: str
    folder: str  # submitit's folder (absolute)
    config: str  # the run's config JSON
    cache: str  # the stage cache the job writes (absolute)


def record(out: Path, submission: Submission) -> None:
    directory = Path(out) / LEDGER_DIR
    directory.mkdir(parents=True, exist_ok=True)
    atomic_write_text(directory / f"{submission.run}.json", json.dumps(asdict(submission), indent=2))


def submissions(out: Path) -> list[Submission]:
    """Every run of `out` submitted and not yet collected, oldest first."""
    paths = sorted((Path(out) / LEDGER_DIR).glob("*.json"), key=lambda p: p.stat().st_mtime)
    entries = [json.loads(path.read_text()) for path in paths]
    entries = [{k: v for k, v in e.items() if k != "sweep"} for e in entries]  # a field written until 2026-12-24
    return [Submission(**e) for e in entries]


def forget(out: Path, run: str) -> None:
    """Called once the run's row is in runs.csv."""
    (Path(out) / LEDGER_DIR / f"{run}.json").unlink(missing_ok=True)
