import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from facadex.errors import GeometryError
from facadex.geometry.plane import (
    fit_plane,
    newell_normal,
    plane_basis,
    project_to_plane,
    ring_area_vectors,
    wall_frame,
)


def test_ring_area_vectors_known_answers():
    square = np.array([[0, 0, 0], [2, 0, 0], [2, 3, 0], [0, 3, 0]], float)  # CCW seen from +z
    tri = np.array([[0, 0, 5], [0, 4, 5], [0, 0, 8]], float)  # x = 0 plane
    pts = np.concatenate([square, square[::-1], tri])
    a = ring_area_vectors(pts, np.array([0, 4, 8]))
    np.testing.assert_allclose(a, [[0, 0, 6], [0, 0, -6], [6, 0, 0]], atol=1e-12)


def test_ring_area_far_from_origin_keeps_precision():
    square = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float) + [85000.123, 447000.456, 3.0]
    np.testing.assert_allclose(ring_area_vectors(square, [0]), [[0, 0, 1]], atol=1e-9)


def test_newell_normal_of_degenerate_ring_raises():
    with pytest.raises(GeometryError, match="no area"):
        newell_normal([[0, 0, 0], [1, 1, 1], [2, 2, 2]])


@pytest.mark.parametrize(
    "n, u, v",
    [
        ([0, -1, 0], [1, 0, 0], [0, 0, 1]),  # facing south: u east
        ([1, 0, 0], [0, 1, 0], [0, 0, 1]),  # facing east: u north
        ([0, 1, 0], [-1, 0, 0], [0, 0, 1]),  # facing north: u west
        ([-1, 0, 0], [0, -1, 0], [0, 0, 1]),  # facing west: u south
    ],
)
def test_wall_frame_cardinal(n, u, v):
    uu, vv, nn = wall_frame(n)
    np.testing.assert_allclose(uu, u, atol=1e-15)
    np.testing.assert_allclose(vv, v, atol=1e-15)
    np.testing.assert_allclose(nn, n, atol=1e-15)


@settings(max_examples=60, deadline=None)
@given(
    st.floats(-np.pi, np.pi),
    st.floats(-1.2, 1.2),
)
def test_wall_frame_is_right_handed_and_matches_convention(az, tilt):
    n = np.array([np.cos(tilt) * np.sin(az), np.cos(tilt) * np.cos(az), np.sin(tilt)]) * 3.0
    u, v, nn = wall_frame(n)
    np.testing.assert_allclose(np.linalg.norm(u), 1, atol=1e-12)
    np.testing.assert_allclose(np.cross(u, v), nn, atol=1e-12)  # (u, v, n) right-handed
    assert abs(u[2]) < 1e-12  # u horizontal
    assert v[2] >= 0  # v points up
    np.testing.assert_allclose(nn, n / 3.0, atol=1e-12)
    # vectorised form agrees with the single one
    u2, v2, n2 = wall_frame(np.stack([n, n]))
    np.testing.assert_allclose(u2[1], u, atol=1e-12)
    np.testing.assert_allclose(v2[0], v, atol=1e-12)


def test_wall_frame_vertical_normal_raises():
    with pytest.raises(GeometryError, match="vertical"):
        wall_frame([0, 0, 1])
    with pytest.raises(GeometryError):
        wall_frame([[1, 0, 0], [0, 0, -2]])


def test_fit_plane_recovers_a_noisy_plane():
    rng = np.random.default_rng(3)
    n_true = np.array([0.3, -0.5, 0.81])
    n_true /= np.linalg.norm(n_true)
    e1, e2 = plane_basis(n_true)
    ab = rng.uniform(-10, 10, (200, 2))
    pts = 5.0 * n_true + ab[:, :1] * e1 + ab[:, 1:] * e2 + rng.normal(0, 0.001, (200, 1)) * n_true
    n, c = fit_plane(pts)
    assert abs(abs(n @ n_true) - 1) < 1e-6
    assert abs(c @ n_true - 5.0) < 1e-3
    with pytest.raises(GeometryError, match="collinear"):
        fit_plane([[0, 0, 0], [1, 1, 1], [2, 2, 2], [3, 3, 3]])


@pytest.mark.parametrize("n", [[0, 0, 1], [0, 0, -1], [0.2, 0.1, 0.97], [1, 0, 0], [0.6, -0.8, 0]])
def test_plane_basis_orthonormal(n):
    e1, e2 = plane_basis(n)
    n = np.asarray(n, float) / np.linalg.norm(n)
    np.testing.assert_allclose([e1 @ e1, e2 @ e2, e1 @ e2, e1 @ n, e2 @ n], [1, 1, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(np.cross(e1, e2), n, atol=1e-12)
    p = 2 * e1 - 3 * e2 + 7 * n
    np.testing.assert_allclose(project_to_plane(p, [0, 0, 0], e1, e2), [2, -3], atol=1e-12)
