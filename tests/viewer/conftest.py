"""Fixtures of the viewer tests: small synthetic models, a matching report, a browser.

The browser is Debian's Chromium (``/usr/bin/chromium``, or ``$FACADEX_CHROMIUM``)
driven by playwright; playwright never downloads a browser here. Where either is missing
the browser tests skip with the reason, except under ``CI=true``, where that is a
failure (CI installs Chromium, see .ci/run).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest

from facadex.citymodel.lod3 import write_lod3
from facadex.pipeline.report import write_report
from facadex.synthetic.scene import write_truth
from facadex.synthetic.street import make_street
from facadex.viewer.server import make_server
from facadex.viewer.site import make_page

CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 # WebGL without a GPU: SwiftShader through ANGLE (Chromium refuses the silent fallback)
                 "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
VIEWPORT = {"width": 1000, "height": 640}


@pytest.fixture(scope="session")
def street_scene():
    """Two synthetic buildings with their true windows and doors (no rendering needed)."""
    return make_street(3, 2, kind="mixed")


@pytest.fixture(scope="session")
def lod3_model(street_scene, tmp_path_factory) -> Path:
    """An LOD2 + LOD3 model: the scene's truth (every opening a Window/Door surface)."""
    return Path(write_truth(street_scene, tmp_path_factory.mktemp("lod3") / "street_lod3.city.json"))


@pytest.fixture(scope="session")
def plain_model(street_scene, tmp_path_factory) -> Path:
    """The same buildings without any opening (no LOD3 geometry)."""
    return Path(write_lod3(street_scene.model, [], [], tmp_path_factory.mktemp("plain") / "street.city.json"))


def _picture(path: Path, colour) -> str:
    img = np.zeros((60, 90, 3), np.uint8)
    img[:] = colour
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), img)
    return path.name


@pytest.fixture(scope="session")
def report_dir(street_scene, lod3_model, tmp_path_factory) -> Path:
    """A report of ``lod3_model``: every façade of the first building done, seen by one
    panorama with two pictures; the other building skipped."""
    root = tmp_path_factory.mktemp("report")
    facades = sorted({o.facade_id for o in street_scene.openings})
    first = facades[0].split("/")[0]
    outcomes = []
    for bid in sorted({f.building_id for f in street_scene.facades}):
        rows = []
        for f in street_scene.facades:
            if f.building_id != bid:
                continue
            if bid == first:
                ops = [o for o in street_scene.openings if o.facade_id == f.facade_id]
                stem = f.facade_id.replace("/", "_")
                rows.append({"facade_id": f.facade_id, "status": "done", "area_m2": round(f.area_m2, 3),
                             "wwr": 0.25, "n_windows": sum(o.kind == "window" for o in ops),
                             "n_doors": sum(o.kind == "door" for o in ops),
                             "views": [{"panorama_id": "pano1", "distance_m": 12.0, "angle_deg": 15.0,
                                        "visible_fraction": 1.0, "score": 0.5, "frds": 0.97, "n_detections": 9,
                                        "image_rectified": "img/" + _picture(root / "img" / f"{stem}_rect.png", (0, 200, 0)),
                                        "image_panorama": "img/" + _picture(root / "img" / f"{stem}_pano.png", (200, 0, 0))}]})
            else:
                rows.append({"facade_id": f.facade_id, "status": "skipped", "reason": "behind"})
        status = "done" if bid == first else "skipped"
        outcomes.append({"building_id": bid, "status": status, "reason": None if status == "done" else "behind",
                         "payload": {"facades": rows}})
    write_report(root, {}, outcomes, model_path=lod3_model)
    return root


class RunningServer:
    def __init__(self, server):
        self.server = server
        self.thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
        self.thread.start()

    @property
    def url(self) -> str:
        return self.server.url

    def stop(self) -> None:
        self.server.shutdown()
        self.server.server_close()
        self.thread.join(5)


@pytest.fixture()
def served(lod3_model, report_dir):
    """The viewer of ``lod3_model`` with its report, on a free port of 127.0.0.1."""
    srv = RunningServer(make_server(make_page(lod3_model, report_dir), lod3_model, report_dir, port=0))
    yield srv
    srv.stop()


def _chromium() -> str | None:
    path = os.environ.get("FACADEX_CHROMIUM") or "/usr/bin/chromium"
    return path if Path(path).is_file() else shutil.which("chromium")


@pytest.fixture(scope="session")
def browser():
    """A headless Chromium context (fresh profile) driven by playwright; skips without one."""
    exe = _chromium()
    reason = None
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        reason = "playwright is not installed (pip install playwright; it drives Debian's chromium)"
    if reason is None and exe is None:
        reason = "no Chromium found at /usr/bin/chromium (apt-get install chromium, or set FACADEX_CHROMIUM)"
    if reason is not None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI=true but the browser tests cannot run: {reason}")
        pytest.skip(reason)
    profile = tempfile.mkdtemp(prefix="facadex-chromium-")
    with sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(profile, executable_path=exe, args=CHROMIUM_ARGS, headless=True,
                                                   viewport=VIEWPORT)
        yield ctx
        ctx.close()
    shutil.rmtree(profile, ignore_errors=True)


@pytest.fixture()
def open_viewer(browser):
    """``open_viewer(url)`` → (page, console messages); waits until the viewer is drawn."""
    pages = []

    def _open(url: str):
        page = browser.new_page()
        pages.append(page)
        messages = []
        page.on("console", lambda m: messages.append((m.type, m.text)))
        page.on("pageerror", lambda e: messages.append(("pageerror", str(e))))
        page.on("requestfailed", lambda r: messages.append(("requestfailed", r.url)))
        page.goto(url)
        page.wait_for_function("window.facadexViewer && window.facadexViewer.ready", timeout=30000)
        return page, messages

    yield _open
    for page in pages:
        page.close()


def save_screenshot(page, name: str) -> bytes:
    """A PNG of the page; also kept in ``$FACADEX_SCREENSHOTS/name`` when that is set (docs/)."""
    png = page.screenshot()
    folder = os.environ.get("FACADEX_SCREENSHOTS")
    if folder:
        Path(folder).mkdir(parents=True, exist_ok=True)
        (Path(folder) / name).write_bytes(png)
    return png
