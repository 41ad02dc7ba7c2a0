"""Real check of the exact camera and of rectification: City of Amsterdam panorama 000149.

The Kattenburg tower (3D Amsterdam LoD2 building 0363100012143961, our CityJSON
conversion, EPSG:7415) stands about 12 m from the camera of panorama
TMX7316010203-000724_pano_0000_000149. The camera is placed from ``panoramas.csv`` alone:
6-decimal lon/lat (≈ 0.1 m), heading 0 (north-centred, levelled images) corrected to grid
north (γ ≈ 0.37°), and no height — so camera z = local ground (1.0 m NAP, the lowest wall
vertex of the model) + 2.5 m (the Amsterdam default of ``facadex.panorama.placement``).

What is measured (see docs/amsterdam-check.md for the numbers):

* **Edges.** The tower façade facing the camera is projected into the panorama: its two
  vertical edges at every metre of height, and its roof line at every top vertex. Along
  the image row (vertical edges) or column (roof) the strongest *signed* intensity step
  of the right kind (sky → brick) within ±60 px is taken as the image edge, with a
  sub-pixel parabola fit; only steps with the sky on their outer side are kept (≥ 25 grey
  levels brighter than the brick side), so window frames and the neighbouring building do
  not count. Error = image edge − projection, in pixels of the 8000-px panorama, and as an
  angle (between the two rays).
* **Pose fit.** A 4-parameter correction (camera x, y, z, heading) fitted to those edges
  (robust least squares), to separate camera error from model error.
* **Rectification.** The tower façade, widened by 1.5 m left, right and above, rectified at
  20 px/m: the magnitude-weighted share of gradient orientations within ±5° of horizontal
  or vertical inside the façade (vs. the same façade in the raw panorama), and where the
  tower's edges and roof land in the rectified frame (in metres from the façade outline).

Run ``.venv/bin/python -m tests.panorama.test_amsterdam_camera`` (from the repository root)
to print the report and write the rectified images to /tmp.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import pytest

PANO_ID = "TMX7316010203-000724_pano_0000_000149"
MODEL_FILE = "kattenburg_0363100012143961.city.json"
WINDOW_PX = 60
SKY_CONTRAST = 25.0


# ----------------------------------------------------------------------------- scene


@dataclass
class Scene:
    model: object
    facades: list
    placed: object  # PlacedPanorama
    image: np.ndarray  # (4000, 8000, 3) RGB
    usable: np.ndarray

    @property
    def camera(self):
        return self.placed.camera(self.image.shape[1])


def load_scene(data: Path) -> Scene:
    from facadex.citymodel.facades import extract_facades
    from facadex.citymodel.reader import load_city_model
    from facadex.panorama.decode import decode_panorama
    from facadex.panorama.metadata import read_panorama_table
    from facadex.panorama.placement import place_panoramas
    from facadex.panorama.validity import usable_mask

    ams = data / "amsterdam"
    model = load_city_model(ams / MODEL_FILE)
    facades = extract_facades(model)
    table = read_panorama_table(ams / "panoramas.csv")
    rec = [r for r in table.records if r.image_id == PANO_ID]
    (placed,) = place_panoramas(rec, crs=model.crs, origin=model.origin, facades=facades)
    image = decode_panorama(placed.record.image_path)
    return Scene(model, facades, placed, np.ascontiguousarray(image), usable_mask(image))


def tower_facade(scene: Scene):
    """The largest façade facing the camera (the tower's front)."""
    C = scene.placed.position
    facing = [f for f in scene.facades if np.dot(C - f.centroid_local, f.segments[0].normal) > 0]
    return max(facing, key=lambda f: f.area_m2)


# ----------------------------------------------------------------------------- edges


@dataclass(frozen=True)
class EdgeSamples:
    """Edge measurements: model points, their projections and the image edges found."""

    kind: np.ndarray  # (N,) str: "left", "right", "roof"
    points: np.ndarray  # (N, 3) local model points
    projected: np.ndarray  # (N, 2) col, row
    found: np.ndarray  # (N, 2) col, row of the image edge
    contrast: np.ndarray  # (N,) outer minus inner mean grey level
    keep: np.ndarray  # (N,) bool: a clean sky/brick step

    @property
    def axis(self) -> np.ndarray:
        return np.where(self.kind == "roof", 1, 0)

    def error_px(self, projected=None) -> np.ndarray:
        p = self.projected if projected is None else projected
        return np.take_along_axis(self.found - p, self.axis[:, None], axis=1)[:, 0]


def edge_model_points(facade, step_m: float = 1.0):
    """(kind, uv) of the façade's vertical edges every ``step_m`` and of its top vertices."""
    (u0, u1), (v0, v1) = facade.u_range, facade.v_range
    poly = np.asarray(facade.polygon_uv)
    top = poly[poly[:, 1] > v1 - 1.0]
    kinds, uvs = [], []
    for kind, u in (("left", u0), ("right", u1)):
        # the wall's height at its edge: the polygon vertex there that is highest
        at = poly[np.abs(poly[:, 0] - u) < 0.1]
        h = at[:, 1].max() if at.size else v1
        for v in np.arange(v0 + 2.0, h - 0.5, step_m):
            kinds.append(kind)
            uvs.append((u, v))
    for uv in top:
        if u0 + 0.5 < uv[0] < u1 - 0.5:  # corners belong to the vertical edges
            kinds.append("roof")
            uvs.append(tuple(uv))
    return np.array(kinds), np.array(uvs, float)


def _gradients(gray):
    g = cv2.GaussianBlur(gray, (0, 0), 1.2)
    return cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3), g


def _peak(profile) -> float:
    k = int(np.argmax(profile))
    if 0 < k < len(profile) - 1:
        a, b, c = profile[k - 1 : k + 2]
        den = a - 2 * b + c
        return k + (0.5 * (a - c) / den if den != 0 else 0.0)
    return float(k)


def measure_edges(image, camera, facade, window_px: int = WINDOW_PX) -> EdgeSamples:
    """Find the image edge next to each projected model edge point (see the module docstring)."""
    kind, uv = edge_model_points(facade)
    X = facade.to_local(uv)
    col, row, _ = camera.project(X)
    c0, c1 = int(col.min()) - 3 * window_px, int(col.max()) + 3 * window_px
    r0, r1 = max(0, int(row.min()) - 3 * window_px), min(image.shape[0], int(row.max()) + 3 * window_px)
    gray = cv2.cvtColor(image[r0:r1, c0:c1], cv2.COLOR_RGB2GRAY).astype(np.float32)
    gx, gy, g = _gradients(gray)
    found = np.stack([col, row], axis=1).copy()
    contrast = np.zeros(len(kind))
    for i, (k, c, r) in enumerate(zip(kind, col - c0, row - r0)):
        ci, ri = int(round(c)), int(round(r))
        if k == "roof":
            prof = -gy[ri - window_px : ri + window_px + 1, ci]  # sky above, brick below
            e = _peak(prof) - window_px + ri
            outer = g[int(e) - 14 : int(e) - 4, ci - 2 : ci + 3].mean()
            inner = g[int(e) + 5 : int(e) + 15, ci - 2 : ci + 3].mean()
            found[i, 1] = e + r0
        else:
            sgn = -1.0 if k == "left" else 1.0  # left edge: sky → brick is a drop to the right
            prof = sgn * gx[ri, ci - window_px : ci + window_px + 1]
            e = _peak(prof) - window_px + ci
            out_sl = slice(int(e) - 14, int(e) - 4) if k == "left" else slice(int(e) + 5, int(e) + 15)
            in_sl = slice(int(e) + 5, int(e) + 15) if k == "left" else slice(int(e) - 14, int(e) - 4)
            outer = g[ri - 2 : ri + 3, out_sl].mean()
            inner = g[ri - 2 : ri + 3, in_sl].mean()
            found[i, 0] = e + c0
        contrast[i] = outer - inner
    return EdgeSamples(kind, X, np.stack([col, row], 1), found, contrast, contrast >= SKY_CONTRAST)


def ray_angle_deg(camera, a, b) -> np.ndarray:
    """Angle between the rays through pixels ``a`` and ``b`` (``(N, 2)`` col, row)."""
    ra = camera.pixel_to_ray(a[:, 0], a[:, 1])
    rb = camera.pixel_to_ray(b[:, 0], b[:, 1])
    return np.degrees(np.arccos(np.clip(np.sum(ra * rb, axis=1), -1.0, 1.0)))


def edge_angle_deg(edges: EdgeSamples, camera, projected=None) -> np.ndarray:
    """Angular error of each edge point along its search axis (the other coordinate kept)."""
    p = edges.projected if projected is None else projected
    f = p.copy()
    ax = edges.axis
    f[np.arange(len(f)), ax] = edges.found[np.arange(len(f)), ax]
    return ray_angle_deg(camera, p, f)


def fit_pose(edges: EdgeSamples, camera):
    """Camera correction ``(dx, dy, dz, dheading_deg)`` minimising the kept edge errors (robust)."""
    from scipy.optimize import least_squares

    from facadex.geometry.rotation import rot_z
    from facadex.geometry.spherical import SphericalCamera

    k = edges.keep

    def cam_for(p):
        return SphericalCamera(camera.position + p[:3], rot_z(-np.radians(p[3])) @ camera.R_local_from_cam, camera.width)

    def resid(p):
        c, r, _ = cam_for(p).project(edges.points[k])
        proj = np.stack([c, r], 1)
        return np.take_along_axis(edges.found[k] - proj, edges.axis[k][:, None], axis=1)[:, 0]

    sol = least_squares(resid, np.zeros(4), loss="soft_l1", f_scale=3.0, x_scale=[0.1, 0.1, 0.1, 0.1])
    return sol.x, cam_for(sol.x)


def reproject(edges: EdgeSamples, camera) -> np.ndarray:
    c, r, _ = camera.project(edges.points)
    return np.stack([c, r], 1)


# ----------------------------------------------------------------------------- rectification


def widened(facade, left=1.5, right=1.5, top=1.5):
    """The same façade frame with its outline grown to a box with margins (to see its edges)."""
    (u0, u1), (v0, v1) = facade.u_range, facade.v_range
    poly = np.array([[u0 - left, v0], [u1 + right, v0], [u1 + right, v1 + top], [u0 - left, v1 + top]])
    return replace(facade, polygon_uv=poly)


def gradient_orientations(gray, mask, strongest: float = 0.2):
    """Orientation (deg in [0, 180)) and magnitude of the strongest ``strongest`` share of gradients in ``mask``."""
    gx, gy, _ = _gradients(gray.astype(np.float32))
    mag = np.hypot(gx, gy)
    sel = mask & (mag > np.percentile(mag[mask], 100 * (1 - strongest)))  # not the brick texture's noise
    return np.degrees(np.arctan2(gy[sel], gx[sel])) % 180.0, mag[sel]


def axis_aligned_fraction(gray, mask, tol_deg: float = 5.0) -> float:
    """Magnitude-weighted share of (strong) gradient orientations within ``tol_deg`` of 0° or 90°."""
    ang, w = gradient_orientations(gray, mask)
    a = ang % 90.0
    near = (a < tol_deg) | (a > 90.0 - tol_deg)
    return float(w[near].sum() / w.sum())


def dominant_orientations(gray, mask) -> tuple[float, float]:
    """Peaks (1° bins) of the magnitude-weighted gradient orientation histogram.

    Returns ``(vertical_lines_deg, horizontal_lines_deg)``: the peak near 0° (signed, in
    [-45, 45): gradients across vertical lines) and the peak near 90° (in [45, 135)).
    """
    ang, w = gradient_orientations(gray, mask)
    h, _ = np.histogram(ang, bins=180, range=(0.0, 180.0), weights=w)
    centres = np.arange(180) + 0.5
    near_h = (centres >= 45) & (centres < 135)
    vert = centres[~near_h][np.argmax(h[~near_h])]
    return float(vert if vert < 90 else vert - 180.0), float(centres[near_h][np.argmax(h[near_h])])


@dataclass(frozen=True)
class RectCheck:
    aligned_rectified: float
    aligned_panorama: float
    peaks_rectified: tuple[float, float]  # (vertical lines, horizontal lines) orientation peaks, deg
    peaks_panorama: tuple[float, float]
    left_m: np.ndarray  # per row: found edge u − façade u_min
    right_m: np.ndarray
    roof_m: np.ndarray  # per column: found roof v − façade top v
    rect: object


def rectification_check(scene: Scene, facade, camera=None, margin_m: float = 2.0, search_m: float = 1.5) -> RectCheck:
    from facadex.panorama.rectify import facade_sampling, rectify_facade

    camera = scene.camera if camera is None else camera
    wide = widened(facade, margin_m, margin_m, margin_m)
    rect = rectify_facade(wide, scene.image, camera, px_per_m=20.0, usable=scene.usable, panorama_id=PANO_ID)
    ppm = rect.px_per_m
    gray = cv2.cvtColor(rect.image, cv2.COLOR_RGB2GRAY).astype(np.float32)
    # inside the real façade outline (its bounding box less 0.5 m), below the roof
    (u0, u1), (v0, v1) = facade.u_range, facade.v_range
    uv = rect.px_to_uv(np.stack(np.meshgrid(np.arange(rect.shape[1]), np.arange(rect.shape[0])), -1))
    inside = (uv[..., 0] > u0 + 0.5) & (uv[..., 0] < u1 - 0.5) & (uv[..., 1] > v0 + 0.5) & (uv[..., 1] < v1 - 0.5)
    inside &= rect.valid
    a_rect = axis_aligned_fraction(gray, inside)
    p_rect = dominant_orientations(gray, inside)
    # the same façade in the panorama itself: its projected bounding box
    s = facade_sampling(facade, camera, px_per_m=20.0)
    c0, c1 = int(s.col[s.inside].min()), int(s.col[s.inside].max())
    r0, r1 = int(s.row[s.inside].min()), int(s.row[s.inside].max())
    pano_gray = cv2.cvtColor(scene.image[r0:r1, c0:c1], cv2.COLOR_RGB2GRAY)
    pmask = np.zeros(pano_gray.shape, bool)
    cc = np.clip(np.round(s.col[s.inside]).astype(int) - c0, 0, c1 - c0 - 1)
    rr = np.clip(np.round(s.row[s.inside]).astype(int) - r0, 0, r1 - r0 - 1)
    pmask[rr, cc] = True
    pmask = cv2.erode(cv2.dilate(pmask.astype(np.uint8), np.ones((5, 5))), np.ones((25, 25))).astype(bool)
    a_pano = axis_aligned_fraction(pano_gray, pmask)
    p_pano = dominant_orientations(pano_gray, pmask)
    # edges in the rectified frame (sky side brighter), rows/cols where the sky is behind
    gx, gy, g = _gradients(gray)
    win = int(round(search_m * ppm))
    xl, xr = (u0 - rect.u_min) * ppm - 0.5, (u1 - rect.u_min) * ppm - 0.5
    rows = np.arange(int((rect.v_max - (v1 - 1.0)) * ppm), int((rect.v_max - 20.0) * ppm))
    left, right = [], []
    for r in rows:
        il = int(round(xl))
        e = _peak(-gx[r, il - win : il + win + 1]) - win + il
        if g[r, max(0, int(e) - 10) : int(e) - 3].mean() - g[r, int(e) + 4 : int(e) + 11].mean() >= SKY_CONTRAST:
            left.append((e - xl) / ppm)
        ir = int(round(xr))
        e = _peak(gx[r, ir - win : ir + win + 1]) - win + ir
        if g[r, int(e) + 4 : int(e) + 11].mean() - g[r, int(e) - 10 : int(e) - 3].mean() >= SKY_CONTRAST:
            right.append((e - xr) / ppm)
    roof = []
    poly = np.asarray(facade.polygon_uv)
    top = poly[poly[:, 1] > v1 - 1.0]
    top = top[np.argsort(top[:, 0])]
    for c in range(int(xl + 1.0 * ppm), int(xr - 1.0 * ppm)):
        v_top = np.interp(rect.u_min + (c + 0.5) / ppm, top[:, 0], top[:, 1])  # the outline's top here
        yt = (rect.v_max - v_top) * ppm - 0.5
        it = int(round(yt))
        e = _peak(-gy[it - win : it + win + 1, c]) - win + it
        if g[max(0, int(e) - 10) : int(e) - 3, c].mean() - g[int(e) + 4 : int(e) + 11, c].mean() >= SKY_CONTRAST:
            roof.append(-(e - yt) / ppm)  # rows grow downwards; v upwards
    return RectCheck(a_rect, a_pano, p_rect, p_pano, np.array(left), np.array(right), np.array(roof), rect)


# ----------------------------------------------------------------------------- tests


@pytest.fixture(scope="module")
def scene(shared_data) -> Scene:
    return load_scene(shared_data)


@pytest.fixture(scope="module")
def edges(scene):
    return measure_edges(scene.image, scene.camera, tower_facade(scene))


def test_camera_placed_as_assumed(scene):
    p = scene.placed
    assert p.z_source == "ground+height"
    assert p.position[2] + scene.model.origin[2] == pytest.approx(1.0 + 2.5, abs=0.01)
    assert 0.3 < p.heading_grid_deg < 0.45  # grid bearing of true north in Amsterdam (RD New)


def test_raw_edge_error_band(scene, edges):
    """The camera from the CSV alone lands the tower's edges within 10–60 px (0.45–2.7°)."""
    k = edges.keep
    assert k.sum() >= 20 and {"left", "right", "roof"} <= set(edges.kind[k])
    err = np.abs(edges.error_px())[k]
    ang = edge_angle_deg(edges, scene.camera)[k]
    assert 5.0 <= np.median(err) <= 40.0
    assert 15.0 <= np.percentile(err, 95) <= 60.0
    assert 0.2 <= np.median(ang) <= 1.8


def test_pose_correction_is_small_and_explains_most_error(scene, edges):
    d, cam = fit_pose(edges, scene.camera)
    assert np.hypot(d[0], d[1]) < 1.5 and abs(d[2]) < 1.5 and abs(d[3]) < 2.0
    after = np.abs(edges.error_px(reproject(edges, cam)))[edges.keep]
    before = np.abs(edges.error_px())[edges.keep]
    assert np.median(after) <= 0.5 * np.median(before)
    assert 0.3 <= np.median(after) <= 10.0  # model error (a wall leaning 1.9°) remains


def test_rectified_tower_is_straight_and_framed(scene, edges):
    f = tower_facade(scene)
    chk = rectification_check(scene, f)
    # the window grid: strong gradients are horizontal/vertical, far more than in the panorama
    assert chk.aligned_rectified >= 0.5
    assert chk.aligned_rectified >= chk.aligned_panorama + 0.2
    vert, horiz = chk.peaks_rectified
    assert abs(vert) <= 2.0 and abs(horiz - 90.0) <= 3.0  # model error leaves ≈ 1.5° on the horizontals
    assert chk.rect.shape == (int(np.ceil((f.v_range[1] + 2.0) * 20 - 1e-9)), int(np.ceil((f.u_range[1] + 4.0) * 20 - 1e-9)))
    # raw camera: the tower's vertical edges within 0.6 m of the façade outline, the roof 0.5–1.8 m above it
    assert len(chk.left_m) > 100 and len(chk.right_m) > 100 and len(chk.roof_m) > 60
    assert 0.05 <= abs(np.median(chk.left_m)) <= 0.6 and 0.05 <= abs(np.median(chk.right_m)) <= 0.6
    assert 0.5 <= abs(np.median(chk.roof_m)) <= 1.8
    # with the fitted camera all three within 0.25 m
    _, cam = fit_pose(edges, scene.camera)
    fit = rectification_check(scene, f, cam)
    for m in (fit.left_m, fit.right_m, fit.roof_m):
        assert len(m) > 60 and abs(np.median(m)) <= 0.25


def test_view_selection_on_the_real_building(scene, shared_data):
    from facadex.citymodel.mesh import building_triangles
    from facadex.geometry.raycast import RayCaster
    from facadex.panorama.metadata import read_panorama_table
    from facadex.panorama.placement import place_panoramas
    from facadex.reconstruct.views import select_views

    table = read_panorama_table(shared_data / "amsterdam" / "panoramas.csv")
    placed = place_panoramas(table.records, crs=scene.model.crs, origin=scene.model.origin, facades=scene.facades,
                             skip_unplaceable=True)
    assert {p.image_id[-6:] for p in placed} >= {"000063", "000149"}
    mesh = building_triangles(scene.model)
    sel = select_views(scene.facades, placed, RayCaster.from_building_mesh(mesh), building_ids=mesh.building_ids)
    (v,) = sel.views(tower_facade(scene).facade_id)
    assert v.image_id == PANO_ID
    assert 9.0 < v.distance_m < 13.0 and v.visible_fraction >= 0.9
    # a 30 m wall seen from 3.5 m NAP and 10 m away: the centre is 45° up, so the angle is large
    assert 35.0 < v.angle_deg < 60.0 and 0.012 < v.m_per_px < 0.03
    assert len(sel.chosen) + len(sel.rejections) == len(scene.facades)
    assert all(r == "behind" or r.startswith(("occluded (", "too oblique (")) for r in sel.rejections.values())


# ----------------------------------------------------------------------------- report


def _stats(x) -> str:
    x = np.abs(np.asarray(x, float))
    return f"median {np.median(x):.1f}, 95% {np.percentile(x, 95):.1f}, max {x.max():.1f} (n={x.size})"


def main() -> None:  # pragma: no cover - a report, run by hand
    root = Path(os.environ.get("FACADEX_DATA", Path(__file__).resolve().parents[2].parent / "shared" / "data"))
    sc = load_scene(root)
    f = tower_facade(sc)
    cam = sc.camera
    print(f"camera local {np.round(sc.placed.position, 3)} (world z {sc.placed.position[2] + sc.model.origin[2]:.2f} m NAP, "
          f"{sc.placed.z_source}), grid heading {sc.placed.heading_grid_deg:.3f}°")
    print(f"tower façade {f.facade_id}: {f.u_range[1]:.2f} m × {f.v_range[1]:.2f} m, normal {np.round(f.segments[0].normal, 3)}")
    e = measure_edges(sc.image, cam, f)
    k = e.keep
    err = e.error_px()
    print(f"edge points: {len(k)} projected, {k.sum()} with a clean sky/brick step")
    for kind in ("left", "right", "roof"):
        sel = k & (e.kind == kind)
        print(f"  raw {kind:5s} error px (signed median {np.median(err[sel]):+.1f}): {_stats(err[sel])}")
    ang = edge_angle_deg(e, cam)[k]
    print(f"  raw all   error px: {_stats(err[k])}; angle deg: {_stats(ang)}")
    d, cam2 = fit_pose(e, cam)
    print(f"pose fit: dx {d[0]:+.2f} m, dy {d[1]:+.2f} m, dz {d[2]:+.2f} m, dheading {d[3]:+.2f}°")
    err2 = e.error_px(reproject(e, cam2))
    for kind in ("left", "right", "roof"):
        sel = k & (e.kind == kind)
        print(f"  fitted {kind:5s} error px (signed median {np.median(err2[sel]):+.1f}): {_stats(err2[sel])}")
    ang2 = edge_angle_deg(e, cam2, reproject(e, cam2))[k]
    print(f"  fitted all   error px: {_stats(err2[k])}; angle deg: {_stats(ang2)}")
    for name, c in (("raw", cam), ("fitted", cam2)):
        chk = rectification_check(sc, f, c)
        print(f"rectified ({name} camera): aligned ±5° {chk.aligned_rectified:.2f} (panorama {chk.aligned_panorama:.2f}); "
              f"orientation peaks {chk.peaks_rectified} (panorama {chk.peaks_panorama}); "
              f"left edge m {np.median(chk.left_m):+.2f} ({len(chk.left_m)} rows), right {np.median(chk.right_m):+.2f} "
              f"({len(chk.right_m)}), roof {np.median(chk.roof_m):+.2f} ({len(chk.roof_m)} cols)")
        out = Path(f"/tmp/amsterdam_000149_tower_rectified_{name}.png")
        img = chk.rect.image.copy()
        img[~chk.rect.valid] //= 3
        cv2.imwrite(str(out), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        print(f"  wrote {out}")


if __name__ == "__main__":  # pragma: no cover
    main()
