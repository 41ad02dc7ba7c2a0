"""Cross-view agreement on hand-made views."""

from __future__ import annotations

import numpy as np
import pytest

from facadex.citymodel.opening import Opening, rectangle_uv
from facadex.errors import InputError
from facadex.evaluate.agreement import cross_view_agreement, pairwise_agreement, rasterise_openings


def w(u, v, s=1.0, pano=None, fid="f"):
    return Opening(fid, "window", rectangle_uv(u, v, u + s, v + s), panorama_id=pano)


def test_identical_views_agree_fully():
    a = [w(0, 0), w(2, 0), w(4, 1.5)]
    r = cross_view_agreement(a, a)
    assert r.mask_iou == 1.0 and r.f1 == 1.0 and r.mean_iou == pytest.approx(1.0)
    assert r.area_a_m2 == pytest.approx(3.0, rel=1e-9)


def test_half_metre_shift_gives_one_third():
    a = [w(0, 0), w(3, 0)]
    b = [w(0.5, 0), w(3.5, 0)]
    r = cross_view_agreement(a, b, resolution_m=0.02)
    assert r.mask_iou == pytest.approx(1 / 3, abs=1e-9)
    assert r.f1 == 0.0  # IoU 1/3 per instance: no match at 0.5
    r = cross_view_agreement(a, b, iou_threshold=0.3)
    assert r.f1 == 1.0 and r.mean_iou == pytest.approx(1 / 3)


def test_missing_openings_and_empty_views():
    a = [w(0, 0), w(2, 0), w(4, 0), w(6, 0)]
    r = cross_view_agreement(a, a[:2])
    assert r.mask_iou == pytest.approx(0.5) and r.recall == pytest.approx(0.5) and r.precision == 1.0
    assert r.f1 == pytest.approx(2 / 3)
    assert cross_view_agreement(a, []).mask_iou == 0.0
    assert cross_view_agreement([], []).mask_iou == 1.0


def test_region_limits_the_comparison():
    a = [w(0, 0), w(5, 0)]
    b = [w(0, 0)]  # view b did not see the right half of the wall
    assert cross_view_agreement(a, b).mask_iou == pytest.approx(0.5)
    region = rectangle_uv(-1, -1, 3, 3)
    assert cross_view_agreement(a, b, region_uv=region).mask_iou == pytest.approx(1.0)


def test_rasterise_cell_centres():
    m = rasterise_openings([w(0.0, 0.0, 1.0)], (0.0, 0.0, 2.0, 1.0), 0.1)
    assert m.shape == (10, 20) and m.sum() == 100 and m[:, :10].all()
    tri = Opening("f", "window", np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 2.0]]))
    m = rasterise_openings([tri], (0, 0, 2, 2), 0.01)
    assert m.sum() * 1e-4 == pytest.approx(2.0, rel=0.02)
    with pytest.raises(InputError):
        rasterise_openings([tri], (0, 0, 0, 2), 0.01)


def test_pairwise_over_panoramas():
    ops = [w(0, 0, pano="p1"), w(2, 0, pano="p1"), w(0, 0, pano="p2"), w(2.1, 0, pano="p2"), w(0, 0, pano="p3"),
           w(0, 0, pano="p1", fid="g"), w(9, 9)]  # no panorama id: ignored
    res = pairwise_agreement(ops)
    assert [(r.facade_id, r.view_a, r.view_b) for r in res] == [("f", "p1", "p2"), ("f", "p1", "p3"), ("f", "p2", "p3")]
    assert res[0].f1 == 1.0 and 0.9 < res[0].mask_iou < 1.0
    assert res[1].recall == pytest.approx(0.5) and res[1].mask_iou == pytest.approx(0.5)


def test_rasterised_openings_equal_the_point_test_at_every_cell_centre():
    from facadex.geometry.polygon import points_in_polygon

    rng = np.random.default_rng(11)
    ops = [w(0.3, 0.5, 1.2), w(2.0, 0.02, 0.98),  # a rectangle, one with edges on cell borders
           Opening("f", "window", np.array([[4.0, 0.0], [6.0, 0.0], [5.0, 1.7]])),  # a gable
           Opening("f", "door", rectangle_uv(1.0, 1.0, 2.0, 2.0) + rng.normal(0, 0.01, (4, 2)))]  # a contour
    bounds, res = (-0.1, -0.1, 6.3, 2.3), 0.02
    mask = rasterise_openings(ops, bounds, res)
    h, wd = mask.shape
    u = bounds[0] + (np.arange(wd) + 0.5) * res
    v = bounds[3] - (np.arange(h) + 0.5) * res
    U, V = np.meshgrid(u, v)
    want = np.zeros_like(mask)
    for o in ops:
        want |= points_in_polygon(U, V, o.polygon_uv)
    np.testing.assert_array_equal(mask, want)
    assert 0.36 * mask.size > mask.sum() > 0.28 * mask.size  # 5.1 of 15.4 m²
