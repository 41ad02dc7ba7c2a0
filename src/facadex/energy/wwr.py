"""Window-to-wall ratios per façade and per orientation, for urban energy tools.

A façade here is one exterior wall surface of the LOD2 shell, without the parts shared
with a neighbour (party walls, :func:`~facadex.energy.zoning.party_wall_regions`); its
openings are the LOD3 windows and doors lying on it (:func:`~facadex.energy.model.host_wall`).
The orientation is that of the outward normal's azimuth (clockwise from the CRS's grid
north): N [315°, 45°), E [45°, 135°), S [135°, 225°), W [225°, 315°).

Tables written by :func:`write_wwr_tables` (docs/energy.md lists every field):

* ``wwr_facades.csv`` — one row per façade;
* ``wwr_buildings.csv`` — one row per building, with CityEnergyAnalyst's architecture
  columns ``Name, wwr_north, wwr_east, wwr_south, wwr_west``;
* ``wwr_buildings.geojson`` — footprints (WGS 84 when the model's CRS is known) with the
  URBANopt feature properties ``id``, ``type: "Building"``, ``name``, ``floor_area``,
  ``footprint_area``, ``number_of_stories``, ``maximum_roof_height``,
  ``window_to_wall_ratio`` (which dragonfly's ``Model.from_geojson`` also reads), plus the
  four orientation ratios.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import Polygon, mapping
from shapely.ops import unary_union

from facadex.citymodel.lod import building_ids as all_building_ids
from facadex.citymodel.model import CityModel
from facadex.energy.model import host_wall
from facadex.energy.shell import read_shells
from facadex.energy.zoning import party_wall_regions, split_storeys, storey_levels
from facadex.errors import InputError
from facadex.fileio import atomic_write_text

__all__ = ["ORIENTATIONS", "building_rows", "facade_rows", "orientation", "write_wwr_tables"]

ORIENTATIONS = ("north", "east", "south", "west")


def orientation(azimuth_deg: float) -> str:
    """The compass sector of an azimuth.

    >>> [orientation(a) for a in (0, 44.9, 45, 180, 300, 359)]
    ['north', 'north', 'east', 'south', 'west', 'north']
    """
    return ORIENTATIONS[int(((azimuth_deg + 45.0) % 360.0) // 90.0)]


def facade_rows(model: CityModel, ids=None, *, glazing_fraction: float = 0.75) -> tuple[list[dict], dict, list[str]]:
    """(façade rows, shells by building, notes) for the given buildings (default: all)."""
    ids = list(ids) if ids else all_building_ids(model)
    shells, reasons = read_shells(model, default_glazing_fraction=glazing_fraction)
    notes = [reasons[b] for b in ids if b in reasons]
    rows = []
    for b in ids:
        shell = shells.get(b)
        if shell is None:
            continue
        party = party_wall_regions(shell, [s for k, s in shells.items() if k != b])
        hosts = [host_wall(shell, o) for o in shell.openings]
        for i, s in enumerate(shell.surfaces):
            if s.kind != "wall":
                continue
            n = s.normal
            az = math.degrees(math.atan2(n[0], n[1])) % 360.0
            wall = s.area_m2 - (party[i].area if i in party else 0.0)
            if wall < 0.01:
                continue
            mine = [o for o, h in zip(shell.openings, hosts) if h == i]
            win = sum(o.area_m2 for o in mine if o.kind == "window")
            glazed = sum(o.area_m2 * o.glazing_fraction for o in mine if o.kind == "window")
            door = sum(o.area_m2 for o in mine if o.kind == "door")
            rows.append({"building_id": b, "facade": f"{b}/wall{i}", "azimuth_deg": round(az, 1),
                         "orientation": orientation(az), "wall_area_m2": round(wall, 3),
                         "window_area_m2": round(win, 3), "glazed_area_m2": round(glazed, 3),
                         "door_area_m2": round(door, 3), "wwr": round(win / wall, 4),
                         "wwr_glazed": round(glazed / wall, 4)})
    return rows, shells, notes


def building_rows(rows: list[dict]) -> dict[str, dict]:
    """Per building: WWR overall and per orientation (0 where it has no façade that way)."""
    out: dict[str, dict] = {}
    for r in rows:
        d = out.setdefault(r["building_id"], {"wall": dict.fromkeys(ORIENTATIONS, 0.0), "win": dict.fromkeys(ORIENTATIONS, 0.0)})
        d["wall"][r["orientation"]] += r["wall_area_m2"]
        d["win"][r["orientation"]] += r["window_area_m2"]
    result = {}
    for b, d in out.items():
        wall, win = sum(d["wall"].values()), sum(d["win"].values())
        result[b] = {"wwr": round(win / wall, 4) if wall else 0.0,
                     **{f"wwr_{o}": round(d["win"][o] / d["wall"][o], 4) if d["wall"][o] else 0.0 for o in ORIENTATIONS}}
    return result


def _csv(rows: list[dict], columns: list[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, columns, lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def write_wwr_tables(model: CityModel, out_dir, ids=None, *, glazing_fraction: float = 0.75) -> list[Path]:
    """Write the three tables of the module docstring into ``out_dir``; their paths."""
    from pyproj import Transformer

    rows, shells, notes = facade_rows(model, ids, glazing_fraction=glazing_fraction)
    if not rows:
        raise InputError("no building with a closed shell and exterior walls: nothing to export"
                         + (f" ({notes[0]})" if notes else ""))
    per_building = building_rows(rows)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    facade_cols = list(rows[0])
    paths = [atomic_write_text(out / "wwr_facades.csv", _csv(rows, facade_cols))]
    cea = [{"Name": b, **{f"wwr_{o}": v[f"wwr_{o}"] for o in ORIENTATIONS}} for b, v in per_building.items()]
    paths.append(atomic_write_text(out / "wwr_buildings.csv", _csv(cea, ["Name"] + [f"wwr_{o}" for o in ORIENTATIONS])))
    to_wgs84 = Transformer.from_crs(model.crs, "EPSG:4326", always_xy=True) if model.crs else None
    features = []
    for b, v in per_building.items():
        shell = shells[b]
        ground = [Polygon(s.points[:, :2] + model.origin[:2]).buffer(0) for s in shell.surfaces if s.kind == "ground"]
        foot = shapely.set_precision(unary_union(ground), 1e-3) if ground else Polygon()
        levels = storey_levels(shell)
        zones, _ = split_storeys(shell, levels)
        geom = foot
        if to_wgs84 is not None and not foot.is_empty:
            geom = shapely.transform(foot, lambda xy: np.column_stack(to_wgs84.transform(xy[:, 0], xy[:, 1])))
        features.append({"type": "Feature", "geometry": mapping(geom) if not geom.is_empty else None, "properties": {
            "id": b, "type": "Building", "name": b, "floor_area": round(sum(z.floor_area_m2 for z in zones), 2),
            "footprint_area": round(foot.area, 2), "number_of_stories": levels.n_storeys,
            "maximum_roof_height": round(shell.z_top - shell.z_ground, 2), "window_to_wall_ratio": v["wwr"],
            **{f"wwr_{o}": v[f"wwr_{o}"] for o in ORIENTATIONS}}})
    doc = {"type": "FeatureCollection", "features": features}
    if to_wgs84 is None:
        doc["crs_note"] = "the city model has no CRS: coordinates are the model's own"
    paths.append(atomic_write_text(out / "wwr_buildings.geojson", json.dumps(doc, indent=1)))
    return paths
