"""The renderer against the project's own spherical camera, on scenes with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from facadex.citymodel.opening import Opening as Opening_
from facadex.citymodel.opening import rectangle_uv
from facadex.synthetic.layout import arched_uv
from facadex.synthetic.render import CLASS_DOOR, CLASS_WINDOW, render_panorama
from facadex.synthetic.street import make_box_scene, make_street
from facadex.synthetic.textures import FacadeAppearance, facade_texture_from_image

W = 2048

OPENINGS = [
    ("window", rectangle_uv(1.0, 3.0, 2.2, 4.8)),
    ("window", rectangle_uv(6.5, 3.2, 8.7, 4.6)),
    ("door", rectangle_uv(4.2, 0.0, 5.3, 2.3)),
    ("window", arched_uv(1.2, 0.8, 2.4, 2.6, 0.6)),
]


@pytest.fixture(scope="module")
def box_render():
    # plain wall, no reveal: the opening outlines are exactly what the camera sees
    app = FacadeAppearance(material="plaster", reveal_m=0.0)
    scene = make_box_scene(OPENINGS, distance_m=10.0, appearance=app)
    spot = scene.cameras[0]
    r = render_panorama(scene, spot.position, spot.heading_deg, 0.0, 0.0, W, seed=3)
    return scene, r


@pytest.fixture(scope="module")
def tilted_render():
    """The same wall from a camera turned, pitched and rolled, off to one side."""
    app = FacadeAppearance(material="plaster", reveal_m=0.0)
    scene = make_box_scene(OPENINGS, distance_m=10.0, appearance=app)
    pos = scene.cameras[0].position + [-3.0, 1.5, 0.4]
    r = render_panorama(scene, pos, 25.0, 6.0, -4.0, W, seed=3)
    return scene, r


def _outline_pixels(scene, r, k, n=400):
    """Projected outline of opening k, densely sampled, with the project's camera."""
    o = scene.openings[k]
    f = scene.facade_by_id[o.facade_id]
    p = o.polygon_uv
    q = np.roll(p, -1, axis=0)
    t = np.linspace(0, 1, n, endpoint=False)[:, None, None]
    pts = (p[None] + t * (q - p)[None]).reshape(-1, 2)
    col, row, _ = r.camera.project(f.to_local(pts))
    return col, row


@pytest.mark.parametrize("which", ["box_render", "tilted_render"])
def test_frontal_instances_land_where_the_camera_projects_the_corners(which, request):
    scene, r = request.getfixturevalue(which)
    cam = r.camera
    for k, o in enumerate(scene.openings):
        rows, cols = np.nonzero(r.instance_ids == k + 1)
        assert len(rows) > 100
        col, row = _outline_pixels(scene, r, k)
        # the pixels of the instance are those whose centres fall inside the outline:
        # extremes within one pixel of the projected outline's extremes (frontal: the
        # extremes are whole edges; tilted: single corners, whose nearest pixel centre
        # inside may lie a little farther)
        tol = 1.0 if which == "box_render" else 1.5
        assert abs(cols.min() - col.min()) <= tol
        assert abs(cols.max() - col.max()) <= tol
        assert abs(rows.min() - row.min()) <= tol
        assert abs(rows.max() - row.max()) <= tol
        # and each true corner projects within one pixel (per axis) of an instance pixel
        f = scene.facade_by_id[o.facade_id]
        cc, rr, _ = cam.project(f.to_local(o.polygon_uv))
        d = np.maximum(np.abs(cols[None, :] - cc[:, None]), np.abs(rows[None, :] - rr[:, None])).min(axis=1)
        assert np.all(d <= tol), d  # a tilted corner's tip may hold no pixel centre within 1 px


def test_frontal_geometry_known_numbers(box_render):
    scene, r = box_render
    # the wall is 10 m north of the camera, which looks north: the image centre column
    H = W // 2
    rows, cols = np.nonzero(r.instance_ids == 3)  # the door, u 4.2..5.3 → x 4.2..5.3, camera x = 5
    az_left = np.degrees(np.arctan2(4.2 - 5.0, 10.0))
    az_right = np.degrees(np.arctan2(5.3 - 5.0, 10.0))
    assert abs(cols.min() - (az_left / 360 + 0.5) * W) <= 1.0
    assert abs(cols.max() - (az_right / 360 + 0.5) * W) <= 1.0
    # the door touches the ground 2 m below the camera; bottom row at its nearest point
    el_bottom = np.degrees(np.arctan2(-2.0, 10.0))
    assert abs(rows.max() - (0.5 - el_bottom / 180) * H) <= 1.0
    # depth at the door centre is the range to the wall
    rc, cc = int(np.median(rows)), int(np.median(cols))
    d = r.camera.pixel_to_ray(cc, rc)
    assert r.depth[rc, cc] == pytest.approx(10.0 / d[1], rel=1e-4)


def test_classes_and_pixel_counts(box_render):
    scene, r = box_render
    kinds = np.array([0] + [CLASS_DOOR if o.kind == "door" else CLASS_WINDOW for o in scene.openings])
    assert np.array_equal(r.classes, kinds[r.instance_ids].astype(np.uint8))
    assert np.count_nonzero(r.classes == CLASS_DOOR) == np.count_nonzero(r.instance_ids == 3)


def test_pixel_counts_match_solid_angle(box_render):
    from facadex.geometry.polygon import points_in_polygon

    scene, r = box_render
    H = W // 2
    cam = r.camera
    for k, o in enumerate(scene.openings):
        f = scene.facade_by_id[o.facade_id]
        (u0, v0, u1, v1) = o.bounds
        n = 300
        du, dv = (u1 - u0) / n, (v1 - v0) / n
        uu, vv = np.meshgrid(u0 + (np.arange(n) + 0.5) * du, v0 + (np.arange(n) + 0.5) * dv)
        inside = points_in_polygon(uu, vv, o.polygon_uv)
        pts = f.to_local(np.stack([uu[inside], vv[inside]], -1))
        rel = pts - cam.position
        rng = np.linalg.norm(rel, axis=1)
        cos_inc = np.abs(rel @ f.segments[0].normal) / rng
        d_omega = du * dv * cos_inc / rng**2
        el = np.arcsin(rel[:, 2] / rng)
        expected = np.sum(d_omega / ((2 * np.pi / W) * (np.pi / H) * np.cos(el)))
        got = np.count_nonzero(r.instance_ids == k + 1)
        assert got == pytest.approx(expected, rel=0.03), (k, got, expected)


def test_seeds_reproduce_byte_identical_images():
    scene = make_street(11, 4, "canal")
    spot = scene.cameras[0]
    kw = dict(seed=5, car_mask=True, jpeg_quality=80, noise=2.0, exposure=1.2)
    a = render_panorama(scene, spot.position, spot.heading_deg, 1.0, -0.5, 512, **kw)
    b = render_panorama(make_street(11, 4, "canal"), spot.position, spot.heading_deg, 1.0, -0.5, 512, **kw)
    assert a.rgb.tobytes() == b.rgb.tobytes()
    assert np.array_equal(a.instance_ids, b.instance_ids)
    assert np.array_equal(a.depth, b.depth)
    c = render_panorama(scene, spot.position, spot.heading_deg, 1.0, -0.5, 512, **{**kw, "seed": 6})
    assert c.rgb.tobytes() != a.rgb.tobytes()
    assert np.array_equal(c.instance_ids, a.instance_ids)  # truth does not depend on the look


def test_car_mask_blacks_out_the_bottom_and_its_truth():
    scene = make_box_scene(OPENINGS, distance_m=4.0)
    spot = scene.cameras[0]
    r = render_panorama(scene, spot.position, 0.0, 0.0, 0.0, 512, seed=1, car_mask=True)
    H = 256
    assert np.all(r.rgb[H - 5:] == 0)
    assert np.all(r.instance_ids[H - 5:] == 0)
    assert r.rgb[: H // 2].mean() > 20


def test_pose_rotates_the_image():
    """A heading of 90° moves the scene a quarter turn to the left in the image."""
    scene = make_box_scene(OPENINGS, distance_m=10.0)
    spot = scene.cameras[0]
    a = render_panorama(scene, spot.position, 0.0, 0.0, 0.0, 512, seed=1)
    b = render_panorama(scene, spot.position, 90.0, 0.0, 0.0, 512, seed=1)
    assert np.array_equal(np.roll(a.instance_ids, -128, axis=1), b.instance_ids)


def test_street_render_truth_agrees_with_projection():
    """On a busy street (occluders, both sides) every instance pixel lies on its opening."""
    scene = make_street(2, 8, "mixed")
    spot = scene.cameras[len(scene.cameras) // 2]
    r = render_panorama(scene, spot.position, spot.heading_deg, 0.0, 0.0, 1024, seed=2)
    ids = np.unique(r.instance_ids)
    ids = ids[ids > 0]
    assert len(ids) >= 10
    cam = r.camera
    for k in ids[:: max(1, len(ids) // 10)]:
        o = scene.openings[k - 1]
        f = scene.facade_by_id[o.facade_id]
        rows, cols = np.nonzero(r.instance_ids == k)
        # back-project the instance pixels onto the façade plane: inside the opening (+ 1 px)
        d = cam.pixel_to_ray(cols.astype(float), rows.astype(float))
        seg = f.segments[0]
        t = ((seg.origin - cam.position) @ seg.normal) / (d @ seg.normal)
        uv = f.to_uv(cam.position + t[:, None] * d)
        px_m = np.max(t) * 2 * np.pi / 1024 * 1.5
        lo, hi = o.polygon_uv.min(axis=0) - px_m, o.polygon_uv.max(axis=0) + px_m
        assert np.all((uv >= lo) & (uv <= hi))
        assert np.allclose(r.depth[rows, cols], t, rtol=1e-3)


def test_photo_texture_shows_the_photo_and_keeps_its_boxes():
    h, w = 160, 200
    img = np.zeros((h, w, 3), np.uint8)
    img[:] = (20, 40, 200)  # blue wall
    boxes = [[20, 30, 60, 90], [120, 100, 160, 160]]  # a window up left, a door at the bottom right
    for x0, y0, x1, y1 in boxes:
        img[y0:y1, x0:x1] = (220, 30, 30)  # red openings
    scene = make_box_scene((), width_m=10.0, height_m=8.0)
    fid = [f for f in scene.facades if f.segments[0].normal[1] < -0.99][0].facade_id
    tex, ops = facade_texture_from_image(img, boxes, ["window", "door"], facade_id=fid, u_range=(0, 10), v_range=(0, 8))
    assert ops[1].sill_m == pytest.approx(0.0) and ops[0].bounds == pytest.approx((1.0, 3.5, 3.0, 6.5))
    scene = scene.with_facade_photo(fid, tex, ops)
    spot = scene.cameras[0]
    r = render_panorama(scene, spot.position, 0.0, 0.0, 0.0, 2048, seed=0)
    for k in (1, 2):
        m = r.instance_ids == k
        assert m.sum() > 200
        rgb = r.rgb[m].astype(float)
        # inside the instance the photo's red shows (lit façade: scaled, not shifted in hue)
        assert np.median(rgb[:, 0]) > 2.5 * np.median(rgb[:, 2])
    # façade points outside the boxes show the blue wall, inside them the red openings
    f = scene.facade_by_id[fid]
    for (u, v), red in [((5.0, 5.0), False), ((0.5, 7.5), False), ((2.0, 5.0), True), ((7.0, 1.0), True)]:
        c, rr, _ = r.camera.project(f.to_local([u, v]))
        px = r.rgb[int(round(float(rr))), int(round(float(c)))].astype(float)
        assert (px[0] > 2.5 * px[2]) if red else (px[2] > 2.5 * px[0]), (u, v, px)


def test_cmp_photo_boxes_cover_the_labelled_windows(shared_data):
    """The xml's <x> tags are row fractions: read the other way round the boxes miss."""
    from PIL import Image

    from facadex.datasets.cmp_photos import load_cmp_facade

    jpg = shared_data / "cmp" / "base" / "cmp_b0001.jpg"
    rgb, boxes, kinds = load_cmp_facade(jpg, crop_to_facade=False)
    labels = np.asarray(Image.open(jpg.with_suffix(".png")))
    assert rgb.shape[:2] == labels.shape
    inside = [np.isin(labels[int(y0):int(y1), int(x0):int(x1)], (3, 8)).mean()
              for (x0, y0, x1, y1), k in zip(boxes, kinds) if k == "window"]
    assert len(inside) > 20
    assert 0.7 <= np.median(inside) <= 1.0
    # cropped to the façade box: the same boxes, shifted with the crop
    crop, cboxes, ckinds = load_cmp_facade(jpg)
    assert crop.shape[0] <= rgb.shape[0] and crop.shape[1] <= rgb.shape[1]
    assert len(cboxes) == len(boxes) and ckinds == kinds


def test_cmp_photo_on_a_facade_renders_the_photo(shared_data):
    from facadex.datasets.cmp_photos import load_cmp_facade
    from facadex.synthetic.scene import texture_with_photos

    rgb, boxes, kinds = load_cmp_facade(shared_data / "cmp" / "base" / "cmp_b0002.jpg")
    assert len(boxes) > 3 and set(kinds) <= {"window", "door"}
    assert np.all(boxes[:, 2] <= rgb.shape[1]) and np.all(boxes[:, 3] <= rgb.shape[0])
    scene = make_box_scene((), width_m=12.0, height_m=15.0, distance_m=14.0)
    fid = [f.facade_id for f in scene.facades if f.segments[0].normal[1] < -0.99][0]
    scene = texture_with_photos(scene, [(rgb, boxes, kinds)], seed=0, facade_ids=[fid])
    assert len(scene.openings) == len(boxes)
    spot = scene.cameras[0]
    r = render_panorama(scene, spot.position, 0.0, 0.0, 0.0, 2048, seed=0)
    visible = {int(i) for i in np.unique(r.instance_ids)} - {0}
    assert len(visible) >= 0.9 * len(boxes)
    # sample the façade on a (u, v) grid through the camera: the photo comes back
    f = scene.facade_by_id[fid]
    uu, vv = np.meshgrid(np.linspace(0.5, 11.5, 60), np.linspace(0.5, 14.5, 70))
    c, rr, _ = r.camera.project(f.to_local(np.stack([uu.ravel(), vv.ravel()], -1)))
    got = r.rgb[np.round(rr).astype(int), np.round(c).astype(int)].astype(float).mean(axis=1)
    h, w = rgb.shape[:2]
    px = np.clip((uu.ravel() / 12.0 * w).astype(int), 0, w - 1)
    py = np.clip(((15.0 - vv.ravel()) / 15.0 * h).astype(int), 0, h - 1)
    want = rgb[py, px].astype(float).mean(axis=1)
    assert np.corrcoef(got, want)[0, 1] > 0.8


def test_chained_facade_renders_on_each_segment():
    """An unrolled two-segment façade: instances sit on the right plane at the right u."""
    from dataclasses import replace

    from facadex.citymodel.facade import Facade, FacadeSegment

    base = make_box_scene((), distance_m=12.0)
    a = np.radians(25.0)
    n0, u0 = np.array([0.0, -1.0, 0.0]), np.array([1.0, 0.0, 0.0])
    u1 = np.array([np.cos(a), np.sin(a), 0.0])
    n1 = np.cross(u1, [0.0, 0.0, 1.0])
    z = base.ground_z
    o0 = np.array([0.0, 12.0, z])
    o1 = o0 + 6.0 * u0
    segs = (FacadeSegment(o0, u0, np.array([0.0, 0, 1]), n0, 0.0, 6.0),
            FacadeSegment(o1, u1, np.array([0.0, 0, 1]), n1, 6.0, 12.0))
    chain = Facade("X/0", "X", ("X",), "2.2", segs, rectangle_uv(0, 0, 12, 8))
    ops = (Opening_("X/0", "window", rectangle_uv(1.0, 3.0, 2.5, 5.0)),
           Opening_("X/0", "window", rectangle_uv(5.0, 3.0, 7.0, 5.0)),  # across the bend
           Opening_("X/0", "door", rectangle_uv(9.0, 0.0, 10.2, 2.4)))
    scene = replace(base, facades=(chain,), openings=ops, appearances={"X/0": FacadeAppearance(reveal_m=0.0)},
                    roofs=())
    r = render_panorama(scene, [6.0, 0.0, z + 2.0], 10.0, 0.0, 0.0, 2048, seed=0)
    cam = r.camera
    for k, o in enumerate(ops):
        rows, cols = np.nonzero(r.instance_ids == k + 1)
        assert len(rows) > 200
        d = cam.pixel_to_ray(cols.astype(float), rows.astype(float))
        hits = cam.position + r.depth[rows, cols].astype(float)[:, None] * d
        # each hit lies on one of the two planes, and its unrolled u is inside the opening
        dist0 = np.abs((hits - o0) @ n0)
        dist1 = np.abs((hits - o1) @ n1)
        on0 = dist0 < 0.01
        assert np.all(on0 | (dist1 < 0.01))
        uu = np.where(on0, (hits - o0) @ u0, 6.0 + (hits - o1) @ u1)
        vv = hits[:, 2] - z
        px = 12.0 * 2 * np.pi / 2048 * 2
        (a0, b0, a1, b1) = o.bounds
        assert np.all((uu > a0 - px) & (uu < a1 + px) & (vv > b0 - px) & (vv < b1 + px))
        if k == 1:
            assert on0.any() and (~on0).any()  # seen on both segments


def test_truth_layers_round_trip(tmp_path, box_render):
    from facadex.synthetic.render import load_render_truth, save_render_truth

    _, r = box_render
    back = load_render_truth(save_render_truth(r, tmp_path / "t.npz"), rgb=r.rgb)
    assert np.array_equal(back.instance_ids, r.instance_ids) and np.array_equal(back.classes, r.classes)
    assert np.array_equal(back.depth, r.depth) and back.image_id == r.image_id
    assert np.allclose(back.camera.R_local_from_cam, r.camera.R_local_from_cam)


def test_sun_shadows_fall_behind_the_building():
    from facadex.synthetic.render import _compile, _ShadowMap

    scene = make_box_scene((), width_m=10.0, height_m=8.0, depth_m=8.0, distance_m=10.0)
    planes = _compile(scene)["planes"]
    sun = np.array([0.0, -np.cos(np.radians(45)), np.sin(np.radians(45))])  # due south, 45° high
    sm = _ShadowMap(scene, planes, sun)
    z = scene.ground_z
    # the building spans x 0..10, y 10..18: its shadow reaches 8 m north of its back wall
    shade = sm.lit(np.array([[5.0, 19.0, z], [5.0, 25.0, z], [2.0, 21.0, z]]), sm.bias_for([0, 0, 1]))
    lit = sm.lit(np.array([[5.0, 9.0, z], [5.0, 27.0, z], [-2.0, 20.0, z], [12.0, 20.0, z]]), sm.bias_for([0, 0, 1]))
    assert np.all(shade == 0.0) and np.all(lit == 1.0)
    # the sunny front wall does not shadow itself
    front = np.array([[5.0, 10.0, z + 4.0], [1.0, 10.0, z + 7.5]])
    assert np.all(sm.lit(front, sm.bias_for([0, -1.0, 0])) == 1.0)


def test_shadows_change_the_look_not_the_truth():
    from facadex.synthetic.render import _sky_params

    seed = next(k for k in range(100) if _sky_params(np.random.default_rng(k))["direct"] > 0.6)
    scene = make_street(5, 6, "modern")
    spot = scene.cameras[0]
    a = render_panorama(scene, spot.position, spot.heading_deg, width=512, seed=seed)
    b = render_panorama(scene, spot.position, spot.heading_deg, width=512, seed=seed, shadows=False)
    assert np.array_equal(a.instance_ids, b.instance_ids) and np.array_equal(a.depth, b.depth)
    diff = a.rgb.astype(int).sum(axis=2) - b.rgb.astype(int).sum(axis=2)
    assert np.mean(diff < -30) > 0.02  # a visible share of the image lies in shadow
    assert np.all(diff <= 3)  # and nothing gets brighter


def test_row_bands_in_threads_give_the_same_image():
    scene = make_street(8, 6, "mixed")
    spot = scene.cameras[1]
    kw = dict(seed=4, noise=1.0, car_mask=True)
    one = render_panorama(scene, spot.position, spot.heading_deg, 2.0, 1.0, 768, threads=1, **kw)
    three = render_panorama(scene, spot.position, spot.heading_deg, 2.0, 1.0, 768, threads=3, **kw)
    assert one.rgb.tobytes() == three.rgb.tobytes()
    assert np.array_equal(one.instance_ids, three.instance_ids) and np.array_equal(one.depth, three.depth)


def test_rectified_truth_matches_the_openings(box_render):
    """The project's rectification of the rendered truth lands on the true openings."""
    from facadex.evaluate.agreement import rasterise_openings
    from facadex.panorama import rectify

    scene, r = box_render
    o0 = scene.openings[0]
    f = scene.facade_by_id[o0.facade_id]
    labels = rectify.rectify_labels(f, r.instance_ids, r.camera, px_per_m=20.0)
    g = rectify.facade_grid(f, 20.0)
    assert labels.shape == g.shape
    h, w = g.shape
    bounds = (g.u_min, g.v_max - h / g.px_per_m, g.u_min + w / g.px_per_m, g.v_max)
    for k, o in enumerate(scene.openings):
        want = rasterise_openings([o], bounds, 1.0 / g.px_per_m)
        got = labels == k + 1
        iou = np.count_nonzero(want & got) / np.count_nonzero(want | got)
        assert iou >= 0.97, (k, iou)  # measured 0.99-1.0 (nearest sampling, 5 cm cells)
