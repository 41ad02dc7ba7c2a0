"""The project's LRU cache: one build per key across threads, a byte bound alone."""

from __future__ import annotations

import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from facadex.cache import BoundedCache
from facadex.errors import InputError


def test_each_key_is_built_once_when_threads_miss_it_together():
    cache = BoundedCache(max_items=4)
    barrier = threading.Barrier(6)
    calls = []

    def build():
        calls.append(1)
        time.sleep(0.05)  # long enough for every thread to arrive while it builds
        return object()

    def work(_):
        barrier.wait()
        return cache.get_or_create("k", build)

    with ThreadPoolExecutor(6) as ex:
        out = list(ex.map(work, range(6)))
    assert len(calls) == 1 and all(o is out[0] for o in out)
    assert (cache.misses, cache.hits) == (1, 5)


def test_a_failed_build_is_retried_by_a_waiting_thread():
    cache = BoundedCache(max_items=4)
    started, attempts = threading.Event(), []

    def build():
        attempts.append(1)
        if len(attempts) == 1:
            started.set()
            time.sleep(0.05)
            raise OSError("first build fails")
        return 7

    with ThreadPoolExecutor(2) as ex:
        first = ex.submit(cache.get_or_create, "k", build)
        started.wait()
        second = ex.submit(cache.get_or_create, "k", build)
        with pytest.raises(OSError):
            first.result()
        assert second.result() == 7
    assert len(attempts) == 2 and cache.get("k") == 7


def test_a_byte_bound_alone_evicts_the_least_recently_used():
    cache = BoundedCache(None, max_bytes=2_500)
    for k in range(3):
        cache.put(k, np.zeros(1_000, np.uint8))
    assert cache.keys() == [1, 2] and cache.nbytes == 2_000 and cache.evictions == 1
    with pytest.raises(InputError, match="max_items, max_bytes or both"):
        BoundedCache(None)
