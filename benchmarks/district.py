"""A synthetic district: one rendered tile repeated on a grid, its panoramas reused.

Rendering 5,000 buildings would take hours; a district of ``copies`` copies of a tile
(``benchmarks/make_tile.py`` output, or any folder ``write_scene_inputs`` wrote) costs
seconds: every copy is the tile's city model shifted by a whole grid step, its building
ids suffixed ``~k``, and its panorama rows shifted by the same step (positions through the
model CRS and back to WGS84 with pyproj, the compass heading corrected for the change in
meridian convergence so the grid heading stays the same) with image paths that are
symbolic links, one folder per copy, to the tile's JPEGs and oracle labels. Each copy is
then a distinct set of files to the pipeline (its own cache keys, its own decodes), with
the same content. The grid step is the tile's extent plus ``gap_m`` (default 300 m, far
beyond view selection's 60 m), so no camera sees another copy.

Layout (``out``)::

    tile.city.json      every copy's buildings (the name ``bench_pipeline.py`` reads)
    panoramas.csv       every copy's panoramas
    images/<k>/         copy k's links to the tile's images and labels
    district.json       the parameters and counts (a rerun with the same ones reuses all)

Importable (``tests/pipeline/test_district.py`` uses it): :func:`make_district`, and
:func:`kill_when_stored` for the kill-and-resume checks (that test, ``bench_resume.py``).
"""

from __future__ import annotations

import copy
import csv
import io
import json
import math
import os
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from facadex.citymodel.lod3 import write_lod3
from facadex.citymodel.merge import merge_models
from facadex.citymodel.model import CityModel
from facadex.citymodel.reader import load_city_model
from facadex.fileio import atomic_write_text
from facadex.geometry.geodesy import (
    get_transformer,
    grid_bearing_of_true_north_deg,
    horizontal_crs,
    lonlat_to_crs,
)
from facadex.pipeline.job import labels_path

WGS84 = "EPSG:4326"
VERSION = 1


@dataclass(frozen=True)
class District:
    """The files of a district and what it holds."""

    folder: Path
    city_model: Path
    panoramas: Path
    copies: int
    n_buildings: int
    n_panoramas: int


def grid_offsets(copies: int, step_xy: tuple[float, float]) -> np.ndarray:
    """``(copies, 3)`` offsets on a near-square grid, row by row.

    >>> grid_offsets(3, (10.0, 20.0)).tolist()
    [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 20.0, 0.0]]
    """
    cols = max(1, math.ceil(math.sqrt(copies)))
    k = np.arange(copies)
    return np.stack([(k % cols) * step_xy[0], (k // cols) * step_xy[1], np.zeros(copies)], axis=1).astype(float)


def copy_id(building_id: str, k: int) -> str:
    """The id of a building in copy ``k`` (copy 0 keeps the tile's ids).

    >>> copy_id("b1", 0), copy_id("b1", 3)
    ('b1', 'b1~3')
    """
    return building_id if k == 0 else f"{building_id}~{k}"


def _shifted_model(base: CityModel, k: int, offset: np.ndarray) -> CityModel:
    doc = copy.deepcopy(base.document)
    objects = {}
    for oid, obj in doc["CityObjects"].items():
        for key in ("parents", "children"):
            if key in obj:
                obj[key] = [copy_id(x, k) for x in obj[key]]
        objects[copy_id(oid, k)] = obj
    doc["CityObjects"] = objects
    roots = [[copy_id(x, k) for x in feature] for feature in base.feature_roots] or [list(objects)]
    return CityModel(doc, base.vertices + offset, base.origin + offset, base.crs, base.version, "cityjson", roots)


def _link(target: Path, link: Path) -> None:
    if link.is_symlink() or link.exists():
        return
    link.parent.mkdir(parents=True, exist_ok=True)
    os.symlink(os.path.relpath(target.resolve(), link.parent.resolve()), link)


def _shifted_rows(rows: list[dict], table_dir: Path, out: Path, k: int, offset: np.ndarray, crs: str) -> list[dict]:
    lon = np.array([float(r["lon"]) for r in rows])
    lat = np.array([float(r["lat"]) for r in rows])
    x, y = lonlat_to_crs(lon, lat, crs)
    lon2, lat2 = get_transformer(horizontal_crs(crs), WGS84).transform(np.asarray(x) + offset[0],
                                                                       np.asarray(y) + offset[1])  # always_xy
    lon2, lat2 = np.atleast_1d(lon2), np.atleast_1d(lat2)
    # the grid heading is what the copy keeps: true = grid - bearing of true north there
    before = np.atleast_1d(grid_bearing_of_true_north_deg(lon, lat, crs))
    after = np.atleast_1d(grid_bearing_of_true_north_deg(lon2, lat2, crs))
    out_rows = []
    for i, r in enumerate(rows):
        src = (table_dir / r["image_path"]).resolve()
        name = f"images/{k}/{Path(r['image_path']).name}"
        _link(src, out / name)
        if labels_path(src).exists():
            _link(labels_path(src), labels_path(out / name))
        new = dict(r)
        new.update(image_id=copy_id(r["image_id"], k), image_path=name, lat=f"{lat2[i]:.9f}", lon=f"{lon2[i]:.9f}",
                   heading_deg=f"{(float(r['heading_deg']) + before[i] - after[i]) % 360.0:.6f}")
        out_rows.append(new)
    return out_rows


def make_district(city_model, panoramas, out, *, copies: int, gap_m: float = 300.0) -> District:
    """Write (or reuse) a district of ``copies`` copies of a tile into ``out``.

    Parameters
    ----------
    city_model, panoramas : path-like
        The tile's model and panorama table (image paths relative to the table's folder).
    out : path-like
        Folder to write; a district made there with the same parameters is reused.
    copies : int
        Copies of the tile (copy 0 is the tile itself, with its own ids).
    gap_m : float
        Free space between neighbouring copies' bounding boxes.
    """
    if copies < 1:
        raise ValueError(f"copies must be >= 1, got {copies}")
    city_model, panoramas, out = Path(city_model), Path(panoramas), Path(out)
    params = {"city_model": str(city_model.resolve()), "panoramas": str(panoramas.resolve()), "copies": copies,
              "gap_m": gap_m, "version": VERSION}
    manifest = out / "district.json"
    files = (out / "tile.city.json", out / "panoramas.csv")
    if manifest.is_file() and all(f.is_file() for f in files):
        have = json.loads(manifest.read_text())
        if have.get("params") == params:
            return District(out, *files, copies, have["buildings"], have["panoramas"])
    out.mkdir(parents=True, exist_ok=True)
    base = load_city_model(city_model)
    lo, hi = base.vertices[:, :2].min(axis=0), base.vertices[:, :2].max(axis=0)
    offsets = grid_offsets(copies, tuple(hi - lo + gap_m))
    with open(panoramas, newline="") as fh:
        reader = csv.DictReader(fh)
        fields, rows = list(reader.fieldnames or []), list(reader)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    for k, off in enumerate(offsets):
        writer.writerows(_shifted_rows(rows, panoramas.parent, out, k, off, base.crs))
    atomic_write_text(files[1], buf.getvalue())
    merged = merge_models([_shifted_model(base, k, off) for k, off in enumerate(offsets)])
    write_lod3(merged, [], [], files[0])
    n_b = copies * sum(1 for o in base.city_objects.values() if o.get("type") == "Building")
    atomic_write_text(manifest, json.dumps({"params": params, "buildings": n_b, "panoramas": copies * len(rows)},
                                           indent=1))
    return District(out, *files, copies, n_b, copies * len(rows))


def kill_when_stored(proc: subprocess.Popen, results: Path, at_least: int, timeout_s: float = 3600.0) -> tuple[int, str]:
    """SIGKILL ``proc``'s process group once ``results`` holds ``at_least`` result files.

    ``proc`` must lead a session of its own (``start_new_session=True``), so that the kill
    takes its pool's or cluster's workers too, as a lost machine would. Returns its return
    code (``-SIGKILL`` when it was killed) and the end of its stderr.
    """
    deadline = time.monotonic() + timeout_s
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            if results.is_dir() and sum(1 for _ in results.glob("*.json")) >= at_least:
                os.killpg(proc.pid, signal.SIGKILL)
                break
            time.sleep(0.05)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        _, err = proc.communicate(timeout=120)
    if isinstance(err, bytes):
        err = err.decode(errors="replace")
    return proc.returncode, (err or "")[-2000:]
