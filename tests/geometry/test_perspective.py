"""The Mapillary/OpenSfM perspective camera: known answers and round trips."""

import numpy as np
import pytest

from facadex.errors import InputError
from facadex.geometry.perspective import BrownIntrinsics, PerspectiveCamera, RadialIntrinsics, distortion_limit


def _cam(heading=0.0, pitch=0.0, k1=0.0, k2=0.0, focal=0.5, w=400, h=300):
    return PerspectiveCamera.from_pose([0.0, 0.0, 0.0], heading, pitch, 0.0, RadialIntrinsics(focal, w, h, k1, k2))


def _assert_round_trip(cam, seed, n=300):
    """Random pixels → unit rays → points at random depths → the same pixels within 1e-6 px."""
    rng = np.random.default_rng(seed)
    cols, rows = rng.uniform(-0.5, cam.width - 0.5, n), rng.uniform(-0.5, cam.height - 0.5, n)
    rays = cam.pixel_to_ray(cols, rows)
    assert np.allclose(np.linalg.norm(rays, axis=-1), 1.0)
    back_c, back_r, _ = cam.project(rays * rng.uniform(2.0, 50.0, (n, 1)))
    assert np.abs(back_c - cols).max() < 1e-6 and np.abs(back_r - rows).max() < 1e-6


def test_known_pixels_without_distortion():
    cam = _cam()
    col, row, z = cam.project([[0.0, 10.0, 0.0], [5.0, 10.0, 0.0], [0.0, 10.0, -5.0], [0.0, -10.0, 0.0]])
    assert np.allclose(col[:3], [199.5, 299.5, 199.5]) and np.allclose(row[:3], [149.5, 149.5, 249.5])
    assert np.allclose(z[:3], 10.0) and np.isnan(col[3]) and np.isnan(row[3])  # behind the camera
    east = _cam(heading=90.0)
    c, r, _ = east.project([[10.0, 0.0, 0.0], [10.0, -5.0, 0.0]])  # south is to the right when facing east
    assert np.allclose(c, [199.5, 299.5]) and np.allclose(r, 149.5)
    up = _cam(pitch=30.0)
    c, r, _ = up.project([[0.0, 10.0, 10.0 * np.tan(np.radians(30.0))]])
    assert np.allclose([c[0], r[0]], [199.5, 149.5])
    assert cam.in_image([-0.5, 399.5, 399.6, np.nan], [0, 0, 0, 0]).tolist() == [True, True, False, False]


def test_distortion_moves_pixels_radially_and_round_trips():
    plain, bent = _cam(), _cam(k1=-0.2, k2=0.05)
    p = [[3.0, 10.0, -2.0]]
    c0, r0, _ = plain.project(p)
    c1, r1, _ = bent.project(p)
    xn, yn = 0.3, 0.2
    d = 1 - 0.2 * (xn**2 + yn**2) + 0.05 * (xn**2 + yn**2) ** 2
    assert np.allclose([c1[0] - 199.5, r1[0] - 149.5], d * np.array([c0[0] - 199.5, r0[0] - 149.5]))
    _assert_round_trip(bent, seed=3)


def test_points_beyond_the_distortion_limit_are_not_folded_back():
    cam = _cam(k1=-0.5)
    r_max = distortion_limit(-0.5, 0.0)
    inside, outside = 0.9 * r_max, 1.1 * r_max
    c, _, _ = cam.project([[inside * 10.0, 10.0, 0.0], [outside * 10.0, 10.0, 0.0]])
    assert np.isfinite(c[0]) and np.isnan(c[1])


def test_mapillary_parameters_and_resizing():
    k = RadialIntrinsics.from_mapillary([0.9], 4000, 3000)
    assert (k.focal, k.k1, k.k2, k.scale) == (0.9, 0.0, 0.0, 4000)
    small = _cam(focal=0.9, w=4000, h=3000).with_size(2000, 1500)
    big = _cam(focal=0.9, w=4000, h=3000)
    p = [[2.0, 10.0, 1.0]]
    assert np.allclose((big.project(p)[0] + 0.5) / 2.0 - 0.5, small.project(p)[0])  # the same ray at half size
    with pytest.raises(InputError):
        RadialIntrinsics.from_mapillary([0.9, 0.1, 0.2, 0.3], 10, 10)
    with pytest.raises(InputError):
        RadialIntrinsics(-1.0, 10, 10)


def test_fisheye_pixel_ray_round_trip_and_known_radius():
    k = RadialIntrinsics(0.4, 1200, 900, k1=0.05, k2=-0.01, projection="fisheye")
    cam = PerspectiveCamera.from_pose(np.zeros(3), 0.0, 0.0, 0.0, k)
    # a point 40° right of the axis (north) lands at radius s·f·θ·d(θ)
    th = np.radians(40.0)
    col, row, _ = cam.project(np.array([[np.sin(th), np.cos(th), 0.0]]))
    assert col[0] - 599.5 == pytest.approx(1200 * 0.4 * th * (1 + 0.05 * th**2 - 0.01 * th**4), abs=1e-9)
    assert row[0] == pytest.approx(449.5)
    cols, rows = np.meshgrid(np.linspace(0, 1199, 13), np.linspace(0, 899, 9))
    c2, r2, _ = cam.project(cam.pixel_to_ray(cols, rows))
    assert np.nanmax(np.abs(c2 - cols)) < 1e-6 and np.nanmax(np.abs(r2 - rows)) < 1e-6


def _brown(**kw):
    k = BrownIntrinsics(**{"fx": 0.5, "fy": 0.5, "width": 400, "height": 300, **kw})
    return PerspectiveCamera.from_pose(np.zeros(3), 0.0, 0.0, 0.0, k)


def test_brown_without_distortion_is_the_pinhole():
    brown, pinhole = _brown(), _cam()
    pts = np.array([[3.0, 10.0, -2.0], [-4.0, 8.0, 3.0], [0.0, 5.0, 0.0]])
    for a, b in zip(brown.project(pts), pinhole.project(pts)):
        assert np.allclose(a, b, atol=1e-12)
    cols, rows = np.meshgrid(np.linspace(-0.5, 399.5, 9), np.linspace(-0.5, 299.5, 7))
    assert np.allclose(brown.pixel_to_ray(cols, rows), pinhole.pixel_to_ray(cols, rows), atol=1e-12)


def test_brown_pinned_pixel_and_round_trip():
    # x_n = 0.3, y_n = 0.2, r² = 0.13: d = 1 − 0.2·0.13 + 0.05·0.13² + 0.01·0.13³ = 0.97486697,
    # xd = 0.3 d + 2·0.001·0.06 − 0.002·(0.13 + 0.18) = 0.291960091,
    # yd = 0.2 d + 0.001·(0.13 + 0.08) − 2·0.002·0.06 = 0.194943394;
    # col = 400·(0.5 xd + 0.01) + 199.5, row = 400·(0.52 yd − 0.02) + 149.5 (worked by hand)
    cam = _brown(fy=0.52, cx=0.01, cy=-0.02, k1=-0.2, k2=0.05, p1=0.001, p2=-0.002, k3=0.01)
    col, row, z = cam.project([[3.0, 10.0, -2.0]])
    assert col[0] == pytest.approx(261.8920182, abs=1e-6) and row[0] == pytest.approx(182.0482260, abs=1e-6)
    assert z[0] == pytest.approx(10.0)
    _assert_round_trip(cam, seed=5)
    # the principal point moves the image: the optical axis lands at s·(cx, cy) from the centre
    c0, r0, _ = cam.project([[0.0, 10.0, 0.0]])
    assert (c0[0], r0[0]) == pytest.approx((199.5 + 4.0, 149.5 - 8.0))


def test_brown_mapillary_parameters_resizing_and_limit():
    k = BrownIntrinsics.from_mapillary([0.8, 0.82, 0.01, -0.02, -0.1, 0.02, 0.001, 0.002, 0.003], 4000, 3000)
    assert (k.fx, k.fy, k.cx, k.cy, k.k1, k.k2, k.p1, k.p2, k.k3) == (0.8, 0.82, 0.01, -0.02, -0.1, 0.02, 0.001,
                                                                      0.002, 0.003)
    assert k.projection == "brown" and k.scale == 4000 and k.focal == pytest.approx(0.81)
    big = PerspectiveCamera.from_pose(np.zeros(3), 0.0, 0.0, 0.0, k)
    small = big.with_size(2000, 1500)
    p = [[2.0, 10.0, 1.0]]
    assert np.allclose((big.project(p)[0] + 0.5) / 2.0 - 0.5, small.project(p)[0])  # the same ray at half size
    with pytest.raises(InputError, match="fx, fy, cx, cy, k1, k2, p1, p2, k3"):
        BrownIntrinsics.from_mapillary([0.8, -0.1, 0.02], 10, 10)
    r_max = distortion_limit(-0.5, 0.0, 0.02)
    # where r·(1 − 0.5 r² + 0.02 r⁶) stops growing: its derivative 1 − 1.5 r² + 0.14 r⁶ is 0 there,
    # a little past k3 = 0's √(2/3)
    assert 1.0 - 1.5 * r_max**2 + 0.14 * r_max**6 == pytest.approx(0.0, abs=1e-9)
    assert np.sqrt(2.0 / 3.0) < r_max < 0.85
    folded = _brown(k1=-0.5, k3=0.02)
    c, _, _ = folded.project([[0.9 * r_max * 10.0, 10.0, 0.0], [1.1 * r_max * 10.0, 10.0, 0.0]])
    assert np.isfinite(c[0]) and np.isnan(c[1])
