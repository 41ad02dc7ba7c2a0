"""The static HTML report: one page that opens from disk, images as files beside it.

Layout of ``DIR``::

    index.html        summary, WWR distribution, one section per building and façade
    img/*.jpg         rectified façades with openings, panorama views with re-projections

The per-façade images are written by the workers while they run (so no image is held
until the end); this module only assembles the page from the stored outcomes.
"""

from __future__ import annotations

import html
from collections import Counter
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from facadex.fileio import atomic_write_text

CSS = """
body{font-family:system-ui,sans-serif;margin:2em;color:#222;max-width:1400px}
h1{margin-bottom:0}.muted{color:#777}table{border-collapse:collapse;margin:1em 0}
td,th{border:1px solid #ddd;padding:.25em .6em;text-align:left;font-size:90%}
.facade{border:1px solid #ccc;border-radius:6px;padding:.6em;margin:.6em 0}
.facade img{max-height:320px;max-width:48%;margin:.2em;border:1px solid #999}
.skipped{background:#fafafa;color:#777}.failed{background:#fee}
.done-badge{color:#080}.skipped-badge{color:#a60}.failed-badge{color:#c00}
"""


def wwr_histogram_svg(values: Iterable[float], bins: int = 10, width: int = 420, height: int = 160) -> str:
    """An SVG bar chart of WWR values in [0, 1] (no plotting library needed)."""
    vals = np.clip(np.asarray(list(values), float), 0, 1)
    counts, edges = np.histogram(vals, bins=bins, range=(0, 1))
    top = max(int(counts.max()) if counts.size else 0, 1)
    bw = (width - 40) / bins
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height + 30}">']
    for i, c in enumerate(counts):
        h = (height - 10) * c / top
        x = 30 + i * bw
        parts.append(f'<rect x="{x:.1f}" y="{height - h:.1f}" width="{bw - 2:.1f}" height="{h:.1f}" fill="#4a90d9">'
                     f'<title>{edges[i]:.1f}–{edges[i + 1]:.1f}: {c}</title></rect>')
        if c:
            parts.append(f'<text x="{x + bw / 2 - 4:.1f}" y="{height - h - 2:.1f}" font-size="10">{c}</text>')
    for i in range(0, bins + 1, 2):
        parts.append(f'<text x="{30 + i * bw - 6:.1f}" y="{height + 14}" font-size="10">{edges[i]:.1f}</text>')
    parts.append(f'<text x="{width / 2 - 40}" y="{height + 28}" font-size="11">window-to-wall ratio</text></svg>')
    return "".join(parts)


def _facade_html(f: dict) -> str:
    e = html.escape
    if f.get("status") != "done":
        status = f.get("status", "skipped")
        return (f'<div class="facade {e(status)}"><b>{e(f["facade_id"])}</b> — {e(status)}: '
                f'{e(str(f.get("reason", "")))}</div>')
    head = (f'<b>{e(f["facade_id"])}</b> — {f.get("n_windows", 0)} windows, {f.get("n_doors", 0)} doors, '
            f'WWR {f.get("wwr", 0):.3f}')
    rows, imgs = [], []
    for v in f.get("views", []):
        frds = v.get("frds")
        rows.append(f'<tr><td>{e(v["panorama_id"])}</td><td>{v.get("distance_m", 0):.1f}</td>'
                    f'<td>{v.get("angle_deg", 0):.0f}</td><td>{v.get("visible_fraction", 0):.2f}</td>'
                    f'<td>{v.get("score", 0):.3f}</td><td>{"" if frds is None else f"{frds:.3f}"}</td>'
                    f'<td>{v.get("n_detections", 0)}</td></tr>')
        for key, alt in (("image_rectified", "rectified façade"), ("image_panorama", "panorama view")):
            if v.get(key):
                imgs.append(f'<img src="{e(v[key])}" alt="{alt} {e(v["panorama_id"])}" loading="lazy">')
    table = ('<table><tr><th>panorama</th><th>distance m</th><th>angle °</th><th>visible</th><th>view score</th>'
             '<th>FRDS</th><th>detections</th></tr>' + "".join(rows) + "</table>")
    return f'<div class="facade">{head}{table}{"".join(imgs)}</div>'


def write_report(report_dir: str | Path, summary: dict, outcomes: Iterable[dict], *, title: str = "facadex report") -> Path:
    """Write ``index.html``; ``outcomes`` are stored TaskOutcome dicts (building_id, status,
    reason, payload)."""
    e = html.escape
    outcomes = sorted(outcomes, key=lambda o: o["building_id"])
    statuses = Counter(o["status"] for o in outcomes)
    wwrs, n_win, n_door = [], 0, 0
    sections = []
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
        sections.append(f'<section{cls}><h3 id="{e(o["building_id"])}">{e(o["building_id"])} {badge}{reason}</h3>'
                        + "".join(_facade_html(f) for f in facades) + "</section>")
    stats = "".join(f"<tr><th>{e(k)}</th><td>{e(str(v))}</td></tr>" for k, v in [
        ("buildings done", statuses.get("done", 0)), ("buildings skipped", statuses.get("skipped", 0)),
        ("buildings failed", statuses.get("failed", 0)), ("façades with openings", len(wwrs)),
        ("windows", n_win), ("doors", n_door),
        ("mean façade WWR", f"{np.mean(wwrs):.3f}" if wwrs else "–"),
    ] + [(k, v) for k, v in summary.items() if isinstance(v, (str, int, float))])
    page = (f'<!doctype html><html><head><meta charset="utf-8"><title>{e(title)}</title><style>{CSS}</style></head>'
            f'<body><h1>{e(title)}</h1><p class="muted">Open from disk; images are in img/.</p>'
            f'<table>{stats}</table><h2>WWR distribution (façades)</h2>{wwr_histogram_svg(wwrs)}'
            f'<h2>Buildings</h2>{"".join(sections)}</body></html>')
    return atomic_write_text(Path(report_dir) / "index.html", page)
