import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from facadex.errors import InputError
from facadex.geometry.rotation import R_local_from_cam
from facadex.geometry.spherical import (
    SphericalCamera,
    angles_to_pixel,
    angles_to_vector,
    pixel_to_angles,
    pixel_to_vector,
    vector_to_angles,
    vector_to_pixel,
)

W = 8000


@pytest.mark.parametrize(
    "col,row,az_deg,el_deg",
    [
        (4000, 2000, 0.0, 0.0),  # centre = forward, horizon
        (6000, 2000, 90.0, 0.0),  # three quarters = right
        (2000, 2000, -90.0, 0.0),  # one quarter = left
        (0, 2000, -180.0, 0.0),  # left edge = backward
        (4000, 0, 0.0, 90.0),  # top row = zenith
        (4000, 1000, 0.0, 45.0),
        (4000, 3000, 0.0, -45.0),
    ],
)
def test_pixel_to_angles_known(col, row, az_deg, el_deg):
    az, el = pixel_to_angles(col, row, W)
    assert np.degrees(az) == pytest.approx(az_deg, abs=1e-12)
    assert np.degrees(el) == pytest.approx(el_deg, abs=1e-12)


def test_known_vectors():
    np.testing.assert_allclose(pixel_to_vector(4000, 2000, W), [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(pixel_to_vector(6000, 2000, W), [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(pixel_to_vector(4000, 0, W), [0, 0, 1], atol=1e-12)


@settings(max_examples=300)
@given(
    col=st.floats(0, W - 1e-6),
    row=st.floats(1e-3, W / 2 - 1e-3),
)
def test_pixel_vector_round_trip(col, row):
    d = pixel_to_vector(col, row, W)
    assert np.linalg.norm(d) == pytest.approx(1.0, abs=1e-12)
    c2, r2 = vector_to_pixel(d, W)
    # the seam: col W-ε and 0 are the same direction
    dc = (float(c2) - col + W / 2) % W - W / 2
    assert abs(dc) < 1e-6 * max(1.0, 1 / np.cos(pixel_to_angles(col, row, W)[1]))
    assert float(r2) == pytest.approx(row, abs=1e-6)


@settings(max_examples=200)
@given(
    az=st.floats(-np.pi, np.pi - 1e-9),
    el=st.floats(-np.pi / 2 + 1e-6, np.pi / 2 - 1e-6),
)
def test_angles_vector_round_trip(az, el):
    az2, el2 = vector_to_angles(angles_to_vector(az, el))
    assert float(el2) == pytest.approx(el, abs=1e-9)
    assert float((az2 - az + np.pi) % (2 * np.pi) - np.pi) == pytest.approx(0.0, abs=1e-7)


def test_vectorised_shapes():
    cols = np.arange(12.0).reshape(3, 4) * 600
    rows = np.full((3, 4), 1000.0)
    d = pixel_to_vector(cols, rows, W)
    assert d.shape == (3, 4, 3)
    c, r = vector_to_pixel(d, W)
    np.testing.assert_allclose(c, cols, atol=1e-8)
    np.testing.assert_allclose(r, rows, atol=1e-8)


@settings(max_examples=100)
@given(
    h=st.floats(-360, 360), p=st.floats(-30, 30), r=st.floats(-30, 30),
)
def test_rotation_is_proper(h, p, r):
    R = R_local_from_cam(h, p, r)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)


def test_heading_pitch_roll_meaning():
    # heading 90: forward looks east; pitch 10: forward tilts up; roll 10: right side down
    np.testing.assert_allclose(R_local_from_cam(90) @ [0, 1, 0], [1, 0, 0], atol=1e-12)
    f = R_local_from_cam(0, 10, 0) @ [0, 1, 0]
    assert f[2] == pytest.approx(np.sin(np.radians(10)))
    right = R_local_from_cam(0, 0, 10) @ [1, 0, 0]
    assert right[2] == pytest.approx(-np.sin(np.radians(10)))


def test_camera_projects_known_points():
    cam = SphericalCamera.from_pose([10.0, 20.0, 2.5], heading_deg=90.0, pitch_deg=0, roll_deg=0, width=W)
    # a point 10 m east at camera height is straight ahead: image centre
    col, row, rng = cam.project([20.0, 20.0, 2.5])
    assert (float(col), float(row), float(rng)) == pytest.approx((4000.0, 2000.0, 10.0))
    # a point 10 m north is to the left (azimuth -90 relative to an east heading)
    col, row, _ = cam.project([10.0, 30.0, 2.5])
    assert float(col) == pytest.approx(2000.0)
    # 10 m north and 10 m up: 45 degrees elevation
    col, row, _ = cam.project([10.0, 30.0, 12.5])
    assert float(row) == pytest.approx(1000.0)


@settings(max_examples=100)
@given(
    h=st.floats(0, 360), p=st.floats(-10, 10), r=st.floats(-10, 10),
    col=st.floats(0, W - 1), row=st.floats(1, W / 2 - 1), dist=st.floats(1, 100),
)
def test_camera_ray_projection_round_trip(h, p, r, col, row, dist):
    cam = SphericalCamera.from_pose([3.0, -4.0, 1.5], h, p, r, W)
    ray = cam.pixel_to_ray(col, row)
    c2, r2, rng = cam.project(cam.position + dist * ray)
    dc = (float(c2) - col + W / 2) % W - W / 2
    assert abs(dc) < 1e-5 / max(np.cos(pixel_to_angles(col, row, W)[1]), 1e-3)
    assert float(r2) == pytest.approx(row, abs=1e-6)
    assert float(rng) == pytest.approx(dist, rel=1e-9)


def test_camera_rejects_bad_input():
    with pytest.raises(InputError, match="even"):
        SphericalCamera.from_pose([0, 0, 0], 0, 0, 0, width=801)
    with pytest.raises(InputError, match=r"\(\.\.\., 3\)"):
        SphericalCamera.from_pose([0, 0], 0, 0, 0, width=800)


def test_angles_to_pixel_wraps():
    c, _ = angles_to_pixel(np.pi, 0.0, W)  # +180 == -180 -> col 0
    assert float(c) == pytest.approx(0.0)


def test_project_equals_vector_to_pixel_bit_for_bit():
    """project computes the range once; the pixels are those of vector_to_pixel exactly."""
    rng = np.random.default_rng(3)
    cam = SphericalCamera.from_pose(rng.normal(size=3), 37.0, 2.0, -1.5, 4096)
    pts = rng.normal(size=(500, 3)) * 20.0
    pts[7] = cam.position  # the centre itself: NaN pixel, range 0
    col, row, r = cam.project(pts)
    d = (pts - cam.position) @ cam.R_local_from_cam
    ok = np.arange(500) != 7
    c_ref, r_ref = vector_to_pixel(d[ok], 4096)
    assert np.array_equal(col[ok], c_ref) and np.array_equal(row[ok], r_ref)
    assert np.array_equal(r[ok], np.linalg.norm(d[ok], axis=-1))
    assert np.isnan(col[7]) and np.isnan(row[7]) and r[7] == 0.0


@pytest.mark.parametrize("pitch, roll, axis", [
    (0.0, 0.0, (0.0, 0.0, 1.0)),  # a level camera, an upright wall: per-column azimuths
    (0.7, -0.4, (0.0, 0.0, 1.0)),  # a tilted camera: per pixel
    (0.0, 0.0, (0.0, 0.3, 0.954)),  # a leaning wall: per pixel
])
def test_project_columns_is_project_of_the_grid(pitch, roll, axis):
    cam = SphericalCamera.from_pose([1.0, -2.0, 2.5], 37.0, pitch, roll, 4096)
    u = np.linspace(-6.0, 9.0, 31)
    base = np.stack([u, np.full_like(u, 12.0), np.zeros_like(u)], axis=1)  # a wall 12 m north
    axes = np.tile(np.asarray(axis) / np.linalg.norm(axis), (u.size, 1))
    v = np.linspace(0.1, 15.0, 23)
    col, row, rng = cam.project_columns(base, axes, v)
    c0, r0, g0 = cam.project(base[None, :, :] + v[:, None, None] * axes[None, :, :])
    assert col.shape == row.shape == rng.shape == (v.size, u.size)
    np.testing.assert_allclose(col, c0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(row, r0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(rng, g0, rtol=0, atol=1e-9)


def test_project_columns_refuses_the_camera_centre():
    from facadex.errors import GeometryError

    cam = SphericalCamera.from_pose([0.0, 0.0, 2.0], 0.0, 0.0, 0.0, 512)
    with pytest.raises(GeometryError, match="camera centre"):
        cam.project_columns([[0.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]], [1.0, 2.0])


@pytest.mark.parametrize("base, axes, v", [
    ([[0.0, 5.0, 0.0]] * 4, [[0.0, 0.0, 1.0]] * 3, [1.0]),  # one axis short
    ([[0.0, 5.0, 0.0]] * 3, [[0.0, 0.0, 1.0]], [1.0]),  # one axis for three columns
    ([[0.0, 5.0, 0.0]] * 3, [[0.0, 0.0, 1.0]] * 3, [[1.0, 2.0]]),  # a 2-D v
])
def test_project_columns_refuses_mismatched_shapes(base, axes, v):
    cam = SphericalCamera.from_pose([0.0, 0.0, 2.0], 0.0, 0.0, 0.0, 512)
    with pytest.raises(InputError, match="one axis per base point"):
        cam.project_columns(base, axes, v)
