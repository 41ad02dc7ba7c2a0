"""The pose fit's new evidence: the sky, an unknown camera height, the held-out judge.

A synthetic street (``make_street``) rendered from a camera raised well above the usual
mast, handed to :func:`refine_pose` with the height unknown (``z_range``): the 1-D scan
and the fit must find it. The judge (held-out outline points, the roofline over the sky)
must refuse a fit it does not confirm and say why.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from facadex.errors import ImageError, InputError
from facadex.panorama.record import PanoramaRecord, PlacedPanorama
from facadex.reconstruct.pose import UNKNOWN_HEIGHT_RANGE_M, refine_pose
from facadex.reconstruct.sky import sky_mask

WIDTH = 2048
RAISE_M = 4.0  # the true camera stands this much above the street's camera spot


def _placed(position, heading_deg) -> PlacedPanorama:
    rec = PanoramaRecord("pano", Path("pano.jpg"), 52.37, 4.90, heading_deg)
    return PlacedPanorama(rec, np.asarray(position, float), float(heading_deg), "ground+height")


@pytest.fixture(scope="module")
def raised():
    from facadex.synthetic.render import render_panorama
    from facadex.synthetic.street import make_street

    sc = make_street(3, 8, "modern")
    cam = sc.cameras[len(sc.cameras) // 2]
    truth = cam.position + np.array([0.0, 0.0, RAISE_M])
    img = render_panorama(sc, truth, cam.heading_deg, 0.0, 0.0, WIDTH, seed=3, threads=1).rgb
    ground = min(float(np.min(f.to_local(np.asarray(f.polygon_uv, float))[:, 2])) for f in sc.facades)
    return sc, img, truth, float(cam.heading_deg), ground


def test_sky_mask_known_answer():
    img = np.full((64, 128, 3), 210, np.uint8)  # an overcast sky
    img[24:, :] = 60  # the street and the buildings' walls
    img[10:64, 40:70] = 60  # a tower reaching up to row 10
    img[30:40, 50:60] = 220  # a window mirroring the sky: bright and smooth, walled in
    sky = sky_mask(img)
    assert sky[:8].all()  # the zenith band
    assert sky[5:9, 40:70].all() and not sky[12:, 40:70].any()  # the tower's top at row 10 (±1 px)
    assert not sky[30:40, 50:60].any()  # the window is not sky
    assert 0.25 < sky.mean() < 0.40
    assert not sky_mask(np.full((64, 128), 40, np.uint8)).any()  # no bright zenith: no sky
    with pytest.raises(ImageError):
        sky_mask(np.zeros((64, 64, 3), np.uint8))


def test_an_unknown_height_is_found(raised):
    """Camera 4 m above its spot, x/y off by ~0.6 m, heading by 0.6°, the table saying ground + 2.5 m."""
    sc, img, truth, heading, ground = raised
    given = np.array([truth[0] + 0.5, truth[1] - 0.35, ground + 2.5])
    lo, hi = UNKNOWN_HEIGHT_RANGE_M
    res = refine_pose(img, _placed(given, heading + 0.6), sc.facades, z_range=(ground + lo, ground + hi))
    assert res.accepted, res.reason
    assert res.height_searched
    assert truth[2] - 0.3 < res.position[2] < truth[2] + 0.3, (res.position[2], truth[2])
    assert 0.0 <= np.hypot(*(res.position - truth)[:2]) < 0.3
    assert abs(res.heading_grid_deg - heading) < 0.25
    # the judge's evidence: held-out points fall, the roofline leaves the sky
    assert res.held_out_after < 0.6 * res.held_out_before
    assert res.sky_inside_after <= res.sky_inside_before
    assert "accepted" in res.note("pano") and "height searched" in res.note("pano")


def test_without_a_height_range_the_same_error_is_out_of_the_fits_reach(raised):
    sc, img, truth, heading, ground = raised
    given = np.array([truth[0], truth[1], ground + 2.5])  # 4 m low, beyond ±1.5 m
    res = refine_pose(img, _placed(given, heading), sc.facades, rescue=False)
    assert not res.accepted and not res.height_searched
    np.testing.assert_array_equal(res.position, given)


def _given(position, heading_deg, pitch_deg=0.0, roll_deg=0.0) -> PlacedPanorama:
    """A panorama whose table gives its elevation (``camera_z_m``) and levelling."""
    rec = PanoramaRecord("pano", Path("pano.jpg"), 52.37, 4.90, heading_deg, pitch_deg, roll_deg)
    return PlacedPanorama(rec, np.asarray(position, float), float(heading_deg), "camera_z_m")


@pytest.mark.parametrize("dz_m", [-4.0, 3.0])
def test_a_wrong_given_height_is_rescued_by_the_height_search(raised, dz_m):
    """The table gives the height, 4 m too low or 3 m too high (a wrong datum, a bridge): the
    fit (±1.5 m) is refused, the rescue's height search (±5 m) finds it and is accepted."""
    sc, img, truth, heading, ground = raised
    res = refine_pose(img, _given(truth + np.array([0.0, 0.0, dz_m]), heading), sc.facades)
    assert res.accepted and res.reason == "ok", res.reason
    # 4 m low the ±5 m window would reach underground: it is floored at the ground + 0.5 m
    window = "±5 m" if dz_m > 0 else f"{ground + 0.5 - (truth[2] + dz_m):+.1f} … +5 m (floored above the ground)"
    assert res.height_searched and f"height searched within {window}: accepted" in res.rescue, res.rescue
    assert -0.2 < res.position[2] - truth[2] < 0.2, (res.position[2], truth[2])
    assert 0.0 <= np.hypot(*(res.position - truth)[:2]) < 0.2
    assert abs(res.heading_grid_deg - heading) < 0.2
    assert not res.levelled and "; vertical edges: " in res.note("pano")


@pytest.mark.parametrize("pitch_deg, roll_deg", [(1.0, 0.0), (0.0, -1.0)])
def test_a_wrong_given_levelling_is_levelled_by_the_vertical_edges(raised, pitch_deg, roll_deg):
    """The table says the camera is tilted 1° (it is level): the outline fit cannot tell a
    tilt from a height and is refused; the vertical edges measure the true vertical (the
    street is rendered level) and the camera is levelled, its position kept."""
    sc, img, truth, heading, ground = raised
    placed = _given(truth, heading, pitch_deg, roll_deg)
    res = refine_pose(img, placed, sc.facades)
    assert res.accepted and res.levelled, res.reason
    out = res.apply(placed)
    assert abs(out.record.pitch_deg) < 0.1 and abs(out.record.roll_deg) < 0.1
    np.testing.assert_allclose(out.position, truth, atol=0.05)
    assert "levelled" in res.rescue and "off the given" in res.rescue


def test_a_height_beyond_the_rescue_is_refused_and_the_pose_kept(raised):
    """7 m too low, beyond the rescue's ±5 m: nothing the judge accepts; the table's pose stays."""
    sc, img, truth, heading, ground = raised
    given = truth - np.array([0.0, 0.0, 7.0])
    placed = _given(given, heading)
    res = refine_pose(img, placed, sc.facades)
    assert not res.accepted and not res.levelled
    assert "floored above the ground): refused" in res.rescue  # the given height is underground
    out = res.apply(placed)
    np.testing.assert_array_equal(out.position, given)
    assert (out.record.pitch_deg, out.record.roll_deg) == (0.0, 0.0)


def test_a_fit_the_sky_does_not_confirm_is_refused(raised):
    """The same fit, judged with a sky test it cannot pass (no rise of the roofline over
    the sky allowed, and a fall demanded): refused, with the reason, the pose kept."""
    sc, img, truth, heading, ground = raised
    given = np.array([truth[0] + 0.5, truth[1] - 0.35, truth[2] + 0.3])
    res = refine_pose(img, _placed(given, heading), sc.facades, max_sky_gain=-1.0)
    assert not res.accepted and res.reason.startswith("the roofline moved onto the sky"), res.reason
    np.testing.assert_array_equal(res.position, given)
    assert "refused (the roofline moved onto the sky" in res.note("pano")
    # the fitted correction itself was right: the judge alone refused it
    assert np.hypot(*(given + res.delta[:3] - truth)[:2]) < 0.3


def test_a_model_drawn_over_the_sky_is_seen(raised):
    """With the camera given 3 m too low the roofline is drawn over the sky; at the fit much
    less (some roofline points of this street have sky just below them even at the true
    pose: the renderer's roofs, thin parapets)."""
    sc, img, truth, heading, ground = raised
    res = refine_pose(img, _placed(truth - np.array([0.0, 0.0, 3.0]), heading), sc.facades,
                      z_range=(ground + 0.5, ground + 15.0))
    assert res.accepted and abs(res.position[2] - truth[2]) < 0.3
    assert 0.8 < res.sky_inside_before <= 1.0
    assert 0.0 <= res.sky_inside_after < 0.4


def test_an_empty_height_range_raises(raised):
    sc, img, truth, heading, _ = raised
    with pytest.raises(InputError):
        refine_pose(img, _placed(truth, heading), sc.facades, z_range=(5.0, 5.0))
