"""mindmap.locks: exclusive across processes, heartbeats keep a long hold alive, a killed holder's lock is broken."""
from __future__ import annotations

import errno
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mindmap import locks
from mindmap.locks import exclusive_lock

ROOT = Path(__file__).resolve().parents[1]
FAST = {"heartbeat_s": 0.2, "stale_s": 1.0}  # the tests' timings; the defaults are 15 s and 120 s

WORKER = """
import os, random, sys, time
from pathlib import Path
from mindmap.locks import exclusive_lock

mode, lock, log = sys.argv[1], sys.argv[2], Path(sys.argv[3])

def write(line):
    with open(log, "a") as f:
        f.write(f"{line} {os.getpid()}\\n")

if mode == "contend":  # say it is ready, wait for the go file, then take the lock n times, holding it a few ms
    (log.parent / f"ready-{os.getpid()}").touch()
    while not (log.parent / "go").exists():
        time.sleep(0.005)
    for _ in range(int(sys.argv[4])):
        with exclusive_lock(lock, heartbeat_s=0.2, stale_s=1.0):
            write("enter")
            time.sleep(0.003)
            write("exit")
        time.sleep(random.uniform(0.01, 0.03))  # mostly free when the other one polls
else:  # "hold": take the lock, say so, hold it for argv[4] seconds
    with exclusive_lock(lock, heartbeat_s=0.2, stale_s=1.0):
        write("enter")
        time.sleep(float(sys.argv[4]))
        write("exit")
"""


def _worker(tmp_path: Path, mode: str, arg, log: Path) -> subprocess.Popen:
    script = tmp_path / "worker.py"
    script.write_text(WORKER)
    return subprocess.Popen([sys.executable, str(script), mode, str(tmp_path / "x.lock"), str(log), str(arg)],
                            cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})


def _wait_for(predicate, timeout_s: float = 10.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


@pytest.fixture
def deadline():
    """Fail a test whose in-process wait for a lock hangs (SIGALRM interrupts the waiter's sleep) after 10 s."""
    def expired(signum, frame):
        raise TimeoutError("still waiting for the lock after 10 s")

    previous = signal.signal(signal.SIGALRM, expired)
    signal.setitimer(signal.ITIMER_REAL, 10.0)
    yield
    signal.setitimer(signal.ITIMER_REAL, 0)
    signal.signal(signal.SIGALRM, previous)


def _lines(log: Path) -> list[tuple[str, str]]:
    return [tuple(line.split()) for line in log.read_text().splitlines()] if log.exists() else []


def test_two_processes_contending_never_overlap(tmp_path):
    n = 40
    log = tmp_path / "log"
    workers = [_worker(tmp_path, "contend", n, log) for _ in range(2)]
    _wait_for(lambda: len(list(tmp_path.glob("ready-*"))) == 2)  # both started: they run side by side
    (tmp_path / "go").touch()
    for worker in workers:
        assert worker.wait(timeout=30) == 0
    lines = _lines(log)
    assert len(lines) == 2 * 2 * n  # every iteration of both happened
    for enter, leave in zip(lines[::2], lines[1::2]):  # each enter is followed by the same process's exit
        assert enter[0] == "enter" and leave == ("exit", enter[1]), lines
    holders = [pid for _, pid in lines[::2]]
    assert sum(a != b for a, b in zip(holders, holders[1:])) >= 2  # they did contend, not run one after the other
    assert list(tmp_path.glob("x.lock*")) == []  # neither the lock file nor a unique file is left


def test_a_killed_holders_lock_is_broken_at_once_on_its_host(tmp_path, capfd, deadline):
    log = tmp_path / "log"
    holder = _worker(tmp_path, "hold", 60, log)
    _wait_for(lambda: _lines(log))
    holder.send_signal(signal.SIGKILL)
    holder.wait()
    lock = tmp_path / "x.lock"
    assert lock.exists()  # left behind, no longer heartbeating
    start = time.monotonic()
    with exclusive_lock(lock, **FAST) as held:
        waited = time.monotonic() - start
        assert held is True
    assert waited < FAST["stale_s"]  # its host is this one and its process is gone: no need to wait
    err = capfd.readouterr().err
    assert "breaking a stale lock, its process has exited" in err and f"pid {holder.pid}," in err
    assert not lock.exists()


def test_a_lock_of_another_host_that_stopped_changing_is_broken_after_stale_s(tmp_path, capfd, deadline):
    lock = tmp_path / "x.lock"
    lock.write_text("node17 4242 0123456789abcdef 2026-12-21T10:00:00+0000\n")  # a job lost with its node
    start = time.monotonic()
    with exclusive_lock(lock, **FAST):
        waited = time.monotonic() - start
    assert FAST["stale_s"] <= waited < FAST["stale_s"] + 3
    err = capfd.readouterr().err
    assert "breaking a stale lock, unchanged for" in err and "host node17, pid 4242" in err


def test_a_live_holder_outlasting_stale_s_is_not_broken(tmp_path, capfd, deadline):
    log = tmp_path / "log"
    holder = _worker(tmp_path, "hold", 2.5 * FAST["stale_s"], log)
    _wait_for(lambda: _lines(log))
    with exclusive_lock(tmp_path / "x.lock", **FAST):
        assert [line[0] for line in _lines(log)] == ["enter", "exit"]  # got it only once the holder let go
    assert holder.wait(timeout=10) == 0
    assert "stale" not in capfd.readouterr().err


def test_the_lock_file_is_removed_after_the_block_and_after_an_exception(tmp_path):
    lock = tmp_path / "x.lock"
    with exclusive_lock(lock) as held:
        assert held is True
        assert lock.read_text().split()[:2] == [socket.gethostname(), str(os.getpid())]
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(KeyError), exclusive_lock(lock):
        raise KeyError("inside")
    assert list(tmp_path.iterdir()) == []
    with exclusive_lock(lock):  # and it can be taken again at once
        pass


def test_breaking_puts_back_a_lock_taken_in_between(tmp_path):
    """A waiter that judged an old holder stale finds, once it has renamed the file aside, a fresh holder's lock
    (another waiter broke the old one and took it first): it must give that one back, not delete it."""
    lock = tmp_path / "x.lock"
    lock.write_text("node1 111 oldtoken 2024-01-01T00:00:00\n")
    stale = locks._look(lock)
    lock.unlink()
    lock.write_text("node2 222 newtoken 2024-01-01T00:05:00\n")
    locks._break(lock, stale, 120.0)
    assert lock.read_text().split()[2] == "newtoken"
    assert list(tmp_path.iterdir()) == [lock]
    locks._break(lock, locks._look(lock), 120.0)  # the one it judged stale is removed
    assert list(tmp_path.iterdir()) == []


def test_without_hard_links_it_falls_back_to_exclusive_create(tmp_path, monkeypatch):
    def no_link(src, dst):
        raise OSError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(os, "link", no_link)
    lock = tmp_path / "x.lock"
    with exclusive_lock(lock):
        assert not locks._create(lock, "someone else\n")  # held: a second taker is refused
        assert locks._token(lock.read_text()) != ""
    assert list(tmp_path.iterdir()) == []


def test_heartbeat_must_be_shorter_than_stale(tmp_path):
    with pytest.raises(ValueError), exclusive_lock(tmp_path / "x.lock", heartbeat_s=5, stale_s=5):
        pass


def test_an_empty_lock_file_left_by_the_flock_era_is_taken_in_seconds(tmp_path, capfd, deadline):
    lock = tmp_path / "stage.lock"
    lock.touch()  # what the flock-based locks left behind for every stage
    start = time.monotonic()
    with exclusive_lock(lock, heartbeat_s=0.2, stale_s=60):
        waited = time.monotonic() - start
    assert locks.EMPTY_STALE_S <= waited < locks.EMPTY_STALE_S + 2 and not lock.exists()
    assert "flock era" in capfd.readouterr().err
