"""Backends (serial, process pool, Dask), bounded in-flight work, per-worker state."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from facadex.cache import BoundedCache
from facadex.errors import InputError
from facadex.pipeline.schedulers import (
    SHIP_WITH_ITEM_BYTES,
    DaskBackend,
    MissingDependencyError,
    ProcessPoolBackend,
    SchedulerError,
    SerialBackend,
    WorkerInitError,
    WorkerLostError,
    default_workers,
    ensure_worker_initialised,
    make_backend,
    worker_cache,
    worker_state,
)

# a LocalCluster's HTTP server moves off a busy port 8787 with a warning: harmless here
pytestmark = pytest.mark.filterwarnings("ignore:Port \\d+ is already in use:UserWarning")

# ------------------------------------------------------------- picklable toy functions


def square_or_raise(x: int) -> int:
    if x % 7 == 3:
        raise ValueError(f"no square for {x}")
    return x * x


def die_on_13(x: int) -> int:
    if x == 13:
        os._exit(3)  # a worker killed mid-task (OOM killer, segfault)
    return x + 1000


def pid_of_worker(_x: int) -> int:
    time.sleep(0.02)  # long enough that both workers take items
    return os.getpid()


def has_module_and_pid(name: str) -> tuple[bool, int]:
    time.sleep(0.02)
    return name in sys.modules, os.getpid()


class BigFunction:
    """A function whose pickle is larger than what travels with every item."""

    def __init__(self) -> None:
        self.table = np.arange(10_000, dtype=np.float64)  # 80 kB

    def __call__(self, x: int):
        return os.getpid(), float(self.table[x])


class CountingSource:
    """An item iterator that records how far ahead of the consumer it was pulled."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.pulled = 0

    def __iter__(self):
        for i in range(self.n):
            self.pulled += 1
            yield i


def _collect_bounded(backend, fn, n, limit):
    source = CountingSource(n)
    seen, max_ahead = {}, 0
    for done in backend.map_unordered(fn, source):
        seen[done.item] = done
        max_ahead = max(max_ahead, source.pulled - len(seen) + 1)
    return seen, max_ahead


def _check_squares(seen, n):
    assert sorted(seen) == list(range(n))
    for i, done in seen.items():
        if i % 7 == 3:
            assert done.value is None
            assert isinstance(done.error, ValueError) and str(done.error) == f"no square for {i}"
        else:
            assert done.error is None and done.value == i * i


# ------------------------------------------------------------------------- backends


def test_serial_backend_runs_in_order_and_returns_errors():
    seen = list(SerialBackend().map_unordered(square_or_raise, range(10)))
    assert [d.item for d in seen] == list(range(10))
    _check_squares({d.item: d for d in seen}, 10)


def test_serial_backend_propagates_keyboard_interrupt():
    def interrupt(x):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        list(SerialBackend().map_unordered(interrupt, [1]))


def test_process_pool_bounded_and_correct():
    with ProcessPoolBackend(2, max_inflight=3) as backend:
        seen, max_ahead = _collect_bounded(backend, square_or_raise, 30, 3)
    _check_squares(seen, 30)
    assert 1 <= max_ahead <= 3


def test_process_pool_isolates_the_item_that_kills_its_worker():
    with ProcessPoolBackend(2, max_inflight=4) as backend:
        seen = {d.item: d for d in backend.map_unordered(die_on_13, range(20))}
        assert backend.restarts >= 1
    assert sorted(seen) == list(range(20))
    assert isinstance(seen[13].error, WorkerLostError)
    assert "worker process died" in str(seen[13].error)
    assert {i: d.value for i, d in seen.items() if i != 13} == {i: i + 1000 for i in range(20) if i != 13}


def test_process_pool_survives_a_pool_that_breaks_while_the_consumer_is_busy():
    # The worker dies while the caller is still handling an earlier result, so the next
    # submit meets an already-broken pool (the race CI once hit): nothing may be lost.
    seen = {}
    with ProcessPoolBackend(2, max_inflight=2) as backend:
        for done in backend.map_unordered(die_on_13, range(20)):
            seen[done.item] = done
            time.sleep(0.05)
        assert backend.restarts >= 1
    assert sorted(seen) == list(range(20))
    assert isinstance(seen[13].error, WorkerLostError)
    assert {i: d.value for i, d in seen.items() if i != 13} == {i: i + 1000 for i in range(20) if i != 13}


@pytest.fixture(scope="module")
def dask_address():
    distributed = pytest.importorskip("distributed")
    import logging

    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None,
        silence_logs=logging.ERROR,
    )
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()


def test_dask_backend_bounded_and_correct(dask_address):
    with DaskBackend(dask_address, max_inflight=3) as backend:
        seen, max_ahead = _collect_bounded(backend, square_or_raise, 25, 3)
        assert backend.workers == 2
        assert backend.describe() == f"dask {dask_address} (2 threads)"
    _check_squares(seen, 25)
    assert 1 <= max_ahead <= 3


def test_dask_default_inflight_is_four_per_thread(dask_address):
    with DaskBackend(dask_address) as backend:
        seen, max_ahead = _collect_bounded(backend, square_or_raise, 40, 8)
    _check_squares(seen, 40)
    assert 1 <= max_ahead <= 8


def test_dask_bad_addresses():
    with pytest.raises(InputError, match="neither a Dask address"):
        DaskBackend("localhost:8786")
    pytest.importorskip("distributed")
    backend = DaskBackend("tcp://127.0.0.1:9", timeout_s=1.0)
    with pytest.raises(SchedulerError, match=r"cannot reach the Dask scheduler at tcp://127.0.0.1:9"):
        list(backend.map_unordered(square_or_raise, [1]))


def test_missing_dask_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    backend = make_backend(2, "local-dask")
    with pytest.raises(MissingDependencyError, match=r"pip install 'facadex\[dask\]'"):
        list(backend.map_unordered(square_or_raise, [1]))


def test_make_backend_choices_and_validation():
    assert isinstance(make_backend(1), SerialBackend)
    pool = make_backend(3, max_inflight=5)
    assert isinstance(pool, ProcessPoolBackend) and pool.workers == 3 and pool.max_inflight == 5
    assert make_backend(2).max_inflight == 8
    assert pool.start_method in {"forkserver", "spawn"}
    assert isinstance(make_backend(1, "tcp://10.0.0.1:8786"), DaskBackend)
    with pytest.raises(InputError, match="workers must be >= 1"):
        make_backend(0)


# --------------------------------------------------------------------- worker state


def test_bounded_cache_lru_order_and_counters():
    cache = BoundedCache(max_items=3)
    calls = []

    def make(k):
        calls.append(k)
        return k.upper()

    for key in ["a", "b", "c", "a", "d", "b", "a"]:
        assert cache.get_or_create(key, lambda k=key: make(k)) == key.upper()
    # "b" was evicted by "d" (a was refreshed), then rebuilt, evicting "c"
    assert calls == ["a", "b", "c", "d", "b"]
    assert cache.keys() == ["d", "b", "a"]
    assert (cache.hits, cache.misses, cache.evictions) == (2, 5, 2)
    assert cache.get("c") is None and cache.get("d") == "D"


def test_bounded_cache_byte_bound_with_arrays():
    cache = BoundedCache(max_items=100, max_bytes=3_000)
    for i in range(5):
        cache.put(i, np.zeros(1_000, dtype=np.uint8))  # 1000 bytes each
    assert cache.keys() == [2, 3, 4] and cache.nbytes == 3_000
    cache.put("huge", np.zeros(5_000, dtype=np.uint8))  # larger than the bound: not kept
    assert "huge" not in cache and cache.nbytes == 3_000
    cache.put(3, np.zeros(2_000, dtype=np.uint8))  # replacing an entry re-counts its size
    assert cache.keys() == [4, 3] and cache.nbytes == 3_000  # 2 evicted: 1000 + 2000
    cache.put(5, np.zeros(1_500, dtype=np.uint8))
    assert cache.keys() == [5] and cache.nbytes == 1_500  # 4 then 3 evicted, oldest first
    cache.clear()
    assert len(cache) == 0 and cache.nbytes == 0
    with pytest.raises(InputError):
        BoundedCache(0)


def test_bounded_cache_is_thread_safe():
    cache = BoundedCache(max_items=8, sizeof=lambda v: 10)
    rng = np.random.default_rng(3)
    keys = rng.integers(0, 20, size=(4, 2_000))

    def hammer(row):
        for k in row:
            assert cache.get_or_create(int(k), lambda k=k: int(k) * 2) == int(k) * 2

    threads = [threading.Thread(target=hammer, args=(row,)) for row in keys]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(cache) == 8 and cache.nbytes == 80
    assert cache.hits + cache.misses == keys.size


def test_worker_cache_is_named_and_shared():
    try:
        c = worker_cache("test-panoramas", max_items=2, max_bytes=10)
        assert worker_cache("test-panoramas", max_items=50) is c and c.max_bytes == 10
        worker_state()["not-a-cache"] = 1
        with pytest.raises(InputError, match="not a cache"):
            worker_cache("not-a-cache", max_items=1)
    finally:
        worker_state().pop("test-panoramas", None)
        worker_state().pop("not-a-cache", None)


def test_worker_init_runs_once_and_failure_is_remembered():
    calls = []
    ensure_worker_initialised("test-key-ok", lambda: calls.append(1))
    ensure_worker_initialised("test-key-ok", lambda: calls.append(1))
    assert calls == [1]

    def bad():
        calls.append("bad")
        raise FileNotFoundError("model.onnx")

    for _ in range(2):
        with pytest.raises(WorkerInitError, match="worker initialisation failed: FileNotFoundError: model.onnx"):
            ensure_worker_initialised("test-key-bad", bad)
    assert calls == [1, "bad"]
    ensure_worker_initialised("any", None)  # no initialiser: nothing to do


def test_a_pool_serves_several_calls_on_the_same_processes():
    """Small functions travel with each item: the preparation's pose fits and then the
    buildings run on the same worker processes (their caches kept); a large function gets
    a pool of its own, and the results are right either way."""
    with ProcessPoolBackend(2) as pool:
        first = {c.value for c in pool.map_unordered(pid_of_worker, range(8))}
        second = {c.value for c in pool.map_unordered(pid_of_worker, range(8))}
        assert first == second and len(first) == 2 and os.getpid() not in first
        big = BigFunction()
        assert len(__import__("pickle").dumps(big)) > SHIP_WITH_ITEM_BYTES
        out = sorted((c.item, c.value[1]) for c in pool.map_unordered(big, range(5)))
        assert out == [(i, float(i)) for i in range(5)]
        assert {c.value[0] for c in pool.map_unordered(big, range(4))}.isdisjoint(first)
        # and a small one after the large one gets a shared pool again
        assert len({c.value for c in pool.map_unordered(pid_of_worker, range(8))}) == 2


@pytest.mark.parametrize("method", ["forkserver", "spawn"])
def test_a_started_pool_has_its_workers_up_with_the_preload_imported(method):
    """start() starts every worker with the preload imported (a module nobody else here
    imports; a missing one is skipped): by the forkserver that forks them, or (spawn, or a
    forkserver already running without it) by each worker as it starts. The first call
    runs on those processes."""
    if method not in __import__("multiprocessing").get_all_start_methods():
        pytest.skip(f"no {method} start method here")
    assert "wave" not in sys.modules
    with ProcessPoolBackend(2, start_method=method, preload=("wave", "facadex.no_such_module")) as pool:
        pool.start()
        executor = pool._executor
        pool.start()  # idempotent
        out = [c.value for c in pool.map_unordered(has_module_and_pid, ["wave"] * 8)]
        assert pool._executor is executor  # the call ran on the started pool
        assert all(loaded for loaded, _ in out)
        assert {pid for _, pid in out} == set(executor._processes) and len(executor._processes) == 2
    assert make_backend(2, preload=("wave",)).preload == ("wave",)
    # fresh interpreters without a preload: the module is not there
    with ProcessPoolBackend(2, start_method="spawn") as pool:
        assert not any(c.value[0] for c in pool.map_unordered(has_module_and_pid, ["wave"] * 4))


def test_default_workers_is_the_affinity():
    expected = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    assert default_workers() == expected >= 1


@pytest.mark.skipif(sys.platform == "win32", reason="no forkserver on Windows")
def test_the_forkserver_preload_keeps_the_applications_and_is_left_alone_once_it_runs():
    # in a fresh interpreter: the preload is process-wide state
    code = """
import multiprocessing
from multiprocessing import forkserver
from facadex.pipeline.schedulers import add_forkserver_preload
multiprocessing.set_forkserver_preload(["json"])        # the application's own
assert add_forkserver_preload(("wave", "json")) is True
assert forkserver._forkserver._preload_modules == ["json", "wave"], forkserver._forkserver._preload_modules
forkserver.ensure_running()                               # now it runs: a new preload would be ignored
assert add_forkserver_preload(("csv",)) is False
assert forkserver._forkserver._preload_modules == ["json", "wave"]
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr[-2000:]


def opencv_threads(_item) -> int:
    import cv2

    return cv2.getNumThreads()


def test_a_pool_or_dask_worker_runs_opencv_on_one_thread_and_the_run_keeps_its_own():
    pytest.importorskip("distributed")
    # in a fresh interpreter: the run's own OpenCV pool (one thread per core, or what
    # OPENCV_FOR_THREADS_NUM says) is left alone, every worker process's is one thread,
    # and an in-process cluster (its workers are threads of the run) leaves the run's alone
    code = textwrap.dedent("""
        import json, cv2
        from facadex.pipeline.schedulers import DaskBackend, ProcessPoolBackend
        from tests.pipeline.test_schedulers import opencv_threads
        if __name__ == "__main__":
            own = cv2.getNumThreads()
            with ProcessPoolBackend(2) as pool:
                in_pool = sorted({c.value for c in pool.map_unordered(opencv_threads, range(6))})
            with DaskBackend("local-dask", workers=1) as dask:
                on_dask = sorted({c.value for c in dask.map_unordered(opencv_threads, range(3))})
            with DaskBackend("local-dask", workers=1, processes=False) as dask:  # threads of this process
                in_process = sorted({c.value for c in dask.map_unordered(opencv_threads, range(3))})
            print(json.dumps([own, in_pool, on_dask, in_process, cv2.getNumThreads()]))
        """)
    env = {**os.environ, "OPENCV_FOR_THREADS_NUM": "3"}
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300,
                          cwd=Path(__file__).resolve().parents[2])
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == [3, [1], [1], [3], 3]
