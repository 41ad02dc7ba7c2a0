"""Scene generator: valid, realistic, reproducible layouts; truth files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from shapely.geometry import Point, Polygon

from facadex.citymodel.opening import Opening, rectangle_uv
from facadex.errors import InputError
from facadex.synthetic.layout import (
    DOOR_SIZE_RANGE_M,
    MARGIN_M,
    MIN_GAP_M,
    WINDOW_SIZE_RANGE_M,
    arched_uv,
    layout_facade,
)
from facadex.synthetic.scene import load_openings, save_openings, scene_from_city_model
from facadex.synthetic.street import make_street


def _check_openings(scene):
    by = {}
    for o in scene.openings:
        by.setdefault(o.facade_id, []).append(o)
    for fid, ops in by.items():
        f = scene.facade_by_id[fid]
        outline = Polygon(f.polygon_uv)
        shrunk = outline.buffer(-MARGIN_M + 1e-6, join_style=2)
        shapes = [Polygon(o.polygon_uv) for o in ops]
        for o, s in zip(ops, shapes):
            assert s.is_valid and s.area > 0
            if o.kind == "door":
                assert o.sill_m == pytest.approx(f.v_range[0], abs=1e-9)  # on the ground
                assert outline.buffer(1e-6).contains(s)
                assert DOOR_SIZE_RANGE_M[0][0] <= o.width_m <= DOOR_SIZE_RANGE_M[0][1]
                assert DOOR_SIZE_RANGE_M[1][0] <= o.height_m <= DOOR_SIZE_RANGE_M[1][1]
            else:
                assert shrunk.contains(s)
                assert WINDOW_SIZE_RANGE_M[0][0] <= o.width_m <= WINDOW_SIZE_RANGE_M[0][1]
                assert WINDOW_SIZE_RANGE_M[1][0] <= o.height_m <= WINDOW_SIZE_RANGE_M[1][1]
            # counter-clockwise in (u, v)
            x, y = o.polygon_uv[:, 0], o.polygon_uv[:, 1]
            assert np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)) > 0
        for i in range(len(shapes)):
            for j in range(i + 1, len(shapes)):
                assert shapes[i].distance(shapes[j]) >= MIN_GAP_M - 1e-6


@pytest.mark.parametrize("kind", ["canal", "modern", "mixed"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_street_openings_are_valid(kind, seed):
    scene = make_street(seed, 8, kind)
    assert len(scene.openings) > 20
    assert set(scene.appearances) == {f.facade_id for f in scene.facades}
    _check_openings(scene)
    # every façade of the model is a façade of the scene, and ids are unique
    assert len({f.facade_id for f in scene.facades}) == len(scene.facades)


def test_styles_have_their_proportions():
    def stats(kind):
        ws = []
        for seed in range(4):
            s = make_street(seed, 10, kind)
            ws += [o.width_m for o in s.openings if o.kind == "window" and o.sill_m > 3.0]
        return np.median(ws)

    canal, modern = stats("canal"), stats("modern")
    assert 0.8 <= canal <= 1.3  # tall narrow windows
    assert modern >= 1.6  # wide windows and ribbons
    # canal streets have arched tops somewhere, doors touch the ground everywhere
    arched = sum(len(o.polygon_uv) > 4 for seed in range(4) for o in make_street(seed, 10, "canal").openings)
    assert arched > 0


def test_cameras_are_8_to_40_m_from_the_street_facades():
    for seed, kind in [(0, "canal"), (1, "modern"), (2, "mixed")]:
        scene = make_street(seed, 10, kind)
        assert len(scene.cameras) >= 3
        dxy = np.array([*scene.street.direction_xy, 0.0])
        fronts = {o.facade_id for o in scene.openings if abs(scene.facade_by_id[o.facade_id].segments[0].normal @ dxy) < 0.1}
        for spot in scene.cameras:
            d = []
            for fid in fronts:
                f = scene.facade_by_id[fid]
                seg = f.segments[0]
                d.append(abs(float((spot.position - seg.origin) @ seg.normal)))
            assert min(d) >= 8.0 - 1e-6
            assert min(d) <= 40.0
        # occluders keep clear of the cameras
        for o in scene.occluders:
            lo, hi = o.bounds()
            for spot in scene.cameras:
                p = spot.position
                assert np.any(p < lo) or np.any(p > hi)
    canal = make_street(0, 10, "canal")
    far = [max(abs(float((c.position - canal.facade_by_id[f].segments[0].origin) @ canal.facade_by_id[f].segments[0].normal))
               for f in {o.facade_id for o in canal.openings}
               if abs(canal.facade_by_id[f].segments[0].normal @ [*canal.street.direction_xy, 0.0]) < 0.1) for c in canal.cameras]
    assert max(far) >= 20.0  # the other side of the canal


def test_seeded_and_reproducible():
    a = make_street(7, 6, "mixed")
    b = make_street(7, 6, "mixed")
    c = make_street(8, 6, "mixed")
    assert len(a.openings) == len(b.openings)
    assert all(np.array_equal(x.polygon_uv, y.polygon_uv) and x.facade_id == y.facade_id for x, y in zip(a.openings, b.openings))
    assert a.appearances == b.appearances
    assert json.dumps(a.model.document, sort_keys=True) == json.dumps(b.model.document, sort_keys=True)
    assert [o.facade_id for o in a.openings] != [o.facade_id for o in c.openings] or any(
        not np.array_equal(x.polygon_uv, y.polygon_uv) for x, y in zip(a.openings, c.openings))


def test_document_is_cityjson_2_lod2_in_rd():
    scene = make_street(3, 4, "canal")
    doc = scene.model.document
    assert doc["version"] == "2.0"
    assert doc["metadata"]["referenceSystem"].endswith("/EPSG/0/7415")
    world = scene.model.vertices
    assert 100_000 < world[:, 0].min() and world[:, 0].max() < 140_000  # Amsterdam in RD
    assert 470_000 < world[:, 1].min() and world[:, 1].max() < 500_000
    for obj in doc["CityObjects"].values():
        g = obj["geometry"][0]
        assert g["type"] == "Solid" and g["lod"] == "2.2"
        types = [g["semantics"]["surfaces"][v]["type"] for v in g["semantics"]["values"][0]]
        assert types.count("GroundSurface") == 1 and types.count("WallSurface") == 4 and "RoofSurface" in types


def test_layout_rejects_bad_input_and_respects_small_facades():
    rng = np.random.default_rng(0)
    with pytest.raises(InputError):
        layout_facade(rng, rectangle_uv(0, 0, 5, 5), "gothic", facade_id="f")
    assert layout_facade(rng, rectangle_uv(0, 0, 0.4, 0.4), "canal", facade_id="f") == []
    ops = layout_facade(rng, np.array([[0, 0], [6, 0], [6, 10], [3, 14], [0, 10]], float), "canal", facade_id="f")
    assert any(o.sill_m > 10.0 for o in ops)  # an attic window in the gable


def test_arched_outline():
    p = arched_uv(0.0, 1.0, 1.2, 3.0, 0.6)
    s = Polygon(p)
    assert s.is_valid
    # a round arch: the rectangle below the springing line plus half a disc
    assert s.area == pytest.approx(1.2 * 1.4 + np.pi * 0.6**2 / 2, rel=2e-2)
    assert p[:, 1].max() == pytest.approx(3.0)


def test_openings_json_round_trip(tmp_path):
    ops = [Opening("b/0", "window", rectangle_uv(0, 1, 2, 3), 0.7, "pano1", "2024-01-01T00:00:00Z"),
           Opening("b/1", "door", arched_uv(0, 0, 1, 2.2, 0.5))]
    path = save_openings(ops, tmp_path / "o.json")
    back = load_openings(path)
    assert [(o.facade_id, o.kind, o.score, o.panorama_id, o.captured_at) for o in back] == \
        [(o.facade_id, o.kind, o.score, o.panorama_id, o.captured_at) for o in ops]
    assert all(np.allclose(a.polygon_uv, b.polygon_uv) for a, b in zip(ops, back))
    (tmp_path / "bad.json").write_text('{"format": "other"}')
    with pytest.raises(InputError):
        load_openings(tmp_path / "bad.json")


def test_write_truth_round_trip(tmp_path):
    from facadex.evaluate.metrics import evaluate_files
    from facadex.synthetic.scene import write_truth

    scene = make_street(4, 3, "canal")
    path = write_truth(scene, tmp_path / "truth.city.json")
    res = evaluate_files(path, path)
    assert res.overall.n_truth == len(scene.openings)
    assert res.overall.f1 == 1.0 and res.overall.mean_iou == pytest.approx(1.0)
    # the LOD3 file's façade areas are the scene's
    assert sum(f.area_m2 for f in res.wwr.per_facade) == pytest.approx(sum(f.area_m2 for f in scene.facades), rel=1e-6)


def test_scene_from_real_model(shared_data):
    from facadex.citymodel.reader import load_city_model

    model = load_city_model(shared_data / "cityjson" / "cjio_tests" / "multi_lod.json")
    scene = scene_from_city_model(model, seed=3, n_cameras=6)
    assert len(scene.openings) > 10
    _check_openings(scene)
    assert len(scene.cameras) == 6
    # cameras stand outside every building: no façade plane is crossed on the way up
    from shapely.ops import unary_union

    prints = unary_union([Polygon(f.to_local(f.polygon_uv)[:, :2]).convex_hull for f in scene.facades if f.is_planar])
    for spot in scene.cameras:
        assert not prints.contains(Point(*spot.position[:2]))
        bottoms = [f.to_local([[0.5 * sum(f.u_range), 0.0]])[0, 2] for f in scene.facades]
        assert min(bottoms) - 1e-6 <= spot.position[2] - 2.5 <= max(bottoms) + 1e-6
        assert spot.position[2] >= scene.ground_z + 2.5 - 1e-9
    again = scene_from_city_model(model, seed=3, n_cameras=6)
    assert [o.facade_id for o in again.openings] == [o.facade_id for o in scene.openings]


def test_photo_facades_lose_their_procedural_balconies():
    from facadex.synthetic.scene import texture_with_photos

    scene = next(s for s in (make_street(k, 8, "modern") for k in range(10))
                 if any(o.kind == "balcony" for o in s.occluders))
    fid = next(o.facade_id for o in scene.occluders if o.kind == "balcony")
    img = np.full((100, 80, 3), 128, np.uint8)
    out = texture_with_photos(scene, [(img, np.array([[10.0, 10.0, 30.0, 40.0]]), ["window"])], seed=0, facade_ids=[fid])
    assert not any(o.facade_id == fid for o in out.occluders)
    assert sum(o.facade_id != fid for o in out.occluders) == sum(o.facade_id != fid for o in scene.occluders)
    assert [o.kind for o in out.openings_of(fid)] == ["window"]
    assert out.appearances[fid].material == "image"


def test_attachments_can_be_switched_off_without_changing_the_rest():
    a = make_street(3, 10, "modern")
    b = make_street(3, 10, "modern", attachments=False)
    assert any(o.kind in ("balcony", "awning") for o in a.occluders)
    assert not any(o.kind in ("balcony", "awning") for o in b.occluders)
    assert [o.kind for o in a.occluders if o.facade_id is None] == [o.kind for o in b.occluders]
    assert all(np.array_equal(x.polygon_uv, y.polygon_uv) for x, y in zip(a.openings, b.openings))


def _halves(facades):
    """Each planar façade cut at mid-u into two façades with their own frames (u from 0)."""
    from shapely.geometry import box

    from facadex.citymodel.facade import Facade, FacadeSegment

    out = []
    for f in facades:
        if not f.is_planar:
            continue
        seg = f.segments[0]
        (u0, u1), _ = f.u_range, f.v_range
        mid = 0.5 * (u0 + u1)
        for k, (a, b) in enumerate([(u0, mid), (mid, u1)]):
            part = Polygon(f.polygon_uv).intersection(box(a, -1e3, b, 1e3))
            ring = np.asarray(part.exterior.coords)[:-1] - [a, 0.0]
            origin = seg.to_local([a, 0.0])
            s2 = FacadeSegment(origin, seg.u_axis, seg.v_axis, seg.normal, 0.0, b - a, seg.surfaces)
            out.append(Facade(f"{f.facade_id}#{k}", f.building_id, f.object_ids, f.lod, (s2,), ring))
    return out


def test_transfer_openings_between_facade_sets_keeps_3d_outlines():
    from facadex.errors import GeometryError
    from facadex.synthetic.scene import transfer_openings

    scene = make_street(5, 4, "canal")
    halves = _halves(scene.facades)
    own = {f.facade_id: f for f in halves}
    # express the scene's truth on the half façades, then back on the scene's façades
    there = transfer_openings(scene.openings, scene.facade_by_id, halves)
    for a, b in zip(scene.openings, there):
        f = scene.facade_by_id[a.facade_id]
        side = int(a.polygon_uv[:, 0].mean() > 0.5 * sum(f.u_range))
        assert b.facade_id == f"{a.facade_id}#{side}"
        assert np.allclose(b.polygon_uv, a.polygon_uv - [side * 0.5 * sum(f.u_range) + (1 - side) * f.u_range[0], 0.0])
    back = transfer_openings(there, own, scene.facades)
    assert [o.facade_id for o in back] == [o.facade_id for o in scene.openings]
    for a, b in zip(scene.openings, back):
        assert np.allclose(a.polygon_uv, b.polygon_uv, atol=1e-9)
    stray = Opening(scene.openings[0].facade_id, "window", scene.openings[0].polygon_uv + [500.0, 0.0])
    with pytest.raises(GeometryError):
        transfer_openings([stray], scene.facade_by_id, halves)


def test_roofs_from_model_are_the_street_roofs():
    from facadex.geometry.plane import newell_normal
    from facadex.synthetic.scene import roofs_from_model

    scene = make_street(6, 5, "mixed")
    roofs = roofs_from_model(scene.model, np.random.default_rng(0))
    # the document's roof surfaces, in the street's order and at the same places
    assert len(roofs) == len(scene.roofs) >= 5
    for a, b in zip(roofs, scene.roofs):
        assert np.allclose(a.ring, b.ring, atol=1e-9)
        assert newell_normal(a.ring)[2] > 0.1
        assert a.tiled == b.tiled  # pitched roofs tiled, flat ones gravel
    # non-roof surfaces are left out; same rng, same roofs
    again = roofs_from_model(scene.model, np.random.default_rng(0))
    assert [(r.rgb, r.seed) for r in again] == [(r.rgb, r.seed) for r in roofs]


def test_photos_are_chosen_by_metric_size_so_windows_stay_plausible():
    from facadex.synthetic.scene import texture_with_photos

    scene = make_street(3, 4, "mixed")
    fid = scene.openings[0].facade_id
    f = scene.facade_by_id[fid]
    (u0, u1), (v0, v1) = f.u_range, f.v_range
    # same aspect as the façade, windows of 1.5 m (fits) or of 0.3 m (a tower squeezed on)
    h_px = 400
    w_px = int(round(h_px * (u1 - u0) / (v1 - v0)))
    img = np.full((h_px, w_px, 3), 100, np.uint8)
    fits_h = 1.5 / (v1 - v0) * h_px
    fits = (img, np.array([[5.0, 5.0, 25.0, 5.0 + fits_h]]), ["window"])
    squeezed = (img.copy(), np.array([[5.0, 5.0, 25.0, 5.0 + fits_h / 5]]), ["window"])
    for order in ([fits, squeezed], [squeezed, fits]):
        out = texture_with_photos(scene, order, seed=0, facade_ids=[fid])
        (o,) = out.openings_of(fid)
        assert np.ptp(o.polygon_uv[:, 1]) == pytest.approx(1.5, rel=0.02)
