"""Build (or reuse) a synthetic tile of many buildings for the speed benchmark.

Rendering a panorama costs time in proportion to the buildings it sees, so a big tile is
made of many short streets laid out on a grid, each street its own scene rendered with
its own buildings only, far enough apart (``--spacing``, default 400 m) that no camera
reaches another street (view selection looks 60 m out). The streets' city models are
merged into one CityJSON file with :func:`facadex.citymodel.merge.merge_models`, their
panorama tables into one table, their truths into one truth file::

    .venv/bin/python benchmarks/make_tile.py [--out /tmp/facadex-tile] [--streets 26]
        [--buildings 8] [--width 2048] [--seed 100] [--jobs 1]

Folder layout (``--out``)::

    tile.city.json        every street's LOD2 buildings, one model (EPSG:7415)
    panoramas.csv         every panorama, image_path relative to this folder
    truth.city.json       LOD3 truth of every street
    tile.json             the parameters and counts (a rerun with the same ones reuses all)
    street000/ ...        one street: its own model, table, JPEGs and oracle labels

A street already rendered with the same parameters is kept (its ``street.json`` says so),
so an interrupted run resumes. Importable: :func:`make_tile` returns a :class:`Tile`.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

DEFAULT_OUT = Path("/tmp/facadex-tile")
KINDS = ("mixed", "canal", "modern")


@dataclass(frozen=True)
class Tile:
    """The files of a generated tile."""

    folder: Path
    city_model: Path
    panoramas: Path
    truth: Path
    n_streets: int
    n_buildings: int
    n_panoramas: int
    render_seconds: float


def street_origin(i: int, spacing_m: float, columns: int, base=(120000.0, 486000.0, 0.5)) -> np.ndarray:
    """World origin (EPSG:7415) of street ``i`` on a ``columns``-wide grid.

    >>> street_origin(7, 300.0, 5).tolist()
    [120600.0, 486300.0, 0.5]
    """
    return np.array([base[0] + (i % columns) * spacing_m, base[1] + (i // columns) * spacing_m, base[2]])


def _params(args) -> dict:
    return {"streets": args.streets, "buildings": args.buildings, "width": args.width, "seed": args.seed,
            "spacing_m": args.spacing, "columns": args.columns, "version": 1}


def _street(i: int, params: dict, folder: Path) -> dict:
    """Render street ``i`` into ``folder`` unless it is there already; its record."""
    from facadex.apps.demo import write_scene_inputs
    from facadex.synthetic.street import make_street

    seed = params["seed"] + i
    want = {"index": i, "seed": seed, "kind": KINDS[i % len(KINDS)], "buildings": params["buildings"],
            "width": params["width"], "origin": street_origin(i, params["spacing_m"], params["columns"]).tolist()}
    marker = folder / "street.json"
    if marker.is_file():
        have = json.loads(marker.read_text())
        if {k: have.get(k) for k in want} == want:
            return have
    scene = make_street(seed, params["buildings"], kind=want["kind"], origin_world=want["origin"])
    inputs = write_scene_inputs(scene, folder, width=params["width"], seed=seed,
                                render_kwargs={"jpeg_quality": 90, "noise": 2.0})
    record = {**want, "n_panoramas": inputs.n_panoramas, "render_seconds": round(inputs.render_seconds, 2),
              "building_ids": sorted(scene.model.city_objects)}
    from facadex.fileio import atomic_write_text

    atomic_write_text(marker, json.dumps(record, indent=1))
    return record


def _merge_tables(tables: list[tuple[str, Path]], out: Path) -> int:
    """One panorama table: rows of every street, image paths made relative to ``out``'s folder."""
    from facadex.fileio import atomic_write_text

    buf, writer, n = io.StringIO(), None, 0
    for prefix, path in tables:
        with open(path, newline="") as fh:
            for row in csv.DictReader(fh):
                if writer is None:
                    writer = csv.DictWriter(buf, fieldnames=list(row), lineterminator="\n")
                    writer.writeheader()
                row["image_path"] = f"{prefix}/{row['image_path']}"
                writer.writerow(row)
                n += 1
    atomic_write_text(out, buf.getvalue())
    return n


MIN_GAP_M = 150.0


def _check_apart(models: list[Path]) -> None:
    """Refuse a layout where the bounding boxes of two streets come within ``MIN_GAP_M``.

    The cameras drive between a street's two rows of buildings, inside its box.
    """
    from facadex.citymodel.reader import load_city_model

    boxes = []
    for m in models:
        xy = load_city_model(m).vertices[:, :2]
        boxes.append((xy.min(axis=0), xy.max(axis=0)))
    lo = np.array([b[0] for b in boxes])
    hi = np.array([b[1] for b in boxes])
    gap = np.maximum(0.0, np.maximum(lo[:, None] - hi[None], lo[None] - hi[:, None]))  # per axis
    dist = np.hypot(gap[..., 0], gap[..., 1])
    np.fill_diagonal(dist, np.inf)
    if len(boxes) > 1 and dist.min() < MIN_GAP_M:
        i, j = np.unravel_index(np.argmin(dist), dist.shape)
        raise SystemExit(f"streets {i} and {j} are only {dist[i, j]:.0f} m apart; use a larger --spacing")


def _merge_files(paths: list[Path], out: Path) -> Path:
    from facadex.citymodel.lod3 import write_lod3
    from facadex.citymodel.merge import merge_models
    from facadex.citymodel.reader import load_city_model

    return write_lod3(merge_models([load_city_model(p) for p in paths]), [], [], out)


def make_tile(out=DEFAULT_OUT, *, streets: int = 26, buildings: int = 8, width: int = 2048, seed: int = 100,
              spacing: float = 400.0, columns: int = 6, jobs: int = 1, log=None) -> Tile:
    """Generate (or reuse) the tile in ``out``; see the module docstring."""
    args = argparse.Namespace(streets=streets, buildings=buildings, width=width, seed=seed, spacing=spacing,
                              columns=columns)
    params = _params(args)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    manifest = out / "tile.json"
    files = [out / "tile.city.json", out / "panoramas.csv", out / "truth.city.json"]
    if manifest.is_file() and all(f.is_file() for f in files):
        have = json.loads(manifest.read_text())
        if have.get("params") == params:
            return Tile(out, *files, have["streets"], have["buildings"], have["panoramas"], have["render_seconds"])
    folders = [out / f"street{i:03d}" for i in range(streets)]
    t0 = time.perf_counter()
    if jobs > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(jobs) as pool:
            records = list(pool.map(_street, range(streets), [params] * streets, folders))
    else:
        records = []
        for i, f in enumerate(folders):
            records.append(_street(i, params, f))
            if log:
                log(f"street {i + 1}/{streets}: {records[-1]['n_panoramas']} panoramas "
                    f"({time.perf_counter() - t0:.0f} s so far)")
    _check_apart([f / "street.city.json" for f in folders])
    n_panos = _merge_tables([(f.name, f / "panoramas.csv") for f in folders], files[1])
    _merge_files([f / "street.city.json" for f in folders], files[0])
    _merge_files([f / "truth.city.json" for f in folders], files[2])
    n_buildings = sum(len(r["building_ids"]) for r in records)
    render_s = round(sum(r["render_seconds"] for r in records), 1)
    from facadex.fileio import atomic_write_text

    atomic_write_text(manifest, json.dumps({"params": params, "streets": streets, "buildings": n_buildings,
                                            "panoramas": n_panos, "render_seconds": render_s,
                                            "wall_seconds": round(time.perf_counter() - t0, 1)}, indent=1))
    return Tile(out, *files, streets, n_buildings, n_panos, render_s)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="tile folder (cache)")
    parser.add_argument("--streets", type=int, default=26)
    parser.add_argument("--buildings", type=int, default=8, help="buildings per street")
    parser.add_argument("--width", type=int, default=2048, help="panorama width (px)")
    parser.add_argument("--seed", type=int, default=100, help="street i uses seed + i")
    parser.add_argument("--spacing", type=float, default=400.0, help="grid spacing of the streets (m)")
    parser.add_argument("--columns", type=int, default=6, help="streets per grid row")
    parser.add_argument("--jobs", type=int, default=1, help="render processes")
    a = parser.parse_args(argv)
    tile = make_tile(a.out, streets=a.streets, buildings=a.buildings, width=a.width, seed=a.seed,
                     spacing=a.spacing, columns=a.columns, jobs=a.jobs,
                     log=lambda m: print(m, file=sys.stderr, flush=True))
    print(f"tile: {tile.n_buildings} buildings, {tile.n_panoramas} panoramas, {tile.n_streets} streets "
          f"in {tile.folder} (rendering {tile.render_seconds} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
