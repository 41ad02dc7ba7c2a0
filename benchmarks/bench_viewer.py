"""How fast the viewer converts and loads a tile of about 1,000 buildings (prints figures).

The tile: ``--streets`` synthetic streets of ``--buildings`` buildings (default 84 × 12 =
1,008), each street's truth (LOD2 + LOD3 with every window and door) merged into one
CityJSON file, so the LOD3 geometry is as heavy as a reconstructed one. Measured:

* the conversion (``facadex.viewer.site.make_page``: read, triangulate, façade ids), wall
  and CPU time, and the size of ``scene.js``;
* the page load in headless Chromium (Debian's, through playwright), from navigation to
  the first frame drawn, for the served page and the exported one (``file://``);
* interactivity: ms per frame while orbiting and ms per click pick, in the page.

    .venv/bin/python benchmarks/bench_viewer.py [--out /tmp/facadex-viewer-bench] [--streets 84]
        [--buildings 12] [--screenshot PNG]

The machine may be shared: wall times are loose, CPU times are given beside them.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
import threading
import time
from pathlib import Path

from facadex.citymodel.lod3 import write_lod3
from facadex.citymodel.merge import merge_models
from facadex.citymodel.reader import load_city_model
from facadex.synthetic.scene import write_truth
from facadex.synthetic.street import make_street
from facadex.viewer.server import make_server
from facadex.viewer.site import export_viewer, make_page

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.make_tile import street_origin  # noqa: E402 - the repository root is on the path only now

CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]


def make_big_model(out: Path, streets: int, buildings: int) -> Path:
    """The merged truth of ``streets`` streets on a grid (reused when present)."""
    path = out / f"tile_{streets}x{buildings}.city.json"
    if path.is_file():
        return path
    parts = []
    for i in range(streets):
        scene = make_street(500 + i, buildings, kind=("mixed", "canal", "modern")[i % 3],
                            origin_world=street_origin(i, 250.0, 10))
        parts.append(load_city_model(write_truth(scene, out / "streets" / f"street{i:03d}.city.json")))
    return Path(write_lod3(merge_models(parts), [], [], path))


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def load_in_browser(url: str, screenshot: Path | None = None) -> dict:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(tempfile.mkdtemp(prefix="facadex-bench-"),
                                                   executable_path="/usr/bin/chromium", args=CHROMIUM_ARGS,
                                                   headless=True, viewport={"width": 1280, "height": 800})
        page = ctx.new_page()
        errors = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        t0 = time.perf_counter()
        page.goto(url)
        page.wait_for_function("window.facadexViewer && window.facadexViewer.ready", timeout=120000)
        load_s = time.perf_counter() - t0
        timing = page.evaluate("facadexViewer.timeFrames(20)")
        if screenshot is not None:
            page.screenshot(path=str(screenshot))
        ctx.close()
    return {"load_s": round(load_s, 2), **{k: round(v, 1) for k, v in timing.items()}, "errors": errors}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("/tmp/facadex-viewer-bench"))
    ap.add_argument("--streets", type=int, default=84)
    ap.add_argument("--buildings", type=int, default=12)
    ap.add_argument("--screenshot", type=Path, default=None, help="PNG of the loaded tile")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    model = make_big_model(args.out, args.streets, args.buildings)
    print(f"model: {model} ({model.stat().st_size / 1e6:.1f} MB), made in {time.perf_counter() - t0:.1f} s")
    w0, c0 = time.perf_counter(), _cpu()
    page = make_page(model)
    wall, cpu = time.perf_counter() - w0, _cpu() - c0
    n_b = len(page.scene["buildings"])
    n_t = sum(b["count"] for g in page.scene["groups"].values() for b in g.values())
    size = len(page.files["scene.js"])
    print(f"conversion: {n_b} buildings, {len(page.scene['items'])} surfaces, {n_t} triangles; "
          f"{wall:.2f} s wall, {cpu:.2f} s CPU; scene.js {size / 1e6:.1f} MB")
    srv = make_server(page, model, port=0)
    thread = threading.Thread(target=srv.serve_forever, daemon=True)
    thread.start()
    try:
        served = load_in_browser(srv.url, args.screenshot)
    finally:
        srv.shutdown()
        srv.server_close()
    print(f"served page: loaded and drawn in {served['load_s']} s; {served['frame_ms']} ms per frame orbiting, "
          f"{served['pick_ms']} ms per pick; page errors: {served['errors'] or 'none'}")
    index = export_viewer(model, args.out / "export")
    exported = load_in_browser(index.as_uri())
    print(f"exported page (file://): loaded and drawn in {exported['load_s']} s; {exported['frame_ms']} ms per frame, "
          f"{exported['pick_ms']} ms per pick; page errors: {exported['errors'] or 'none'}")
    (args.out / "bench_viewer.json").write_text(json.dumps({
        "buildings": n_b, "triangles": n_t, "scene_js_bytes": size, "conversion_wall_s": round(wall, 2),
        "conversion_cpu_s": round(cpu, 2), "served": served, "exported": exported}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
