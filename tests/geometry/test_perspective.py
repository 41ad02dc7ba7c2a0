"""The Mapillary/OpenSfM perspective camera: known answers and round trips."""

import numpy as np
import pytest

from facadex.errors import InputError
from facadex.geometry.perspective import PerspectiveCamera, RadialIntrinsics, distortion_limit


def _cam(heading=0.0, pitch=0.0, k1=0.0, k2=0.0, focal=0.5, w=400, h=300):
    return PerspectiveCamera.from_pose([0.0, 0.0, 0.0], heading, pitch, 0.0, RadialIntrinsics(focal, w, h, k1, k2))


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
    rng = np.random.default_rng(3)
    cols, rows = rng.uniform(-0.5, 399.5, 200), rng.uniform(-0.5, 299.5, 200)
    rays = bent.pixel_to_ray(cols, rows)
    assert np.allclose(np.linalg.norm(rays, axis=-1), 1.0)
    back_c, back_r, _ = bent.project(rays * rng.uniform(2.0, 50.0, (200, 1)))
    assert np.abs(back_c - cols).max() < 1e-6 and np.abs(back_r - rows).max() < 1e-6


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
