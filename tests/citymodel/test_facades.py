"""Façades from hand-made buildings (known answers) and from the shared real files."""

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from facadex.citymodel.facades import extract_facades
from facadex.citymodel.lod import building_ids
from facadex.citymodel.reader import load_city_model, load_city_model_from_dict
from facadex.errors import CityModelError, InputError

X0, Y0 = 85010.0, 447020.0
SEM = {"surfaces": [{"type": "GroundSurface"}, {"type": "RoofSurface"}, {"type": "WallSurface"}]}


def make_doc(objects, vertices, crs="https://www.opengis.net/def/crs/EPSG/0/7415"):
    """A CityJSON 2.0 document with float vertices quantised at 1 mm."""
    v = np.asarray(vertices, float)
    translate = [X0 - 10.0, Y0 - 10.0, 0.0]
    q = np.round((v - translate) / 0.001).astype(int).tolist()
    return {
        "type": "CityJSON",
        "version": "2.0",
        "transform": {"scale": [0.001, 0.001, 0.001], "translate": translate},
        "metadata": {"referenceSystem": crs},
        "CityObjects": objects,
        "vertices": q,
    }


def box_parts(w=10.0, d=6.0, h=8.0, split_south_at=None):
    """Vertices and the outward Solid shell of a w × d × h box at (X0, Y0).

    Surfaces: ground, roof, south, east, north, west (the south wall optionally cut in two
    at ``x = split_south_at``, with the cut vertices in the ground and roof rings too).
    """
    v = [[X0, Y0, 0], [X0 + w, Y0, 0], [X0 + w, Y0 + d, 0], [X0, Y0 + d, 0],
         [X0, Y0, h], [X0 + w, Y0, h], [X0 + w, Y0 + d, h], [X0, Y0 + d, h]]
    if split_south_at is None:
        ground = [3, 2, 1, 0]
        roof = [4, 5, 6, 7]
        south = [[[0, 1, 5, 4]]]
    else:
        v += [[X0 + split_south_at, Y0, 0], [X0 + split_south_at, Y0, h]]
        ground = [3, 2, 1, 8, 0]
        roof = [4, 9, 5, 6, 7]
        south = [[[0, 8, 9, 4]], [[8, 1, 5, 9]]]
    shell = [[ground], [roof], *south, [[1, 2, 6, 5]], [[2, 3, 7, 6]], [[3, 0, 4, 7]]]
    values = [0, 1] + [2] * (len(shell) - 2)
    return v, shell, values


def box_model(semantics=True, reverse=False, **kw):
    v, shell, values = box_parts(**kw)
    if reverse:
        shell = [[ring[::-1] for ring in surface] for surface in shell]
    geom = {"type": "Solid", "lod": "2.2", "boundaries": [shell]}
    if semantics:
        geom["semantics"] = dict(SEM, values=[values])
    return load_city_model_from_dict(make_doc({"box": {"type": "Building", "geometry": [geom]}}, v))


def assert_facade_invariants(f, min_area=1.0):
    poly = f.polygon_uv
    x, y = poly[:, 0], poly[:, 1]
    signed = 0.5 * (np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    assert signed > 0, f"{f.facade_id}: polygon_uv not counter-clockwise"
    assert not np.allclose(poly[0], poly[-1]), "polygon_uv must not be closed"
    assert f.area_m2 >= min_area
    assert abs(poly[:, 1].min()) < 1e-6 and abs(poly[:, 0].min()) < 1e-6
    segs = f.segments
    assert segs[0].u_start == 0.0
    for a, b in zip(segs[:-1], segs[1:]):
        assert a.u_end == pytest.approx(b.u_start, abs=1e-9)
    assert segs[-1].u_end == pytest.approx(poly[:, 0].max(), abs=1e-6)
    for s in segs:
        for vec in (s.u_axis, s.v_axis, s.normal):
            assert np.linalg.norm(vec) == pytest.approx(1.0, abs=1e-9)
        np.testing.assert_allclose(np.cross(s.u_axis, s.v_axis), s.normal, atol=1e-9)
        assert abs(s.u_axis[2]) < 1e-9
        assert s.surfaces


# ----------------------------------------------------------------------------- the box
@pytest.mark.parametrize("semantics", [True, False])
@pytest.mark.parametrize("reverse", [False, True])
def test_box_gives_four_facades_with_known_frames(semantics, reverse):
    model = box_model(semantics=semantics, reverse=reverse)
    facades = extract_facades(model)
    assert [f.facade_id for f in facades] == ["box/0", "box/1", "box/2", "box/3"]
    o = model.to_local([X0, Y0, 0.0])
    expected = [  # file order: south, east, north, west
        ([0, -1, 0], [1, 0, 0], o + [0, 0, 0], 10.0),
        ([1, 0, 0], [0, 1, 0], o + [10, 0, 0], 6.0),
        ([0, 1, 0], [-1, 0, 0], o + [10, 6, 0], 10.0),
        ([-1, 0, 0], [0, -1, 0], o + [0, 6, 0], 6.0),
    ]
    for f, (n, u, origin, width) in zip(facades, expected):
        assert_facade_invariants(f)
        assert f.is_planar and f.lod == "2.2" and f.building_id == "box" and f.object_ids == ("box",)
        seg = f.segments[0]
        np.testing.assert_allclose(seg.normal, n, atol=1e-9)
        np.testing.assert_allclose(seg.u_axis, u, atol=1e-9)
        np.testing.assert_allclose(seg.v_axis, [0, 0, 1], atol=1e-9)
        np.testing.assert_allclose(seg.origin, origin, atol=1e-6)
        assert f.u_range == pytest.approx((0.0, width), abs=1e-6)
        assert f.v_range == pytest.approx((0.0, 8.0), abs=1e-6)
        assert f.area_m2 == pytest.approx(width * 8.0, abs=1e-4)
        assert len(f.polygon_uv) == 4
        # the façade's top-right corner (seen from outside) maps to the right 3D corner
        np.testing.assert_allclose(f.to_local([width, 8.0]), origin + width * np.asarray(u) + [0, 0, 8], atol=1e-6)
    assert [s.path for s in facades[0].surfaces] == [(0, 2)]


def test_box_as_open_multisurface_with_flipped_walls():
    """No roof, walls in random orientation: parity/footprint decide the outward side."""
    v, shell, values = box_parts()
    surfaces = [shell[0]] + [s if k % 2 else [s[0][::-1]] for k, s in enumerate(shell[2:])]
    geom = {"type": "MultiSurface", "lod": "2", "boundaries": surfaces,
            "semantics": dict(SEM, values=[0, 2, 2, 2, 2])}
    model = load_city_model_from_dict(make_doc({"b": {"type": "Building", "geometry": [geom]}}, v))
    normals = [f.segments[0].normal for f in extract_facades(model)]
    np.testing.assert_allclose(normals, [[0, -1, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0]], atol=1e-9)


def test_split_wall_merges_into_one_facade():
    model = box_model(split_south_at=4.0)
    facades = extract_facades(model)
    assert len(facades) == 4
    south = facades[0]
    assert [s.path for s in south.surfaces] == [(0, 2), (0, 3)]
    assert south.area_m2 == pytest.approx(80.0, abs=1e-4)
    assert len(south.polygon_uv) == 4  # the cut vertices are gone from the outline
    assert [f.facade_id for f in facades] == ["box/0", "box/1", "box/2", "box/3"]


def test_stepped_wall_with_t_junction_merges():
    """3DBAG-like: south wall cut at a roof step, the pieces do not share a vertex."""
    v = [[X0, Y0, 0], [X0 + 4, Y0, 0], [X0 + 4, Y0, 8], [X0, Y0, 8],
         [X0 + 10, Y0, 0], [X0 + 10, Y0, 5], [X0 + 4, Y0, 5]]
    left = [[0, 1, 2, 3]]  # its right edge (x=4, z 0..8) contains the right piece's edge
    right = [[1, 4, 5, 6]]
    geom = {"type": "MultiSurface", "lod": "2.2", "boundaries": [left, right],
            "semantics": dict(SEM, values=[2, 2])}
    model = load_city_model_from_dict(make_doc({"b": {"type": "Building", "geometry": [geom]}}, v))
    (f,) = extract_facades(model)
    assert f.area_m2 == pytest.approx(4 * 8 + 6 * 5, abs=1e-4)
    got = Polygon(f.polygon_uv)
    want = Polygon([(0, 0), (10, 0), (10, 5), (4, 5), (4, 8), (0, 8)])
    assert got.symmetric_difference(want).area < 1e-6
    assert len(f.polygon_uv) == 6


def test_offset_parallel_walls_do_not_merge():
    """A 0.3 m recess: parallel walls, not coplanar within 5 cm → two façades."""
    v = [[X0, Y0, 0], [X0 + 4, Y0, 0], [X0 + 4, Y0, 6], [X0, Y0, 6],
         [X0 + 4, Y0 + 0.3, 0], [X0 + 8, Y0 + 0.3, 0], [X0 + 8, Y0 + 0.3, 6], [X0 + 4, Y0 + 0.3, 6]]
    geom = {"type": "MultiSurface", "lod": "2.2", "boundaries": [[[0, 1, 2, 3]], [[1, 4, 7, 2]], [[4, 5, 6, 7]]],
            "semantics": dict(SEM, values=[2, 2, 2])}
    model = load_city_model_from_dict(make_doc({"b": {"type": "Building", "geometry": [geom]}}, v))
    facades = extract_facades(model, min_area_m2=0.5)
    assert [round(f.area_m2, 3) for f in facades] == [24.0, 1.8, 24.0]


# ----------------------------------------------------------------------------- towers
def tower_model(n_sides, radius=6.0, h=20.0):
    ang = np.arange(n_sides) * 2 * np.pi / n_sides
    ring = np.stack([X0 + radius * np.cos(ang), Y0 + radius * np.sin(ang)], axis=1)  # CCW from above
    v = [[x, y, 0.0] for x, y in ring] + [[x, y, h] for x, y in ring]
    n = n_sides
    ground = [[list(range(n))[::-1]]]
    roof = [[list(range(n, 2 * n))]]
    walls = [[[k, (k + 1) % n, n + (k + 1) % n, n + k]] for k in range(n)]
    geom = {"type": "Solid", "lod": "2.2", "boundaries": [ground + roof + walls],
            "semantics": dict(SEM, values=[[0, 1] + [2] * n])}
    doc = make_doc({"tower": {"type": "Building", "geometry": [geom]}}, v)
    return load_city_model_from_dict(doc), ring, 2 * n * radius * np.sin(np.pi / n), h


def test_24_gon_tower_is_one_chained_facade():
    model, ring, perimeter, h = tower_model(24)
    (f,) = extract_facades(model)
    assert_facade_invariants(f)
    assert len(f.segments) == 24 and not f.is_planar
    # vertices are quantised at 1 mm: 24 pieces add up to a few mm
    assert f.u_range == pytest.approx((0.0, perimeter), abs=5e-3)
    assert f.v_range == pytest.approx((0.0, h), abs=1e-6)
    assert f.area_m2 == pytest.approx(perimeter * h, rel=1e-4)
    assert len(f.polygon_uv) == 4
    # u runs left to right seen from outside = clockwise seen from above; the cut is at
    # the piece whose normal has the smallest azimuth (clockwise from north)
    az = np.degrees(np.arctan2(f.segments[0].normal[0], f.segments[0].normal[1])) % 360
    assert az == pytest.approx(7.5, abs=0.05)
    bottoms = np.array([s.to_local([[s.u_start, 0.0]])[0] for s in f.segments])
    np.testing.assert_allclose(bottoms[:, 2], 0.0, atol=1e-9)
    # each segment starts where the previous one ends (a continuous unrolled frame)
    for a, b in zip(f.segments[:-1], f.segments[1:]):
        np.testing.assert_allclose(a.to_local([[a.u_end, 7.0]])[0], b.to_local([[b.u_start, 7.0]])[0], atol=1e-6)
        cos = a.normal @ b.normal
        assert np.degrees(np.arccos(cos)) == pytest.approx(15.0, abs=0.05)
    # Facade.to_local along u walks the footprint polygon
    pts = f.to_local(np.stack([np.linspace(0, perimeter, 97), np.full(97, 3.0)], axis=1))
    world = model.to_world(pts)
    radial = np.hypot(world[:, 0] - X0, world[:, 1] - Y0)
    assert radial.max() <= 6.0 + 2e-3 and radial.min() >= 6.0 * np.cos(np.pi / 24) - 2e-3
    normals = f.normal_at(np.array([0.1, perimeter / 2]))
    assert normals.shape == (2, 3)


def test_12_gon_chains_only_with_a_wider_tolerance():
    model, _, perimeter, h = tower_model(12)
    assert len(extract_facades(model)) == 12  # 30° joints > 20° default
    (f,) = extract_facades(model, chain_tol_deg=35.0)
    assert len(f.segments) == 12
    assert f.u_range[1] == pytest.approx(perimeter, abs=5e-3)
    assert f.area_m2 == pytest.approx(perimeter * h, rel=1e-4)


def test_open_chain_bay_window():
    """A box whose south wall has a 3-piece bay (±15°): the bay pieces and the wall chain."""
    a = np.radians(15)
    xs = [0.0, 3.0, 3.0 + 2 * np.cos(a), 5.0 + 2 * np.cos(a), 5.0 + 4 * np.cos(a), 8.0 + 4 * np.cos(a)]
    ys = [0.0, 0.0, -2 * np.sin(a), -2 * np.sin(a), 0.0, 0.0]
    h = 6.0
    bottom = [[X0 + x, Y0 + y, 0.0] for x, y in zip(xs, ys)]
    top = [[X0 + x, Y0 + y, h] for x, y in zip(xs, ys)]
    v = bottom + top
    k = len(xs)
    walls = [[[i, i + 1, k + i + 1, k + i]] for i in range(k - 1)]
    geom = {"type": "MultiSurface", "lod": "2.2", "boundaries": walls, "semantics": dict(SEM, values=[2] * (k - 1))}
    model = load_city_model_from_dict(make_doc({"b": {"type": "Building", "geometry": [geom]}}, v))
    (f,) = extract_facades(model)
    widths = [s.u_end - s.u_start for s in f.segments]
    # straight wall pieces at both ends have the same normal → the two 3 m pieces are separate
    # segments joined through the bay; every piece is a segment of one chain
    assert widths == pytest.approx([3.0, 2.0, 2.0, 2.0, 3.0], abs=1e-3)
    assert f.area_m2 == pytest.approx(12.0 * h, abs=1e-2)


# ----------------------------------------------------------------------------- options
def test_determinism_and_building_selection():
    model = box_model(split_south_at=3.0)
    a = extract_facades(model)
    b = extract_facades(model, ["box"])
    assert [f.facade_id for f in a] == [f.facade_id for f in b]
    for fa, fb in zip(a, b):
        np.testing.assert_array_equal(fa.polygon_uv, fb.polygon_uv)
    with pytest.raises(CityModelError, match="no city object"):
        extract_facades(model, ["nope"])
    with pytest.raises(CityModelError, match="LOD 1.3"):
        extract_facades(model, ["box"], lod="1.3")
    assert extract_facades(model, lod="1.3") == []  # whole model: buildings without it are skipped
    with pytest.raises(InputError, match="coplanar_tol_deg"):
        extract_facades(model, coplanar_tol_deg=-1)


def test_min_area_filters():
    model = box_model(w=10.0, d=0.5, h=1.5)
    assert [round(f.area_m2, 2) for f in extract_facades(model)] == [15.0, 15.0]
    assert len(extract_facades(model, min_area_m2=0.5)) == 4


def test_lod_choice_follows_preference():
    v, shell, values = box_parts()
    v2, shell2, _ = box_parts(h=3.0)
    off = len(v)
    shell2 = [[[i + off for i in r] for r in s] for s in shell2]
    geoms = [
        {"type": "Solid", "lod": "1.2", "boundaries": [shell2]},
        {"type": "Solid", "lod": "2.2", "boundaries": [shell], "semantics": dict(SEM, values=[values])},
    ]
    model = load_city_model_from_dict(make_doc({"b": {"type": "Building", "geometry": geoms}}, v + v2))
    assert {f.lod for f in extract_facades(model)} == {"2.2"}
    low = extract_facades(model, lod="1.2")
    assert {f.lod for f in low} == {"1.2"} and low[0].v_range[1] == pytest.approx(3.0)


# ----------------------------------------------------------------------------- real files
BAG_FILES = [
    "cityjson/cjdb_3dbag_v2021/5870_ext.jsonl",
    "cityjson/cjdb_3dbag_v2021/tile_901_trimmed.jsonl",
    "cityjson/duckdb_3dbag_delft_v2/delft_subset.city.jsonl",
    "cityjson/citybuf_3dbag_v2/one_feature.city.jsonl",
    "cityjson/cjio_tests/multi_lod.json",
]


@pytest.mark.parametrize("rel", BAG_FILES)
def test_3dbag_files(shared_data, rel):
    model = load_city_model(shared_data / rel)
    facades = extract_facades(model)
    n_b = len(building_ids(model))
    assert n_b >= 1
    per_building = len(facades) / n_b
    assert 3.0 <= per_building <= 20.0
    assert len({f.facade_id for f in facades}) == len(facades)
    assert {f.lod for f in facades} == {"2.2"}
    for f in facades:
        assert_facade_invariants(f)
    # outward: for the larger façades that stand on the ground (not step walls above a
    # lower roof), 0.3 m in front is outside the LOD 0 footprint, 0.3 m behind inside
    checked = good = 0
    ground = {}
    for f in facades:
        ground[f.building_id] = min(ground.get(f.building_id, np.inf), f.segments[0].origin[2])
    for f in facades:
        if f.area_m2 < 5 or not f.is_planar or f.segments[0].origin[2] > ground[f.building_id] + 0.5:
            continue
        foot = _footprint(model, f.building_id)
        if foot is None:
            continue
        rp = Polygon(f.polygon_uv).representative_point()
        p = f.to_local([[rp.x, min(rp.y, 0.5)]])[0]
        n = f.segments[0].normal
        front, back = p + 0.3 * n, p - 0.3 * n
        checked += 1
        good += (not foot.contains(shapely.Point(front[:2]))) and foot.contains(shapely.Point(back[:2]))
    assert checked > 0 and good / checked >= 0.97


def _footprint(model, bid):
    """Union of the GroundSurfaces of the building's chosen geometry, local xy."""
    from facadex.citymodel.facades import collect_surfaces
    from facadex.citymodel.lod import building_geometries

    surf = collect_surfaces(model, building_geometries(model, bid))
    idx = surf.vertex_index
    polys = [
        Polygon(model.vertices_local[idx[a:b], :2])
        for t, rings in zip(surf.semantic, surf.rings)
        if t == "GroundSurface"
        for is_outer, a, b in rings[:1]
    ]
    return shapely.unary_union([shapely.make_valid(p) for p in polys]) if polys else None


def test_all_shared_files_give_valid_facades(shared_data):
    files = sorted((shared_data / "cityjson").rglob("*.json*"))
    assert len(files) >= 10
    total = 0
    for path in files:
        model = load_city_model(path)
        facades = extract_facades(model)
        total += len(facades)
        for f in facades:
            assert_facade_invariants(f)
        if building_ids(model):
            assert len(facades) >= len(building_ids(model)), path.name
    assert 2500 <= total <= 4000


def test_kattenburg(shared_data):
    path = shared_data / "amsterdam" / "kattenburg_0363100012143961.city.json"
    model = load_city_model(path)
    facades = extract_facades(model)
    assert 6 <= len(facades) <= 14
    for f in facades:
        assert_facade_invariants(f)
    big = [f for f in facades if f.area_m2 > 250]
    assert len(big) == 4
    az = sorted(np.degrees(np.arctan2(f.segments[0].normal[0], f.segments[0].normal[1])) % 360 for f in big)
    # the four sides of the tower, about 90° apart (grid azimuths of the outward normals)
    assert np.allclose(np.diff(az), 90, atol=2.5)
    # the south side (seen by panorama 000149): vertical 1 m strips plus leaning triangles
    # above the steps, merged into one façade ~10.8 m wide and ~30 m high
    south = min(big, key=lambda f: abs(np.degrees(np.arctan2(*f.segments[0].normal[:2])) % 360 - 197))
    assert len(south.surfaces) >= 20
    assert 10.0 <= south.u_range[1] <= 11.5 and 29.5 <= south.v_range[1] <= 31.0
    # all four sides point away from the building's centre
    centre = model.vertices_local.mean(axis=0)
    for f in big:
        assert (f.centroid_local - centre)[:2] @ f.segments[0].normal[:2] > 3.0


# ----------------------------------------------------------------------------- properties
@settings(max_examples=25, deadline=None)
@given(
    st.floats(0, 2 * np.pi),
    st.floats(3.0, 30.0),
    st.floats(3.0, 30.0),
    st.floats(2.5, 40.0),
    st.integers(0, 1),
)
def test_rotated_boxes(theta, w, d, h, reverse):
    """Any box, rotated about z: four façades whose frames rotate with it."""
    v, shell, values = box_parts(w=w, d=d, h=h)
    c, s = np.cos(theta), np.sin(theta)
    xy = np.asarray(v, float)[:, :2] - [X0, Y0]
    rot = xy @ np.array([[c, s], [-s, c]])
    v = np.column_stack([rot + [X0, Y0], np.asarray(v)[:, 2]]).tolist()
    if reverse:
        shell = [[ring[::-1] for ring in surface] for surface in shell]
    geom = {"type": "Solid", "lod": "2.2", "boundaries": [shell], "semantics": dict(SEM, values=[values])}
    model = load_city_model_from_dict(make_doc({"b": {"type": "Building", "geometry": [geom]}}, v))
    facades = extract_facades(model)
    assert len(facades) == 4
    widths = [f.u_range[1] for f in facades]
    np.testing.assert_allclose(widths, [w, d, w, d], atol=3e-3)
    np.testing.assert_allclose([f.v_range[1] for f in facades], h, atol=1e-3)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    for f, n0 in zip(facades, ([0, -1, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0])):
        assert_facade_invariants(f)
        np.testing.assert_allclose(f.segments[0].normal, R @ n0, atol=1e-3)
    # (u, v) → local → (u, v) round trip on a planar façade
    uv = np.array([[0.5, 0.5], [w / 2, h / 3]])
    np.testing.assert_allclose(facades[0].to_uv(facades[0].to_local(uv)), uv, atol=1e-9)


def test_seq_and_plain_give_the_same_facades(tmp_path):
    from tests.citymodel.test_reader import _to_seq, bag_like_document

    doc = bag_like_document()
    path = tmp_path / "m.city.jsonl"
    path.write_text(_to_seq(doc))
    plain = extract_facades(load_city_model_from_dict(doc))
    seq = extract_facades(load_city_model(path))
    assert [f.facade_id for f in plain] == [f.facade_id for f in seq]
    assert len(plain) == 8
    for a, b in zip(plain, seq):
        np.testing.assert_allclose(a.polygon_uv, b.polygon_uv, atol=1e-9)
        np.testing.assert_allclose(a.segments[0].origin, b.segments[0].origin, atol=1e-9)
        assert a.object_ids == b.object_ids == (a.building_id + "-0",)


def _two_parts_doc():
    """Building with two BuildingPart boxes touching along x = X0 + 10 (same height)."""
    va, sa, values = box_parts(w=10.0, d=6.0, h=8.0)
    vb, sb, _ = box_parts(w=6.0, d=6.0, h=8.0)
    vb = (np.asarray(vb) + [10.0, 0, 0]).tolist()
    sb = [[[i + 8 for i in r] for r in s] for s in sb]
    def g(sh):
        return [{"type": "Solid", "lod": "2.2", "boundaries": [sh], "semantics": dict(SEM, values=[values])}]

    objects = {
        "B": {"type": "Building", "children": ["B-a", "B-b"]},
        "B-a": {"type": "BuildingPart", "parents": ["B"], "geometry": g(sa)},
        "B-b": {"type": "BuildingPart", "parents": ["B"], "geometry": g(sb)},
    }
    return make_doc(objects, va + vb)


def test_touching_parts_interior_wall_dropped_and_fronts_merged():
    model = load_city_model_from_dict(_two_parts_doc())
    facades = extract_facades(model)
    # the south and north fronts run over both parts (coplanar, sharing a vertical edge);
    # the wall between the parts (drawn by each part) is gone
    widths = sorted(round(f.u_range[1], 3) for f in facades)
    assert widths == [6.0, 6.0, 16.0, 16.0]
    front = [f for f in facades if f.u_range[1] > 15][0]
    assert set(front.object_ids) == {"B-a", "B-b"}
    assert front.area_m2 == pytest.approx(16 * 8, abs=1e-3)
    kept = extract_facades(model, drop_interior_walls=False)
    assert len(kept) == 6
