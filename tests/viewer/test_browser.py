"""The viewer in a real browser (headless Chromium): loads, draws, picks, toggles LOD."""

import io
import json

import numpy as np
import pytest
from PIL import Image

from facadex.viewer.site import export_viewer
from tests.viewer.conftest import save_screenshot

pytestmark = pytest.mark.slow


def _pixels(png: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def _canvas_pixels(page, png: bytes) -> np.ndarray:
    box = page.locator("#view").bounding_box()
    img = _pixels(png)
    return img[int(box["y"]): int(box["y"] + box["height"]), int(box["x"]): int(box["x"] + box["width"])]


def _window_share(img: np.ndarray) -> float:
    """Fraction of pixels of the windows' hue (cyan: blue and green well above red, lit or shaded);
    walls, roofs, ground and the background have none of it."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return float(((b - r > 100) & (g - r > 60)).mean())


def _errors(messages):
    return [m for m in messages if m[0] in ("error", "pageerror", "requestfailed")]


def _window_item(page) -> int:
    return page.evaluate("FACADEX_SCENE.items.findIndex((it) => it.t === 'window')")


def test_served_page_draws_the_model(served, open_viewer):
    page, messages = open_viewer(served.url)
    png = save_screenshot(page, "viewer-lod3.png")
    assert _errors(messages) == []
    img = _canvas_pixels(page, png)
    background = np.array([0xe9, 0xee, 0xf2])
    drawn = (np.abs(img - background).sum(axis=-1) > 30).mean()
    assert 0.03 < drawn < 0.95  # the buildings cover part of the canvas, not none and not all
    assert _window_share(img) > 0.005  # windows are seen, in their colour
    assert len(np.unique(img.reshape(-1, 3) // 16, axis=0)) > 10  # shaded, not a flat fill
    assert page.evaluate("facadexViewer.drawn()")["window"] > 0


def test_exported_page_opens_from_disk(lod3_model, report_dir, tmp_path, open_viewer):
    index = export_viewer(lod3_model, tmp_path / "export", report_dir)
    page, messages = open_viewer(index.as_uri())
    assert _errors(messages) == []
    assert page.evaluate("facadexViewer.drawn()")["wall"] > 0
    img = _canvas_pixels(page, page.screenshot())
    assert _window_share(img) > 0.0005


def test_click_on_a_known_window_shows_its_attributes(served, open_viewer):
    page, messages = open_viewer(served.url)
    item = _window_item(page)
    expected = page.evaluate(f"FACADEX_SCENE.items[{item}]")
    assert page.evaluate(f"facadexViewer.lookAt({item})")
    box = page.locator("#view").bounding_box()
    page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    info = page.locator("#info")
    assert info.get_attribute("data-kind") == "window"
    assert int(info.get_attribute("data-item")) == item
    text = info.inner_text()
    assert expected["a"]["facadex_opening_id"] in text and "confidence" in text
    assert "façade " + expected["f"] in text
    save_screenshot(page, "viewer-window.png")
    assert _errors(messages) == []


def test_click_on_a_facade_shows_the_report_and_its_pictures(served, open_viewer):
    page, messages = open_viewer(served.url)
    # a wall of the building the report has done
    item = page.evaluate("""FACADEX_SCENE.items.findIndex((it) => it.t === 'wall' && it.f &&
        FACADEX_SCENE.report.buildings[FACADEX_SCENE.buildings[it.b].id].status === 'done' &&
        FACADEX_SCENE.report.buildings[FACADEX_SCENE.buildings[it.b].id].facades[it.f])""")
    assert item >= 0
    page.evaluate(f"facadexViewer.select({item})")
    text = page.locator("#info").inner_text()
    rep = page.evaluate(f"FACADEX_SCENE.report.buildings[FACADEX_SCENE.buildings[FACADEX_SCENE.items[{item}].b].id]"
                        f".facades[FACADEX_SCENE.items[{item}].f]")
    doors = "1 door" if rep["n_doors"] == 1 else f"{rep['n_doors']} doors"
    assert "status\tdone" in text and "views used\tpano1" in text
    assert f"openings\t{rep['n_windows']} windows, {doors}\n" in text
    imgs = page.locator("#info img")
    assert imgs.count() == 2
    page.wait_for_function("[...document.querySelectorAll('#info img')].every((i) => i.complete && i.naturalWidth === 90)")
    assert _errors(messages) == []


def test_lod_toggle_changes_what_is_drawn(served, open_viewer):
    page, messages = open_viewer(served.url)
    lod3 = page.evaluate("facadexViewer.drawn()")
    img3 = _canvas_pixels(page, page.screenshot())
    page.click("#lod2")
    lod2 = page.evaluate("facadexViewer.drawn()")
    img2 = _canvas_pixels(page, save_screenshot(page, "viewer-lod2.png"))
    assert page.evaluate("facadexViewer.lod()") == "lod2"
    assert "window" not in lod2 and lod3["window"] > 0
    assert lod2["wall"] < lod3["wall"]  # the LOD2 walls have no holes to triangulate around
    assert _window_share(img2) < 0.2 * _window_share(img3)
    page.click("#lod3")
    assert page.evaluate("facadexViewer.drawn()") == lod3
    assert _errors(messages) == []


def test_search_finds_a_building(served, open_viewer):
    page, _ = open_viewer(served.url)
    bid = page.evaluate("FACADEX_SCENE.buildings[1].id")
    page.fill("#search", bid)
    page.press("#search", "Enter")
    assert ("building " + bid) in page.locator("#info").inner_text()
    page.fill("#search", "NO-SUCH-BUILDING")
    page.press("#search", "Enter")
    assert "no building NO-SUCH-BUILDING" in page.locator("#msg").inner_text()


def test_a_model_without_openings_is_drawn(plain_model, tmp_path, open_viewer):
    index = export_viewer(plain_model, tmp_path / "plain")
    page, messages = open_viewer(index.as_uri())
    assert _errors(messages) == []
    drawn = page.evaluate("facadexViewer.drawn()")
    assert drawn["wall"] > 0 and drawn["roof"] > 0 and "window" not in drawn
    page.click("#lod2")
    assert page.evaluate("facadexViewer.drawn()") == drawn  # LOD2 is all there is


def test_report_link_opens_the_building_in_the_reports_own_view(report_dir, open_viewer):
    doc = json.loads((report_dir / "report.json").read_text())
    bid = next(b["building_id"] for b in doc["buildings"] if b["status"] == "done")
    page, messages = open_viewer((report_dir / "viewer" / "index.html").as_uri() + f"#building={bid}")
    assert ("building " + bid) in page.locator("#info").inner_text()
    item = page.evaluate("""FACADEX_SCENE.items.findIndex((it) => it.t === 'wall' && it.f &&
        (FACADEX_SCENE.report.buildings[FACADEX_SCENE.buildings[it.b].id].facades[it.f] || {}).status === 'done')""")
    page.evaluate(f"facadexViewer.select({item})")
    page.wait_for_function("[...document.querySelectorAll('#info img')].length === 2 && "
                           "[...document.querySelectorAll('#info img')].every((i) => i.complete && i.naturalWidth === 90)")
    assert _errors(messages) == []
