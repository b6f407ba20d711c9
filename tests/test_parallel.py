"""mindmap.parallel: the worker count setting, and results in item order from one process or several."""
import pytest

from mindmap.config import ConfigError
from mindmap.parallel import default_workers, episode_pool, in_order


def test_workers_from_the_environment(monkeypatch):
    monkeypatch.setenv("MINDMAP_WORKERS", "3")
    assert default_workers() == 3
    monkeypatch.delenv("MINDMAP_WORKERS")
    assert 1 <= default_workers() <= 4
    for bad in ("0", "two", "-1", "1.5"):
        monkeypatch.setenv("MINDMAP_WORKERS", bad)
        with pytest.raises(ConfigError, match="MINDMAP_WORKERS"):
            default_workers()


def test_one_worker_runs_only_what_is_consumed():
    calls = []
    results = in_order(episode_pool(1), lambda x: calls.append(x) or -x, range(100), workers=1)
    assert [next(results) for _ in range(3)] == [0, -1, -2] and calls == [0, 1, 2]  # nothing run ahead


def test_processes_yield_in_item_order():
    pool = episode_pool(2)
    try:
        assert list(in_order(pool, abs, range(0, -9, -1), workers=2)) == list(range(9))
    finally:
        pool.shutdown()
