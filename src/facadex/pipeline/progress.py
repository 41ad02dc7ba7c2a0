"""Progress of a batch: a rich bar on a terminal, plain log lines anywhere else.

Library code never prints; the CLI makes a reporter with :func:`make_progress` and hands it
to :func:`~facadex.pipeline.batch.run_batch`, which calls ``start`` once, ``update`` per
building, ``note`` for messages (resuming, interruption) and ``close`` at the end.

A plain line looks like::

    [facadex] 120/600 buildings (20%), 3.1/s, ETA 2m35s, 4 skipped, 2 failed

The rate counts only buildings processed by this run (not those resumed from the store),
so the ETA holds when a run is resumed.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import IO, Protocol, runtime_checkable

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskProgressColumn,
    TextColumn,
)

from facadex.errors import InputError

__all__ = ["PlainProgress", "ProgressReporter", "RichProgress", "format_duration", "make_progress"]

PREFIX = "[facadex]"


@runtime_checkable
class ProgressReporter(Protocol):
    """What :func:`~facadex.pipeline.batch.run_batch` reports to."""

    def start(self, total: int, completed: int = 0) -> None:
        """The batch begins: ``total`` buildings, ``completed`` of them finished earlier."""

    def update(self, building_id: str, status: str) -> None:
        """One building finished with ``status`` (``"done"``, ``"skipped"``, ``"failed"``)."""

    def note(self, message: str) -> None:
        """A one-line message for the user."""

    def close(self) -> None:
        """The batch ended (normally or not); idempotent."""


def format_duration(seconds: float) -> str:
    """Short human form of a duration.

    >>> [format_duration(s) for s in (0.4, 42, 155, 3725, 90061)]
    ['0s', '42s', '2m35s', '1h02m', '25h01m']
    >>> format_duration(float("inf"))
    '?'
    """
    if not math.isfinite(seconds) or seconds < 0:
        return "?"
    s = int(round(seconds))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{(s % 3600) // 60:02d}m"


def _format_rate(rate: float) -> str:
    if rate <= 0:
        return "-/s"
    return f"{rate:.1f}/s" if rate >= 0.95 else f"{rate:.2f}/s"


class _Counts:
    """Shared bookkeeping of both reporters."""

    def __init__(self, total: int, clock: Callable[[], float]) -> None:
        self.clock = clock
        self.total = int(total)
        self.resumed = 0
        self.completed = 0
        self.processed = 0
        self.by_status = {"done": 0, "skipped": 0, "failed": 0}
        self.t0 = self.now = clock()

    def begin(self, total: int, completed: int) -> None:
        if int(total) < 0 or not 0 <= int(completed) <= int(total):
            raise InputError(f"progress start: need 0 <= completed ({completed}) <= total ({total})")
        self.total = int(total)
        self.resumed = self.completed = int(completed)
        self.processed = 0
        self.by_status = {"done": 0, "skipped": 0, "failed": 0}
        self.t0 = self.now = self.clock()

    def tick(self) -> float:
        """Read the clock once; rate and ETA use this reading until the next tick."""
        self.now = self.clock()
        return self.now

    def add(self, status: str) -> None:
        self.tick()
        self.completed += 1
        self.processed += 1
        self.by_status[status] = self.by_status.get(status, 0) + 1

    def elapsed(self) -> float:
        return max(self.now - self.t0, 0.0)

    def rate(self) -> float:
        elapsed = self.elapsed()
        return self.processed / elapsed if elapsed > 0 and self.processed else 0.0

    def eta(self) -> float:
        rate = self.rate()
        remaining = max(self.total - self.completed, 0)
        if remaining == 0:
            return 0.0
        return remaining / rate if rate > 0 else math.inf

    def issues(self) -> str:
        parts = [f"{self.by_status[s]} {s}" for s in ("skipped", "failed") if self.by_status.get(s)]
        return ", ".join(parts)


class PlainProgress:
    """Log lines to a stream: every ``every`` buildings or ``interval_s`` seconds, and at the end.

    Parameters
    ----------
    total
        Buildings expected (``start`` may change it).
    stream
        Where lines go (default ``sys.stderr`` at creation time).
    every
        Emit a line after this many buildings; default about 5 % of the total (≥ 1).
    interval_s
        Also emit a line when this much time passed since the last one (checked at each
        update; there is no timer thread).
    clock
        Monotonic seconds, injectable for tests.

    Examples
    --------
    >>> import io
    >>> out = io.StringIO()
    >>> ticks = iter(range(100))
    >>> p = PlainProgress(4, stream=out, every=2, clock=lambda: float(next(ticks)))
    >>> p.start(4)
    >>> for bid, status in [("a", "done"), ("b", "failed"), ("c", "done"), ("d", "skipped")]:
    ...     p.update(bid, status)
    >>> p.close()
    >>> print(out.getvalue(), end="")
    [facadex] 2/4 buildings (50%), 1.0/s, ETA 2s, 1 failed
    [facadex] 4/4 buildings (100%), 1.0/s, ETA 0s, 1 skipped, 1 failed
    [facadex] processed 4 buildings in 5s (0.80/s): 2 done, 1 skipped, 1 failed
    """

    def __init__(
        self,
        total: int,
        *,
        stream: IO[str] | None = None,
        every: int | None = None,
        interval_s: float = 10.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self._every = every
        self.interval_s = float(interval_s)
        self._c = _Counts(total, clock)
        self._last_emit_at = self._c.t0
        self._last_emit_n = 0
        self._closed = False

    @property
    def every(self) -> int:
        if self._every is not None:
            return max(1, int(self._every))
        return max(1, math.ceil((self._c.total - self._c.resumed) / 20))

    def _write(self, line: str) -> None:
        self.stream.write(f"{PREFIX} {line}\n")
        self.stream.flush()

    def line(self) -> str:
        """The current status line (without the prefix)."""
        c = self._c
        pct = 100.0 * c.completed / c.total if c.total else 100.0
        text = (f"{c.completed}/{c.total} buildings ({pct:.0f}%), {_format_rate(c.rate())}, "
                f"ETA {format_duration(c.eta())}")
        issues = c.issues()
        return f"{text}, {issues}" if issues else text

    def start(self, total: int, completed: int = 0) -> None:
        self._c.begin(total, completed)
        self._last_emit_at = self._c.t0
        self._last_emit_n = 0
        self._closed = False

    def update(self, building_id: str, status: str) -> None:
        c = self._c
        c.add(status)
        now = c.now
        if (c.processed - self._last_emit_n >= self.every
                or now - self._last_emit_at >= self.interval_s
                or c.completed >= c.total):
            self._write(self.line())
            self._last_emit_at = now
            self._last_emit_n = c.processed

    def note(self, message: str) -> None:
        self._write(message)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        c = self._c
        c.tick()
        counts = ", ".join(f"{c.by_status[s]} {s}" for s in ("done", "skipped", "failed"))
        self._write(f"processed {c.processed} buildings in {format_duration(c.elapsed())} "
                    f"({_format_rate(c.rate())}): {counts}")


class RichProgress:
    """A live ``rich`` progress bar (rate, ETA, skipped/failed counts) for terminals.

    ``console_kwargs`` go to :class:`rich.console.Console` (e.g. ``force_terminal=True``,
    ``width=100`` in tests).
    """

    def __init__(
        self,
        total: int,
        *,
        stream: IO[str] | None = None,
        clock: Callable[[], float] = time.monotonic,
        **console_kwargs,
    ) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.console = Console(file=self.stream, **console_kwargs)
        self._c = _Counts(total, clock)
        self._progress = None
        self._task = None
        self._closed = False

    def _fields(self) -> dict[str, str]:
        c = self._c
        issues = c.issues()
        return {
            "rate": _format_rate(c.rate()),
            "eta": format_duration(c.eta()),
            "issues": f"· {issues}" if issues else "",
        }

    def start(self, total: int, completed: int = 0) -> None:
        self._c.begin(total, completed)
        if self._progress is not None:
            self._progress.stop()
        self._progress = Progress(
            TextColumn("[bold]buildings"),
            BarColumn(),
            MofNCompleteColumn(),
            TaskProgressColumn(),
            TextColumn("{task.fields[rate]}"),
            TextColumn("ETA {task.fields[eta]}"),
            TextColumn("{task.fields[issues]}"),
            console=self.console,
            transient=False,
        )
        self._task = self._progress.add_task(
            "buildings", total=self._c.total, completed=self._c.completed, **self._fields()
        )
        self._progress.start()
        self._closed = False

    def update(self, building_id: str, status: str) -> None:
        self._c.add(status)
        if self._progress is not None:
            self._progress.update(self._task, completed=self._c.completed, **self._fields())

    def note(self, message: str) -> None:
        self.console.print(f"{PREFIX} {message}", markup=False, highlight=False)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._c.tick()
        if self._progress is not None:
            self._progress.update(self._task, completed=self._c.completed, **self._fields())
            self._progress.stop()
        c = self._c
        counts = ", ".join(f"{c.by_status[s]} {s}" for s in ("done", "skipped", "failed"))
        self.note(f"processed {c.processed} buildings in {format_duration(c.elapsed())} "
                  f"({_format_rate(c.rate())}): {counts}")


def make_progress(
    total: int,
    *,
    stream: IO[str] | None = None,
    plain: bool | None = None,
    every: int | None = None,
    interval_s: float = 10.0,
) -> ProgressReporter:
    """The reporter the CLI hands to ``run_batch``.

    A :class:`RichProgress` bar when ``stream`` (default ``sys.stderr``) is a terminal,
    otherwise :class:`PlainProgress` lines; ``plain`` forces the choice.

    >>> import io
    >>> type(make_progress(10, stream=io.StringIO())).__name__
    'PlainProgress'
    """
    stream = stream if stream is not None else sys.stderr
    if plain is None:
        isatty = getattr(stream, "isatty", None)
        plain = not (callable(isatty) and isatty())
    if plain:
        return PlainProgress(total, stream=stream, every=every, interval_s=interval_s)
    return RichProgress(total, stream=stream)
