"""Executor backends for the batch runner: in-process, a local process pool, Dask.

All three sit behind one small interface, :class:`Backend`, whose only job is
:meth:`Backend.map_unordered`: call a picklable function on each item of an iterable and
yield :class:`Completed` records in the order they finish, with **a bounded number of items
in flight** (a 10k-building city never becomes 10k futures at once). A backend never
decides what a failure means; it hands the error back and the batch runner records it.

Per-worker state lives here too: :func:`worker_state` is a plain dict private to the
process (or, for threaded Dask workers, shared by the threads of one process), and
:func:`worker_cache` gives a :class:`~facadex.cache.BoundedCache` in it, e.g. for decoded
panoramas, so each worker decodes an image once and memory stays bounded.

Dask is imported only inside :class:`DaskBackend`; without it the error names
``pip install 'facadex[dask]'``.
"""

from __future__ import annotations

import importlib
import logging
import multiprocessing
import os
import pickle
import signal
import sys
import threading
import time
import uuid
import warnings
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing import forkserver
from typing import Any, Generic, NamedTuple, TypeVar

import cv2

from facadex.cache import BoundedCache
from facadex.errors import FacadexError, InputError

#: How often a pool worker checks that its run is still there (s).
ORPHAN_CHECK_S = 0.5

T = TypeVar("T")

__all__ = [
    "Backend",
    "Completed",
    "DaskBackend",
    "MissingDependencyError",
    "ProcessPoolBackend",
    "SchedulerError",
    "SerialBackend",
    "WorkerInitError",
    "default_workers",
    "WorkerLostError",
    "ensure_worker_initialised",
    "make_backend",
    "worker_cache",
    "worker_state",
]


# --------------------------------------------------------------------------- errors


class MissingDependencyError(FacadexError, ImportError):
    """An optional dependency (an extra such as ``facadex[dask]``) is not installed."""


class SchedulerError(FacadexError, RuntimeError):
    """A scheduler that cannot be reached or started."""


class WorkerInitError(FacadexError, RuntimeError):
    """The per-worker initialiser failed: no building can run on that worker."""


class WorkerLostError(FacadexError, RuntimeError):
    """A worker process died (killed, out of memory, a crash in native code) mid-task."""


# --------------------------------------------------------------------- worker state

_WORKER_STATE: dict[str, Any] = {}
_INIT_LOCK = threading.Lock()  # held while an initialiser runs
_STATE_LOCK = threading.Lock()  # guards named caches; separate, so an initialiser may use them
_INIT_DONE: dict[str, str | None] = {}  # init key -> None (ok) or the error message


def worker_state() -> dict[str, Any]:
    """The per-process state dict of the current worker.

    Each worker process has its own; in the serial backend it is the calling process's.
    Threads of one process (threaded Dask workers) share it, so objects kept here must be
    safe to share (:class:`BoundedCache` is). Typical use, in a ``worker_init`` hook or
    lazily inside the work function::

        state = worker_state()
        if "model" not in state:
            state["model"] = load_city_model(path)

    >>> worker_state()["example"] = 1
    >>> worker_state()["example"]
    1
    >>> del worker_state()["example"]
    """
    return _WORKER_STATE


def ensure_worker_initialised(key: str, init: Callable[[], None] | None) -> None:
    """Run ``init`` once per process for this ``key`` (thread-safe); later calls are free.

    A failed initialiser is remembered: every later call with the same key raises the
    same :class:`WorkerInitError` at once instead of retrying the (probably expensive)
    set-up for each building.
    """
    if init is None:
        return
    with _INIT_LOCK:
        if key in _INIT_DONE:
            message = _INIT_DONE[key]
            if message is not None:
                raise WorkerInitError(message)
            return
        try:
            init()
        except Exception as exc:
            message = f"worker initialisation failed: {type(exc).__name__}: {exc}"
            _INIT_DONE[key] = message
            raise WorkerInitError(message) from exc
        _INIT_DONE[key] = None


def worker_cache(
    name: str,
    *,
    max_items: int,
    max_bytes: int | None = None,
    sizeof: Callable[[Any], int] | None = None,
) -> BoundedCache:
    """The named :class:`BoundedCache` in :func:`worker_state`, created on first use.

    The bounds of the first call win; later calls return the same cache.

    >>> c = worker_cache("doctest-cache", max_items=4)
    >>> c is worker_cache("doctest-cache", max_items=99), c.max_items
    (True, 4)
    >>> del worker_state()["doctest-cache"]
    """
    with _STATE_LOCK:
        cache = _WORKER_STATE.get(name)
        if cache is None:
            cache = BoundedCache(max_items, max_bytes=max_bytes, sizeof=sizeof)
            _WORKER_STATE[name] = cache
        elif not isinstance(cache, BoundedCache):
            raise InputError(f"worker_state()[{name!r}] holds a {type(cache).__name__}, not a cache")
        return cache


# -------------------------------------------------------------------------- backends


class Completed(NamedTuple, Generic[T]):
    """One finished item: ``value`` when the call returned, ``error`` when it raised."""

    item: T
    value: Any
    error: BaseException | None


class Backend(ABC):
    """Runs a function over items with bounded concurrency; one backend per batch.

    Use as a context manager; :meth:`close` releases processes and connections.
    """

    name: str = "backend"

    @property
    @abstractmethod
    def workers(self) -> int:
        """How many items may run at the same time."""

    @abstractmethod
    def map_unordered(self, fn: Callable[[T], Any], items: Iterable[T]) -> Iterator[Completed[T]]:
        """Yield a :class:`Completed` for each item, in completion order.

        ``fn`` must be picklable for the process and Dask backends. An ``Exception`` raised
        by ``fn`` (or by the machinery, e.g. a dead worker) comes back as
        ``Completed.error``; ``BaseException`` such as ``KeyboardInterrupt`` propagates and
        stops the run. ``items`` is consumed lazily.
        """

    def start(self) -> None:  # noqa: B027 - most backends start on their first map
        """Connect or start the workers now rather than on the first :meth:`map_unordered`
        (so that a run can time its start apart from its work). Idempotent."""

    def close(self) -> None:  # noqa: B027 - a backend without resources has nothing to release
        """Release resources (idempotent)."""

    def __enter__(self) -> Backend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def describe(self) -> str:
        """A short human-readable description, e.g. ``"process pool (2 workers)"``."""
        return f"{self.name} ({self.workers} worker{'s' if self.workers != 1 else ''})"


class SerialBackend(Backend):
    """Runs each item in the calling process, one after another (easy to debug)."""

    name = "serial"

    @property
    def workers(self) -> int:
        return 1

    def map_unordered(self, fn: Callable[[T], Any], items: Iterable[T]) -> Iterator[Completed[T]]:
        for item in items:
            try:
                value = fn(item)
            except Exception as exc:
                yield Completed(item, None, exc)
            else:
                yield Completed(item, value, None)


# The process pool ships a large function once per worker (through the initialiser)
# rather than once per item: a functools.partial carrying options is pickled `workers`
# times, not `len(items)` times. A small one (the batch's: a path and a token) travels
# with each item as bytes pickled once, so the same worker processes - with their
# caches, ray casters and loaded models - serve one call after another (the pose fits of
# the preparation, then the buildings) instead of a new pool starting for each.
_INSTALLED: dict[str, Callable[[Any], Any]] = {}
#: Largest pickled function sent with every item (bytes).
SHIP_WITH_ITEM_BYTES = 16 * 1024


def _worker_init(run_pid: int, preload: tuple[str, ...] = ()) -> None:
    """Set up a pool worker: deaf to Ctrl-C, gone when its run (process ``run_pid``) is, and
    with the ``preload`` modules imported."""
    # Ctrl-C reaches the whole process group: let the parent alone handle it (it stops the
    # pool), instead of every worker printing its own KeyboardInterrupt traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # A worker waits on a queue whose pipe it holds both ends of, and (forkserver) holds the
    # forkserver's liveness pipe too, so neither it nor the forkserver notices when the run
    # is killed (SIGKILL, the OOM killer): they would live on as orphans holding the run's
    # stdout/stderr open. The worker watches the run and exits when it is gone.
    def exit_with_the_run() -> None:
        while _process_alive(run_pid):
            time.sleep(ORPHAN_CHECK_S)
        os._exit(1)

    threading.Thread(target=exit_with_the_run, name="facadex-run-watch", daemon=True).start()
    native_code_on_one_thread()
    for module in preload:
        try:
            importlib.import_module(module)
        except Exception:  # noqa: BLE001 - an optimisation: the task's own import reports it
            pass


def native_code_on_one_thread() -> None:
    """Keep OpenCV's own thread pool to one thread in this process: a worker is one core.

    OpenCV starts a pool of one thread per core (``cv2.remap`` and resizing run on it), so
    each of N one-thread workers on an N-core node would start N threads of its own. On
    the 2-core development machine those threads did little (0.13 of 10.0 CPU s in a
    serial run of the 40-building street at 2048 px, 0.22 of 16.9 at 4096 px), but a
    worker should be one core's work. Called in every pool worker and before the first
    task of each Dask worker process; the run's own process (``workers=1``) keeps
    OpenCV's default.
    """
    global _NATIVE_LIMITED
    if not _NATIVE_LIMITED:
        cv2.setNumThreads(1)
        _NATIVE_LIMITED = True


_NATIVE_LIMITED = False


@dataclass(frozen=True)
class _OnOneNativeThread:
    """A Dask task's function, run with :func:`native_code_on_one_thread` done first in its
    worker process (a cluster started elsewhere gets it too), except in the process that
    submitted it (``client_pid``: an in-process cluster, ``processes=False``), whose own
    OpenCV setting is the caller's to keep."""

    fn: Callable[[Any], Any]
    client_pid: int

    def __call__(self, item):
        if os.getpid() != self.client_pid:
            native_code_on_one_thread()
        return self.fn(item)


def _process_alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie, killed but not yet reaped, does not)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except FileNotFoundError:
        return False
    except OSError:  # no /proc (macOS): a signal 0 says whether the pid exists
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True


def _install(run_pid: int, preload: tuple[str, ...], token: str, fn: Callable[[Any], Any]) -> None:
    _worker_init(run_pid, preload)
    _INSTALLED[token] = fn


def _started() -> int:
    """A pool worker's first task at :meth:`ProcessPoolBackend.start`: its process id."""
    return os.getpid()


def add_forkserver_preload(modules: Sequence[str]) -> bool:
    """Add ``modules`` to what this process's forkserver imports when it starts.

    The preload is process-wide: what the application (or an earlier pool) put there is
    kept, the modules are added after it. A forkserver that already runs imported its
    preload when it started and ignores a new one: then nothing is changed and False is
    returned (the workers import the modules themselves as they start, :func:`_worker_init`).
    """
    server = forkserver._forkserver  # the module's one server; its fields are private (CPython 3.8+)
    if getattr(server, "_forkserver_pid", None) is not None:
        return False
    have = list(getattr(server, "_preload_modules", ["__main__"]))  # "__main__": multiprocessing's default
    multiprocessing.get_context("forkserver").set_forkserver_preload(have + [m for m in modules if m not in have])
    return True


def _start_workers(executor: ProcessPoolExecutor, n: int) -> None:
    """Start ``n`` processes of ``executor`` (one trivial task each, not waited for)."""
    try:
        for _ in range(n):
            executor.submit(_started)
    except (RuntimeError, BrokenProcessPool):  # closed or broken meanwhile: the run's own calls report it
        pass


def _run_installed(token: str, item: Any) -> Any:
    return _INSTALLED[token](item)


def _run_shipped(token: str, payload: bytes, item: Any) -> Any:
    fn = _INSTALLED.get(token)
    if fn is None:
        _INSTALLED.clear()  # the previous call's function is done with
        fn = _INSTALLED[token] = pickle.loads(payload)
    return fn(item)


def _default_start_method() -> str:
    methods = multiprocessing.get_all_start_methods()
    # fork is unsafe once threads exist (Dask, rich, BLAS pools); forkserver is as safe
    # as spawn and starts workers faster on POSIX.
    return "forkserver" if "forkserver" in methods and sys.platform != "darwin" else "spawn"


class ProcessPoolBackend(Backend):
    """A local :class:`~concurrent.futures.ProcessPoolExecutor` with bounded submissions.

    Parameters
    ----------
    workers
        Number of worker processes (≥ 1).
    max_inflight
        Most items submitted and not yet collected; default ``4 * workers``.
    start_method
        ``"forkserver"`` (default on Linux) or ``"spawn"``; never ``"fork"`` by default,
        which is unsafe once the parent has threads.
    preload
        Modules each worker imports as it starts (the work's own, e.g.
        ``("facadex.pipeline.job",)``): with :meth:`start` called early, the workers import
        them while the caller does its own work (a worker's import of the pipeline takes
        ~1.4 s of CPU) instead of at their first task.

    When a worker process dies the pool is broken and every item in flight fails with it.
    The backend then restarts the pool and reruns those items **one at a time**: an item
    that kills its worker again is reported as :class:`WorkerLostError`, the innocent ones
    complete normally.

    A function that pickles small (≤ :data:`SHIP_WITH_ITEM_BYTES`) travels with each item
    and the worker processes stay up between calls until :meth:`close`: one backend can
    run the preparation's pose fits and then the buildings on the same processes. A
    larger one is installed once per worker of a pool started for that call.

    :meth:`start` starts every worker at once and returns without waiting for them.
    """

    name = "process pool"

    def __init__(
        self, workers: int, *, max_inflight: int | None = None, start_method: str | None = None,
        preload: tuple[str, ...] = (),
    ) -> None:
        if int(workers) < 1:
            raise InputError(f"workers must be >= 1, got {workers}")
        self._workers = int(workers)
        self.max_inflight = int(max_inflight) if max_inflight else 4 * self._workers
        if self.max_inflight < 1:
            raise InputError(f"max_inflight must be >= 1, got {max_inflight}")
        self.start_method = start_method or _default_start_method()
        self.preload = tuple(preload)
        self.restarts = 0
        self._executor: ProcessPoolExecutor | None = None
        self._shared = False  # the executor serves any small function (kept between calls)

    @property
    def workers(self) -> int:
        return self._workers

    def _new_executor(self, token: str | None, fn: Callable[[Any], Any] | None) -> ProcessPoolExecutor:
        """An executor with ``fn`` installed in each worker, or (``fn`` None) a shared one."""
        context = multiprocessing.get_context(self.start_method)
        if fn is None:
            return ProcessPoolExecutor(max_workers=self._workers, mp_context=context, initializer=_worker_init,
                                       initargs=(os.getpid(), self.preload))
        return ProcessPoolExecutor(max_workers=self._workers, mp_context=context, initializer=_install,
                                   initargs=(os.getpid(), self.preload, token, fn))

    def start(self) -> None:
        """Start the shared pool's workers now, without waiting for them to be ready.

        The pool starts a process per task submitted while none is idle, so one trivial
        task per worker starts them all. With the forkserver start method and a
        :attr:`preload`, the forkserver (started here, unless this process already runs
        one) imports the preload once and the workers are forked from it with the modules
        in place; otherwise each worker imports them as it starts. Starting a process waits
        for the forkserver to be up, so the processes are started from a thread and this
        call returns at once. The first :meth:`map_unordered` of a function that travels
        with its items runs on these processes. Idempotent.
        """
        if self._executor is not None:
            return
        if self.start_method == "forkserver" and self.preload:
            add_forkserver_preload(self.preload)
        self._executor = self._new_executor(None, None)
        self._shared = True
        threading.Thread(target=_start_workers, args=(self._executor, self._workers),
                         name="facadex-pool-start", daemon=True).start()

    def _shutdown(self, *, wait_: bool) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=wait_, cancel_futures=True)
            self._executor = None
        self._shared = False

    def map_unordered(self, fn: Callable[[T], Any], items: Iterable[T]) -> Iterator[Completed[T]]:
        try:
            payload = pickle.dumps(fn, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as exc:
            raise InputError(
                f"the work function must be picklable to run in a process pool (a module-level "
                f"function, a functools.partial of one, or an instance of a module-level "
                f"class); {type(exc).__name__}: {exc}"
            ) from exc
        token = uuid.uuid4().hex
        source = iter(items)
        exhausted = False
        suspects: deque[T] = deque()  # in flight when a worker died: rerun alone
        # Refused at submission because the pool had already broken (a worker died between
        # the last wait and this submit): these never ran, so they go back in the normal way.
        unsent: deque[T] = deque()
        pending: dict[Future, tuple[T, bool]] = {}  # future -> (item, running alone)
        shipped = len(payload) <= SHIP_WITH_ITEM_BYTES
        if not (shipped and self._shared):  # a shared pool from an earlier call is kept
            self._shutdown(wait_=True)
            self._executor = self._new_executor(None, None) if shipped else self._new_executor(token, fn)
            self._shared = shipped

        def submit(item: T, alone: bool) -> bool:
            try:
                if shipped:
                    future = self._executor.submit(_run_shipped, token, payload, item)
                else:
                    future = self._executor.submit(_run_installed, token, item)
            except BrokenProcessPool:
                (suspects if alone else unsent).appendleft(item)
                return False
            pending[future] = (item, alone)
            return True

        try:
            while True:
                broken = False
                if suspects:
                    if not pending:
                        broken = not submit(suspects.popleft(), True)
                else:
                    while len(pending) < self.max_inflight:
                        if unsent:
                            item = unsent.popleft()
                        elif exhausted:
                            break
                        else:
                            try:
                                item = next(source)
                            except StopIteration:
                                exhausted = True
                                break
                        if not submit(item, False):
                            broken = True
                            break
                if not pending and not broken:
                    break
                if not broken:
                    done, _ = wait(list(pending), return_when=FIRST_COMPLETED)
                    for fut in done:
                        item, alone = pending.pop(fut)
                        try:
                            value = fut.result()
                        except BrokenProcessPool:
                            broken = True
                            if alone:
                                yield Completed(item, None, WorkerLostError(
                                    "the worker process died while running this task "
                                    "(killed, out of memory, or a crash in native code)"))
                            else:
                                suspects.append(item)
                        except Exception as exc:
                            yield Completed(item, None, exc)
                        else:
                            yield Completed(item, value, None)
                if broken:
                    for fut, (item, _alone) in list(pending.items()):
                        if fut.done() and not fut.cancelled() and fut.exception() is None:
                            yield Completed(item, fut.result(), None)
                        else:
                            suspects.append(item)
                    pending.clear()
                    self._shutdown(wait_=True)
                    self._executor = self._new_executor(None, None) if shipped else self._new_executor(token, fn)
                    self._shared = shipped
                    self.restarts += 1
        except BaseException:
            self._shutdown(wait_=False)
            raise
        if not shipped:
            self._shutdown(wait_=True)

    def close(self) -> None:
        self._shutdown(wait_=False)


LOCAL_DASK = "local-dask"


def _import_distributed():
    try:
        import distributed
    except ImportError as exc:
        raise MissingDependencyError(
            "the Dask scheduler needs the optional Dask dependencies: "
            "pip install 'facadex[dask]'"
        ) from exc
    return distributed


class DaskBackend(Backend):
    """Dask distributed: a scheduler address (``tcp://host:8786``) or a local cluster.

    Parameters
    ----------
    address
        ``"tcp://HOST:PORT"`` (any address ``distributed.Client`` accepts) or
        ``"local-dask"`` to start a :class:`distributed.LocalCluster` here.
    workers
        For ``"local-dask"``: the number of worker processes (one thread each).
    max_inflight
        Most futures alive at once; default ``4 ×`` the cluster's total threads, measured
        when the run starts.
    processes
        For ``"local-dask"``: worker processes (default; CPU-bound work needs them to get
        past the GIL) or threads in this process (quick to start, for tests).
    timeout_s
        How long to wait for the scheduler before giving up.

    Results come back to the client, so the result store only needs to be reachable
    from the machine that calls :func:`facadex.pipeline.batch.run_batch`; the workers need
    the inputs (city model, panoramas) at the same paths.
    """

    name = "dask"

    def __init__(
        self,
        address: str,
        *,
        workers: int = 1,
        max_inflight: int | None = None,
        processes: bool = True,
        timeout_s: float = 30.0,
    ) -> None:
        if address != LOCAL_DASK and "://" not in address:
            raise InputError(
                f"scheduler {address!r} is neither a Dask address such as "
                f"'tcp://HOST:8786' nor {LOCAL_DASK!r}"
            )
        if int(workers) < 1:
            raise InputError(f"workers must be >= 1, got {workers}")
        self.address = address
        self._n_local = int(workers)
        self.max_inflight = max_inflight
        self.processes = processes
        self.timeout_s = float(timeout_s)
        self._client = None
        self._cluster = None
        self._nthreads = 0

    @property
    def workers(self) -> int:
        return self._nthreads or self._n_local

    def describe(self) -> str:
        where = "local cluster" if self.address == LOCAL_DASK else self.address
        return f"dask {where} ({self.workers} thread{'s' if self.workers != 1 else ''})"

    def _connect(self):
        if self._client is not None:
            return self._client
        distributed = _import_distributed()
        try:
            if self.address == LOCAL_DASK:
                import dask

                # The Nanny sets MALLOC_TRIM_THRESHOLD_=65536 in its workers, which sends every
                # large numpy temporary through mmap: 1.5-2x the CPU of a process pool on
                # this workload (docs/speed.md). Leave glibc's default alone.
                with warnings.catch_warnings(), dask.config.set(
                        {"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None}):
                    # the scheduler's HTTP server (unused here) moves off a busy port 8787
                    warnings.filterwarnings("ignore", message=r"Port \d+ is already in use")
                    self._cluster = distributed.LocalCluster(
                        n_workers=self._n_local,
                        threads_per_worker=1,
                        processes=self.processes,
                        dashboard_address=None,
                        silence_logs=logging.ERROR,
                    )
                self._client = distributed.Client(self._cluster, timeout=self.timeout_s)
            else:
                self._client = distributed.Client(self.address, timeout=self.timeout_s)
        except (OSError, TimeoutError) as exc:
            self.close()
            raise SchedulerError(
                f"cannot reach the Dask scheduler at {self.address}: {exc}"
            ) from exc
        return self._client

    def start(self) -> None:
        """Connect to the scheduler (start the local cluster) and read its thread count."""
        client = self._connect()
        self._nthreads = max(1, sum(client.nthreads().values()))

    def map_unordered(self, fn: Callable[[T], Any], items: Iterable[T]) -> Iterator[Completed[T]]:
        distributed = _import_distributed()
        client = self._connect()
        self._nthreads = max(1, sum(client.nthreads().values()))
        limit = int(self.max_inflight) if self.max_inflight else 4 * self._nthreads
        source = iter(items)
        pending: dict[Any, T] = {}
        queue = distributed.as_completed()
        task = _OnOneNativeThread(fn, os.getpid())

        def submit_next() -> bool:
            try:
                item = next(source)
            except StopIteration:
                return False
            fut = client.submit(task, item, pure=False)
            pending[fut] = item
            queue.add(fut)
            return True

        try:
            while len(pending) < limit and submit_next():
                pass
            while pending:
                fut = next(queue)
                item = pending.pop(fut)
                try:
                    value = fut.result()
                except Exception as exc:
                    yield Completed(item, None, exc)
                else:
                    yield Completed(item, value, None)
                del fut  # drop our reference so the cluster can forget the result
                while len(pending) < limit and submit_next():
                    pass
        except BaseException:
            if pending:
                try:
                    client.cancel(list(pending))
                except Exception:
                    pass
            raise

    def close(self) -> None:
        client, cluster = self._client, self._cluster
        self._client = self._cluster = None
        if client is not None:
            try:
                client.close()
            except Exception:
                pass
        if cluster is not None:
            try:
                cluster.close()
            except Exception:
                pass


def default_workers() -> int:
    """The cores this process may run on (its CPU affinity, else ``os.cpu_count()``), ≥ 1.

    What ``--workers`` defaults to: in a container or under ``taskset`` the affinity is
    what counts, not the machine's core count.
    """
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not on Linux
        n = os.cpu_count() or 1
    return max(1, int(n))


def make_backend(
    workers: int = 1, scheduler: str | None = None, *, max_inflight: int | None = None,
    preload: tuple[str, ...] = (),
) -> Backend:
    """The backend for the CLI's ``--workers N`` / ``--scheduler ADDRESS`` options.

    ``preload``: modules a process pool's workers import as they start
    (:class:`ProcessPoolBackend`).

    >>> make_backend(1).describe()
    'serial (1 worker)'
    >>> make_backend(2).describe()
    'process pool (2 workers)'
    >>> make_backend(2, "local-dask").describe()
    'dask local cluster (2 threads)'
    """
    if int(workers) < 1:
        raise InputError(f"workers must be >= 1, got {workers}")
    if scheduler is not None:
        return DaskBackend(scheduler, workers=workers, max_inflight=max_inflight)
    if int(workers) == 1:
        return SerialBackend()
    return ProcessPoolBackend(workers, max_inflight=max_inflight, preload=preload)
