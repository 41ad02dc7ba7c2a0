"""View selection by the frustum: a perspective photo sees only what lies in its field of view."""

from pathlib import Path

import numpy as np
import pytest

from facadex.geometry.perspective import RadialIntrinsics
from facadex.geometry.raycast import RayCaster, box_triangles
from facadex.panorama.record import PanoramaRecord, PlacedPanorama
from facadex.reconstruct.frustum import photo_m_per_px
from facadex.reconstruct.views import select_views
from tests.reconstruct.test_views import BOX, box_facades, pano


def photo(image_id, xyz, heading, focal=0.5, size=(1000, 750)):
    k = RadialIntrinsics(focal, size[0], size[1])
    rec = PanoramaRecord(image_id, Path(f"{image_id}.jpg"), 0.0, 0.0, heading, intrinsics=k)
    return PlacedPanorama(rec, np.asarray(xyz, float), heading, "camera_z_m")


@pytest.fixture(scope="module")
def scene():
    tri, idx = box_triangles([BOX])
    return box_facades(BOX, "A"), RayCaster(tri, idx)


def test_a_photo_facing_the_wall_sees_it_and_measures_the_pinhole_resolution(scene):
    facs, rc = scene
    p = photo("ph", [5, 0, 4], 0.0, focal=0.5)  # 10 m in front of the south wall, looking north at it
    sel = select_views(facs[:1], [p], rc, building_ids=["A"], widths={"ph": 1000})
    (c,) = sel.views("A/0")
    # focal 0.5 × 1000 px: the 10 × 8 m wall spans ±26.6° × ±21.8°, all inside ±45° × ±36.9°
    assert c.visible_fraction == pytest.approx(1.0)
    # median over the wall of the worst-direction m/px: between the head-on 0.02 and the corners'
    assert 0.02 <= c.m_per_px <= 0.02 * 1.35


def test_a_photo_looking_away_sees_nothing(scene):
    facs, rc = scene
    sel = select_views(facs[:1], [photo("away", [5, 0, 4], 180.0)], rc, building_ids=["A"], widths={"away": 1000})
    assert sel.views("A/0") == () and sel.rejections["A/0"] == "outside the photos' field of view"


def test_a_narrow_photo_sees_a_fraction_and_a_panorama_there_sees_all(scene):
    facs, rc = scene
    # a photo at 45° to the east of the wall's normal, a 0.5-wide field (±26.6°): sees part of the wall
    narrow = photo("narrow", [5, 0, 4], 30.0, focal=1.0)
    sel = select_views(facs[:1], [narrow], rc, building_ids=["A"], widths={"narrow": 1000}, min_visible_fraction=0.05)
    (c,) = sel.views("A/0")
    # field ±26.6° about 30°: bearings 3.4°..56.6° → u from 5 + 10·tan(3.4°) = 5.6 m to the east edge (10 m)
    assert 0.35 <= c.visible_fraction <= 0.5
    sel2 = select_views(facs[:1], [pano("pan", [5, 0, 4])], rc, building_ids=["A"], widths=2000)
    assert sel2.views("A/0")[0].visible_fraction == pytest.approx(1.0)


def test_photo_m_per_px_known_answer_at_an_angle():
    # a wall turned 60° from the optical axis at 10 m depth: the u direction shrinks by cos 60°
    p = photo("x", [0, 0, 0], 0.0, focal=0.5)
    cam = p.photo_camera()
    u = np.array([[np.cos(np.radians(60)), np.sin(np.radians(60)), 0.0]])
    m = photo_m_per_px(cam, [[0, 10, 0]], u, [[0, 0, 1]], step_m=1e-3)
    assert m[0] == pytest.approx(10 / 500 / np.cos(np.radians(60)), rel=1e-3)


def test_photos_from_one_position_are_one_viewpoint(scene):
    facs, rc = scene
    # three positions; two narrow photos (±22.6° × ±17.4°) at each, turned ±12°, side by side across the wall
    shots = [photo(f"p{i}{s}", [x, 0, 4], 0.0 + d, focal=1.2) for i, x in enumerate((3.0, 5.0, 7.0))
             for s, d in (("a", -12.0), ("b", 12.0))]
    sel = select_views(facs[:1], shots, rc, building_ids=["A"], widths={p.image_id: 1000 for p in shots},
                       max_views=2, min_visible_fraction=0.1)
    views = sel.views("A/0")
    spots = {v.image_id[:2] for v in views}
    assert len(spots) == 2 and len(views) == 4  # both photos of each of two positions
    assert all(0.3 <= v.visible_fraction <= 0.8 for v in views)
