from pathlib import Path

import numpy as np
import pytest

from facadex.citymodel.facade import Facade, FacadeSegment
from facadex.errors import InputError
from facadex.geometry.raycast import RayCaster, box_triangles
from facadex.panorama.record import PanoramaRecord, PlacedPanorama
from facadex.reconstruct.views import ViewCandidate, facade_distance, facade_samples, select_views

UP = np.array([0.0, 0.0, 1.0])


def chain_facade(points_xy, z0, height, fid, bid="b"):
    p = np.asarray(points_xy, float)
    segs, u0 = [], 0.0
    for a, b in zip(p[:-1], p[1:]):
        d = np.r_[b - a, 0.0]
        L = np.linalg.norm(d)
        u = d / L
        segs.append(FacadeSegment(np.r_[a, z0], u, UP.copy(), np.cross(u, UP), u0, u0 + L))
        u0 += L
    return Facade(fid, bid, (bid,), "2.2", tuple(segs), np.array([[0, 0], [u0, 0], [u0, height], [0, height]], float))


def box_facades(box, bid):
    """The four walls of an axis-aligned box (footprint counter-clockwise: normals outward)."""
    x0, y0, z0, x1, y1, z1 = box
    ring = [[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]
    return [chain_facade(ring[i : i + 2], z0, z1 - z0, f"{bid}/{i}", bid) for i in range(4)]


def pano(image_id, xyz, heading=0.0):
    rec = PanoramaRecord(image_id, Path(f"{image_id}.jpg"), 0.0, 0.0, heading)
    return PlacedPanorama(rec, np.asarray(xyz, float), heading, "camera_z_m")


BOX = [0.0, 10.0, 0.0, 10.0, 20.0, 8.0]  # building "A": its south wall A/0 faces -y at y = 10


def test_samples_and_distance():
    south = box_facades(BOX, "A")[0]
    assert np.allclose(south.segments[0].normal, [0, -1, 0])
    smp = facade_samples(south, 1.0, 100)
    assert smp.points.shape == (80, 3)
    assert np.allclose(smp.points[:, 1], 10.0)
    smp64 = facade_samples(south, 1.0, 64)
    assert 48 <= smp64.points.shape[0] <= 64
    d = facade_distance(south, [[5, 0, 2.5], [-3, 6, 12], [5, 30, 2.5], [5, 10, 4]])
    np.testing.assert_allclose(d, [10.0, np.sqrt(9 + 16 + 16), 20.0, 0.0])
    chain = chain_facade([[0, 0], [10, 0], [10, 10]], 0.0, 5.0, "c/0")
    np.testing.assert_allclose(facade_distance(chain, [[5, -3, 1], [13, 5, 7], [5, 5, 1]]), [3.0, np.sqrt(9 + 4), 5.0])


def test_head_on_view_measures():
    facs = box_facades(BOX, "A")
    tri, idx = box_triangles([BOX])
    rc = RayCaster(tri, idx)
    sel = select_views(facs[:1], [pano("p0", [5, 0, 2.5]), pano("far", [5, -100, 2.5])], rc, building_ids=["A"])
    (v,) = sel.views("A/0")
    assert isinstance(v, ViewCandidate) and v.image_id == "p0" and v.facade_id == "A/0"
    assert v.distance_m == pytest.approx(10.0)
    assert 3.0 < v.angle_deg < 12.0  # reference point ≈ façade centre (5, 10, 4): atan(1.5 / 10) = 8.5°
    assert v.visible_fraction == 1.0
    r = 10.0 / np.cos(np.radians(v.angle_deg))  # range to the reference point on the plane y = 10
    assert r * 2 * np.pi / 8000 <= v.m_per_px * (1 + 1e-9) and v.m_per_px < 1.05 * r * 2 * np.pi / 8000 / np.cos(np.radians(v.angle_deg))
    expect = v.visible_fraction * np.cos(np.radians(v.angle_deg)) * 0.05 / (0.05 + v.m_per_px)
    assert v.score == pytest.approx(expect)
    assert sel.rejections == {}
    assert sel.by_image() == {"p0": ["A/0"]}


def test_ranking_and_max_views():
    facs = box_facades(BOX, "A")[:1]
    tri, idx = box_triangles([BOX])
    rc = RayCaster(tri, idx)
    pans = [pano("oblique", [45, -5, 2.5]), pano("near", [5, 2, 2.5]), pano("mid", [5, -20, 2.5])]
    sel = select_views(facs, pans, rc, max_views=2)
    ids = [v.image_id for v in sel.views("A/0")]
    assert ids == ["near", "mid"]
    assert sel.views("A/0")[0].score > sel.views("A/0")[1].score
    sel3 = select_views(facs, pans, rc, max_views=3)
    assert [v.image_id for v in sel3.views("A/0")] == ["near", "mid", "oblique"]


def test_rejection_reasons():
    facs = box_facades(BOX, "A")  # 0 south, 1 east, 2 north, 3 west
    tri, idx = box_triangles([BOX, [-30, -30, 0, -29, -29, 40]])
    rc = RayCaster(tri, idx)
    # one camera, due south-west and low: sees the south wall (head-on-ish) and the west wall obliquely
    cam = pano("sw", [-1.0, -30.0, 2.5])
    sel = select_views(facs, [cam], rc, building_ids=["A", "far"])
    assert sel.views("A/0")[0].image_id == "sw"
    assert sel.rejections["A/1"] == "behind"  # east wall faces away
    assert sel.rejections["A/2"] == "behind"
    # the west wall's reference point (0, 15, 4) seen from x = -1, 45 m south and 1.5 m lower: ≈ 88.7°
    ang = np.degrees(np.arccos(1.0 / np.sqrt(1 + 45**2 + 1.5**2)))
    assert sel.rejections["A/3"].startswith("too oblique (") and abs(float(sel.rejections["A/3"][13:-2]) - ang) < 3
    # the same camera with B in between: the south wall is mostly hidden
    tri2, idx2 = box_triangles([BOX, [-2.0, -10.0, 0.0, 12.0, -9.0, 30.0]])
    sel2 = select_views(facs[:1], [cam], RayCaster(tri2, idx2), building_ids=["A", "B"])
    assert sel2.rejections["A/0"] == "occluded (visible 0%)"
    # nobody within reach
    sel3 = select_views(facs[:1], [pano("x", [500, 500, 2])], rc)
    assert sel3.rejections == {"A/0": "no panorama within 60 m"}
    assert select_views(facs[:1], [], rc, max_distance_m=25).rejections == {"A/0": "no panorama within 25 m"}


def test_partial_occlusion_fraction():
    facs = box_facades(BOX, "A")[:1]
    # an occluder 5 m in front of the camera covering x in [-inf, 5] at all heights → about half of the wall
    occluder = [-20.0, 4.0, -1.0, 5.0, 4.5, 100.0]
    tri, idx = box_triangles([BOX, occluder])
    sel = select_views(facs, [pano("c", [5.0, 0.0, 2.5])], RayCaster(tri, idx), building_ids=["A", "O"])
    (v,) = sel.views("A/0")
    assert v.visible_fraction == pytest.approx(0.5, abs=0.07)
    low = select_views(facs, [pano("c", [5.0, 0.0, 2.5])], RayCaster(tri, idx), min_visible_fraction=0.6)
    assert low.rejections["A/0"] == f"occluded (visible {100 * v.visible_fraction:.0f}%)"


def test_curved_tower_sees_its_visible_half():
    # a half-cylinder tower (radius 8 m, 24 segments) bulging towards -y, with its mesh
    th = np.linspace(np.pi, 2 * np.pi, 25)  # from (-8, 0) via (0, -8) to (8, 0): counter-clockwise
    xy = np.stack([8 * np.cos(th), 8 * np.sin(th)], axis=1)
    tower = chain_facade(xy, 0.0, 30.0, "T/0", "T")
    a, b = np.c_[xy[:-1], np.zeros(24)], np.c_[xy[1:], np.zeros(24)]
    top = np.array([0, 0, 30.0])
    tri = np.concatenate([np.stack([a, b, b + top], 1), np.stack([a, b + top, a + top], 1)])
    rc = RayCaster(tri, np.zeros(len(tri), int))
    front = select_views([tower], [pano("front", [0, -40, 2.5])], rc, building_ids=["T"], max_samples=400)
    (v,) = front.views("T/0")
    # facing samples: within acos(8/40) = 78° of the front, 156/180 of the arc (less a sample
    # column at each end, where the segment normals sit on the limit)
    assert 0.75 < v.visible_fraction < 0.92 and v.distance_m == pytest.approx(32.0, abs=0.1)
    # reference point at mid-height (15 m) of the front seen from 2.5 m, 32 m away: atan(12.5 / 32) ≈ 21°
    assert abs(v.angle_deg - np.degrees(np.arctan2(12.5, 32))) < 4
    side = select_views([tower], [pano("side", [40, -1, 2.5])], rc, building_ids=["T"], max_samples=400)
    (s,) = side.views("T/0")
    assert 0.35 < s.visible_fraction < 0.6  # about half the half-cylinder faces +x
    # measured at the centre of the visible part (≈ 40° round from +x: 50° with the elevation;
    # ± 10° as the reference is the sample nearest to it, 1.4 m apart on an 8 m radius),
    # not at the tower's front (which this camera sees at 80°)
    assert 40 < s.angle_deg < 62
    behind = select_views([tower], [pano("back", [0, 40, 2.5])], rc)
    assert behind.rejections["T/0"] == "behind"
    # without the own-building tolerance the facing samples are still seen (targets on the mesh)
    assert select_views([tower], [pano("side", [40, -1, 2.5])], rc, max_samples=400).views("T/0")[0].visible_fraction == pytest.approx(
        s.visible_fraction, abs=0.05
    )


def test_widths_and_inputs():
    facs = box_facades(BOX, "A")[:1]
    cams = [pano("p0", [5, 0, 2.5])]
    v8 = select_views(facs, cams, None, widths={"p0": 8000}).views("A/0")[0]
    v2 = select_views(facs, cams, None, widths=2000).views("A/0")[0]
    assert v2.m_per_px == pytest.approx(4 * v8.m_per_px)
    with pytest.raises(InputError):
        select_views(facs, cams, None, widths={"other": 8000})
    with pytest.raises(InputError):
        select_views(facs, cams, None, max_views=0)


def test_many_facades_and_panoramas_keep_their_ids():
    # two buildings side by side, each seen head-on by its own camera and obliquely by the other's
    boxes = [[0.0, 10.0, 0.0, 10.0, 20.0, 8.0], [30.0, 10.0, 0.0, 40.0, 20.0, 8.0]]
    facs = box_facades(boxes[0], "A")[:1] + box_facades(boxes[1], "B")[:1]
    tri, idx = box_triangles(boxes)
    pans = [pano("far", [300, 300, 2]), pano("camB", [35, 0, 2.5]), pano("camA", [5, 0, 2.5])]
    sel = select_views(facs, pans, RayCaster(tri, idx), building_ids=["A", "B"], max_views=2)
    assert [v.image_id for v in sel.views("A/0")] == ["camA", "camB"]
    assert [v.image_id for v in sel.views("B/0")] == ["camB", "camA"]
    assert all(v.facade_id == f for f in ("A/0", "B/0") for v in sel.views(f))
    assert sel.views("A/0")[1].distance_m == pytest.approx(np.hypot(25.0, 10.0))
    assert sorted(sel.by_image()) == ["camA", "camB"]


def test_min_elevation_hides_the_bottom_band():
    facs = box_facades(BOX, "A")[:1]
    tri, idx = box_triangles([BOX])
    cams = [pano("c", [5.0, 0.0, 2.5])]
    full = select_views(facs, cams, RayCaster(tri, idx), max_samples=100).views("A/0")[0]
    # rows of samples at v = 0.5 and 1.5 m lie 5.1°–11.3° below the camera's horizon (10–11.2 m away)
    cut = select_views(facs, cams, RayCaster(tri, idx), max_samples=100, min_elevation_deg=-5.0).views("A/0")[0]
    assert full.visible_fraction == 1.0 and cut.visible_fraction == pytest.approx(0.75)
    assert cut.angle_deg == full.angle_deg and cut.distance_m == full.distance_m
    # a camera pitched 10° down sees the same points 10° higher in its own frame
    pitched = PlacedPanorama(cams[0].record.__class__("c", Path("c.jpg"), 0.0, 0.0, 0.0, pitch_deg=-10.0),
                             cams[0].position, 0.0, "camera_z_m")
    down = select_views(facs, [pitched], None, max_samples=100, min_elevation_deg=-5.0).views("A/0")[0]
    assert down.visible_fraction == 1.0
