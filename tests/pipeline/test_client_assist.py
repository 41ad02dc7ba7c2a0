"""The calling process taking items of a pool's map (pipeline/client_assist.py)."""

from __future__ import annotations

import threading
import time

from facadex.pipeline.client_assist import ClientWorker, SharedItems
from facadex.pipeline.schedulers import ProcessPoolBackend


def _square(x: int) -> int:
    if x == 7:
        raise ValueError("seven")
    return x * x


def test_shared_items_go_to_one_consumer_each():
    def slow_items(n):  # a generator, which two threads may not run at once
        for i in range(n):
            time.sleep(0)  # hands the GIL over mid-step
            yield i

    source = SharedItems(slow_items(2000))
    got: list[list[int]] = [[], [], []]
    errors: list[BaseException] = []

    def drain(k):
        try:
            for item in source:
                got[k].append(item)
        except BaseException as exc:  # noqa: BLE001 - the test's finding ("generator already executing")
            errors.append(exc)

    threads = [threading.Thread(target=drain, args=(k,)) for k in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    every = sorted(x for g in got for x in g)
    assert every == list(range(2000))


def test_a_client_worker_and_a_pool_run_every_item_once():
    source = SharedItems(range(40))
    with ProcessPoolBackend(2) as pool:
        worker = ClientWorker(_square, source)
        from_pool = list(pool.map_unordered(_square, source))
        from_here = worker.join()
    done = from_pool + from_here
    assert sorted(d.item for d in done) == list(range(40))
    for d in done:
        if d.item == 7:
            assert isinstance(d.error, ValueError) and d.value is None
        else:
            assert d.error is None and d.value == d.item * d.item


def test_a_stopped_client_worker_finishes_its_item_and_takes_no_more():
    go, started = threading.Event(), threading.Event()

    def slow(x):
        started.set()
        go.wait(10)
        return -x

    source = SharedItems(range(5))
    worker = ClientWorker(slow, source)
    assert started.wait(10)
    worker.stop()
    go.set()
    done = worker.join()
    assert [(d.item, d.value, d.error) for d in done] == [(0, 0, None)]
    assert list(source) == [1, 2, 3, 4]  # left for the pool


def test_a_client_worker_on_an_empty_source_completes_nothing():
    assert ClientWorker(_square, SharedItems([])).join() == []


def test_a_base_exception_is_kept_with_its_item_and_ends_the_thread():
    def exits(x):
        if x == 1:
            raise SystemExit(3)
        return x

    source = SharedItems(range(5))
    done = ClientWorker(exits, source).join()
    assert [(d.item, d.value) for d in done] == [(0, 0), (1, None)]
    assert isinstance(done[1].error, SystemExit) and done[1].error.code == 3
    assert list(source) == [2, 3, 4]  # left for the pool
