"""The one least-recently-used cache of the project, bounded by item count and bytes.

Decoded panoramas (:class:`facadex.panorama.decode.PanoramaCache`) and the per-worker caches
of the batch runner (:func:`facadex.pipeline.schedulers.worker_cache`) both keep their values
in a :class:`BoundedCache`.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Generic, TypeVar

from facadex.errors import InputError

V = TypeVar("V")

__all__ = ["BoundedCache"]


def _default_sizeof(value: object) -> int:
    nbytes = getattr(value, "nbytes", None)
    return int(nbytes) if isinstance(nbytes, int) else 0


class BoundedCache(Generic[V]):
    """A thread-safe least-recently-used cache bounded by item count and, optionally, bytes.

    Parameters
    ----------
    max_items
        Most entries kept (≥ 1); ``None`` for no count bound (then give ``max_bytes``).
    max_bytes
        Most total size kept, measured by ``sizeof``; ``None`` for no byte bound. An
        entry larger than ``max_bytes`` on its own is returned but not kept.
    sizeof
        Size of one value in bytes; by default ``value.nbytes`` when it has one (numpy
        arrays), else 0.

    Every :meth:`get` and :meth:`get_or_create` counts one hit or one miss.

    Examples
    --------
    >>> cache = BoundedCache(max_items=2)
    >>> cache.get_or_create("a", lambda: 1), cache.get_or_create("b", lambda: 2)
    (1, 2)
    >>> cache.get_or_create("a", lambda: -1)  # hit: the factory is not called
    1
    >>> _ = cache.get_or_create("c", lambda: 3)  # evicts "b", the least recently used
    >>> sorted(cache.keys()), cache.hits, cache.misses, cache.evictions
    (['a', 'c'], 1, 3, 1)
    """

    def __init__(
        self,
        max_items: int | None,
        *,
        max_bytes: int | None = None,
        sizeof: Callable[[V], int] | None = None,
    ) -> None:
        if max_items is None and max_bytes is None:
            raise InputError("a BoundedCache needs max_items, max_bytes or both")
        if max_items is not None and int(max_items) < 1:
            raise InputError(f"BoundedCache max_items must be >= 1, got {max_items}")
        if max_bytes is not None and int(max_bytes) < 0:
            raise InputError(f"BoundedCache max_bytes must be >= 0, got {max_bytes}")
        self.max_items = None if max_items is None else int(max_items)
        self.max_bytes = None if max_bytes is None else int(max_bytes)
        self._sizeof = sizeof or _default_sizeof
        self._data: OrderedDict[Hashable, tuple[V, int]] = OrderedDict()
        self._inflight: dict[Hashable, threading.Event] = {}
        self._lock = threading.Lock()
        self.nbytes = 0
        self.hits = 0
        self.misses = 0
        self.evictions = 0

    def __len__(self) -> int:
        return len(self._data)

    def __contains__(self, key: Hashable) -> bool:
        return key in self._data

    def keys(self) -> list[Hashable]:
        """The keys, least recently used first."""
        with self._lock:
            return list(self._data)

    def _lookup(self, key: Hashable) -> tuple[V, int] | None:
        """The entry, marked recently used and counted as a hit; None (not counted) if absent.

        Call with the lock held."""
        entry = self._data.get(key)
        if entry is not None:
            self._data.move_to_end(key)
            self.hits += 1
        return entry

    def get(self, key: Hashable, default: V | None = None) -> V | None:
        """The cached value (marking it recently used), or ``default``."""
        with self._lock:
            entry = self._lookup(key)
            if entry is None:
                self.misses += 1
                return default
            return entry[0]

    def put(self, key: Hashable, value: V) -> None:
        """Store ``value``, evicting least recently used entries to respect the bounds."""
        size = int(self._sizeof(value))
        with self._lock:
            old = self._data.pop(key, None)
            if old is not None:
                self.nbytes -= old[1]
            if self.max_bytes is not None and size > self.max_bytes:
                return
            self._data[key] = (value, size)
            self.nbytes += size
            while (self.max_items is not None and len(self._data) > self.max_items) or (
                self.max_bytes is not None and self.nbytes > self.max_bytes
            ):
                _, (_, evicted_size) = self._data.popitem(last=False)
                self.nbytes -= evicted_size
                self.evictions += 1

    def get_or_create(self, key: Hashable, factory: Callable[[], V]) -> V:
        """The cached value, or ``factory()`` stored and returned.

        The factory runs outside the lock, once per key even when several threads miss the
        same key at the same time: the others wait for it and count a hit. When it raises,
        or its value is too large to keep, a waiting thread builds the value itself.
        """
        while True:
            with self._lock:
                entry = self._lookup(key)
                if entry is not None:
                    return entry[0]
                event = self._inflight.get(key)
                if event is None:
                    self.misses += 1
                    event = self._inflight[key] = threading.Event()
                    break
            event.wait()
            with self._lock:  # the builder is done: take its value, or build it ourselves
                entry = self._lookup(key)
                if entry is not None:
                    return entry[0]
                if key not in self._inflight:
                    self.misses += 1
                    event = self._inflight[key] = threading.Event()
                    break
        try:
            value = factory()
            self.put(key, value)
            return value
        finally:
            with self._lock:
                self._inflight.pop(key, None)
            event.set()

    def clear(self) -> None:
        """Drop every entry (the counters stay)."""
        with self._lock:
            self._data.clear()
            self.nbytes = 0
