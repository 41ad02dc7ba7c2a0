import numpy as np
import pytest

from facadex.citymodel.opening import Opening, rectangle_uv
from facadex.geometry.polygon import iou_matrix
from facadex.panorama.rectified import RectifiedFacade
from facadex.reconstruct.fusion import ViewOpenings, fuse_views, register_views, seen_fraction


def win(u0, v0, u1, v1, pano, score=1.0):
    return Opening("b/0", "window", rectangle_uv(u0, v0, u1, v1), score=score, panorama_id=pano)


def rect(valid):
    h, w = valid.shape
    return RectifiedFacade("b/0", "x", np.zeros((h, w, 3), np.uint8), valid, 10.0, 0.0, h / 10.0)


def test_iou_matrix_known():
    m = iou_matrix([win(0, 0, 1, 1, "a").polygon_uv],
                   [win(0.5, 0, 1.5, 1, "b").polygon_uv, win(5, 5, 6, 6, "b").polygon_uv])
    assert m[0, 0] == pytest.approx(1 / 3) and m[0, 1] == 0.0


def test_matched_openings_average_by_weight():
    a = ViewOpenings("a", 3.0, (win(1.0, 1.0, 2.0, 2.0, "a"),))
    b = ViewOpenings("b", 1.0, (win(1.4, 1.0, 2.4, 2.0, "b"),))
    out = fuse_views([b, a])
    assert len(out) == 1
    assert out[0].bounds[0] == pytest.approx(1.1) and out[0].panorama_id == "a"


def test_unmatched_from_worse_view_kept_only_where_better_view_was_blind():
    valid = np.ones((100, 100), bool)
    valid[:, 50:] = False  # the better view saw only u < 5 m
    a = ViewOpenings("a", 2.0, (win(1, 1, 2, 2, "a"),), rect(valid))
    b = ViewOpenings("b", 1.0, (win(3, 3, 4, 4, "b"), win(7, 3, 8, 4, "b")), rect(np.ones((100, 100), bool)))
    out = fuse_views([a, b])
    assert sorted(o.bounds[0] for o in out) == [1, 7]


def test_seen_fraction_bounds():
    valid = np.zeros((100, 100), bool)
    valid[:, :50] = True
    r = rect(valid)
    assert seen_fraction(r, rectangle_uv(1, 1, 3, 3)) == pytest.approx(1.0)
    assert seen_fraction(r, rectangle_uv(6, 1, 8, 3)) == pytest.approx(0.0)
    assert seen_fraction(r, rectangle_uv(4, 1, 6, 3)) == pytest.approx(0.5, abs=0.06)


def test_iou_matrix_survives_invalid_polygons():
    bow = Opening("b/0", "window", np.array([[0, 0], [1, 1], [1, 0], [0, 1]], float))  # self-crossing
    m = iou_matrix([bow.polygon_uv], [win(0, 0, 1, 1, "b").polygon_uv])
    assert 0.0 < m[0, 0] <= 0.5


def test_fragment_in_the_better_view_gives_way_to_the_whole_opening():
    a = ViewOpenings("a", 2.0, (win(1.0, 1.0, 2.0, 1.5, "a"),))  # upper part hidden by a tree
    b = ViewOpenings("b", 1.0, (win(1.0, 1.0, 2.0, 3.0, "b"),))
    out = fuse_views([a, b])
    assert len(out) == 1 and out[0].bounds == pytest.approx((1.0, 1.0, 2.0, 3.0))
    # and a fragment seen by the worse view never replaces a whole one
    out = fuse_views([ViewOpenings("b", 2.0, b.openings), ViewOpenings("a", 1.0, a.openings)])
    assert len(out) == 1 and out[0].bounds == pytest.approx((1.0, 1.0, 2.0, 3.0))


def test_pose_weight_and_confidence_known_values():
    from facadex.reconstruct.fusion import POSE_RESIDUAL_HALF_PX, facade_confidence, pose_weight

    assert pose_weight(0.0) == 1.0 and pose_weight(float("nan")) == 1.0 and pose_weight(None) == 1.0
    assert pose_weight(POSE_RESIDUAL_HALF_PX) == pytest.approx(0.5)
    assert pose_weight(2 * POSE_RESIDUAL_HALF_PX) == pytest.approx(0.2)
    assert 0.0 < pose_weight(100.0) < 0.001
    assert facade_confidence([0.5, 0.8], 0.75) == pytest.approx(0.6)
    assert facade_confidence([0.9], None) == pytest.approx(0.9) and facade_confidence([], None) == 0.0


def test_a_view_with_a_poorly_confirmed_pose_moves_the_fused_opening_less():
    """Two views of equal selection score, 0.4 m apart: the well-posed one (residual 1 px)
    pulls the edge nearer itself than the poorly posed one (6 px)."""
    from facadex.reconstruct.fusion import pose_weight

    good, poor = pose_weight(1.0), pose_weight(6.0)
    a = ViewOpenings("a", 1.0 * good, (win(1.0, 1.0, 2.0, 2.0, "a"),))
    b = ViewOpenings("b", 1.0 * poor, (win(1.4, 1.0, 2.4, 2.0, "b"),))
    (out,) = fuse_views([a, b])
    expected = (good * 1.0 + poor * 1.4) / (good + poor)
    assert out.bounds[0] == pytest.approx(expected) and 1.05 < out.bounds[0] < 1.15
    assert out.panorama_id == "a"


def lattice(du=0.0, dv=0.0, pano="x", cols=(0.0, 2.0, 4.0, 6.0), rows=(1.0, 4.0, 7.0)):
    return tuple(win(u + du, v + dv, u + du + 1.0, v + dv + 1.8, pano) for u in cols for v in rows)


def test_register_openings_finds_the_shift_of_a_lattice():
    from facadex.reconstruct.fusion import register_openings

    ref = lattice()
    # the other view: centres 0.425 m up and 0.135 m right, one window missed, one false one, sizes off a little
    other = [win(*(np.array(o.bounds) + [0.12, 0.45, 0.15, 0.4]), "b") for o in lattice()[1:]]
    other.append(win(9.0, 1.0, 10.0, 2.5, "b"))
    r = register_openings(ref, other)
    assert r.n_pairs == 11
    assert r.du_m == pytest.approx(-0.135, abs=0.01) and r.dv_m == pytest.approx(-0.425, abs=0.01)


def test_register_openings_refuses_what_it_cannot_tell():
    from facadex.reconstruct.fusion import register_openings

    assert register_openings(lattice(), lattice(dv=0.4)[:2]) is None  # too few pairs
    # a whole bay away (2 m) is beyond the shifts searched: not taken for a match
    assert register_openings(lattice(cols=(0.0, 2.0, 4.0)), lattice(du=2.0, cols=(0.0, 2.0, 4.0))) is not None
    r = register_openings(lattice(cols=(0.0, 2.0, 4.0)), lattice(du=2.0, cols=(0.0, 2.0, 4.0)))
    assert (r.du_m, r.dv_m) == (0.0, 0.0)  # the overlapping columns agree unshifted
    assert register_openings(lattice(), lattice(du=1.5, dv=1.5)) is None


def test_fusion_registers_a_far_view_onto_the_near_one():
    """A near view (weight 3) and a far one (weight 1) whose windows sit 0.4 m up the wall:
    the fused windows land within 0.05 m of the near view's (the inverse-variance frame:
    0.4 / 10 = 0.04 m up), not halfway; without registration the edges average to 0.1 m."""
    near = ViewOpenings("near", 3.0, lattice(pano="near"))
    far = ViewOpenings("far", 1.0, lattice(dv=0.4, pano="far"))
    out = fuse_views([near, far])
    assert len(out) == 12
    dv = np.array([o.bounds[1] for o in sorted(out, key=lambda o: o.bounds)]) - \
        np.array([o.bounds[1] for o in sorted(near.openings, key=lambda o: o.bounds)])
    np.testing.assert_allclose(dv, 0.04, atol=1e-9)
    plain = fuse_views([near, far], register=False)
    assert np.median([o.bounds[1] for o in plain]) - np.median([o.bounds[1] for o in near.openings]) == \
        pytest.approx(0.1)
    # views that agree within REGISTER_MIN_SHIFT_M are left as they are
    close = ViewOpenings("far", 1.0, lattice(dv=0.2, pano="far"))
    assert [o.bounds for o in fuse_views([near, close])] == [o.bounds for o in fuse_views([near, close], register=False)]


def test_view_agreement_is_measured_on_the_registered_views():
    """Two views of one lattice, the far one 0.4 m up the wall: registered they agree
    exactly (mask IoU 1); as they come, each 1.0 × 1.8 m window overlaps its twin by
    1.4 of 2.2 m of height (IoU 7/11 ≈ 0.636)."""
    from types import SimpleNamespace

    from facadex.pipeline.job import view_agreement

    wall = SimpleNamespace(polygon_uv=np.array([[-1.0, 0.0], [8.0, 0.0], [8.0, 10.0], [-1.0, 10.0]]))
    near = ViewOpenings("near", 3.0, lattice(pano="near"))
    far = ViewOpenings("far", 1.0, lattice(dv=0.4, pano="far"))
    assert view_agreement(register_views([near, far])[0], wall) == pytest.approx(1.0, abs=0.01)
    assert view_agreement([near, far], wall) == pytest.approx(7.0 / 11.0, abs=0.02)
    assert view_agreement([near], wall) is None
