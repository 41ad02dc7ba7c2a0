import numpy as np
import pytest

from facadex.errors import GeometryError, InputError
from facadex.geometry.raycast import RayCaster, _moller_trumbore, box_triangles


def brute_force(tri, origins, dirs, max_dist):
    d = dirs / np.linalg.norm(dirs, axis=1)[:, None]
    T = tri.shape[0]
    best = np.full(len(origins), np.inf)
    arg = np.full(len(origins), -1)
    for i in range(len(origins)):
        t, ok = _moller_trumbore(
            np.broadcast_to(origins[i], (T, 3)), np.broadcast_to(d[i], (T, 3)), tri[:, 0], tri[:, 1] - tri[:, 0],
            tri[:, 2] - tri[:, 0], np.zeros(T),
        )
        ok &= (t > 1e-9) & (t <= max_dist)
        if ok.any():
            k = np.flatnonzero(ok)[np.argmin(t[ok])]
            best[i], arg[i] = t[k], k
    return best, arg


def city(rng, nx=5, ny=4):
    boxes = []
    for i in range(nx):
        for j in range(ny):
            w, dp, h = rng.uniform(5, 12), rng.uniform(5, 12), rng.uniform(4, 30)
            boxes.append([i * 20.0, j * 20.0, 0.0, i * 20.0 + w, j * 20.0 + dp, h])
    return box_triangles(boxes)


def test_box_triangles_outward_and_closed():
    tri, idx = box_triangles([[1, 2, 3, 4, 6, 9]])
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    centre = np.array([2.5, 4.0, 6.0])
    assert np.all(np.einsum("ij,ij->i", normal, tri.mean(axis=1) - centre) > 0)
    # area of the surface: 2(3·4 + 3·6 + 4·6) = 108
    assert 0.5 * np.linalg.norm(normal, axis=1).sum() == pytest.approx(108.0)
    assert idx.tolist() == [0] * 12


def test_single_triangle_known_hits():
    tri = np.array([[[0, 5, 0], [10, 5, 0], [0, 5, 10]]], float)
    rc = RayCaster(tri, np.array([7]))
    dist, ids, tris = rc.first_hit([[1.0, 0.0, 1.0], [1.0, 0.0, 1.0], [9.0, 0.0, 9.0], [1.0, 8.0, 1.0]],
                                   [[0, 1, 0], [0, 3, 3], [0, 1, 0], [0, 1, 0]])
    assert dist[0] == pytest.approx(5.0)
    assert dist[1] == pytest.approx(5.0 * np.sqrt(2))  # hits (1, 5, 6)
    assert np.isinf(dist[2]) and ids[2] == -1 and tris[2] == -1  # outside the triangle
    assert np.isinf(dist[3])  # triangle behind the origin
    assert ids[0] == 7 and tris[0] == 0


def test_parallel_ray_hits_nothing():
    tri = np.array([[[0, 5, 0], [10, 5, 0], [0, 5, 10]]], float)
    rc = RayCaster(tri, np.array([0]))
    # in the triangle's plane, and parallel above it
    dist, ids, _ = rc.first_hit([[-1.0, 5.0, 1.0], [-1.0, 4.0, 1.0]], [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    assert np.all(np.isinf(dist)) and np.all(ids == -1)


def test_max_dist_and_shapes():
    tri, idx = box_triangles([[0, 10, 0, 10, 20, 10]])
    rc = RayCaster(tri, idx + 3)
    o = np.zeros((2, 3, 3)) + [5.0, 0.0, 2.0]
    d = np.array([0.0, 2.0, 0.0])
    dist, ids, _ = rc.first_hit(o, d, max_dist=np.array([[9.0, 10.5, 30.0]] * 2))
    assert dist.shape == (2, 3)
    assert np.isinf(dist[0, 0]) and dist[0, 1] == pytest.approx(10.0) and dist[1, 2] == pytest.approx(10.0)
    assert ids[0, 1] == 3


@pytest.mark.parametrize("cell", [None, 1.0, 3.7, 50.0])
def test_matches_brute_force(cell):
    rng = np.random.default_rng(1)
    tri, idx = city(rng)
    rc = RayCaster(tri, idx, cell_size_m=cell)
    n = 400
    o = np.column_stack([rng.uniform(-30, 120, n), rng.uniform(-30, 100, n), rng.uniform(0, 40, n)])
    d = rng.normal(size=(n, 3))
    d[:50, :2] = 0.0  # vertical rays
    d[50:100, 1:] = 0.0  # along x, possibly on grid lines
    o[50:100, 1] = 20.0 * rng.integers(0, 4, 50)
    dist, ids, tris = rc.first_hit(o, d, 80.0)
    best, _ = brute_force(tri, o, d, 80.0)
    hit = np.isfinite(best)
    assert 0.1 < hit.mean() < 0.9  # the test exercises both cases
    np.testing.assert_array_equal(np.isfinite(dist), hit)
    np.testing.assert_allclose(dist[hit], best[hit], rtol=1e-12, atol=1e-9)
    assert np.all(ids[hit] == idx[tris[hit]])


def test_ray_through_shared_edge_does_not_leak():
    tri, idx = box_triangles([[0, 0, 0, 10, 10, 10]])
    rc = RayCaster(tri, idx)
    # the face y=0 is split along its diagonal: aim exactly at points of the diagonal
    s = np.linspace(0.5, 9.5, 19)
    targets = np.column_stack([s, np.zeros_like(s), s])
    o = np.array([5.0, -10.0, 5.0])
    dist, _, _ = rc.first_hit(o, targets - o)
    np.testing.assert_allclose(dist, np.linalg.norm(targets - o, axis=1), rtol=1e-12)


def test_occluded():
    tri, idx = box_triangles([[0, 10, 0, 10, 12, 10], [20, 10, 0, 30, 12, 10]])
    rc = RayCaster(tri, idx)
    cam = np.array([5.0, 0.0, 2.0])
    targets = np.array([
        [5.0, 10.0, 5.0],   # on the near wall: not occluded by itself
        [5.0, 9.0, 5.0],    # in front of it
        [5.0, 12.0, 5.0],   # far wall of the same box: hidden by the near wall
        [5.0, 30.0, 5.0],   # behind the box
        [14.0, 30.0, 5.0],  # through the gap between the boxes
    ])
    cams = np.array([cam, cam, cam, cam, [16.0, 0.0, 2.0]])
    occ = rc.occluded(cams, targets)
    assert occ.tolist() == [False, False, True, True, False]
    # ignoring the box itself
    assert rc.occluded(cams, targets, ignore_id=0).tolist() == [False] * 5
    assert rc.occluded(cams, targets, ignore_id=np.array([1, 1, 0, 1, 1])).tolist() == [False, False, False, True, False]
    # a generous tolerance forgives a point just behind the wall, a tight one does not
    assert not rc.occluded(cam, [5.0, 10.02, 5.0], eps=0.05)
    assert rc.occluded(cam, [5.0, 10.2, 5.0], eps=0.05)
    assert not rc.occluded(cam, cam)  # zero-length segment


def test_occluded_matches_first_hit():
    rng = np.random.default_rng(5)
    tri, idx = city(rng)
    rc = RayCaster(tri, idx)
    n = 2000
    o = np.column_stack([rng.uniform(-10, 100, n), rng.uniform(-10, 80, n), rng.uniform(0, 3, n)])
    t = np.column_stack([rng.uniform(-10, 100, n), rng.uniform(-10, 80, n), rng.uniform(0, 30, n)])
    L = np.linalg.norm(t - o, axis=1)
    dist, _, _ = rc.first_hit(o, t - o)
    expect = dist < L - (1e-3 + 1e-6 * L)
    assert 0.1 < expect.mean() < 0.9
    np.testing.assert_array_equal(rc.occluded(o, t), expect)


def test_empty_scene_and_bad_input():
    rc = RayCaster(np.zeros((0, 3, 3)), np.zeros(0, int))
    dist, ids, _ = rc.first_hit([0.0, 0, 0], [1.0, 0, 0])
    assert np.isinf(dist) and ids == -1
    tri, idx = box_triangles([[0, 0, 0, 1, 1, 1]])
    rc = RayCaster(tri, idx)
    with pytest.raises(GeometryError):
        rc.first_hit([0.0, 0, 0], [0.0, 0, 0])
    with pytest.raises(InputError):
        RayCaster(tri[:, :2], idx)
    with pytest.raises(InputError):
        RayCaster(tri, idx.astype(float))
    with pytest.raises(InputError):
        rc.first_hit([0.0, 0], [1.0, 0])


def test_blocked_own_building_tolerance():
    # an L-shaped building 0 (two boxes) and a building 1 just in front of part of its wall
    tri, _ = box_triangles([[0, 10, 0, 10, 20, 10], [10, 4, 0, 14, 20, 10], [-6, 9.9, 0, -4, 9.95, 3]])
    ids = np.array([0] * 24 + [1] * 12)
    rc = RayCaster(tri, ids)
    cam = np.array([5.0, 0.0, 2.0])
    targets = np.array([
        [5.0, 10.0, 5.0],    # own wall, in view
        [5.0, 10.1, 5.0],    # 10 cm behind the wall plane (a façade slightly off the mesh): forgiven
        [5.0, 10.5, 5.0],    # 50 cm behind it: hidden by its own wall
        [12.0, 20.0, 5.0],   # far side of the wing: hidden by the same building
        [-5.0, 10.0, 1.0],   # behind building 1, which stands 5 cm in front of the plane
    ])
    cams = np.array([cam, cam, cam, cam, [-5.0, 0.0, 1.0]])
    assert rc.blocked(cams, targets, own_id=0).tolist() == [False, False, True, True, True]
    # without an own id, every triangle blocks from eps (5 cm)
    assert rc.blocked(cams, targets).tolist() == [False, True, True, True, True]


def test_threads_and_chunks_do_not_change_results():
    rng = np.random.default_rng(3)
    tri, idx = city(rng)
    n = 3000
    o = np.column_stack([rng.uniform(-10, 100, n), rng.uniform(-10, 80, n), rng.uniform(0, 5, n)])
    d = rng.normal(size=(n, 3))
    ref = RayCaster(tri, idx).first_hit(o, d, 70.0)
    other = RayCaster(tri, idx, chunk_rays=257, threads=2).first_hit(o, d, 70.0)
    for a, b in zip(ref, other):
        np.testing.assert_array_equal(a, b)
