"""The static HTML report: one page that opens from disk, images as files beside it.

Layout of ``DIR``::

    index.html        summary, the colour legend, a map of the tile, the WWR distribution,
                      one section per building and façade (each with a link to its 3D view)
    report.json       the same per building and façade, for tools (the viewer reads it)
    img/*.jpg         rectified façades with openings, panorama views with re-projections
    viewer/           the 3D view of the LOD3 model (facadex.viewer), when the model is given

The per-façade images are written by the workers while they run (so no image is held
until the end); this module only assembles the page from the stored outcomes.
"""

from __future__ import annotations

import html
import json
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import shapely
from shapely.geometry import Polygon

from facadex.citymodel.mesh import building_triangles
from facadex.fileio import atomic_write_text
from facadex.pipeline.drawing import LEGEND
from facadex.viewer.site import export_viewer

REPORT_FORMAT = "facadex-report"
VIEWER_DIR = "viewer"

CSS = """
body{font-family:system-ui,sans-serif;margin:2em;color:#222;max-width:1400px}
h1{margin-bottom:0}.muted{color:#777}table{border-collapse:collapse;margin:1em 0}
td,th{border:1px solid #ddd;padding:.25em .6em;text-align:left;font-size:90%}
.facade{border:1px solid #ccc;border-radius:6px;padding:.6em;margin:.6em 0}
.facade img{max-height:320px;max-width:48%;margin:.2em;border:1px solid #999}
.skipped{background:#fafafa;color:#777}.failed{background:#fee}
.done-badge{color:#080}.skipped-badge{color:#a60}.failed-badge{color:#c00}
.legend span.sw{display:inline-block;width:14px;height:14px;margin:0 .3em -3px 1em;border:1px solid #555}
"""
# WWR colour ramp of the map (light to dark), WWR 0 … WWR_RAMP_MAX
WWR_RAMP = ((255, 247, 188), (254, 196, 79), (217, 95, 14), (120, 40, 10))
WWR_RAMP_MAX = 0.6
STATUS_FILL = {"skipped": "#d0d0d0", "failed": "#f4b6b6"}


def plural(n: int, one: str, many: str | None = None) -> str:
    """``"1 door"``, ``"2 doors"``, ``"0 windows"``.

    >>> plural(1, "door"), plural(2, "door"), plural(0, "façade"), plural(3, "child", "children")
    ('1 door', '2 doors', '0 façades', '3 children')
    """
    return f"{n} {one if n == 1 else (many or one + 's')}"


def wwr_colour(wwr: float) -> str:
    """The map's colour of a WWR: :data:`WWR_RAMP` interpolated, clipped at :data:`WWR_RAMP_MAX`.

    >>> wwr_colour(0.0), wwr_colour(1.0)
    ('#fff7bc', '#78280a')
    """
    t = float(np.clip(wwr / WWR_RAMP_MAX, 0, 1)) * (len(WWR_RAMP) - 1)
    i = min(int(t), len(WWR_RAMP) - 2)
    a, b = np.array(WWR_RAMP[i], float), np.array(WWR_RAMP[i + 1], float)
    r, g, bl = np.round(a + (b - a) * (t - i)).astype(int)
    return f"#{r:02x}{g:02x}{bl:02x}"


def _nice_ticks(lo: float, hi: float, n: int = 5) -> np.ndarray:
    span = max(hi - lo, 1e-9)
    raw = span / n
    step = 10 ** np.floor(np.log10(raw))
    step *= next(m for m in (1, 2, 5, 10) if m * step >= raw)
    return np.arange(np.ceil(lo / step) * step, hi + step * 1e-9, step)


def wwr_histogram_svg(values: Iterable[float], bins: int = 10, width: int = 460, height: int = 170) -> str:
    """An SVG bar chart of façade WWR values in [0, 1], both axes labelled (no plotting library)."""
    vals = np.clip(np.asarray(list(values), float), 0, 1)
    counts, edges = np.histogram(vals, bins=bins, range=(0, 1))
    top = max(int(counts.max()) if counts.size else 0, 1)
    left, bottom = 46, 36
    plot_w, plot_h = width - left - 10, height - 10
    bw = plot_w / bins
    parts = [(f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height + bottom}" role="img" '
             f'aria-label="WWR distribution">')]
    for i, c in enumerate(counts):
        h = plot_h * c / top
        x = left + i * bw
        parts.append(f'<rect x="{x:.1f}" y="{height - h:.1f}" width="{bw - 2:.1f}" height="{h:.1f}" fill="#4a90d9">'
                     f'<title>{edges[i]:.1f}–{edges[i + 1]:.1f}: {c}</title></rect>')
    parts.append(f'<line x1="{left}" y1="{height}" x2="{left + plot_w}" y2="{height}" stroke="#333"/>'
                 f'<line x1="{left}" y1="{height}" x2="{left}" y2="{height - plot_h}" stroke="#333"/>')
    for i in range(0, bins + 1, 2):
        parts.append(f'<text x="{left + i * bw:.1f}" y="{height + 13}" font-size="10" text-anchor="middle">{edges[i]:.1f}</text>')
    for t in _nice_ticks(0, top, 4):
        if t != int(t):
            continue
        y = height - plot_h * t / top
        parts.append(f'<text x="{left - 4}" y="{y + 3:.1f}" font-size="10" text-anchor="end">{int(t)}</text>')
    parts.append(f'<text x="{left + plot_w / 2:.0f}" y="{height + 30}" font-size="11" text-anchor="middle">'
                 f'window-to-wall ratio (window area / wall area, –)</text>'
                 f'<text x="12" y="{height - plot_h / 2:.0f}" font-size="11" text-anchor="middle" '
                 f'transform="rotate(-90 12 {height - plot_h / 2:.0f})">façades (count)</text></svg>')
    return "".join(parts)


@dataclass(frozen=True)
class TileMap:
    """What the map of the tile draws, in the model's local frame (metres).

    Attributes
    ----------
    footprints : dict building_id → list of (N, 2) arrays
        Outer rings of each building's footprint.
    panoramas : dict image_id → (2,) array
        Camera positions.
    facade_centres : dict facade_id → (2,) array
        Where the view lines end.
    origin : (2,) array
        Local → world offset, for the axis labels (model CRS).
    crs : str or None
    """

    footprints: dict
    panoramas: dict
    facade_centres: dict
    origin: np.ndarray = field(default_factory=lambda: np.zeros(2))
    crs: str | None = None


def tile_map_of(model, facades: Mapping, panoramas: Mapping) -> TileMap:
    """The map's content for a run: footprints from the model's triangles (everything not
    vertical, projected and united), façade centres, panorama positions.

    ``facades``: facade_id → Facade; ``panoramas``: image_id → PlacedPanorama (the job's).
    """
    ids = sorted({f.building_id for f in facades.values()})
    mesh = building_triangles(model, ids)
    t = mesh.triangles
    normals = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    length = np.linalg.norm(normals, axis=1)
    flat = (length > 1e-9) & (np.abs(normals[:, 2]) > 0.3 * np.maximum(length, 1e-12))
    footprints = {}
    for k, bid in enumerate(mesh.building_ids):
        tris = t[flat & (mesh.building_index == k)][:, :, :2]
        if not len(tris):
            continue
        shape = shapely.union_all([Polygon(x) for x in tris]).buffer(0.01).buffer(-0.01)
        polys = getattr(shape, "geoms", [shape])
        footprints[bid] = [np.asarray(p.exterior.coords)[:-1] for p in polys if p.geom_type == "Polygon" and p.area > 0]
    return TileMap(footprints,
                   {pid: np.asarray(p.position[:2], float) for pid, p in panoramas.items()},
                   {fid: np.asarray(f.centroid_local[:2], float) for fid, f in facades.items()},
                   np.asarray(model.origin[:2], float), model.crs)


def tile_map_svg(tile: TileMap, outcomes: Iterable[Mapping], *, width: int = 760) -> str:
    """An SVG map: footprints coloured by building WWR (grey: skipped, red: failed), panoramas
    as dots with a line to every façade they were used for, axes in model-CRS metres."""
    outcomes = list(outcomes)
    status = {o["building_id"]: o["status"] for o in outcomes}
    wwr, lines = {}, []
    for o in outcomes:
        facades = [f for f in (o.get("payload") or {}).get("facades", []) if f.get("status") == "done"]
        area = sum(float(f.get("area_m2") or 0) for f in facades)
        if facades and area > 0:
            wwr[o["building_id"]] = sum(float(f.get("wwr") or 0) * float(f.get("area_m2") or 0) for f in facades) / area
        for f in facades:
            for v in f.get("views", []):
                if v.get("panorama_id") in tile.panoramas and f["facade_id"] in tile.facade_centres:
                    lines.append((tile.panoramas[v["panorama_id"]], tile.facade_centres[f["facade_id"]]))
    pts = [r for rings in tile.footprints.values() for r in rings] + [np.atleast_2d(p) for p in tile.panoramas.values()]
    if not pts:
        return '<p class="muted">No footprints to map.</p>'
    allp = np.vstack(pts)
    lo, hi = allp.min(axis=0) - 5, allp.max(axis=0) + 5
    left, bottom, top_pad, right_pad = 70, 44, 10, 10
    scale = (width - left - right_pad) / max(hi[0] - lo[0], 1e-6)
    height = int(np.ceil((hi[1] - lo[1]) * scale)) + top_pad

    def xy(p):
        p = np.asarray(p, float)
        return left + (p[..., 0] - lo[0]) * scale, top_pad + (hi[1] - p[..., 1]) * scale

    e = html.escape
    parts = [(f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height + bottom}" role="img" '
             f'aria-label="map of the tile">')]
    for bid, rings in tile.footprints.items():
        st = status.get(bid, "skipped")
        fill = wwr_colour(wwr[bid]) if bid in wwr else STATUS_FILL.get(st, STATUS_FILL["skipped"])
        stroke = "#c00" if st == "failed" else "#333"
        tip = f"{bid}: {st}" + (f", WWR {wwr[bid]:.2f}" if bid in wwr else "")
        for ring in rings:
            x, y = xy(ring)
            d = "M" + "L".join(f"{a:.1f},{b:.1f}" for a, b in zip(x, y)) + "Z"
            parts.append(f'<a href="#{e(bid)}"><path d="{d}" fill="{fill}" stroke="{stroke}" stroke-width="1">'
                         f'<title>{e(tip)}</title></path></a>')
    for a, b in lines:
        (x0, y0), (x1, y1) = xy(a), xy(b)
        parts.append(f'<line x1="{x0:.1f}" y1="{y0:.1f}" x2="{x1:.1f}" y2="{y1:.1f}" stroke="#2b6cb0" '
                     f'stroke-width="0.8" stroke-opacity="0.7"/>')
    for pid, p in tile.panoramas.items():
        x, y = xy(p)
        parts.append(f'<circle cx="{x:.1f}" cy="{y:.1f}" r="3.5" fill="#2b6cb0" stroke="#fff"><title>{e(pid)}</title></circle>')
    # axes, world coordinates of the model CRS
    x_axis_y = top_pad + (hi[1] - lo[1]) * scale
    parts.append(f'<line x1="{left}" y1="{x_axis_y:.1f}" x2="{width - right_pad}" y2="{x_axis_y:.1f}" stroke="#333"/>'
                 f'<line x1="{left}" y1="{top_pad}" x2="{left}" y2="{x_axis_y:.1f}" stroke="#333"/>')
    for t in _nice_ticks(lo[0] + tile.origin[0], hi[0] + tile.origin[0]):
        x = left + (t - tile.origin[0] - lo[0]) * scale
        parts.append(f'<text x="{x:.1f}" y="{x_axis_y + 13:.1f}" font-size="10" text-anchor="middle">{t:.0f}</text>')
    for t in _nice_ticks(lo[1] + tile.origin[1], hi[1] + tile.origin[1]):
        y = top_pad + (hi[1] - (t - tile.origin[1])) * scale
        parts.append(f'<text x="{left - 4}" y="{y + 3:.1f}" font-size="10" text-anchor="end">{t:.0f}</text>')
    crs = f", {e(tile.crs)}" if tile.crs else ""
    parts.append(f'<text x="{(left + width) / 2:.0f}" y="{x_axis_y + 32:.1f}" font-size="11" text-anchor="middle">'
                 f'easting (m{crs})</text><text x="14" y="{x_axis_y / 2:.0f}" font-size="11" text-anchor="middle" '
                 f'transform="rotate(-90 14 {x_axis_y / 2:.0f})">northing (m{crs})</text></svg>')
    return "".join(parts)


def _map_legend() -> str:
    stops = [0.0, 0.2, 0.4, WWR_RAMP_MAX]
    ramp = "".join(f'<span class="sw" style="background:{wwr_colour(s)}"></span>{s:.1f}' for s in stops)
    return (f'<p class="legend">building WWR (–): {ramp}+ <span class="sw" style="background:{STATUS_FILL["skipped"]}">'
            f'</span>skipped / not seen <span class="sw" style="background:{STATUS_FILL["failed"]};border-color:#c00">'
            '</span>failed <span class="sw" style="background:#2b6cb0;border-radius:7px"></span>panorama, '
            'with a line to each façade it was used for</p>')


def colour_legend_html() -> str:
    """The one legend of the colours in every picture of the report (from :data:`drawing.LEGEND`)."""
    items = "".join(f'<span class="sw" style="background:rgb{rgb}"></span>{html.escape(text)}' for rgb, text in LEGEND)
    return f'<p class="legend"><b>Pictures:</b>{items}</p>'


def _view_link(bid: str, with_viewer: bool) -> str:
    if not with_viewer:
        return ""
    return f' <a href="{VIEWER_DIR}/index.html#building={html.escape(bid)}">3D view</a>'


def _facade_html(f: dict) -> str:
    e = html.escape
    if f.get("status") != "done":
        status = f.get("status", "skipped")
        return (f'<div class="facade {e(status)}"><b>{e(f["facade_id"])}</b> — {e(status)}: '
                f'{e(str(f.get("reason", "")))}</div>')
    head = (f'<b>{e(f["facade_id"])}</b> — {plural(int(f.get("n_windows", 0)), "window")}, '
            f'{plural(int(f.get("n_doors", 0)), "door")}, WWR {f.get("wwr", 0):.3f}')
    rows, imgs = [], []
    for v in f.get("views", []):
        if "error" in v:
            rows.append(f'<tr><td colspan="7">{e(str(v["error"]))}</td></tr>')
            continue
        frds = v.get("frds")
        rows.append(f'<tr><td>{e(v["panorama_id"])}</td><td>{v.get("distance_m", 0):.1f}</td>'
                    f'<td>{v.get("angle_deg", 0):.0f}</td><td>{v.get("visible_fraction", 0):.2f}</td>'
                    f'<td>{v.get("score", 0):.3f}</td><td>{"" if frds is None else f"{frds:.3f}"}</td>'
                    f'<td>{v.get("n_detections", 0)}</td></tr>')
        for key, alt in (("image_rectified", "rectified façade"), ("image_panorama", "panorama view")):
            if v.get(key):
                imgs.append(f'<img src="{e(v[key])}" alt="{alt} {e(v["panorama_id"])}" loading="lazy">')
    table = ('<table><tr><th>panorama</th><th>distance (m)</th><th>angle to normal (°)</th><th>visible fraction</th>'
             '<th>view score</th><th>FRDS</th><th>detections</th></tr>' + "".join(rows) + "</table>")
    return f'<div class="facade">{head}{table}{"".join(imgs)}</div>'


def report_index(outcomes: Iterable[Mapping], model_file: str | None) -> dict:
    """``report.json``: per building its status and per façade its results and pictures."""
    keys = ("facade_id", "status", "reason", "area_m2", "wwr", "n_windows", "n_doors", "views")
    return {"format": REPORT_FORMAT, "version": 1, "model": model_file,
            "buildings": [{"building_id": o["building_id"], "status": o["status"], "reason": o.get("reason"),
                           "facades": [{k: f.get(k) for k in keys if k in f}
                                       for f in (o.get("payload") or {}).get("facades", [])]}
                          for o in outcomes]}


def write_report(report_dir: str | Path, summary: dict, outcomes: Iterable[dict], *, title: str = "facadex report",
                 files: Mapping[str, str] | None = None, tile_map: TileMap | None = None,
                 model_path: str | Path | None = None) -> Path:
    """Write ``index.html``, ``report.json`` and (with ``model_path``) the 3D view.

    Parameters
    ----------
    report_dir : path
    summary : dict
        Extra rows of the summary table (str, int or float values).
    outcomes : iterable of dict
        Stored TaskOutcome dicts (building_id, status, reason, payload).
    files : mapping label → file name, optional
        The outputs the report describes ("LOD3 model", "openings table", ...).
    tile_map : TileMap, optional
        Footprints and panorama positions for the map; no map without it.
    model_path : path, optional
        The LOD3 model: its 3D view is written to ``DIR/viewer/`` and every building links to it.
    """
    e = html.escape
    report_dir = Path(report_dir)
    outcomes = sorted(outcomes, key=lambda o: o["building_id"])
    statuses = Counter(o["status"] for o in outcomes)
    wwrs, n_win, n_door = [], 0, 0
    sections = []
    with_viewer = model_path is not None
    for o in outcomes:
        facades = (o.get("payload") or {}).get("facades", [])
        for f in facades:
            if f.get("status") == "done":
                wwrs.append(f.get("wwr", 0.0))
                n_win += f.get("n_windows", 0)
                n_door += f.get("n_doors", 0)
        badge = f'<span class="{o["status"]}-badge">{o["status"]}</span>'
        reason = f' — {e(str(o["reason"]))}' if o.get("reason") else ""
        cls = ' class="failed"' if o["status"] == "failed" else ""
        sections.append(f'<section{cls}><h3 id="{e(o["building_id"])}">{e(o["building_id"])} {badge}{reason}'
                        f'{_view_link(o["building_id"], with_viewer)}</h3>'
                        + "".join(_facade_html(f) for f in facades) + "</section>")
    stats = "".join(f"<tr><th>{e(k)}</th><td>{e(str(v))}</td></tr>" for k, v in [
        ("buildings done", statuses.get("done", 0)), ("buildings skipped", statuses.get("skipped", 0)),
        ("buildings failed", statuses.get("failed", 0)), ("façades with openings", len(wwrs)),
        ("windows", n_win), ("doors", n_door),
        ("mean façade WWR", f"{np.mean(wwrs):.3f}" if wwrs else "–"),
    ] + [(k, v) for k, v in summary.items() if isinstance(v, (str, int, float))] + list((files or {}).items()))
    atomic_write_text(report_dir / "report.json",
                      json.dumps(report_index(outcomes, Path(model_path).name if model_path else None), indent=1))
    viewer = ""
    if with_viewer:
        export_viewer(model_path, report_dir / VIEWER_DIR, report_dir)
        viewer = f'<p><a href="{VIEWER_DIR}/index.html">Open the 3D view of the model</a> (opens from disk).</p>'
    tile = (f"<h2>Map of the tile</h2>{_map_legend()}{tile_map_svg(tile_map, outcomes)}" if tile_map is not None else "")
    page = (f'<!doctype html><html><head><meta charset="utf-8"><title>{e(title)}</title><style>{CSS}</style></head>'
            f'<body><h1>{e(title)}</h1><p class="muted">Open from disk; images are in img/.</p>{viewer}'
            f'<table>{stats}</table>{colour_legend_html()}{tile}'
            f'<h2>WWR distribution (façades)</h2>{wwr_histogram_svg(wwrs)}'
            f'<h2>Buildings</h2>{"".join(sections)}</body></html>')
    return atomic_write_text(report_dir / "index.html", page)
