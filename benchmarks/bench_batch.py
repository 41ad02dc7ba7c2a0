"""Scaling of the batch engine on a synthetic CPU-bound task.

Runs the same batch (default 40 tasks of about 50 ms of pure-Python arithmetic each, which
holds the GIL like most per-building work) through each backend and prints wall time,
throughput and the speed-up over the serial run:

    .venv/bin/python benchmarks/bench_batch.py [--tasks 40] [--task-ms 50] [--repeat 1]

Backends: serial (in-process), process pool with 1 and 2 workers, Dask ``local-dask`` with
2 workers (cluster start-up included), and Dask through a ``tcp://`` address of a
LocalCluster started beforehand (start-up excluded: what a long-running cluster costs).
Every run writes its outcomes to a fresh temporary result store, as the real batch does.
"""

from __future__ import annotations

import argparse
import functools
import logging
import os
import tempfile
import time

from facadex.pipeline.batch import TaskOutcome, run_batch
from facadex.pipeline.schedulers import ProcessPoolBackend
from facadex.pipeline.store import ResultStore


def busy(iterations: int) -> int:
    total = 0
    for i in range(iterations):
        total += (i * i) % 7
    return total


def cpu_task(building_id: str, *, iterations: int) -> TaskOutcome:
    """The toy building: a fixed amount of GIL-holding arithmetic."""
    t0, c0 = time.perf_counter(), time.process_time()
    value = busy(iterations)
    return TaskOutcome.done(building_id, {
        "value": value, "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0})


def calibrate(task_ms: float) -> int:
    """Iterations of :func:`busy` that take about ``task_ms`` of CPU time here (best of 5).

    CPU time, not wall time, so that a busy machine does not shrink the task.
    """
    n = 100_000
    best = min(_timed(n) for _ in range(5))
    return max(1, int(n * task_ms / 1e3 / best))


def _timed(n: int) -> float:
    t0 = time.process_time()
    busy(n)
    return time.process_time() - t0


def run_once(label: str, ids, work, **kwargs) -> dict:
    with tempfile.TemporaryDirectory(prefix="facadex-bench-") as tmp:
        t0 = time.perf_counter()
        summary = run_batch(ids, work, store=ResultStore(tmp), **kwargs)
        wall = time.perf_counter() - t0
        store = ResultStore(tmp)
        outcomes = list(store.iter_outcomes())
    assert summary.counts["done"] == len(ids), summary.reasons
    return {"label": label, "wall": wall, "rate": len(ids) / wall,
            "task_wall": sum(o.payload["wall_s"] for o in outcomes),
            "task_cpu": sum(o.payload["cpu_s"] for o in outcomes)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", type=int, default=40)
    parser.add_argument("--task-ms", type=float, default=50.0)
    parser.add_argument("--repeat", type=int, default=1, help="runs per backend (best kept)")
    parser.add_argument("--no-dask", action="store_true")
    args = parser.parse_args()

    iterations = calibrate(args.task_ms)
    work = functools.partial(cpu_task, iterations=iterations)
    ids = [f"bench.{i:05d}" for i in range(args.tasks)]
    print(f"facadex batch benchmark: {args.tasks} tasks x ~{args.task_ms:.0f} ms "
          f"({iterations} iterations), {os.cpu_count()} CPUs visible, best of {args.repeat}, "
          f"load average {os.getloadavg()[0]:.2f}")

    # label -> a function making fresh run_batch arguments (a backend serves one batch)
    configs = [
        ("serial (in-process)", dict),
        # a one-worker pool shows the pool's own overhead, apart from any parallelism
        ("process pool, 1 worker", lambda: {"backend": ProcessPoolBackend(1)}),
        ("process pool, 2 workers", lambda: {"workers": 2}),
    ]
    if not args.no_dask:
        configs.append(("dask local-dask, 2 workers (incl. start-up)",
                        lambda: {"workers": 2, "scheduler": "local-dask"}))
    rows = [
        min((run_once(label, ids, work, **make_kwargs()) for _ in range(args.repeat)),
            key=lambda r: r["wall"])
        for label, make_kwargs in configs
    ]

    if not args.no_dask:
        import distributed

        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                      dashboard_address=None,
                                      silence_logs=logging.ERROR) as cluster:
            label = "dask tcp:// address, 2 workers (cluster already up)"
            rows.append(min((run_once(label, ids, work, scheduler=cluster.scheduler_address)
                             for _ in range(args.repeat)), key=lambda r: r["wall"]))

    base = rows[0]["wall"]
    print(f"{'backend':<52} {'wall s':>7} {'tasks/s':>8} {'speed-up':>8} "
          f"{'sum task wall s':>15} {'sum task cpu s':>14} {'cores used':>10}")
    for r in rows:
        print(f"{r['label']:<52} {r['wall']:7.2f} {r['rate']:8.1f} {base / r['wall']:7.2f}x "
              f"{r['task_wall']:15.2f} {r['task_cpu']:14.2f} {r['task_cpu'] / r['wall']:10.2f}")
    print("sum task wall > sum task cpu: the workers waited for a core (machine busy); "
          "cores used = task CPU time / wall time (ideal: the number of workers).")


if __name__ == "__main__":
    main()
