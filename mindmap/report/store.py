"""runs.csv: one row per finished run (task, variant, seed), read, validated and written safely.

The file holds at most one row per run key: appending a run whose key is already there replaces the old row, so
a failed run that a resumed sweep retries is overwritten by its new outcome, and `finished_keys` (status "ok"
only) tells the sweep what to skip. Every write goes through a temporary file, fsync and os.replace under a lock,
so a kill at any moment leaves either the old or the new complete CSV. Success rates are fractions in [0, 1].
"""
from __future__ import annotations

import contextlib
import csv
import subprocess
from pathlib import Path

from mindmap.atomic import atomic_write_text, csv_text
from mindmap.errors import UsageError
from mindmap.locks import exclusive_lock

# device: where the run trained ("cpu", "cuda:0 (card)"), with ", eval on ..." when it evaluated elsewhere;
# world_size: its training processes; eval_workers: its simulator processes at evaluation
COLUMNS = ("task", "variant", "seed", "split", "episodes", "successes", "success_rate", "train_time_s",
           "eval_time_s", "config_hash", "git_commit", "status", "error", "device", "world_size", "eval_workers")
RUNTIME_DEFAULTS = {"device": "cpu", "world_size": 1, "eval_workers": 1}  # every run before they were recorded
# the headers of files written before a column existed -> what their rows held (splits came first, then devices)
OLDER_HEADERS = {tuple(c for c in COLUMNS if c not in RUNTIME_DEFAULTS): RUNTIME_DEFAULTS,
                 tuple(c for c in COLUMNS if c not in RUNTIME_DEFAULTS and c != "split"): dict(RUNTIME_DEFAULTS,
                                                                                             split="test")}
STATUSES = ("ok", "failed")
SPLITS = ("test", "dev")  # eval.split: the episodes a row was evaluated on
INT_COLUMNS = ("seed", "episodes", "successes", "world_size", "eval_workers")
FLOAT_COLUMNS = ("success_rate", "train_time_s", "eval_time_s")
# numbers a failed run may not have; an ok run must have all of them
OPTIONAL_FOR_FAILED = ("episodes", "successes", "success_rate", "train_time_s", "eval_time_s", "world_size",
                       "eval_workers")

RunKey = tuple  # (task, variant, seed)


# ---------------------------------------------------------------- rows

def run_row(task: str, variant: str, seed: int, *, split: str = "test", episodes: int | None = None,
            successes: int | None = None, train_time_s: float | None = None, eval_time_s: float | None = None,
            config_hash: str = "", git_commit: str = "", error: str | BaseException | None = None,
            device: str = "cpu", world_size: int = 1, eval_workers: int = 1) -> dict:
    """A complete runs.csv row; status is "failed" when `error` is given, success_rate is computed."""
    rate = successes / episodes if episodes and successes is not None else None
    if error is not None and not isinstance(error, str):
        error = f"{type(error).__name__}: {error}"
    return {"task": task, "variant": variant, "seed": seed, "split": split, "episodes": episodes,
            "successes": successes, "success_rate": rate, "train_time_s": train_time_s, "eval_time_s": eval_time_s,
            "config_hash": config_hash, "git_commit": git_commit,
            "status": "failed" if error is not None else "ok", "error": error or "", "device": device,
            "world_size": world_size, "eval_workers": eval_workers}


def git_commit(cwd: str | Path | None = None) -> str:
    """Short hash of HEAD with "-dirty" when tracked files outside results/ have changes (the rows a sweep
    writes there do not make the code dirty); "unknown" outside a git checkout."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=cwd, capture_output=True,
                              text=True, timeout=10)
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ":/",
                                ":(top,exclude)results"], cwd=cwd,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return head.stdout.strip() + ("-dirty" if dirty else "")
    except (OSError, subprocess.TimeoutExpired):
        return "unknown"


def run_key(row: dict) -> RunKey:
    return (row["task"], row["variant"], int(row["seed"]))


def validate_row(row: dict) -> dict:
    """Check columns and values of one row; return it typed. ValueError says what is wrong and what is allowed."""
    unknown = sorted(set(row) - set(COLUMNS))
    missing = [c for c in COLUMNS if c not in row]
    if unknown or missing:
        parts = [f"unknown columns {unknown}"] if unknown else []
        parts += [f"missing columns {missing}"] if missing else []
        raise ValueError(f"runs.csv row: {'; '.join(parts)}; allowed columns: {', '.join(COLUMNS)}")
    typed = {c: _parse(c, row[c]) for c in COLUMNS}
    if typed["status"] not in STATUSES:
        raise ValueError(f"runs.csv row: status {typed['status']!r}; allowed: {', '.join(STATUSES)}")
    for name in ("task", "variant"):
        if not typed[name]:
            raise ValueError(f"runs.csv row: {name} is empty; expected a name")
    if typed["seed"] is None:
        raise ValueError("runs.csv row: seed is empty; expected an integer")
    if typed["split"] not in SPLITS:
        raise ValueError(f"runs.csv row: split {typed['split']!r}; allowed: {', '.join(SPLITS)}")
    if typed["status"] == "ok":
        _check_ok_row(typed)
    elif not typed["error"]:
        raise ValueError("runs.csv row: a failed run needs a non-empty error message")
    return typed


def _check_ok_row(row: dict) -> None:
    empty = [c for c in OPTIONAL_FOR_FAILED if row[c] is None]
    if empty:
        raise ValueError(f"runs.csv row: status ok but {empty} empty; an ok run needs all of them")
    if row["error"]:
        raise ValueError(f"runs.csv row: status ok but error is {row['error']!r}; it must be empty when ok")
    if not 0 <= row["successes"] <= row["episodes"] or row["episodes"] == 0:
        raise ValueError(f"runs.csv row: successes={row['successes']}, episodes={row['episodes']}; "
                         "expected 0 <= successes <= episodes and episodes > 0")
    if abs(row["success_rate"] - row["successes"] / row["episodes"]) > 1e-6:
        raise ValueError(f"runs.csv row: success_rate={row['success_rate']} but successes/episodes="
                         f"{row['successes'] / row['episodes']:.6f}")


def _parse(column: str, value):
    """CSV text (or a Python value) -> typed value; empty text -> None for numbers."""
    if column in INT_COLUMNS or column in FLOAT_COLUMNS:
        if value is None or (isinstance(value, str) and not value.strip()):
            return None
        try:
            number = float(value)
        except (TypeError, ValueError):
            kind = "an integer" if column in INT_COLUMNS else "a number"
            raise ValueError(f"runs.csv row: {column}={value!r}; expected {kind} or empty") from None
        if column in INT_COLUMNS:
            if number != int(number):
                raise ValueError(f"runs.csv row: {column}={value!r}; expected an integer")
            return int(number)
        return number
    return "" if value is None else str(value)


def _format(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(round(value, 6))  # round: times and rates need no more, and the CSV stays readable
    return str(value)


# ---------------------------------------------------------------- the CSV file

def read_runs(csv_path: str | Path) -> list[dict]:
    """All rows of runs.csv, typed (ints, floats, None for empty numbers); [] when the file does not exist."""
    path = Path(csv_path)
    if not path.exists():
        return []
    with open(path, newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        if reader.fieldnames is None:
            return []
        header = tuple(reader.fieldnames)
        if header != COLUMNS and header not in OLDER_HEADERS:
            raise ValueError(f"{path}: header {reader.fieldnames} is not the runs.csv schema {list(COLUMNS)}")
        rows = []
        for line, row in enumerate(reader, start=2):
            try:
                rows.append(validate_row(dict(row, **OLDER_HEADERS.get(header, {}))))
            except ValueError as err:
                raise ValueError(f"{path}:{line}: {err}") from None
    return rows


def finished_keys(csv_path: str | Path) -> dict[RunKey, str]:
    """{(task, variant, seed): config hash} of every status-ok row: a resumed sweep skips these and retries
    failed ones."""
    return {run_key(r): r["config_hash"] for r in read_runs(csv_path) if r["status"] == "ok"}


def append_run(csv_path: str | Path, row: dict) -> dict:
    """Add one run to runs.csv atomically (a row with the same key is replaced, unless it is a finished run of
    another config hash: UsageError); return the typed row.

    Reads the existing rows, writes all of them plus the new one to a temporary file in the same
    directory, fsyncs it and os.replace()s it over the CSV, so readers and a kill at any moment see
    either the old or the new complete file. An advisory lock serialises concurrent writers.
    """
    new = validate_row(row)
    path = Path(csv_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with _locked(path) as exclusive:
        if exclusive:  # without the lock a live writer's tmp file might be among them
            _remove_stale_tmp(path)
        rows = read_runs(path)
        for r in rows:  # e.g. two sweeps with different --set writing into one directory at once
            if run_key(r) == run_key(new) and r["status"] == "ok" and r["config_hash"] and new["config_hash"] \
                    and r["config_hash"] != new["config_hash"]:
                raise UsageError(f"{path} already has {r['task']} {r['variant']} seed={r['seed']} from another config "
                                 f"(hash {r['config_hash']}, this run's {new['config_hash']}), written since this "
                                 "sweep started; this run's row is not written: rerun it with another --out (its "
                                 "stages are cached)")
        rows = [r for r in rows if run_key(r) != run_key(new)]
        rows.append(new)
        atomic_write_text(path, _csv_text(rows))
    return new


def remove_runs(csv_path: str | Path, keys: set[RunKey]) -> None:
    """Drop the rows with these (task, variant, seed) keys from runs.csv, atomically, under append_run's lock."""
    path = Path(csv_path)
    with _locked(path):
        atomic_write_text(path, _csv_text([r for r in read_runs(path) if run_key(r) not in keys]))


def _remove_stale_tmp(path: Path) -> None:
    """Delete tmp files of writers killed before their os.replace (safe: we hold the lock)."""
    for tmp in path.parent.glob(f".{path.name}.*.tmp"):
        with contextlib.suppress(OSError):
            tmp.unlink()


def _csv_text(rows: list[dict]) -> str:
    return csv_text(COLUMNS, ({c: _format(row[c]) for c in COLUMNS} for row in rows))


def _locked(path: Path):
    """Exclusive lock on `.<csv>.lock` so concurrent writers never drop each other's rows (the sweep
    driver is normally the only writer)."""
    return exclusive_lock(path.with_name(f".{path.name}.lock"))
