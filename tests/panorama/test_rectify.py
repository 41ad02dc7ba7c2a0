import numpy as np
import pytest

from facadex.citymodel.facade import Facade, FacadeSegment
from facadex.errors import ImageError
from facadex.geometry.raycast import RayCaster, box_triangles
from facadex.geometry.spherical import SphericalCamera
from facadex.panorama.rectify import (
    facade_grid,
    facade_sampling,
    rectify_facade,
    rectify_labels,
    sample_linear,
    sample_nearest,
    surface_m_per_px,
)

SKY = (90, 140, 200)
W = 1600  # synthetic panoramas: small enough to render quickly


def chain_facade(points_xy, z0, height, fid="b/0", gable=None):
    """A façade along a polyline (outward normal on the right of the walking direction... i.e. u to the right seen from outside)."""
    p = np.asarray(points_xy, float)
    segs, u0 = [], 0.0
    up = np.array([0, 0, 1.0])
    for a, b in zip(p[:-1], p[1:]):
        d = np.r_[b - a, 0.0]
        L = np.linalg.norm(d)
        u = d / L
        n = np.cross(u, up)  # u = up × n  ⇔  n = u × up
        segs.append(FacadeSegment(np.r_[a, z0], u, up.copy(), n, u0, u0 + L))
        u0 += L
    poly = [[0, 0], [u0, 0], [u0, height], [0, height]] if gable is None else [[0, 0], [u0, 0], [u0, height], [u0 / 2, height + gable], [0, height]]
    return Facade(fid, "b", ("b",), "2.2", tuple(segs), np.array(poly, float))


def truth_uv(facade, cam, width):
    """Ray-trace the façade: (u, v, hit) for every pixel of a width-``width`` panorama."""
    H = width // 2
    cols, rows = np.meshgrid(np.arange(width), np.arange(H))
    d = cam.with_width(width).pixel_to_ray(cols, rows)
    best = np.full((H, width), np.inf)
    U = np.zeros((H, width))
    V = np.zeros((H, width))
    vmax = facade.v_range[1]
    for s in facade.segments:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((s.origin - cam.position) @ s.normal) / (d @ s.normal)
        X = cam.position + t[..., None] * d
        u = (X - s.origin) @ s.u_axis + s.u_start
        v = (X - s.origin) @ s.v_axis
        ok = (t > 0) & (u >= s.u_start) & (u <= s.u_end) & (v >= 0) & (v <= vmax) & (t < best)
        best = np.where(ok, t, best)
        U = np.where(ok, u, U)
        V = np.where(ok, v, V)
    return U, V, np.isfinite(best)


def checker(u, v, square=1.0):
    return ((np.floor(u / square) + np.floor(v / square)) % 2).astype(bool)


def render(facade, cam, width=W, square=1.0):
    U, V, hit = truth_uv(facade, cam, width)
    img = np.empty(hit.shape + (3,), np.uint8)
    img[...] = SKY
    c = checker(U, V, square)
    img[hit & c] = 250
    img[hit & ~c] = 20
    return img


def grid_uv(rect):
    h, w = rect.shape
    return rect.px_to_uv(np.stack(np.meshgrid(np.arange(w), np.arange(h)), axis=-1))


def away_from_edges(uv, square=1.0, margin=0.15):
    fu = np.abs(uv[..., 0] / square - np.round(uv[..., 0] / square))
    fv = np.abs(uv[..., 1] / square - np.round(uv[..., 1] / square))
    return (fu > margin) & (fv > margin)


def assert_checker(rect, square=1.0, where=None, min_ok=0.995):
    uv = grid_uv(rect)
    c = checker(uv[..., 0], uv[..., 1], square)
    sel = away_from_edges(uv, square) & (rect.valid if where is None else where)
    g = rect.image[..., 0].astype(int)
    ok = np.where(c, g > 200, g < 60)[sel]
    assert sel.sum() > 100
    assert ok.mean() >= min_ok, ok.mean()


FLAT = chain_facade([[-7.5, 15.0], [7.5, 15.0]], -2.5, 12.0)  # faces -y (towards the camera at the origin)


@pytest.fixture(scope="module")
def flat_pano():
    cam = SphericalCamera.from_pose([0.0, 0.0, 0.0], 0.0, 0.0, 0.0, W)
    return cam, render(FLAT, cam)


def test_grid_and_mapping_conventions():
    g = facade_grid(FLAT, 20.0)
    assert g.shape == (240, 300) and g.u_min == 0.0 and g.v_max == 12.0
    uv = g.pixel_uv()
    np.testing.assert_allclose(uv[0, 0], [0.025, 11.975])
    np.testing.assert_allclose(uv[-1, -1], [14.975, 0.025])
    small = facade_grid(FLAT, 20.0, max_size_px=150)
    assert small.px_per_m == pytest.approx(10.0) and small.shape == (120, 150)


def test_rectify_flat_checker(flat_pano):
    cam, img = flat_pano
    rect = rectify_facade(FLAT, img, cam, px_per_m=10.0, panorama_id="p1")
    assert rect.shape == (120, 150) and rect.panorama_id == "p1" and rect.facade_id == "b/0"
    assert rect.valid.all()
    assert_checker(rect)
    # the façade's straight-ahead point is 15 m away: 2π·15/W m per source pixel
    mid = rect.m_per_px_source[rect.uv_to_px([7.5, 2.5]).round().astype(int)[1], 75]
    assert mid == pytest.approx(2 * np.pi * 15 / W, rel=0.02)


def test_seam_behind_the_camera():
    """Heading 180°: the façade straddles the panorama's left/right edge."""
    cam = SphericalCamera.from_pose([0.0, 0.0, 0.0], 180.0, 0.0, 0.0, W)
    img = render(FLAT, cam)
    assert (img[:, :5] != SKY).any() and (img[:, -5:] != SKY).any()  # really split by the seam
    rect = rectify_facade(FLAT, img, cam, px_per_m=10.0)
    assert_checker(rect, min_ok=0.999)


def test_pitch_roll_and_other_width():
    cam = SphericalCamera.from_pose([1.0, -2.0, 0.5], 20.0, 4.0, -3.0, W)
    img = render(FLAT, cam)
    rect = rectify_facade(FLAT, img, cam.with_width(8000), px_per_m=10.0)  # width is adapted
    assert_checker(rect)


def test_chained_facade_unrolls():
    # a bay of three segments around the camera (a polygonal arc, convex towards the camera)
    pts = [[-9.0, 10.0], [-3.0, 13.0], [3.0, 13.0], [9.0, 10.0]]
    f = chain_facade(pts, -2.0, 10.0)
    assert len(f.segments) == 3
    cam = SphericalCamera.from_pose([0.0, 0.0, 0.0], 0.0, 0.0, 0.0, W)
    img = render(f, cam)
    rect = rectify_facade(f, img, cam, px_per_m=10.0)
    L = sum(s.u_end - s.u_start for s in f.segments)
    assert rect.shape[1] == int(np.ceil(L * 10 - 1e-9))
    assert_checker(rect)


def test_gable_polygon_and_back_side(flat_pano):
    cam, _ = flat_pano
    f = chain_facade([[-7.5, 15.0], [7.5, 15.0]], -2.5, 8.0, gable=4.0)
    img = render(f, cam)
    rect = rectify_facade(f, img, cam, px_per_m=10.0)
    frac = rect.valid.mean()
    assert frac == pytest.approx(f.area_m2 / (15.0 * 12.0), abs=0.01)
    assert_checker(rect)
    # seen from behind (camera beyond the wall): nothing is valid
    back = SphericalCamera.from_pose([0.0, 30.0, 0.0], 180.0, 0.0, 0.0, W)
    rb = rectify_facade(f, render(f, back), back, px_per_m=10.0)
    assert not rb.valid.any()


def test_usable_mask_and_density_floor(flat_pano):
    cam, img = flat_pano
    usable = np.ones(img.shape[:2], bool)
    usable[int(0.505 * usable.shape[0]):] = False  # 0.005·π below the horizon is unusable
    rect = rectify_facade(FLAT, img, cam, px_per_m=10.0, usable=usable[::2, ::2])  # any resolution
    uv = grid_uv(rect)
    X = FLAT.to_local(uv)
    el = np.arcsin((X[..., 2]) / np.linalg.norm(X, axis=-1))
    expect = el > -0.005 * np.pi
    edge = np.abs(el + 0.005 * np.pi) < 0.005
    assert np.array_equal(rect.valid[~edge], expect[~edge])
    assert 0.3 < rect.valid.mean() < 0.9
    # density floor: the source has ≤ 17 px/m there; 12 px/m keeps the centre, drops the far corners
    dense = rectify_facade(FLAT, img, cam, px_per_m=10.0, min_px_per_m=12.0)
    assert dense.valid[60, 75] and not dense.valid[0, 0]
    m = rect.m_per_px_source
    np.testing.assert_array_equal(dense.valid, m <= 1 / 12.0)
    # without the density the rest is the same, and the floor still applies
    lean = rectify_facade(FLAT, img, cam, px_per_m=10.0, usable=usable[::2, ::2], source_density=False)
    assert lean.m_per_px_source is None
    assert np.array_equal(lean.image, rect.image) and np.array_equal(lean.valid, rect.valid)
    lean_dense = rectify_facade(FLAT, img, cam, px_per_m=10.0, min_px_per_m=12.0, source_density=False)
    assert lean_dense.m_per_px_source is None and np.array_equal(lean_dense.valid, dense.valid)


def test_m_per_px_against_numerical_jacobian():
    cam = SphericalCamera.from_pose([2.0, 0.0, 1.0], 30.0, 5.0, 2.0, 8000)
    s = facade_sampling(FLAT, cam, px_per_m=20.0)
    h, w = s.grid.shape
    r, c = np.meshgrid(np.arange(5, h - 5, 37), np.arange(5, w - 5, 41), indexing="ij")
    ppm = s.grid.px_per_m
    dcol_du = (s.col[r, c + 1] - s.col[r, c - 1]) * ppm / 2
    drow_du = (s.row[r, c + 1] - s.row[r, c - 1]) * ppm / 2
    dcol_dv = -(s.col[r + 1, c] - s.col[r - 1, c]) * ppm / 2
    drow_dv = -(s.row[r + 1, c] - s.row[r - 1, c]) * ppm / 2
    J = np.stack([np.stack([dcol_du, dcol_dv], -1), np.stack([drow_du, drow_dv], -1)], -2)
    smin = np.linalg.svd(J, compute_uv=False)[..., -1]
    np.testing.assert_allclose(s.m_per_px_source[r, c], 1 / smin, rtol=2e-3)


def test_surface_m_per_px_known():
    R = np.eye(3)
    # head-on at 10 m, 8000 px: 2π·10/8000; tilted 60° about the vertical: twice as coarse along u
    assert surface_m_per_px([0, 10.0, 0], [0, 0, 0.0], R, 8000, [1.0, 0, 0], [0, 0, 1.0]) == pytest.approx(2 * np.pi * 10 / 8000)
    ua = np.array([np.cos(np.radians(60)), np.sin(np.radians(60)), 0.0])
    assert surface_m_per_px([0, 10.0, 0], [0, 0, 0.0], R, 8000, ua, [0, 0, 1.0]) == pytest.approx(2 * 2 * np.pi * 10 / 8000, rel=1e-9)


def test_occlusion_by_another_building(flat_pano):
    cam, img = flat_pano
    # a 4 m wide pillar-like building 5 m in front of the camera, below 3 m height
    tri, idx = box_triangles([[-2.0, 5.0, -3.0, 2.0, 6.0, 0.5], [-7.5, 15.0, -2.5, 7.5, 20.0, 9.5]])
    rc = RayCaster(tri, idx)
    rect = rectify_facade(FLAT, img, cam, px_per_m=10.0, raycaster=rc, facade_building_id=1)
    uv = grid_uv(rect)
    X = FLAT.to_local(uv)
    # analytic shadow of the front box on the façade plane y = 15, seen from the origin
    t5 = 5.0 / 15.0
    xs, zs = X[..., 0] * t5, X[..., 2] * t5
    shadow = (np.abs(xs) < 2.0) & (zs < 0.5)
    near = (np.abs(np.abs(xs) - 2.0) < 0.1) | (np.abs(zs - 0.5) < 0.1)  # upsampled coarse grid: 0.25 m at 15 m
    assert np.array_equal(rect.valid[~near], ~shadow[~near])
    assert 0.05 < shadow.mean() < 0.5
    # the façade's own building (behind the wall) never occludes it, even unflagged
    alone = rectify_facade(FLAT, img, cam, px_per_m=10.0, raycaster=RayCaster(tri[12:], idx[12:]))
    assert alone.valid.all()


def test_rectify_labels_nearest(flat_pano):
    cam, _ = flat_pano
    U, V, hit = truth_uv(FLAT, cam, W)
    labels = np.where(hit, 1 + checker(U, V).astype(np.int32) + 100000, 0).astype(np.int32)
    lab = rectify_labels(FLAT, labels, cam, px_per_m=10.0, fill=-1)
    assert lab.dtype == np.int32 and lab.shape == (120, 150)
    rect_like = facade_grid(FLAT, 10.0)
    uv = rect_like.pixel_uv()
    sel = away_from_edges(uv)
    np.testing.assert_array_equal(lab[sel], 100001 + checker(uv[..., 0], uv[..., 1])[sel])
    back = SphericalCamera.from_pose([0.0, 30.0, 0.0], 0.0, 0.0, 0.0, W)
    assert (rectify_labels(FLAT, labels, back, px_per_m=10.0, fill=-1) == -1).all()


def test_samplers_wrap_and_scale():
    img = np.zeros((4, 8, 3), np.uint8)
    img[:, 0] = 100
    img[:, 7] = 200
    out = sample_linear(img, np.array([[7.5, -0.5, 8.0]]), np.array([[1.0, 1.0, 1.0]]))
    np.testing.assert_allclose(out[0, :, 0], [150, 150, 100], atol=1)
    lab = np.arange(32).reshape(4, 8)
    assert sample_nearest(lab, np.array([8.2, -0.6]), np.array([0.0, 3.4])).tolist() == [0, 31]
    # coordinates of a 16-wide panorama on the 8-wide label image
    assert sample_nearest(lab, np.array([3.0, 4.0]), np.array([0.0, 0.0]), width=16).tolist() == [1, 2]


def test_bad_images_rejected(flat_pano):
    cam, img = flat_pano
    with pytest.raises(ImageError):
        rectify_facade(FLAT, img[:, :100], cam)
    with pytest.raises(ImageError):
        rectify_facade(FLAT, img.astype(np.float32), cam)
    with pytest.raises(ImageError):
        rectify_labels(FLAT, img, cam)


def test_sampling_points_are_facade_to_local():
    pts = [[-9.0, 10.0], [-3.0, 13.0], [3.0, 13.0], [9.0, 10.0]]
    for f in (FLAT, chain_facade(pts, -2.0, 10.0)):
        cam = SphericalCamera.from_pose([0.5, 0.0, 1.0], 10.0, 0.0, 0.0, 4000)
        s = facade_sampling(f, cam, px_per_m=7.0)
        np.testing.assert_allclose(s.points, f.to_local(s.grid.pixel_uv()), atol=1e-12)
        col, row, _ = cam.project(s.points)
        np.testing.assert_allclose(np.mod(s.col, 4000), col, atol=1e-9)
        np.testing.assert_allclose(s.row, row, atol=1e-12)
        n = f.normal_at(s.grid.pixel_uv()[..., 0])
        np.testing.assert_array_equal(s.front, np.sum((cam.position - s.points) * n, axis=-1) > 0)


def test_sampling_points_at_a_coarse_grid_are_those_of_every_pixel():
    """The occlusion rays and the source density read the points on a coarse grid
    (``points_at``): the same floats as every pixel's points there; and a tilted camera
    (per-pixel azimuths) projects them as :meth:`SphericalCamera.project` does."""
    pts = [[-9.0, 10.0], [-3.0, 13.0], [3.0, 13.0], [9.0, 10.0]]
    f = chain_facade(pts, -2.0, 10.0)
    cam = SphericalCamera.from_pose([0.5, 0.0, 1.0], 190.0, 2.0, -1.5, 4000)
    s = facade_sampling(f, cam, px_per_m=7.0)
    rows, cols = np.array([0, 3, 17, s.grid.shape[0] - 1]), np.array([0, 5, 44, s.grid.shape[1] - 1])
    np.testing.assert_array_equal(s.points_at(rows, cols), s.points[np.ix_(rows, cols)])
    col, row, _ = cam.project(s.points)
    np.testing.assert_allclose(np.mod(s.col, 4000), col, atol=1e-9)
    np.testing.assert_allclose(s.row, row, atol=1e-9)
    assert np.ptp(s.col) < 2000  # unwrapped across the seam behind the camera: one piece
