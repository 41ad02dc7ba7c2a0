"""The calling process taking items of a map while a process pool starts.

A pool's workers need a second or more to come up (the forkserver imports the pipeline),
and the caller often has nothing to do meanwhile: the preparation's pose fits, for one,
wait for them with a core idle. :class:`ClientWorker` runs the same function in a
thread of this process on items drawn from the same :class:`SharedItems` that the pool's
``map_unordered`` draws from, until it is told to stop (when the pool's first result comes
back), so that every item runs exactly once, in one place or the other.

What runs here is not isolated: an item that kills its process kills the caller. The
worker is meant for the few items of the start-up window only, of work whose result does
not depend on where it runs.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from facadex.pipeline.schedulers import Completed


class SharedItems:
    """An iterator several consumers draw from, in threads: each item goes to one of them.

    >>> s = SharedItems("abc")
    >>> next(s), list(s)
    ('a', ['b', 'c'])
    """

    def __init__(self, items: Iterable[Any]):
        self._items = iter(items)
        self._lock = threading.Lock()

    def __iter__(self) -> Iterator[Any]:
        return self

    def __next__(self) -> Any:
        with self._lock:
            return next(self._items)


class ClientWorker:
    """Runs ``fn`` on items of ``source`` in a thread of this process until :meth:`stop`.

    Started on construction. Each item it takes it finishes (a stop is seen between
    items); :meth:`join` waits for the last and returns a :class:`Completed` per item, in
    the order they were taken, an ``Exception`` from ``fn`` kept as its ``error`` as a
    pool's ``map_unordered`` reports it. A ``BaseException`` (``SystemExit`` raised by a
    library, ``KeyboardInterrupt``) cannot reach the caller from a thread: it is kept as
    that item's ``error`` too, and the thread takes no further item.
    """

    def __init__(self, fn: Callable[[Any], Any], source: SharedItems):
        self._fn = fn
        self._source = source
        self._stop = threading.Event()
        self._done: list[Completed] = []
        self._thread = threading.Thread(target=self._run, name="facadex-client-worker", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                item = next(self._source)
            except StopIteration:
                return
            try:
                self._done.append(Completed(item, self._fn(item), None))
            except Exception as exc:  # noqa: BLE001 - reported with the item, as the pool does
                self._done.append(Completed(item, None, exc))
            except BaseException as exc:  # noqa: BLE001 - SystemExit from a library, an interrupt
                # a thread cannot pass it on to the caller: the item it took is reported
                # (not lost), and the thread takes no more (the pool takes the rest)
                self._done.append(Completed(item, None, exc))
                return

    def stop(self) -> None:
        """Take no further item (the one in hand is finished)."""
        self._stop.set()

    def join(self) -> list[Completed]:
        """Stop, wait for the item in hand, and return what this worker completed."""
        self.stop()
        self._thread.join()
        return list(self._done)
