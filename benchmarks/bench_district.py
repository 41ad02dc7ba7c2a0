"""District-scale speed and memory: 1k, 2k, 5k buildings from one rendered tile.

A district of N buildings is the benchmark tile (``benchmarks/make_tile.py``) repeated on
a grid, its panoramas reused with shifted positions (``benchmarks/district.py``: no
rendering beyond the tile's). Each size runs ``reconstruct`` in a fresh child process
(``bench_pipeline.py --one``, ``resume=False``, no decode floor) and prints wall time,
CPU time (this process and its workers, from /proc) and peak memory — of the main process
and of the largest worker — per size, so that time can be checked for linearity and memory
for flatness; then the same district on a Dask ``LocalCluster`` with 1 and 2 workers. Per
run it also prints the client's wall and CPU per stage (``seconds.client`` of the run's
summary: the serial stages before and after the batch, and the client's CPU during it,
scheduler included for ``local-dask``), the workers' CPU, and the Amdahl bound those give
for 2 workers over 1 on 2 idle cores (:func:`amdahl_bound`) — the figure that holds on a
loaded machine, where a measured speed-up does not::

    .venv/bin/python benchmarks/bench_district.py [--tile /tmp/facadex-tile]
        [--sizes 1000,2000,5000] [--config pool2] [--dask-size 1000] [--detector auto]
        [--out /tmp/facadex-district] [--json OUT.json] [--src OTHER/src]

``--sizes`` and ``--dask-size`` (0: no Dask comparison) are parameters because a 5k run
takes a long time on a small machine; ``--src`` runs another version of facadex (a base
checkout's ``src``) on the same districts, for a before/after in one sitting. Districts
are cached in ``--out/<copies>``, each run's outputs kept in ``--out/runs/<size>/<config>``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from bench_pipeline import _child, pick_detector  # noqa: E402 (after the path)
from district import make_district  # noqa: E402

#: the client's stages (``seconds.client`` of the run's summary) that run while no worker
#: works on a building: before the batch and after it
SERIAL_STAGES = ("read", "start_backend", "prepare", "save_job", "collect", "lod3", "tables", "summary_report")


def _run(tile_folder: Path, config: str, detector: str, exact_poses: bool, keep: Path,
         src: Path | None = None) -> tuple[dict, dict]:
    """The bench_pipeline figures of one run (with the LOD3 file's size), and the run's
    summary (kept in ``keep``); facadex imported from ``src`` when given."""
    args = argparse.Namespace(tile=tile_folder, keep=keep, limit=None, floor=False, exact_poses=exact_poses)
    row = _child(args, config, detector, src=src)
    row["lod3_mb"] = round((keep / config / "tile_lod3.city.json").stat().st_size / 2**20, 1)
    summary = json.loads((keep / config / "tile_lod3.summary.json").read_text())
    return row, summary


def amdahl_bound(serial_cpu_s: float, batch_client_cpu_s: float, batch_wall_s: float, workers_cpu_s: float) -> float:
    """Most that 2 workers can gain over 1 on 2 idle cores, from one run's CPU split.

    S: the client's serial stages (before and after the batch); W: the workers' CPU;
    c = the client's CPU during the batch / the batch's wall time: the share of a core the
    client takes while the workers run (scheduling, receiving and storing results, and,
    with ``local-dask``, the scheduler's and Nannies' periodic work, which costs CPU per
    second rather than per building). With one worker the client runs on the other, idle
    core: T1 = S + W. With two, workers and client share both cores: the batch takes
    B2 = W / (2 − c), so the bound is ``(S + W) / (S + W / (2 − c))``.

    >>> round(amdahl_bound(0.0, 0.0, 100.0, 100.0), 2), round(amdahl_bound(10.0, 10.0, 100.0, 100.0), 2)
    (2.0, 1.76)
    """
    s, w = serial_cpu_s, workers_cpu_s
    c = min(batch_client_cpu_s / batch_wall_s, 1.0) if batch_wall_s > 0 else 0.0
    return (s + w) / (s + w / (2.0 - c))


def _row(size: int, district, r: dict, summary: dict) -> dict:
    n = r["buildings"]
    client = summary["seconds"].get("client", {})
    serial_cpu = sum(client.get(k, {}).get("cpu", 0.0) for k in SERIAL_STAGES)
    batch_cpu = client.get("batch", {}).get("cpu", 0.0)
    batch_wall = client.get("batch", {}).get("wall", 0.0)
    return {"size": size, "copies": district.copies, "buildings": n, "panoramas": district.n_panoramas,
            "config": r["config"], "backend": r["backend"], "wall_s": r["wall_s"], "cpu_s": r["cpu_s"],
            "wall_s_per_building": round(r["wall_s"] / max(n, 1), 4),
            "cpu_s_per_building": round(r["cpu_s"] / max(n, 1), 4),
            "peak_rss_main_mb": r["rss"]["self_mb"], "peak_rss_worker_mb": r["rss"]["worker_max_mb"],
            "done": r["buildings_done"], "openings": r["openings"], "load": [r["load_before"][0], r["load_after"][0]],
            "lod3_mb": r.get("lod3_mb"),
            # the client's own CPU (preparation, scheduler, writing) and its workers'
            "cpu_client_s": r["cpu_self_s"], "cpu_workers_s": r["cpu_workers_s"],
            "client_stages": client, "client_serial_cpu_s": round(serial_cpu, 2),
            "client_batch_cpu_s": round(batch_cpu, 2),
            "client_batch_core_share": round(batch_cpu / batch_wall, 4) if batch_wall > 0 else 0.0,
            "amdahl_2_workers": round(amdahl_bound(serial_cpu, batch_cpu, batch_wall, r["cpu_workers_s"]), 3),
            "prepare_stages": summary["seconds"].get("prepare_stages", {}), "facadex_src": r.get("facadex_src")}


def format_client(rows: list[dict]) -> str:
    """The client's wall / CPU s per stage, the workers' CPU and the Amdahl bound, per run."""
    stages = list(dict.fromkeys(k for r in rows for k in r["client_stages"]))
    head = f"{'client stage, wall / CPU s':<28}" + "".join(f"{r['buildings']:>8} {r['config']:<8}" for r in rows)
    lines = [head]
    for st in stages:
        cells = []
        for r in rows:
            v = r["client_stages"].get(st, {"wall": 0.0, "cpu": 0.0})
            cells.append(f"{v['wall']:>8.1f}/{v['cpu']:<7.1f}")
        lines.append(f"  {st + (' (serial)' if st in SERIAL_STAGES else ''):<26}" + " ".join(cells))
    for label, key in (("client serial CPU s (S)", "client_serial_cpu_s"),
                       ("client CPU s in the batch", "client_batch_cpu_s"),
                       ("  per batch wall s (c)", "client_batch_core_share"),
                       ("workers' CPU s (W)", "cpu_workers_s"), ("Amdahl bound 1 → 2 workers", "amdahl_2_workers")):
        lines.append(f"{label:<28}" + " ".join(f"{r[key]:>16.3f}" for r in rows))
    return "\n".join(lines)


def format_table(rows: list[dict]) -> str:
    head = (f"{'buildings':>9} {'config':>8} {'wall s':>8} {'CPU s':>8} {'wall/b':>7} {'CPU/b':>7} "
            f"{'RSS main MB':>11} {'RSS worker MB':>13} {'openings':>8} {'LOD3 MB':>7} {'load':>11}")
    lines = [head]
    for r in rows:
        lines.append(f"{r['buildings']:>9} {r['config']:>8} {r['wall_s']:>8.1f} {r['cpu_s']:>8.1f} "
                     f"{r['wall_s_per_building']:>7.3f} {r['cpu_s_per_building']:>7.3f} "
                     f"{r['peak_rss_main_mb']:>11.0f} {r['peak_rss_worker_mb']:>13.0f} {r['openings']:>8} "
                     f"{r['lod3_mb'] or 0:>7.1f} "
                     f"{r['load'][0]:>5.1f}→{r['load'][1]:<5.1f}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tile", type=Path, default=Path("/tmp/facadex-tile"), help="a make_tile.py folder")
    parser.add_argument("--sizes", default="1000,2000,5000", help="comma list of district sizes (buildings)")
    parser.add_argument("--config", default="pool2", help="bench_pipeline configuration for the sizes")
    parser.add_argument("--dask-size", type=int, default=1000, help="size for dask1 vs dask2 (0: skip)")
    parser.add_argument("--detector", default="auto")
    parser.add_argument("--exact-poses", action="store_true", help="no pose refinement (the tile's poses are exact)")
    parser.add_argument("--out", type=Path, default=Path("/tmp/facadex-district"))
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--src", type=Path, default=None,
                        help="import facadex from this src folder (another version, e.g. a base to compare with)")
    a = parser.parse_args(argv)
    tile = json.loads((a.tile / "tile.json").read_text())
    per_copy = tile["buildings"]
    detector = pick_detector(a.detector)
    print(f"tile: {per_copy} buildings, {tile['panoramas']} panoramas, {tile['params']['width']} px; "
          f"detector {detector}; {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}"
          + (f"; facadex from {a.src}" if a.src else ""), flush=True)
    plan = [(int(s), a.config) for s in a.sizes.split(",") if s.strip()]
    if a.dask_size:
        plan += [(a.dask_size, "dask1"), (a.dask_size, "dask2")]
    rows = []
    for size, config in plan:
        copies = max(1, math.ceil(size / per_copy))
        d = make_district(a.tile / "tile.city.json", a.tile / "panoramas.csv", a.out / str(copies), copies=copies)
        rows.append(_row(size, d, *_run(d.folder, config, detector, a.exact_poses, a.out / "runs" / str(size), a.src)))
        r = rows[-1]
        print(f"  {r['buildings']} buildings, {config}: {r['wall_s']:.1f} s wall, {r['cpu_s']:.1f} s CPU, "
              f"peak RSS main {r['peak_rss_main_mb']:.0f} MB, worker {r['peak_rss_worker_mb']:.0f} MB, "
              f"load {r['load'][0]:.1f}→{r['load'][1]:.1f}", flush=True)
        if a.json:  # kept after every size: a long run stopped midway still leaves its figures
            a.json.write_text(json.dumps({"tile": tile, "detector": detector, "rows": rows}, indent=1))
    print(format_table(rows))
    print(format_client(rows))
    main_rows = [r for r in rows if r["config"] == a.config]
    if len(main_rows) >= 2:
        lo, hi = main_rows[0], main_rows[-1]
        print(f"{lo['buildings']} → {hi['buildings']} buildings ({hi['buildings'] / lo['buildings']:.1f}×): "
              f"CPU {hi['cpu_s'] / lo['cpu_s']:.2f}×, wall {hi['wall_s'] / lo['wall_s']:.2f}×, peak worker RSS "
              f"{lo['peak_rss_worker_mb']:.0f} → {hi['peak_rss_worker_mb']:.0f} MB, main "
              f"{lo['peak_rss_main_mb']:.0f} → {hi['peak_rss_main_mb']:.0f} MB")
    dask = {r["config"]: r for r in rows if r["config"].startswith("dask")}
    if {"dask1", "dask2"} <= set(dask):
        d1, d2 = dask["dask1"], dask["dask2"]
        print(f"Dask LocalCluster at {d1['buildings']} buildings: 1 → 2 workers "
              f"{d1['wall_s'] / d2['wall_s']:.2f}× (wall; the machine's load is beside each row)")
        print(f"  CPU s: client serial {d1['client_serial_cpu_s']:.1f} / {d2['client_serial_cpu_s']:.1f}, client in "
              f"the batch {d1['client_batch_cpu_s']:.1f} / {d2['client_batch_cpu_s']:.1f}, workers "
              f"{d1['cpu_workers_s']:.1f} / {d2['cpu_workers_s']:.1f}")
        print(f"  Amdahl bound on 2 idle cores, (S + W) / (S + W / (2 - c)), from each run: "
              f"{d1['amdahl_2_workers']:.2f}× / {d2['amdahl_2_workers']:.2f}×")
    if a.json:
        a.json.write_text(json.dumps({"tile": tile, "detector": detector, "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
