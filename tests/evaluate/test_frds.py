"""FRDS (the paper's Eq. 5) and the re-projection of openings into views."""

import numpy as np
import pytest

from facadex.citymodel.facade import Facade, FacadeSegment
from facadex.citymodel.opening import Opening, rectangle_uv
from facadex.detect.base import Detection
from facadex.errors import GeometryError, InputError
from facadex.evaluate.frds import (
    frds,
    frds_for_facade,
    reproject_openings,
    reproject_openings_to_panorama,
    reproject_openings_to_rectified,
)
from facadex.geometry.pinhole import PinholeCamera, intrinsics, look_at_rotation
from facadex.geometry.polygon import fill_polygons
from facadex.geometry.spherical import SphericalCamera
from facadex.panorama.rectified import RectifiedFacade
from facadex.reconstruct.paper_camera import (
    estimate_paper_camera,
    frame_facade,
    oblique_panorama,
    openings_from_crop,
    perspective_crop,
    planar_facade,
    true_camera,
    window_grid_uv,
)


@pytest.fixture(scope="module")
def wall():
    return planar_facade(12.0, 9.0, facade_id="b1/0")


def _windows(wall):
    return [Opening(wall.facade_id, "window", p) for p in window_grid_uv(wall)]


# ---------------------------------------------------------------- Eq. 5 on known masks


def test_frds_known_masks():
    a = np.zeros((10, 20), bool)
    a[:, :10] = True
    b = np.zeros((10, 20), bool)
    b[:, 5:15] = True
    c = np.zeros((10, 20), bool)
    c[:5, :10] = True
    assert frds(a, a) == 1.0
    assert frds(a, ~a) == 0.0
    assert frds(a, b) == pytest.approx(0.5)  # half of each overlaps
    assert frds(a, c) == pytest.approx(2 * 50 / (100 + 50))  # c inside a, half its size
    assert frds(a.astype(np.uint8), c.astype(np.float32)) == pytest.approx(2 / 3)


def test_frds_soft_values_follow_eq5():
    rp = np.array([[1.0, 0.5], [0.0, 0.25]])
    gt = np.array([[1.0, 1.0], [0.5, 0.0]])
    expected = 2 * (1 + 0.5) / ((1 + 0.25 + 0.0625) + (1 + 1 + 0.25))
    assert frds(rp, gt) == pytest.approx(expected)


def test_frds_empty_and_valid():
    z = np.zeros((4, 4), bool)
    one = z.copy()
    one[1, 1] = True
    assert frds(z, z) == 1.0  # perfect match of two empty views
    assert np.isnan(frds(z, z, both_empty=np.nan))
    assert frds(z, one) == 0.0 and frds(one, z) == 0.0
    other = z.copy()
    other[3, 3] = True
    valid = np.ones((4, 4), bool)
    valid[3, 3] = False
    assert frds(one, one | other) == pytest.approx(2 / 3)
    assert frds(one, one | other, valid=valid) == 1.0


def test_frds_rejects_bad_masks():
    with pytest.raises(InputError):
        frds(np.zeros((3, 3)), np.zeros((3, 4)))
    with pytest.raises(InputError):
        frds(np.full((3, 3), 2.0), np.zeros((3, 3)))
    with pytest.raises(InputError):
        frds(np.zeros(9), np.zeros(9))
    with pytest.raises(InputError):
        frds(np.zeros((3, 3)), np.zeros((3, 3)), valid=np.ones((2, 2), bool))


# ---------------------------------------------------------------- re-projection, perspective


def test_reproject_frontal_window_area(wall):
    # fronto-parallel camera at the window's height: a 2 m × 1.5 m window at 10 m, f = 500
    K = intrinsics(500, 500, 319.5, 239.5)
    cam = PinholeCamera.from_center(K, look_at_rotation([0, 1, 0]), [6.0, -10.0, 4.5], 640, 480)
    op = Opening(wall.facade_id, "window", rectangle_uv(5.0, 3.75, 7.0, 5.25))
    mask = reproject_openings([op], wall, cam)
    assert mask.shape == (480, 640)
    assert mask.sum() == pytest.approx(100 * 75, abs=2 * (100 + 75))  # (2·500/10) × (1.5·500/10)
    rows, cols = np.nonzero(mask)
    assert cols.min() == pytest.approx(270, abs=1) and cols.max() == pytest.approx(369, abs=1)
    assert rows.min() == pytest.approx(202, abs=1) and rows.max() == pytest.approx(276, abs=1)
    assert not reproject_openings([], wall, cam).any()
    with pytest.raises(InputError):
        reproject_openings([op], wall, cam, shape=(10, 10))
    with pytest.raises(InputError):
        reproject_openings([Opening("x/1", "window", op.polygon_uv)], wall, cam)
    behind = PinholeCamera.from_center(K, look_at_rotation([0, -1, 0]), [6.0, -10.0, 4.5], 640, 480)
    with pytest.raises(GeometryError):
        reproject_openings([op], wall, behind)


def test_truth_reprojected_by_true_camera_scores_one(wall):
    pin = frame_facade(oblique_panorama(wall, 15.0, 45.0), wall, out_width=512)
    ops = _windows(wall)
    ref = fill_polygons([pin.project(wall.to_local(o.polygon_uv))[0] for o in ops], pin.shape)
    assert ref.sum() > 1000
    assert frds_for_facade(ops, wall, pin, ref) == 1.0


def test_frds_is_blind_to_the_paper_cameras_metric_error(wall):
    """The paper's evaluation is circular: its own camera re-projects its own back-projection."""
    cam = oblique_panorama(wall, 15.0, 45.0, width=512)
    crop = perspective_crop(np.zeros((256, 512, 3), np.uint8), cam, wall, margin=0.0, out_width=512)
    truth = _windows(wall)
    dets = [Detection("window", crop.camera.project(wall.to_local(o.polygon_uv))[0], 1.0) for o in truth]
    seg_mask = fill_polygons([d.polygon_px for d in dets], crop.shape)  # the "image reference"
    paper = estimate_paper_camera(crop, wall)
    ops = openings_from_crop(dets, crop, wall, paper)
    err = np.median([np.abs(o.polygon_uv.mean(0) - t.polygon_uv.mean(0)).max() for o, t in zip(ops, truth)])
    assert err > 0.5  # windows half a metre and more off on the wall …
    assert frds_for_facade(ops, wall, paper, seg_mask) > 0.99  # … and the paper's FRDS is ~1
    fair = frds_for_facade(ops, wall, true_camera(crop), seg_mask)  # re-projected truthfully
    assert fair < 0.6


# ---------------------------------------------------------------- re-projection, panorama


def _raycast_mask(openings, wall, cam: SphericalCamera):
    """Independent rasteriser: each pixel's ray meets the wall y = 0 inside an opening."""
    cols, rows = np.meshgrid(np.arange(cam.width, dtype=float), np.arange(cam.height, dtype=float))
    d = cam.pixel_to_ray(cols, rows)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -cam.position[1] / d[..., 1]
    hit = cam.position + s[..., None] * d
    out = np.zeros(d.shape[:2], bool)
    for o in openings:
        u0, v0, u1, v1 = o.bounds
        out |= (s > 0) & (hit[..., 0] > u0) & (hit[..., 0] < u1) & (hit[..., 2] > v0) & (hit[..., 2] < v1)
    return out


@pytest.mark.parametrize("heading_offset", [0.0, 180.0])
def test_reproject_to_panorama_matches_ray_casting(wall, heading_offset):
    base = oblique_panorama(wall, 12.0, 30.0, width=2048)
    # aim at a window's centre (u = 7.5 m): with the 180° offset the seam runs through it
    to_window = np.degrees(np.arctan2(*(wall.to_local([7.5, 4.5]) - base.position)[:2]))
    cam = SphericalCamera.from_pose(base.position, to_window + heading_offset, 2.0, 1.0, 2048)
    ops = _windows(wall)
    got = reproject_openings_to_panorama(ops, wall, cam.with_width(8000), (1024, 2048))
    ref = _raycast_mask(ops, wall, cam)
    assert ref.sum() > 2000
    inter, union = np.sum(got & ref), np.sum(got | ref)
    assert inter / union > 0.95
    assert frds(got, ref) > 0.97
    if heading_offset == 180.0:  # the wall is behind: openings straddle the seam
        assert got[:, 0].any() and got[:, -1].any()


def test_reproject_to_panorama_refuses_a_pole_and_bad_shapes():
    # a "ceiling" façade right above the camera: its opening surrounds the zenith
    seg = FacadeSegment(np.array([-5.0, -5.0, 10.0]), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]),
                        np.array([0, 0, -1.0]), 0.0, 10.0)
    ceiling = Facade("c/0", "c", ("c",), "2.2", (seg,), rectangle_uv(0, 0, 10, 10))
    op = Opening("c/0", "window", rectangle_uv(4, 4, 6, 6))
    cam = SphericalCamera.from_pose([0.0, 0.0, 0.0], 0.0, 0, 0, 512)
    with pytest.raises(GeometryError, match="pole"):
        reproject_openings_to_panorama([op], ceiling, cam, (256, 512))
    with pytest.raises(InputError):
        reproject_openings_to_panorama([op], ceiling, cam, (256, 256))


def test_reproject_to_rectified_known_pixels(wall):
    rect = RectifiedFacade("b1/0", "p1", np.zeros((180, 240, 3), np.uint8), np.ones((180, 240), bool), 20.0, 0.0, 9.0)
    op = Opening("b1/0", "window", rectangle_uv(1.0, 2.0, 2.5, 4.0))  # 30 × 40 px at 20 px/m
    mask = reproject_openings_to_rectified([op], rect)
    assert mask.sum() == 30 * 40
    rows, cols = np.nonzero(mask)
    assert (cols.min(), cols.max()) == (20, 49) and (rows.min(), rows.max()) == (100, 139)
    assert frds(mask, mask) == 1.0
    with pytest.raises(InputError):
        reproject_openings_to_rectified([Opening("x/1", "window", op.polygon_uv)], rect)


def test_boolean_masks_score_as_their_float_copies():
    rng = np.random.default_rng(5)
    for k in range(20):
        a, b = rng.random((30, 40)) < 0.3, rng.random((30, 40)) < rng.choice([0.0, 0.5])
        valid = rng.random((30, 40)) < 0.8 if k % 2 else None
        assert frds(a, b, valid=valid) == frds(a.astype(float), b.astype(float), valid=valid)
    empty = np.zeros((3, 3), bool)
    assert frds(empty, empty) == 1.0 and np.isnan(frds(empty, empty, both_empty=float("nan")))
    with pytest.raises(InputError):
        frds(empty, np.zeros((3, 4), bool))
    with pytest.raises(InputError):
        frds(empty, empty, valid=np.ones((2, 2), bool))
