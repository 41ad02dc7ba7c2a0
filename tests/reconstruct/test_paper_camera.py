"""The paper's camera as a baseline: crops, Eq. 3–4, back-projection, what it costs."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from facadex.citymodel.facade import Facade, FacadeSegment
from facadex.citymodel.opening import rectangle_uv
from facadex.detect.base import Detection
from facadex.errors import GeometryError, ImageError, InputError
from facadex.geometry.pinhole import PinholeCamera, intersect_rays_plane, intrinsics, look_at_rotation
from facadex.geometry.spherical import SphericalCamera
from facadex.reconstruct.paper_camera import (
    F_INIT_PAPER,
    PerspectiveCrop,
    backproject,
    corner_error_study,
    corner_error_table,
    densify_uv,
    eq2_backproject,
    estimate_paper_camera,
    frame_facade,
    oblique_panorama,
    openings_from_crop,
    paper_rotation,
    perspective_crop,
    planar_facade,
    reconstruct_with_paper_camera,
    true_camera,
    window_grid_uv,
)

DOC = Path(__file__).resolve().parents[2] / "docs" / "paper-baseline.md"


@pytest.fixture(scope="module")
def wall():
    return planar_facade(12.0, 9.0, facade_id="b1/0")


@pytest.fixture(scope="module")
def corners(wall):
    return window_grid_uv(wall).reshape(-1, 2)


def _errors(wall, corners, angle_deg, *, distance=15.0, height=2.5, margin=0.0, framing="centred"):
    pano = oblique_panorama(wall, distance, angle_deg, camera_height_m=height)
    pin = frame_facade(pano, wall, margin=margin, framing=framing)
    xy, depth = pin.project(wall.to_local(corners))
    assert np.all(depth > 0)
    paper = estimate_paper_camera(pin, wall)
    e_paper = np.linalg.norm(backproject(xy, paper, wall) - corners, axis=-1)
    e_true = np.linalg.norm(backproject(xy, pin, wall) - corners, axis=-1)
    return e_paper, e_true


# ---------------------------------------------------------------- pinhole maths


def test_look_at_rotation_axes():
    R = look_at_rotation([1.0, 1.0, 0.0])
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[2], [2**-0.5, 2**-0.5, 0], atol=1e-12)  # z forward
    np.testing.assert_allclose(R[0], [2**-0.5, -(2**-0.5), 0], atol=1e-12)  # x right (south-east)
    np.testing.assert_allclose(R[1], [0, 0, -1], atol=1e-12)  # y down
    with pytest.raises(GeometryError):
        look_at_rotation([0.0, 0.0, 2.0])


@settings(max_examples=100, deadline=None)
@given(
    x=st.floats(-500, 1500), y=st.floats(-500, 1000),
    yaw=st.floats(-180, 180), pitch=st.floats(-60, 60),
)
def test_pinhole_pixel_ray_round_trip(x, y, yaw, pitch):
    a, p = np.radians(yaw), np.radians(pitch)
    fwd = [np.cos(p) * np.sin(a), np.cos(p) * np.cos(a), np.sin(p)]
    cam = PinholeCamera.from_center(intrinsics(800, 820, 511.5, 383.5), look_at_rotation(fwd), [3.0, -4.0, 2.0], 1024, 768)
    X = cam.center + 7.5 * cam.pixel_to_ray([x, y])
    xy, depth = cam.project(X)
    np.testing.assert_allclose(xy, [x, y], atol=1e-7)
    assert depth > 0


def test_pinhole_projects_known_point_and_marks_behind():
    cam = PinholeCamera.from_center(intrinsics(100, 100, 50, 40), look_at_rotation([0, 1, 0]), [0, 0, 0], 101, 81)
    xy, z = cam.project([[1.0, 10.0, 2.0], [0.0, -1.0, 0.0]])
    np.testing.assert_allclose(xy[0], [60.0, 20.0])  # right → +x, up → -y
    assert z[0] == pytest.approx(10.0) and z[1] == pytest.approx(-1.0)
    assert np.all(np.isnan(xy[1]))
    np.testing.assert_allclose(cam.center, 0.0, atol=1e-12)


def test_pinhole_rejects_bad_inputs():
    with pytest.raises(InputError):
        PinholeCamera(np.eye(3), np.diag([1.0, 1.0, -1.0]), [0, 0, 0], 10, 10)  # reflection
    with pytest.raises(InputError):
        PinholeCamera(np.ones((3, 3)), np.eye(3), [0, 0, 0], 10, 10)


def test_intersect_rays_plane_refuses_parallel_and_behind():
    n = [0.0, -1.0, 0.0]
    p = intersect_rays_plane([0, -5, 0], [[0, 1, 0], [0.3, 1, 0.1]], [0, 0, 0], n)
    np.testing.assert_allclose(p[:, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(p[1], [1.5, 0.0, 0.5])
    with pytest.raises(GeometryError, match="parallel"):
        intersect_rays_plane([0, -5, 0], [[1, 0, 0]], [0, 0, 0], n)
    with pytest.raises(GeometryError, match="away"):
        intersect_rays_plane([0, -5, 0], [[0, -1, 0]], [0, 0, 0], n)


# ---------------------------------------------------------------- the paper's R


@pytest.mark.parametrize("az_deg", [0, 30, 90, 135, 180, 225, 270, 333])
def test_paper_rotation_is_level_camera_looking_into_the_facade(az_deg):
    """R = R_x(90°)·R_y(0)·R_z(π-β) (Fig. 5) equals the level camera looking along -n."""
    a = np.radians(az_deg)
    n = np.array([np.sin(a), np.cos(a), 0.0])  # outward normal, compass azimuth az
    beta = np.arctan2(-n[0], n[1])
    np.testing.assert_allclose(paper_rotation(beta), look_at_rotation(-n), atol=1e-12)


# ---------------------------------------------------------------- framing


@pytest.mark.parametrize("angle", [0.0, 45.0, 60.0])
def test_frame_centres_the_facade_and_holds_its_corners(wall, angle):
    pano = oblique_panorama(wall, 15.0, angle)
    pin = frame_facade(pano, wall, margin=0.05)
    xy, _ = pin.project(wall.centroid_local)
    np.testing.assert_allclose(xy, [(pin.width - 1) / 2, (pin.height - 1) / 2], atol=1e-9)
    np.testing.assert_allclose(pin.center, pano.position, atol=1e-12)
    assert abs(pin.K[0, 0] - pin.K[1, 1]) < 1e-12  # square pixels
    c, _ = pin.project(wall.to_local(wall.polygon_uv))
    dx = np.abs(c[:, 0] - (pin.width - 1) / 2).max()
    assert dx * 1.05 == pytest.approx(pin.width / 2, rel=1e-9)  # widest corner + 5 % = the edge
    assert np.all(np.abs(c[:, 1] - (pin.height - 1) / 2) <= pin.height / 2)


def test_tight_framing_touches_the_outline(wall):
    pin = frame_facade(oblique_panorama(wall, 15.0, 45.0), wall, margin=0.0, framing="tight")
    c, _ = pin.project(wall.to_local(wall.polygon_uv))
    assert c[:, 0].min() == pytest.approx(-0.5, abs=1e-9) and c[:, 0].max() == pytest.approx(pin.width - 0.5, abs=1e-9)
    assert c[:, 1].min() == pytest.approx(-0.5, abs=1e-9) and c[:, 1].max() == pytest.approx(pin.height - 0.5, abs=0.5)
    xy, _ = pin.project(wall.centroid_local)  # at 45° the crop centre is not the façade centre
    assert abs(xy[0] - (pin.width - 1) / 2) > 20


def test_tall_narrow_facade_keeps_the_crop_bounded():
    tower = planar_facade(1.0, 20.0)
    pin = frame_facade(oblique_panorama(tower, 15.0, 0.0), tower, max_side=2048)
    assert 2048 - 2048 / pin.width - 1 <= pin.height <= 2048 and pin.width < 200
    c, _ = pin.project(tower.to_local(tower.polygon_uv))
    assert np.all((c[:, 0] > -0.5) & (c[:, 0] < pin.width - 0.5))
    assert np.all((c[:, 1] > -1.0) & (c[:, 1] < pin.height))


def test_frame_refusals(wall):
    behind = SphericalCamera.from_pose([6.0, 15.0, 2.5], 180.0, 0, 0, 2048)
    with pytest.raises(GeometryError, match="behind"):
        frame_facade(behind, wall)
    close = oblique_panorama(wall, 4.0, 0.0)
    with pytest.raises(GeometryError, match="fov_max_deg"):
        frame_facade(close, wall)
    assert frame_facade(close, wall, fov_max_deg=170).width == 1024
    with pytest.raises(GeometryError, match="behind the panorama"):
        frame_facade(oblique_panorama(wall, 2.0, 0.0), wall, fov_max_deg=179)
    with pytest.raises(InputError):
        frame_facade(close, wall, framing="loose")


# ---------------------------------------------------------------- back-projection


@pytest.mark.parametrize("angle", [0.0, 45.0, 60.0])
def test_true_camera_back_projection_is_exact(wall, corners, angle):
    _, e_true = _errors(wall, corners, angle, margin=0.05)
    assert e_true.max() < 1e-6


def test_paper_camera_exact_when_frontal_centred_and_tight(wall, corners):
    # camera at the façade's mid-height, straight in front, tight crop: every assumption holds
    e, _ = _errors(wall, corners, 0.0, height=4.5, margin=0.0)
    assert e.max() < 1e-6


def test_paper_camera_frontal_realistic_height_band(wall, corners):
    # 2.5 m camera pitched up at the centre: keystone the affine model cannot represent
    e, _ = _errors(wall, corners, 0.0, height=2.5, margin=0.0)
    assert 0.05 < np.median(e) < 0.25 and 0.2 < e.max() < 0.7


def test_paper_camera_margin_scales_the_wall(wall, corners):
    # a 5 % margin breaks "crop corner = façade corner": the wall shrinks by 1/1.05 about
    # its centre, an error of r · 0.05 / 1.05 at distance r from the centre
    e, _ = _errors(wall, corners, 0.0, height=4.5, margin=0.05)
    r = np.linalg.norm(corners - [6.0, 4.5], axis=-1)
    np.testing.assert_allclose(e, r * 0.05 / 1.05, rtol=1e-6, atol=1e-9)


def test_paper_camera_error_grows_with_obliqueness(wall, corners):
    med = [np.median(_errors(wall, corners, a, height=4.5)[0]) for a in (0.0, 30.0, 45.0, 60.0)]
    assert med[0] < 1e-6
    assert np.all(np.diff(med) > 0.05)
    assert 0.5 < med[2] < 1.5  # 45°: the paper's stated weakness, well above a pixel (1.2 cm)
    e45, _ = _errors(wall, corners, 45.0, framing="tight")
    assert 0.8 < np.median(e45) < 2.0  # tight crop: the centre pixel is not the façade centre


def test_paper_camera_structure(wall):
    pano = oblique_panorama(wall, 15.0, 30.0)
    pin = frame_facade(pano, wall)
    paper = estimate_paper_camera(pin, wall)
    n = wall.segments[0].normal
    # Eq. 3: the façade centre is at (0, 0, 1) in the camera frame → the centre 1 m in front
    np.testing.assert_allclose(paper.camera.to_cam(wall.centroid_local), [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(paper.camera.center, wall.centroid_local + n, atol=1e-12)
    # Eq. 4: the bottom-left corner maps to the crop's bottom-left corner
    xy, _ = paper.camera.project(paper.corner_local)
    np.testing.assert_allclose(xy, [-0.5, pin.height - 0.5], atol=1e-9)
    np.testing.assert_allclose(paper.corner_local, [0, 0, 0], atol=1e-12)
    # f is the crop's pixels per metre
    assert paper.K[0, 0] == pytest.approx(pin.width / 12.0)
    assert paper.K[1, 1] == pytest.approx(pin.height / 9.0)
    assert paper.f_init == F_INIT_PAPER
    # Section 4.1: the initial focal length does not change t
    for f0 in (1.0, 5000.0):
        np.testing.assert_allclose(estimate_paper_camera(pin, wall, f_init=f0).t, paper.t, atol=1e-12)


def test_eq2_literal_equals_plane_intersection_for_normal_rotation(wall):
    pin = frame_facade(oblique_panorama(wall, 15.0, 45.0), wall)
    paper = estimate_paper_camera(pin, wall)
    xy = np.array([[0.0, 0.0], [100.5, 700.0], [1023.0, 5.0]])
    uv = backproject(xy, paper, wall)
    np.testing.assert_allclose(wall.to_uv(eq2_backproject(xy, paper)), uv, atol=1e-9)
    np.testing.assert_allclose(eq2_backproject(xy, paper)[:, 1], 0.0, atol=1e-9)  # on the wall y = 0


def test_view_rotation_reading(wall, corners):
    """The other reading (Z_C opposite the view vector) leaves the wall and soon breaks."""
    pano = oblique_panorama(wall, 15.0, 45.0)
    pin = frame_facade(pano, wall)
    paper = estimate_paper_camera(pin, wall, rotation="view")
    assert paper.beta_rad == pytest.approx(-np.radians(135))  # view vector 45° east of -Y_w
    xy, _ = pin.project(wall.to_local(corners))
    with pytest.raises(GeometryError, match="away"):  # a pinhole 1 m from the wall at 45°
        backproject(xy, paper, wall)
    pin10 = frame_facade(oblique_panorama(wall, 15.0, 10.0), wall)
    xy10, _ = pin10.project(wall.to_local(corners))
    view10 = estimate_paper_camera(pin10, wall, rotation="view")
    normal10 = estimate_paper_camera(pin10, wall)
    assert np.abs(eq2_backproject(xy10, view10)[:, 1]).max() > 0.5  # literal Eq. 2 leaves the wall
    e_view = np.linalg.norm(backproject(xy10, view10, wall) - corners, axis=-1)
    e_normal = np.linalg.norm(backproject(xy10, normal10, wall) - corners, axis=-1)
    assert np.median(e_view) > 2 * np.median(e_normal)
    with pytest.raises(InputError):
        estimate_paper_camera(pin, wall, rotation="sideways")


def test_backproject_refuses_rays_that_miss(wall):
    K = intrinsics(500, 500, 255.5, 255.5)
    along = PinholeCamera.from_center(K, look_at_rotation([1, 0, 0]), [6, -3, 2], 512, 512)
    with pytest.raises(GeometryError, match="parallel"):
        backproject([[255.5, 255.5]], along, wall)
    away = PinholeCamera.from_center(K, look_at_rotation([0, -1, 0]), [6, -3, 2], 512, 512)
    with pytest.raises(GeometryError, match="away"):
        backproject([[255.5, 255.5]], away, wall)


def _chain():
    h = 2**-0.5
    s0 = FacadeSegment(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), np.array([0, -1.0, 0]), 0.0, 6.0)
    s1 = FacadeSegment(np.array([6.0, 0, 0]), np.array([h, h, 0]), np.array([0, 0, 1.0]), np.array([h, -h, 0]), 6.0, 12.0)
    return Facade("b2/0", "b2", ("b2",), "2.2", (s0, s1), rectangle_uv(0, 0, 12, 9))


def test_chained_facade_is_framed_but_refused_by_the_paper_camera():
    chain = _chain()
    pano = SphericalCamera.from_pose([6.0, -20.0, 2.5], 10.0, 0, 0, 2048)
    pin = frame_facade(pano, chain)
    c, _ = pin.project(chain.to_local(densify_uv(chain.polygon_uv, 0.25)))
    assert np.all((c >= -0.5) & (c <= [pin.width - 0.5, pin.height - 0.5 + 0.5]))
    with pytest.raises(GeometryError, match="chain"):
        estimate_paper_camera(pin, chain)
    with pytest.raises(GeometryError, match="chain"):
        backproject([[10.0, 10.0]], pin, chain)


# ---------------------------------------------------------------- crop of a synthetic panorama


def _direction_panorama(cam: SphericalCamera) -> np.ndarray:
    """Each pixel coloured by its local-frame direction: rgb = 127.5 (1 + d)."""
    H, W = cam.height, cam.width
    cols, rows = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    d = cam.pixel_to_ray(cols, rows)
    return np.round(127.5 * (1 + d)).astype(np.uint8)


@pytest.mark.parametrize("heading,angle", [(37.0, 30.0), (None, 45.0)])
def test_perspective_crop_samples_the_right_directions(wall, heading, angle):
    base = oblique_panorama(wall, 15.0, angle, width=2048)
    if heading is None:  # façade straight behind: the crop straddles the panorama's seam
        to_facade = np.degrees(np.arctan2(*(wall.centroid_local - base.position)[:2]))
        heading = to_facade + 180.0
    cam = SphericalCamera.from_pose(base.position, heading, 3.0, -2.0, 2048)
    pano = _direction_panorama(cam)
    crop = perspective_crop(pano, cam.with_width(8192), wall, out_width=256, panorama_id="p1")
    assert isinstance(crop, PerspectiveCrop) and crop.image.shape == (*crop.shape, 3)
    assert crop.panorama_id == "p1" and crop.facade_id == "b1/0"
    xs, ys = np.meshgrid(np.arange(crop.width, dtype=float), np.arange(crop.height, dtype=float))
    expected = 127.5 * (1 + true_camera(crop).pixel_to_ray(np.stack([xs, ys], -1)))
    err = np.abs(crop.image.astype(float) - expected)
    assert err.max() < 2.0
    assert crop.valid.all()
    # façade mask = pixels whose ray meets the wall inside its 12 m × 9 m outline
    rays = crop.camera.pixel_to_ray(np.stack([xs, ys], -1))
    s_ = -crop.position[1] / rays[..., 1]
    hit = crop.position + s_[..., None] * rays
    inside = (hit[..., 0] > 0) & (hit[..., 0] < 12) & (hit[..., 2] > 0) & (hit[..., 2] < 9)
    assert np.mean(crop.facade_mask != inside) < 0.01
    assert 0.4 < crop.facade_mask.mean() < 0.95


def test_perspective_crop_validity_and_input_checks(wall):
    cam = oblique_panorama(wall, 15.0, 0.0, width=1024)
    pano = _direction_panorama(cam)
    pv = np.ones(pano.shape[:2], bool)
    pv[: cam.height // 2 + 40] = False  # everything above ~ -14° elevation unusable
    crop = perspective_crop(pano, cam, wall, out_width=128, panorama_valid=pv)
    xs, ys = np.meshgrid(np.arange(crop.width, dtype=float), np.arange(crop.height, dtype=float))
    el = np.degrees(np.arcsin(crop.camera.pixel_to_ray(np.stack([xs, ys], -1))[..., 2]))
    far = np.abs(el + 14.06) > 0.5
    np.testing.assert_array_equal(crop.valid[far], (el < -14.06)[far])
    with pytest.raises(InputError):
        PerspectiveCrop(crop.image[:-1], crop.valid, crop.facade_mask, crop.camera, "b1/0")
    with pytest.raises(ImageError):
        perspective_crop(pano[:, :-2], cam, wall)
    with pytest.raises(ImageError):
        perspective_crop(pano.astype(np.float32), cam, wall)


# ---------------------------------------------------------------- openings from detections


def test_openings_from_crop_true_and_paper(wall, corners):
    cam = oblique_panorama(wall, 15.0, 45.0, width=512)
    crop = perspective_crop(np.zeros((256, 512, 3), np.uint8), cam, wall, margin=0.0, panorama_id="pano-7")
    truth = window_grid_uv(wall)
    dets = []
    for k, poly in enumerate(truth):
        xy, _ = crop.camera.project(wall.to_local(poly))
        dets.append(Detection("door" if k == 0 else "window", xy, 0.9))
    exact = openings_from_crop(dets, crop, wall, true_camera(crop), captured_at="2024-05-01")
    assert [o.kind for o in exact[:2]] == ["door", "window"]
    assert all(o.panorama_id == "pano-7" and o.captured_at == "2024-05-01" and o.score == 0.9 for o in exact)
    for o, t in zip(exact, truth):
        np.testing.assert_allclose(np.sort(o.polygon_uv, axis=0), np.sort(t, axis=0), atol=1e-6)
        x, y = o.polygon_uv[:, 0], o.polygon_uv[:, 1]
        assert np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)) > 0  # counter-clockwise
    paper = openings_from_crop(dets, crop, wall, estimate_paper_camera(crop, wall))
    shift = np.array([np.abs(o.polygon_uv.mean(0) - t.mean(0)).max() for o, t in zip(paper, truth)])
    assert 0.2 < np.median(shift) < 3.0
    with pytest.raises(InputError):
        openings_from_crop(dets, crop, planar_facade(12, 9, facade_id="other/1"), true_camera(crop))
    small = PinholeCamera(crop.K, crop.R_cam_from_local, crop.camera.t, 10, 10)
    with pytest.raises(InputError):
        openings_from_crop(dets, crop, wall, small)


class _ProjectingDetector:
    """A perfect detector for a known crop camera: the truth's projection, in crop pixels."""

    name = "projecting"

    def __init__(self, wall, polys, pano_cam, width):
        self.wall, self.polys, self.pano_cam, self.width, self.seen = wall, polys, pano_cam, width, {}

    def detect(self, image, valid, m_per_px):
        self.seen = {"shape": image.shape, "valid": valid.copy(), "m_per_px": m_per_px}
        pin = frame_facade(self.pano_cam, self.wall, margin=0.0, out_width=self.width)
        return [Detection("window", pin.project(self.wall.to_local(p))[0], 0.8) for p in self.polys]


def test_reconstruct_with_paper_camera_end_to_end(wall):
    cam = oblique_panorama(wall, 15.0, 0.0, camera_height_m=4.5, width=1024)
    pano = np.full((512, 1024, 3), 90, np.uint8)
    truth = window_grid_uv(wall)
    det = _ProjectingDetector(wall, truth, cam, 512)
    res = reconstruct_with_paper_camera(pano, cam, wall, det, margin=0.0, out_width=512, panorama_id="p9")
    assert det.seen["shape"] == (384, 512, 3)
    assert det.seen["m_per_px"] == pytest.approx(12.0 / 512)  # the paper's own scale
    assert det.seen["valid"].mean() > 0.95  # the wall fills the tight frontal crop
    assert len(res.openings) == 12 and len(res.detections) == 12
    assert all(o.panorama_id == "p9" and o.facade_id == wall.facade_id for o in res.openings)
    for o, t in zip(res.openings, truth):  # frontal, centred, tight: the paper camera is exact
        np.testing.assert_allclose(o.polygon_uv.mean(0), t.mean(0), atol=1e-6)
    assert res.camera.K[0, 0] == pytest.approx(512 / 12.0)


# ---------------------------------------------------------------- the study and its table


def test_corner_error_study_and_the_committed_table():
    rows = corner_error_study()
    assert len(rows) == 12
    for r in rows:
        assert np.isfinite(r.paper_median_m) and r.exact_max_m < 1e-9
    for d in (10.0, 20.0, 30.0):
        med = [r.paper_median_m for r in rows if r.distance_m == d]
        assert np.all(np.diff(med) > 0)  # worse with angle at every distance
    for a in (30.0, 45.0, 60.0):
        med = [r.paper_median_m for r in rows if r.angle_deg == a]
        assert np.all(np.diff(med) < 0)  # and closer up
    text = DOC.read_text(encoding="utf-8")
    assert corner_error_table(rows) in text
    assert corner_error_table(corner_error_study(framing="tight")) in text
    fail = corner_error_study([4.0], [0.0])
    assert np.isnan(fail[0].paper_median_m) and "fov_max_deg" in fail[0].note
    assert "n/a" in corner_error_table(fail)
