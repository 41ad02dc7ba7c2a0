"""An accepted fit that hid a tilt: the tilt check of :func:`refine_pose`.

A synthetic street (``make_street(5, 8, "mixed")``, JPEG and noise) rendered level from a
known camera; the table says the camera is rolled 1°. The outline fit absorbs that roll
into the position and heading (0.2 m off) and its judge accepts it; what it leaves on the
roofline (``vertical_offset_after_px``) asks for the vertical edges, which level the
camera, and the levelled fit puts the camera back on its spot. A fit accepted from a
plain position and heading error leaves the roofline on the image and is not checked.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from facadex.panorama.record import PanoramaRecord, PlacedPanorama
from facadex.reconstruct import pose

WIDTH = 2048


@pytest.fixture(scope="module")
def street():
    from facadex.synthetic.render import render_panorama
    from facadex.synthetic.street import make_street

    sc = make_street(5, 8, "mixed")
    cam = sc.cameras[3]
    img = render_panorama(sc, cam.position, cam.heading_deg, 0.0, 0.0, WIDTH, seed=5, threads=1,
                          jpeg_quality=90, noise=2.0).rgb
    return sc, img, np.asarray(cam.position, float), float(cam.heading_deg)


def _placed(position, heading_deg, roll_deg=0.0) -> PlacedPanorama:
    rec = PanoramaRecord("pano", Path("pano.jpg"), 52.37, 4.90, heading_deg, 0.0, roll_deg)
    return PlacedPanorama(rec, np.asarray(position, float), heading_deg, "camera_z_m")


def test_a_roll_the_fit_absorbed_is_found_and_levelled(street):
    sc, img, C, h = street
    placed = _placed(C, h, roll_deg=1.0)
    hidden = pose.refine_pose(img, placed, sc.facades, tilt_check=False)
    assert hidden.accepted and hidden.reason == "ok"  # the judge accepts the fit that hid the roll
    assert 0.15 < np.linalg.norm(hidden.position - C) < 0.5 and hidden.apply(placed).record.roll_deg == 1.0
    assert hidden.vertical_offset_after_px > pose.TILT_CHECK_OFFSET_PX
    r = pose.refine_pose(img, placed, sc.facades)
    assert r.accepted and r.levelled, r.rescue
    out = r.apply(placed)
    assert abs(out.record.roll_deg) < 0.1 and abs(out.record.pitch_deg) < 0.1
    assert np.linalg.norm(out.position - C) < 0.05 and abs(out.heading_grid_deg - h) < 0.05
    assert r.rescue.startswith("tilt check (roofline ") and r.rescue.endswith(", levelled")


def test_a_fit_that_leaves_the_roofline_on_the_image_is_not_checked(street, monkeypatch):
    sc, img, C, h = street
    monkeypatch.setattr(pose, "measure_tilt", lambda *a, **k: pytest.fail("the vertical edges were measured"))
    placed = _placed(C + [0.6, -0.5, 0.2], h + 0.7)
    r = pose.refine_pose(img, placed, sc.facades)
    assert r.accepted and r.reason == "ok" and not r.levelled and r.rescue == ""
    assert 0.0 <= r.vertical_offset_after_px <= pose.TILT_CHECK_OFFSET_PX
    assert np.linalg.norm(r.position - C) < 0.05
