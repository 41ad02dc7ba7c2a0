"""When a refused fit is rescued: only where the given pose's roofline is off the image's.

A synthetic street (``make_street(7, 8, "canal")``) rendered level from a known camera.
The rescue (:func:`refine_pose`: vertical edges, then a height search) mends gross tilts
and heights; a refused fit whose start already has its eaves and ridges on their image
edges (``vertical_offset_px`` at most :data:`RESCUE_MIN_OFFSET_PX`) is not rescued, so
an exact pose whose fit is refused (here by a judge made strict) pays for no levelling
measurement and no second fit, while a height 3 m off or a roll of 1° is rescued.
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

    sc = make_street(7, 8, "canal")
    cam = sc.cameras[len(sc.cameras) // 2]
    img = render_panorama(sc, cam.position, cam.heading_deg, 0.0, 0.0, WIDTH, seed=7, threads=1).rgb
    return sc, img, np.asarray(cam.position, float), float(cam.heading_deg)


@pytest.fixture
def spies(monkeypatch):
    """Counts of the fits and of the levelling measurements the rescue asks for."""
    counts = {"fits": 0, "tilts": 0}
    fit, tilt = pose.fit_pose, pose.measure_tilt

    def counted_fit(*a, **k):
        counts["fits"] += 1
        return fit(*a, **k)

    def counted_tilt(*a, **k):
        counts["tilts"] += 1
        return tilt(*a, **k)

    monkeypatch.setattr(pose, "fit_pose", counted_fit)
    monkeypatch.setattr(pose, "measure_tilt", counted_tilt)
    return counts


def _placed(position, heading_deg, pitch_deg=0.0, roll_deg=0.0) -> PlacedPanorama:
    rec = PanoramaRecord("pano", Path("pano.jpg"), 52.37, 4.90, heading_deg, pitch_deg, roll_deg)
    return PlacedPanorama(rec, np.asarray(position, float), heading_deg, "camera_z_m")


def test_an_exact_pose_whose_fit_is_refused_is_not_rescued(street, spies):
    sc, img, C, h = street
    # a judge that asks for 0.5 px: the exact pose is neither confirmed early nor accepted
    r = pose.refine_pose(img, _placed(C, h), sc.facades, good_cost_px=0.5)
    assert not r.accepted and not r.levelled
    assert 0.0 <= r.vertical_offset_px <= 0.2  # eaves and ridges on their image edges
    assert spies == {"fits": 1, "tilts": 0}  # no levelling measured, no height searched
    assert r.rescue.startswith("not tried: the roofline at the start pose is 0.")
    np.testing.assert_array_equal(r.apply(_placed(C, h)).position, C)


def test_a_height_3_m_off_is_rescued(street, spies):
    sc, img, C, h = street
    r = pose.refine_pose(img, _placed(C + [0.0, 0.0, 3.0], h), sc.facades)
    assert r.accepted and r.height_searched, r.reason
    assert "height searched within ±5 m: accepted" in r.rescue
    assert spies["fits"] == 2 and spies["tilts"] == 1
    out = r.apply(_placed(C + [0.0, 0.0, 3.0], h))
    assert np.linalg.norm(out.position - C) < 0.1 and abs(out.heading_grid_deg - h) < 0.1


def test_a_roll_of_1_degree_is_rescued(street, spies):
    sc, img, C, h = street
    placed = _placed(C, h, roll_deg=1.0)
    r = pose.refine_pose(img, placed, sc.facades)
    assert r.accepted and r.levelled, r.reason
    assert r.rescue.startswith("roofline ") and ", levelled" in r.rescue and spies["tilts"] == 1
    out = r.apply(placed)
    assert abs(out.record.roll_deg) < 0.15 and abs(out.record.pitch_deg) < 0.15
    assert np.linalg.norm(out.position - C) < 0.1


def test_an_unknown_height_whose_scan_finds_the_assumed_one_is_fitted(street):
    """The height unknown and searched around the right elevation: the scan's best is the
    assumed height itself (dz 0 of -2, 0, +2 m), which is fitted and accepted, not refused as
    "within the fit's reach" (that stop is the rescue's, ``z_beyond_m`` > 0)."""
    sc, img, C, h = street
    r = pose.fit_pose(img, _placed(C, h), sc.facades, z_range=(C[2] - 2.0, C[2] + 2.0), z_step_m=2.0)
    assert r.accepted and r.height_searched, r.reason
    assert abs(r.position[2] - C[2]) < 0.1 and np.linalg.norm(r.position[:2] - C[:2]) < 0.1
