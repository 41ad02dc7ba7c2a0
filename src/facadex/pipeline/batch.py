"""The batch runner: many buildings, one pure task each, a status per building.

:func:`run_batch` takes building ids and a ``work(building_id) -> TaskOutcome`` function and

* skips the ids a previous run finished (``resume``; failed ones are retried),
* runs the rest in-process (``workers=1``), in a local process pool (``workers>1``) or on
  Dask (``scheduler="tcp://HOST:PORT"`` or ``"local-dask"``),
* turns any exception from ``work`` into a ``"failed"`` outcome carrying the error text, and
  carries on,
* writes each outcome to the :class:`~facadex.pipeline.store.ResultStore` atomically the
  moment it arrives (a killed run loses nothing it finished),
* keeps only ids, statuses and reasons in memory (payloads go straight to the store),
* reports progress through a :class:`~facadex.pipeline.progress.ProgressReporter`.

``work`` must be picklable for the pool and Dask backends: a module-level function, a
``functools.partial`` of one, or an instance of a module-level class. Keep it small (paths
and options): heavy state (the city model, a detector) belongs in ``worker_init``, which
runs once per worker process before its first building, and in
:func:`~facadex.pipeline.schedulers.worker_state`.

Examples
--------
>>> import tempfile
>>> from facadex.pipeline.store import ResultStore
>>> def work(building_id):
...     if building_id == "b2":
...         return TaskOutcome.skipped(building_id, "no panorama within 40 m")
...     return TaskOutcome.done(building_id, {"openings": 3})
>>> with tempfile.TemporaryDirectory() as tmp:
...     summary = run_batch(["b1", "b2"], work, store=ResultStore(tmp))
...     again = run_batch(["b1", "b2", "b3"], work, store=ResultStore(tmp))
>>> summary.counts
{'done': 1, 'skipped': 1, 'failed': 0}
>>> again.processed, again.resumed, again.counts["done"]
(1, ('b1', 'b2'), 2)
"""

from __future__ import annotations

import json
import math
import time
import traceback
import uuid
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, NamedTuple, get_args

import numpy as np

from facadex.errors import InputError
from facadex.pipeline.schedulers import (
    WorkerInitError,
    ensure_worker_initialised,
    make_backend,
    worker_cache,
    worker_state,
)

if TYPE_CHECKING:
    from facadex.pipeline.progress import ProgressReporter
    from facadex.pipeline.schedulers import Backend
    from facadex.pipeline.store import ResultStore

__all__ = [
    "BatchSummary",
    "BuildingStatus",
    "STATUSES",
    "TaskOutcome",
    "call_work",
    "detached_json",
    "run_batch",
    "worker_cache",
    "worker_state",
]

BuildingStatus = Literal["done", "skipped", "failed"]
STATUSES: tuple[BuildingStatus, ...] = get_args(BuildingStatus)
OUTCOME_VERSION = 1
_TRACEBACK_LINES = 30


def _json_default(value: Any) -> Any:
    """Let numpy scalars and arrays into payloads (as plain numbers and lists)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (tuple, set, frozenset)):
        return list(value)
    raise TypeError(f"{type(value).__name__} is not JSON-serialisable")


@dataclass(frozen=True)
class TaskOutcome:
    """What happened to one building.

    Attributes
    ----------
    building_id
        The id as given to the batch.
    status
        ``"done"``, ``"skipped"`` (with the reason, e.g. ``"no panorama within 40 m"``) or
        ``"failed"`` (with the error text).
    reason
        Required (non-empty) for ``"skipped"`` and ``"failed"``; an optional note for
        ``"done"``.
    payload
        JSON-serialisable result (openings, façade statuses, timings...). numpy scalars and
        arrays are accepted and stored as numbers and lists; NaN and infinity are refused
        (strict JSON: use ``None``).
    seconds
        Wall time of the ``work`` call. :func:`run_batch` sets it to its own measurement,
        the same way on every backend.
    """

    building_id: str
    status: BuildingStatus
    reason: str | None = None
    payload: dict = field(default_factory=dict)
    seconds: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.building_id, str) or not self.building_id:
            raise InputError(f"building_id must be a non-empty string, got {self.building_id!r}")
        if self.status not in STATUSES:
            raise InputError(
                f"status of {self.building_id!r} must be one of {', '.join(STATUSES)}, "
                f"got {self.status!r}"
            )
        if self.reason is not None and not isinstance(self.reason, str):
            raise InputError(f"reason of {self.building_id!r} must be a string or None")
        if self.status != "done" and not (self.reason and self.reason.strip()):
            raise InputError(f"a {self.status!r} outcome ({self.building_id!r}) needs a reason")
        if not isinstance(self.payload, dict):
            raise InputError(
                f"payload of {self.building_id!r} must be a dict, got {type(self.payload).__name__}"
            )
        if not (isinstance(self.seconds, (int, float)) and math.isfinite(self.seconds)
                and self.seconds >= 0):
            raise InputError(f"seconds of {self.building_id!r} must be finite and >= 0")

    # -- constructors -----------------------------------------------------

    @classmethod
    def done(cls, building_id: str, payload: dict | None = None, *, reason: str | None = None,
             seconds: float = 0.0) -> TaskOutcome:
        """A finished building."""
        return cls(building_id, "done", reason, dict(payload or {}), seconds)

    @classmethod
    def skipped(cls, building_id: str, reason: str, payload: dict | None = None, *,
                seconds: float = 0.0) -> TaskOutcome:
        """A building deliberately not reconstructed, with the reason why."""
        return cls(building_id, "skipped", reason, dict(payload or {}), seconds)

    @classmethod
    def failed(cls, building_id: str, reason: str, payload: dict | None = None, *,
               seconds: float = 0.0) -> TaskOutcome:
        """A building whose processing raised; ``reason`` is the error text."""
        return cls(building_id, "failed", reason, dict(payload or {}), seconds)

    # -- JSON -------------------------------------------------------------

    def as_dict(self) -> dict[str, Any]:
        """The outcome as plain data (the payload is not copied)."""
        return {
            "building_id": self.building_id,
            "status": self.status,
            "reason": self.reason,
            "seconds": self.seconds,
            "payload": self.payload,
        }

    def to_json(self) -> str:
        """Strict JSON text of the outcome (the store's file format).

        Raises ``TypeError`` / ``ValueError`` when the payload is not JSON-serialisable.

        >>> TaskOutcome.done("b1", {"n": 2}, seconds=0.5).to_json()
        '{"facadex_outcome": 1, "building_id": "b1", "status": "done", "reason": null, "seconds": 0.5, "payload": {"n": 2}}'
        """
        return json.dumps(
            {"facadex_outcome": OUTCOME_VERSION, **self.as_dict()},
            allow_nan=False,
            default=_json_default,
        )

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TaskOutcome:
        """Inverse of :meth:`as_dict`."""
        return cls(
            building_id=data["building_id"],
            status=data["status"],
            reason=data.get("reason"),
            payload=data.get("payload") or {},
            seconds=float(data.get("seconds") or 0.0),
        )

    @classmethod
    def from_json(cls, text: str) -> TaskOutcome:
        """Inverse of :meth:`to_json`.

        >>> o = TaskOutcome.skipped("b/2", "too oblique", {"facades": [1, 2]})
        >>> TaskOutcome.from_json(o.to_json()) == o
        True
        """
        data = json.loads(text)
        if not isinstance(data, dict) or data.get("facadex_outcome") != OUTCOME_VERSION:
            raise InputError("not a facadex building outcome (version 1)")
        return cls.from_dict(data)


def _error_text(exc: BaseException) -> str:
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _failure(building_id: str, exc: BaseException, seconds: float, *,
             prefix: str = "") -> TaskOutcome:
    tb = traceback.format_exception(type(exc), exc, exc.__traceback__)
    lines = "".join(tb).rstrip().splitlines()[-_TRACEBACK_LINES:]
    return TaskOutcome.failed(
        building_id, prefix + _error_text(exc),
        {"error_type": type(exc).__name__, "traceback": lines}, seconds=seconds,
    )


def call_work(work: Callable[[str], TaskOutcome], building_id: str) -> TaskOutcome:
    """Run ``work(building_id)`` exactly as the batch does, in this process.

    Any ``Exception`` becomes a ``"failed"`` outcome whose reason is ``"ErrorType: message"``
    and whose payload holds the error type and the last lines of the traceback; a return
    value that is not a :class:`TaskOutcome` for this id fails the same way.
    ``KeyboardInterrupt`` and ``SystemExit`` propagate: they stop the batch. ``seconds``
    is the measured wall time of the call.

    >>> call_work(lambda b: 1 / 0, "b9").reason
    'ZeroDivisionError: division by zero'
    """
    t0 = time.perf_counter()
    try:
        outcome = work(building_id)
    except Exception as exc:
        return _failure(building_id, exc, time.perf_counter() - t0)
    seconds = time.perf_counter() - t0
    if not isinstance(outcome, TaskOutcome):
        return TaskOutcome.failed(
            building_id, f"work returned {type(outcome).__name__}, not a TaskOutcome",
            seconds=seconds)
    if outcome.building_id != building_id:
        return TaskOutcome.failed(
            building_id,
            f"work returned the outcome of {outcome.building_id!r} when asked for {building_id!r}",
            seconds=seconds)
    return TaskOutcome(outcome.building_id, outcome.status, outcome.reason, outcome.payload, seconds)


class _Record(NamedTuple):
    """What travels back from a worker: the status line plus the serialised outcome, and
    the payload's detached members apart (:func:`detached_json`; None: none)."""

    building_id: str
    status: BuildingStatus
    reason: str | None
    seconds: float
    text: str
    detached: str | None = None


def detached_json(building_id: str, members: Mapping[str, Any]) -> str:
    """Strict JSON text of payload members kept beside an outcome (the store's
    ``detached/`` files): read only by who needs them, so that reading the outcome does
    not parse them.

    >>> detached_json("b1", {"cut": [1, 2]})
    '{"facadex_detached": 1, "building_id": "b1", "payload": {"cut": [1, 2]}}'
    """
    return json.dumps({"facadex_detached": OUTCOME_VERSION, "building_id": building_id, "payload": dict(members)},
                      allow_nan=False, default=_json_default)


def _record(outcome: TaskOutcome, detach: tuple[str, ...] = ()) -> _Record:
    try:
        payload = outcome.payload or {}
        apart = {k: payload[k] for k in detach if k in payload}
        if apart:
            kept = TaskOutcome(outcome.building_id, outcome.status, outcome.reason,
                               {k: v for k, v in payload.items() if k not in apart}, outcome.seconds)
            return _Record(outcome.building_id, outcome.status, outcome.reason, outcome.seconds, kept.to_json(),
                           detached_json(outcome.building_id, apart))
        text = outcome.to_json()
    except (TypeError, ValueError) as exc:
        outcome = TaskOutcome.failed(
            outcome.building_id, f"the result payload is not JSON-serialisable: {exc}",
            seconds=outcome.seconds)
        text = outcome.to_json()
    return _Record(outcome.building_id, outcome.status, outcome.reason, outcome.seconds, text)


@dataclass(frozen=True)
class _BatchTask:
    """The picklable unit shipped to workers: a chunk of ids in, records out."""

    work: Callable[[str], TaskOutcome]
    worker_init: Callable[[], None] | None
    init_key: str
    detach: tuple[str, ...] = ()

    def __call__(self, ids: tuple[str, ...]) -> list[_Record]:
        ensure_worker_initialised(self.init_key, self.worker_init)
        return [_record(call_work(self.work, bid), self.detach) for bid in ids]


@dataclass(frozen=True)
class BatchSummary:
    """The outcome of a batch, over every requested building.

    Attributes
    ----------
    total
        Number of distinct building ids requested.
    counts
        ``{"done": n, "skipped": n, "failed": n}`` over all requested ids, including those
        finished by an earlier run.
    ids
        The ids of each status, in request order.
    reasons
        ``{building_id: reason}`` for skipped and failed buildings.
    resumed
        Ids taken as finished from the store, not run again.
    processed
        Ids run by this call.
    wall_seconds
        Wall time of this call.
    rate
        ``processed / wall_seconds`` (buildings per second; 0 when nothing ran).
    backend
        Which backend ran them, e.g. ``"process pool (2 workers)"``.
    """

    total: int
    counts: dict[str, int]
    ids: dict[str, tuple[str, ...]]
    reasons: dict[str, str]
    resumed: tuple[str, ...]
    processed: int
    wall_seconds: float
    rate: float
    backend: str

    @property
    def ok(self) -> bool:
        """No building failed."""
        return self.counts.get("failed", 0) == 0

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-ready data (lists for tuples)."""
        return {
            "total": self.total,
            "counts": dict(self.counts),
            "ids": {k: list(v) for k, v in self.ids.items()},
            "reasons": dict(self.reasons),
            "resumed": list(self.resumed),
            "processed": self.processed,
            "wall_seconds": self.wall_seconds,
            "rate": self.rate,
            "backend": self.backend,
        }


def _unique_ids(building_ids: Iterable[str]) -> list[str]:
    if isinstance(building_ids, str):
        raise InputError("building_ids must be a sequence of ids, not one string")
    seen: dict[str, None] = {}
    for bid in building_ids:
        if not isinstance(bid, str) or not bid:
            raise InputError(f"a building id must be a non-empty string, got {bid!r}")
        seen.setdefault(bid, None)
    return list(seen)


def _chunks(ids: Sequence[str], size: int) -> Iterator[tuple[str, ...]]:
    for start in range(0, len(ids), size):
        yield tuple(ids[start:start + size])


class _StoreWriter:
    """Writes outcomes to the store from a few threads, so fsyncs overlap.

    An atomic write costs one fsync (milliseconds on most disks), which would cap a single
    writing thread at a few hundred buildings per second, too few for a large cluster.
    fsync releases the GIL, so a small pool overlaps the writes with each other and with
    the work. At most ``max_pending`` writes wait at a time (bounded memory); a write error
    surfaces at the next :meth:`submit` or at :meth:`flush`.
    """

    def __init__(self, store: ResultStore, threads: int = 4, max_pending: int = 16) -> None:
        self.store = store
        self.max_pending = max_pending
        self._pool = ThreadPoolExecutor(threads, thread_name_prefix="facadex-store")
        self._pending: deque = deque()
        self.written = 0

    def submit(self, building_id: str, text: str, detached: str | None = None) -> None:
        # the keyword only where there is something detached: a store of one's own with the
        # older ``put_json(building_id, text)`` keeps working for the runs that detach nothing
        put = (self._pool.submit(self.store.put_json, building_id, text) if detached is None
               else self._pool.submit(self.store.put_json, building_id, text, detached=detached))
        self._pending.append(put)
        while self._pending and (len(self._pending) > self.max_pending or self._pending[0].done()):
            self._pending.popleft().result()  # re-raises OutputError from the writer
            self.written += 1

    def flush(self) -> None:
        """Wait for every queued write; raise the first error after all have finished."""
        first: Exception | None = None
        while self._pending:
            try:
                self._pending.popleft().result()
                self.written += 1
            except Exception as exc:
                first = first or exc
        if first is not None:
            raise first

    def close(self) -> None:
        """Finish queued writes (errors are dropped here: use :meth:`flush` to see them)."""
        self._pool.shutdown(wait=True)
        self._pending.clear()


class _NoProgress:
    def start(self, total: int, completed: int = 0) -> None: ...
    def update(self, building_id: str, status: BuildingStatus) -> None: ...
    def note(self, message: str) -> None: ...
    def close(self) -> None: ...


def run_batch(
    building_ids: Sequence[str],
    work: Callable[[str], TaskOutcome],
    *,
    store: ResultStore,
    workers: int = 1,
    scheduler: str | None = None,
    resume: bool = True,
    progress: ProgressReporter | None = None,
    worker_init: Callable[[], None] | None = None,
    chunk: int = 1,
    config: Mapping[str, Any] | None = None,
    max_inflight: int | None = None,
    backend: Backend | None = None,
    detach: Sequence[str] = (),
) -> BatchSummary:
    """Run ``work`` on each building, storing each outcome as it arrives.

    Parameters
    ----------
    building_ids
        Ids to process; duplicates are run once.
    work
        ``work(building_id) -> TaskOutcome``; picklable unless ``workers == 1`` and no
        scheduler. Exceptions it raises become ``"failed"`` outcomes (see :func:`call_work`).
    store
        Where outcomes go, one file per building.
    workers
        1: in this process. More: a local process pool of that size. With ``scheduler ==
        "local-dask"``: the number of Dask worker processes.
    scheduler
        A Dask scheduler address (``"tcp://HOST:8786"``) or ``"local-dask"``; needs
        ``pip install 'facadex[dask]'``.
    resume
        Skip ids the store holds as done or skipped (failed ones are retried). ``False``
        reruns every requested id; when ``config`` no longer matches the store's manifest it
        also discards all the store's old outcomes first.
    progress
        Receives ``start``, one ``update`` per building, ``note`` messages and ``close``;
        ``None`` for silence (library code never prints).
    worker_init
        Called once in each worker process (or once here for ``workers == 1``) before its
        first building; picklable. If it raises, the batch stops with
        :class:`~facadex.pipeline.schedulers.WorkerInitError`.
    chunk
        Buildings per submitted task (> 1 cuts scheduling overhead for very short tasks;
        outcomes of a chunk are stored when the whole chunk returns).
    config
        The options that shape the results (JSON-serialisable). Checked against and written
        to the store's manifest; a mismatch while resuming raises
        :class:`~facadex.pipeline.store.ManifestMismatchError`.
    max_inflight
        Most tasks submitted at once (default 4 × workers).
    backend
        An explicit :class:`~facadex.pipeline.schedulers.Backend` (e.g. a one-worker
        process pool, or one of your own); overrides ``workers``, ``scheduler`` and
        ``max_inflight``. ``run_batch`` closes it.
    detach
        Payload members stored apart from the outcome (:meth:`ResultStore.detached`;
        e.g. a bulky record only one reader needs): :meth:`ResultStore.get` still gives
        the whole payload, ``get(..., detached=False)`` reads the outcome without them.

    Returns
    -------
    BatchSummary

    Raises
    ------
    InputError
        Bad arguments (empty id, workers < 1, ...).
    ManifestMismatchError
        ``resume`` into a store made with other options.
    OutputError
        The store cannot be written (the batch stops: results could not be kept).
    WorkerInitError
        ``worker_init`` failed.
    KeyboardInterrupt
        Propagated after the outcomes received so far are stored.
    """
    ids = _unique_ids(building_ids)
    if int(chunk) < 1:
        raise InputError(f"chunk must be >= 1, got {chunk}")
    if int(workers) < 1:
        raise InputError(f"workers must be >= 1, got {workers}")
    reporter = progress if progress is not None else _NoProgress()

    store.prepare()
    store.remove_stale_temp_files()
    if config is not None:
        if resume:
            note = store.check_manifest(config)
            if note is not None:
                store.write_manifest(config)
        else:
            try:
                store.check_manifest(config)
            except InputError:
                removed = store.clear()
                reporter.note(f"--no-resume: discarded {removed} result(s) made with other options")
            store.write_manifest(config)

    statuses: dict[str, BuildingStatus] = {}
    reasons: dict[str, str] = {}
    resumed: list[str] = []
    if resume:
        stored, unreadable = store.scan()
        for bid in ids:
            entry = stored.get(bid)
            if entry is not None and entry.status != "failed":
                statuses[bid] = entry.status
                if entry.reason and entry.status != "done":
                    reasons[bid] = entry.reason
                resumed.append(bid)
        del stored
        if unreadable:
            reporter.note(f"{len(unreadable)} unreadable result file(s) in {store.root} will be redone")
    todo = [bid for bid in ids if bid not in statuses]

    if backend is None:
        backend = make_backend(workers, scheduler, max_inflight=max_inflight)
    task = _BatchTask(work, worker_init, uuid.uuid4().hex, tuple(detach))
    reporter.start(len(ids), completed=len(resumed))
    if resumed:
        reporter.note(f"resuming: {len(resumed)} of {len(ids)} buildings already finished")
    processed = 0
    t0 = time.perf_counter()
    results = backend.map_unordered(task, _chunks(todo, int(chunk))) if todo else iter(())
    writer = _StoreWriter(store)
    try:
        if todo:
            for item in results:
                if item.error is not None:
                    if isinstance(item.error, WorkerInitError):
                        raise item.error
                    records = [
                        _record(_failure(bid, item.error, 0.0, prefix=f"{backend.name}: "))
                        for bid in item.item
                    ]
                else:
                    records = item.value
                for r in records:
                    writer.submit(r.building_id, r.text, r.detached)
                    statuses[r.building_id] = r.status
                    if r.status != "done" and r.reason:
                        reasons[r.building_id] = r.reason
                    else:
                        reasons.pop(r.building_id, None)
                    processed += 1
                    reporter.update(r.building_id, r.status)
        writer.flush()
    except BaseException as exc:
        try:
            writer.flush()  # what arrived is kept, also when stopping
        except Exception:
            pass
        if not isinstance(exc, WorkerInitError):
            reporter.note(
                f"stopped ({_error_text(exc)}): {writer.written} result(s) of this run are "
                f"stored in {store.root}; run again to finish the rest"
            )
        raise
    finally:
        close = getattr(results, "close", None)
        if close is not None:
            close()  # a generator backend releases its futures/processes now, not at GC
        backend.close()
        writer.close()
        reporter.close()
    wall = time.perf_counter() - t0

    by_status: dict[str, list[str]] = {s: [] for s in STATUSES}
    for bid in ids:
        by_status[statuses[bid]].append(bid)
    return BatchSummary(
        total=len(ids),
        counts={s: len(v) for s, v in by_status.items()},
        ids={s: tuple(v) for s, v in by_status.items()},
        reasons={bid: reasons[bid] for bid in ids if bid in reasons},
        resumed=tuple(resumed),
        processed=processed,
        wall_seconds=wall,
        rate=processed / wall if wall > 0 and processed else 0.0,
        backend=backend.describe(),
    )
