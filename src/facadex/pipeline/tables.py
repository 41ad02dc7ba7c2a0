"""The openings table: one row per opening, as CSV and as GeoJSON in the model CRS."""

from __future__ import annotations

import csv
import io
import json
from collections import defaultdict
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from facadex.citymodel.facade import Facade
from facadex.citymodel.opening import Opening
from facadex.fileio import atomic_text_writer, atomic_write_text

COLUMNS = (
    "building_id", "facade_id", "type", "width_m", "height_m", "sill_height_m", "area_m2",
    "panorama_id", "captured_at", "score", "facadex_glazing_fraction", "centre_x", "centre_y", "centre_z",
)


def opening_rows(openings: Iterable[Opening], facades: Mapping[str, Facade], origin) -> list[dict]:
    """Table rows; ``centre_*`` is the opening's centre in world (model CRS) coordinates."""
    origin = np.asarray(origin, float)
    openings = list(openings)
    lo = [o.polygon_uv.min(axis=0) for o in openings]
    hi = [o.polygon_uv.max(axis=0) for o in openings]
    # each façade's opening centres lifted in one call: the same numbers as one by one
    by_facade: dict[str, list[int]] = defaultdict(list)
    for i, o in enumerate(openings):
        by_facade[o.facade_id].append(i)
    centres = np.zeros((len(openings), 3))
    ground = {}
    for fid, idx in by_facade.items():
        uv = np.array([[(lo[i][0] + hi[i][0]) / 2, (lo[i][1] + hi[i][1]) / 2] for i in idx])
        centres[idx] = facades[fid].to_local(uv) + origin
        ground[fid] = facades[fid].v_range[0]
    rows = []
    for o, a, b, centre in zip(openings, lo, hi, centres.tolist()):
        f = facades[o.facade_id]
        rows.append({
            "building_id": f.building_id,
            "facade_id": o.facade_id,
            "type": o.kind,
            "width_m": round(float(b[0] - a[0]), 3),
            "height_m": round(float(b[1] - a[1]), 3),
            "sill_height_m": round(float(a[1]) - ground[o.facade_id], 3),
            "area_m2": round(o.area_m2, 3),
            "panorama_id": o.panorama_id or "",
            "captured_at": o.captured_at or "",
            "score": round(float(o.score), 4),
            "facadex_glazing_fraction": round(o.glazing, 3),
            "centre_x": round(centre[0], 3),
            "centre_y": round(centre[1], 3),
            "centre_z": round(centre[2], 3),
        })
    return rows


def write_openings_csv(rows: list[dict], path: str | Path) -> Path:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return atomic_write_text(path, buf.getvalue())


def write_openings_geojson(openings: Iterable[Opening], facades: Mapping[str, Facade], origin, crs: str | None,
                           path: str | Path, rows: list[dict] | None = None) -> Path:
    """GeoJSON FeatureCollection of 3D opening polygons in the model CRS (not WGS84).

    The CRS is named in a ``crs`` member (the GeoJSON 2008 form, which GIS tools still
    read) so that the file is not mistaken for WGS84. ``rows``: the openings'
    :func:`opening_rows`, when the caller has them (the CSV's), so they are made once.
    """
    openings = list(openings)
    rows = opening_rows(openings, facades, origin) if rows is None else rows
    origin = np.asarray(origin, float)
    doc = {"type": "FeatureCollection",
           "features": _features(openings, rows, facades, origin)}
    if crs:
        doc["crs"] = _crs_member(crs)
    return atomic_write_text(path, json.dumps(doc))


def write_openings_tables(groups: Iterable[Iterable[Opening]], facades: Mapping[str, Facade], origin,
                          crs: str | None, csv_path: str | Path, geojson_path: str | Path) -> tuple[Path, Path]:
    """Both tables at once, group by group (a building's openings each; a façade's
    openings all in one group): the bytes of :func:`write_openings_csv` and
    :func:`write_openings_geojson` of every opening, but only one group's rows are ever
    held, so that a district's tables take the memory of one building."""
    origin = np.asarray(origin, float)
    with atomic_text_writer(csv_path) as table, atomic_text_writer(geojson_path) as gj:
        writer = csv.DictWriter(table, fieldnames=COLUMNS, lineterminator="\n")
        writer.writeheader()
        gj.write('{"type": "FeatureCollection", "features": [')
        first = True
        for group in groups:
            group = list(group)
            if not group:
                continue
            rows = opening_rows(group, facades, origin)
            writer.writerows(rows)
            # the group's features as one list's text: its items joined by ", ", as before
            gj.write(("" if first else ", ") + json.dumps(_features(group, rows, facades, origin))[1:-1])
            first = False
        gj.write("]" + (f', "crs": {json.dumps(_crs_member(crs))}' if crs else "") + "}")
    return Path(csv_path), Path(geojson_path)


def _features(openings: list[Opening], rows: list[dict], facades: Mapping[str, Facade],
              origin: np.ndarray) -> list[dict]:
    """The GeoJSON feature of each opening (its row as properties, its outline lifted into
    the model CRS, closed, rounded to the millimetre); each façade's outlines lifted in
    one call (the lift is elementwise: the same numbers as one by one)."""
    by_facade: dict[str, list[int]] = defaultdict(list)
    for i, o in enumerate(openings):
        by_facade[o.facade_id].append(i)
    rings: list = [None] * len(openings)
    for fid, idx in by_facade.items():
        outlines = [openings[i].polygon_uv for i in idx]
        closed = np.concatenate([np.vstack([p, p[:1]]) for p in outlines])  # each ring closed on its first corner
        lifted = (facades[fid].to_local(closed) + origin).round(3).tolist()
        start = 0
        for i, p in zip(idx, outlines):
            rings[i] = lifted[start:start + len(p) + 1]
            start += len(p) + 1
    return [{"type": "Feature", "properties": row, "geometry": {"type": "Polygon", "coordinates": [ring]}}
            for row, ring in zip(rows, rings)]


def _crs_member(crs: str) -> dict:
    return {"type": "name", "properties": {"name": f"urn:ogc:def:crs:EPSG::{crs.split(':')[-1]}"}}
