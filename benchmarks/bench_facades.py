"""Benchmark: load each shared city model and extract its façades.

Prints, per file: buildings, façades (chained ones in brackets), seconds for loading and
for façade extraction (best of ``--repeat`` runs), and milliseconds per building.

    .venv/bin/python benchmarks/bench_facades.py            # the 3DBAG files
    .venv/bin/python benchmarks/bench_facades.py --all      # every shared city model

The data folder is ``$FACADEX_DATA`` or ``../shared/data`` beside the repository.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

from facadex.citymodel.facades import extract_facades
from facadex.citymodel.lod import building_ids
from facadex.citymodel.mesh import building_triangles
from facadex.citymodel.reader import load_city_model

BAG = [
    "cityjson/cjdb_3dbag_v2021/5870_ext.jsonl",
    "cityjson/cjdb_3dbag_v2021/tile_901_trimmed.jsonl",
    "cityjson/duckdb_3dbag_delft_v2/delft_subset.city.jsonl",
    "cityjson/citybuf_3dbag_v2/one_feature.city.jsonl",
    "cityjson/citybuf_3dbag_v2/503100000000296.city.jsonl",
    "cityjson/cjio_tests/multi_lod.json",
]
OTHER = [
    "cityjson/cjio_tests/DH_01_subs.city.json",
    "cityjson/cjio_tests/delft.json",
    "cityjson/cjio_tests/delft_1b.json",
    "cityjson/cjio_tests/rotterdam_one.json",
    "cityjson/cjio_tests/rotterdam_subset.json",
    "cityjson/cjio_tests/zurich_subset_lod2.json",
    "amsterdam/kattenburg_0363100012143961.city.json",
]


def _best(fn, repeat):
    """Best wall-clock seconds over ``repeat`` runs (and the CPU seconds of that run)."""
    best, cpu, out = float("inf"), float("inf"), None
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        dt, dc = time.perf_counter() - t, time.process_time() - c
        if dt < best:
            best, cpu = dt, dc
    return best, cpu, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=None, help="shared data folder")
    parser.add_argument("--all", action="store_true", help="also the non-3DBAG models")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--mesh", action="store_true", help="also time building_triangles")
    args = parser.parse_args()
    root = args.data or Path(os.environ.get("FACADEX_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
    files = BAG + (OTHER if args.all else [])
    print(f"load average: {' '.join(f'{x:.1f}' for x in os.getloadavg())} on {os.cpu_count()} CPUs")
    header = f"{'file':44s} {'bldg':>5s} {'façades':>12s} {'load s':>8s} {'façades s':>10s} {'cpu s':>7s} {'ms/bldg':>8s}"
    if args.mesh:
        header += f" {'mesh s':>8s} {'tris':>7s}"
    print(header)
    tot_b = tot_f = 0
    tot_t = tot_c = 0.0
    for rel in files:
        path = root / rel
        if not path.exists():
            print(f"{rel:44s} missing")
            continue
        t_load, _, model = _best(lambda path=path: load_city_model(path), args.repeat)
        t_fac, c_fac, facades = _best(lambda model=model: extract_facades(model), args.repeat)
        n_b = len(building_ids(model))
        chained = sum(not f.is_planar for f in facades)
        line = (
            f"{Path(rel).name:44s} {n_b:5d} {len(facades):6d} ({chained:3d}) {t_load:8.3f} {t_fac:10.3f} "
            f"{c_fac:7.3f} {1000 * t_fac / max(n_b, 1):8.1f}"
        )
        if args.mesh:
            t_mesh, _, mesh = _best(lambda model=model: building_triangles(model), args.repeat)
            line += f" {t_mesh:8.3f} {mesh.n_triangles:7d}"
        print(line)
        tot_b += n_b
        tot_f += len(facades)
        tot_t += t_fac
        tot_c += c_fac
    print(f"{'total':44s} {tot_b:5d} {tot_f:6d}       {'':8s} {tot_t:10.3f} {tot_c:7.3f} {1000 * tot_t / max(tot_b, 1):8.1f}")


if __name__ == "__main__":
    main()
