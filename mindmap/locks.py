"""Exclusive file locks that hold on NFS and Lustre: a stage directory or runs.csv is written by one process at a time.

`with exclusive_lock(path):` makes the lock file `path` (one line: host, pid, random token, start time), runs the
block and removes the file: at most one holder at a time across the processes and hosts sharing the directory,
where flock(2) may be silently ignored. Why link(2): open(2) notes that O_EXCL is not supported on older NFS and
that portable programs should instead "create a unique file on the same filesystem (e.g., incorporating hostname
and PID), and use link(2) to make a link to the lockfile", the lock being taken if link returns 0 or the unique
file's link count is then 2. Where the filesystem has no hard links (EPERM/ENOTSUP: some FUSE mounts) the lock file
is made with O_CREAT|O_EXCL instead.

Heartbeat: while held, a daemon thread touches the file's mtime every `heartbeat_s` (default 15 s), so a build of
hours or days keeps its lock. Stale: a waiter polls (every 0.05 s, growing to 1 s) and breaks the lock once its
(mtime, owner line) has not changed for `stale_s` (default 120 s) on the waiter's own monotonic clock; the file's
mtime is never compared with a clock, since the file server's and the nodes' clocks differ. 120 s is 8 heartbeats,
more than NFS's attribute cache (acregmax, 60 s by default) plus a heartbeat. Breaking renames the file aside
(atomic); if it is still the one judged stale it is deleted, with a warning on stderr naming the dead holder, else
(another waiter broke it and took the lock first) it is put back. A holder stopped for longer than `stale_s`
(SIGSTOP, a suspended job) loses its lock to a waiter; its heartbeat then says so on stderr. Not re-entrant: taking
a lock this process already holds waits forever (its own heartbeat keeps it fresh). A holder killed between making
and removing its `<lock>.<host>.<pid>.<hex>` unique file leaves that file behind, harmless. An empty lock file
(no owner line: left by the flock(2) locks of versions before 2026-12-21, which never removed their files) is
broken after EMPTY_STALE_S instead, so an existing cache does not wait two minutes per stage. A lock whose holder
is a process of the waiter's own host that has exited (a job cancelled or requeued there) is broken at once.
"""
from __future__ import annotations

import contextlib
import errno
import os
import socket
import sys
import threading
import time
import uuid
from pathlib import Path

HEARTBEAT_S = 15.0
STALE_S = 120.0
EMPTY_STALE_S = 2.0  # a lock file is empty only for the instant between O_EXCL's create and its write
POLL_MIN_S, POLL_MAX_S = 0.05, 1.0
_NO_HARD_LINKS = {errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.ENOSYS}


@contextlib.contextmanager
def exclusive_lock(path: str | Path, *, heartbeat_s: float = HEARTBEAT_S, stale_s: float = STALE_S):
    """Hold the exclusive lock `path` while the block runs (waiting for, or breaking, another holder's); yields True."""
    if not 0 < heartbeat_s < stale_s:
        raise ValueError(f"need 0 < heartbeat_s < stale_s, got {heartbeat_s} and {stale_s}")
    path = Path(path)
    token = uuid.uuid4().hex
    _acquire(path, f"{socket.gethostname()} {os.getpid()} {token} {time.strftime('%Y-%m-%dT%H:%M:%S%z')}\n",
             stale_s)
    stop = threading.Event()
    beat = threading.Thread(target=_heartbeat, args=(path, token, heartbeat_s, stop), daemon=True,
                            name=f"heartbeat {path.name}")
    beat.start()
    try:
        yield True
    finally:
        stop.set()
        beat.join()
        state = _look(path)
        if state is not None and _token(state[1]) == token:  # not if broken and taken by another meanwhile
            with contextlib.suppress(FileNotFoundError):
                path.unlink()


def _acquire(path: Path, owner: str, stale_s: float) -> None:
    delay, seen, since = POLL_MIN_S, None, 0.0
    while not _create(path, owner):
        state = _look(path)
        if state is None:  # released since: try again at once
            continue
        now = time.monotonic()
        if state != seen:
            seen, since = state, now
            if _holder_is_gone(state[1]):  # a process of this host that has exited: no need to wait for stale_s
                _break(path, seen, 0.0)
                seen = None
                continue
        elif now - since >= (stale_s if seen[1] else min(stale_s, EMPTY_STALE_S)):
            _break(path, seen, now - since)
            seen = None
            continue
        time.sleep(delay)
        delay = min(2 * delay, POLL_MAX_S)


def _create(path: Path, text: str) -> bool:
    """Make the file `path` holding `text` unless one is there; whether this call made it."""
    unique = path.with_name(f"{path.name}.{socket.gethostname()}.{os.getpid()}.{uuid.uuid4().hex[:8]}")
    unique.write_text(text)  # complete before anyone can see it under `path`
    try:
        os.link(unique, path)
        return True
    except OSError as error:
        if os.stat(unique).st_nlink == 2:  # linked, but the reply was lost (NFS retransmission)
            return True
        if error.errno == errno.EEXIST:
            return False
        if error.errno in _NO_HARD_LINKS:
            return _create_exclusive(path, text)
        raise
    finally:
        with contextlib.suppress(FileNotFoundError):
            unique.unlink()


def _create_exclusive(path: Path, text: str) -> bool:
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    except FileExistsError:
        return False
    with os.fdopen(fd, "w") as file:  # a waiter reading it empty meanwhile sees a change once it is written
        file.write(text)
    return True


def _look(path: Path) -> tuple[int, str] | None:
    """(mtime_ns, owner line) of a lock file, None if there is none. Opening it makes NFS revalidate its attributes."""
    try:
        with open(path, errors="replace") as file:
            return os.fstat(file.fileno()).st_mtime_ns, file.read()
    except FileNotFoundError:
        return None


def _holder_is_gone(owner: str) -> bool:
    """Whether the owner line names a process of this host that no longer exists (killed, cancelled, requeued)."""
    fields = owner.split()
    if len(fields) < 2 or fields[0] != socket.gethostname() or not fields[1].isdigit():
        return False
    try:
        os.kill(int(fields[1]), 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # alive, another user's
        return False
    return False


def _token(owner: str) -> str:
    fields = owner.split()
    return fields[2] if len(fields) > 2 else ""


def _describe(owner: str) -> str:
    fields = owner.split()
    if not fields:
        return "no owner recorded: a lock file of the flock era"
    return f"host {fields[0]}, pid {fields[1]}, since {fields[3]}" if len(fields) > 3 else repr(owner)


def _break(path: Path, stale: tuple[int, str], idle_s: float) -> None:
    """Remove the lock file if it is still the one seen unchanged for stale_s; put back one taken meanwhile."""
    aside = path.with_name(f"{path.name}.stale.{socket.gethostname()}.{os.getpid()}.{uuid.uuid4().hex[:8]}")
    try:
        os.rename(path, aside)
    except FileNotFoundError:  # released, or broken by another waiter
        return
    try:
        state = _look(aside)
        if state == stale:
            reason = f"unchanged for {idle_s:.0f} s" if idle_s else "its process has exited"
            _warn(f"{path}: breaking a stale lock, {reason}; its holder ({_describe(stale[1])}) is presumed dead")
        elif state is not None:  # another waiter broke it and took a fresh lock, or the holder came back
            _create(path, state[1])
    finally:
        with contextlib.suppress(FileNotFoundError):
            aside.unlink()


def _heartbeat(path: Path, token: str, every_s: float, stop: threading.Event) -> None:
    while not stop.wait(every_s):
        state = _look(path)
        if state is None or _token(state[1]) != token:
            _warn(f"{path}: this process's lock was broken as stale (no heartbeat for stale_s: was it stopped?); "
                  "another process may be writing beside it")
            return
        with contextlib.suppress(FileNotFoundError):
            os.utime(path)


def _warn(message: str) -> None:
    """On stderr at any verbosity (mindmap.console.info is silent with -q)."""
    print(f"warning: {message}", file=sys.stderr, flush=True)
