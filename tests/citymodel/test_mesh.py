import numpy as np
import pytest

from facadex.citymodel.lod import building_ids
from facadex.citymodel.mesh import BuildingMesh, building_triangles
from facadex.citymodel.reader import load_city_model, load_city_model_from_dict
from facadex.citymodel.triangulate import _shapely_triangles, triangulate_polygon
from facadex.errors import CityModelError
from tests.citymodel.test_facades import SEM, X0, Y0, box_model, box_parts, make_doc, tower_model


def _volume(tri):
    """Signed volume enclosed by outward triangles (divergence theorem)."""
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)


@pytest.mark.parametrize("reverse", [False, True])
def test_box_mesh_known_answers(reverse):
    model = box_model(reverse=reverse)
    mesh = building_triangles(model)
    assert isinstance(mesh, BuildingMesh)
    assert mesh.triangles.shape == (12, 3, 3) and mesh.triangles.dtype == np.float64
    assert mesh.building_index.dtype == np.int32 and set(mesh.building_index) == {0}
    assert mesh.building_ids == ("box",)
    assert mesh.triangle_areas().sum() == pytest.approx(2 * (60 + 80 + 48), abs=1e-6)
    # outward and closed: the enclosed volume is +w·d·h whatever the file's ring order
    assert _volume(mesh.triangles) == pytest.approx(480.0, abs=1e-6)
    centre = model.to_local([X0 + 5, Y0 + 3, 4])
    t = mesh.triangles
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    assert np.all(np.einsum("ij,ij->i", n, t.mean(axis=1) - centre) > 0)


def test_several_buildings_and_selection():
    v1, s1, val = box_parts()
    v2, s2, _ = box_parts(w=4.0, d=4.0, h=3.0)
    v2 = (np.asarray(v2) + [30, 0, 0]).tolist()
    s2 = [[[i + 8 for i in r] for r in s] for s in s2]
    def g(sh):
        return {"type": "Solid", "lod": "2.2", "boundaries": [sh], "semantics": dict(SEM, values=[val])}

    doc = make_doc({"a": {"type": "Building", "geometry": [g(s1)]}, "b": {"type": "Building", "geometry": [g(s2)]}}, v1 + v2)
    model = load_city_model_from_dict(doc)
    mesh = building_triangles(model)
    assert mesh.building_ids == ("a", "b")
    assert np.bincount(mesh.building_index).tolist() == [12, 12]
    assert _volume(mesh.triangles[mesh.building_index == 1]) == pytest.approx(48.0, abs=1e-6)
    only_b = building_triangles(model, ["b"])
    assert only_b.building_ids == ("b",) and only_b.n_triangles == 12
    np.testing.assert_allclose(only_b.triangles, mesh.triangles[mesh.building_index == 1])


def test_polygon_with_hole_and_concave_outline():
    outer = [[0, 0], [10, 0], [10, 6], [4, 6], [4, 3], [0, 3]]  # L shape, area 48
    hole = [[1, 1], [2, 1], [2, 2], [1, 2]]  # clockwise or not, earcut takes it as a hole
    pts = np.array(outer + hole, float)
    for tri_fn in (triangulate_polygon, _shapely_triangles):
        tri = tri_fn(pts, np.array([6, 10]))
        t = pts[tri]
        area = 0.5 * np.abs((t[:, 1, 0] - t[:, 0, 0]) * (t[:, 2, 1] - t[:, 0, 1]) - (t[:, 1, 1] - t[:, 0, 1]) * (t[:, 2, 0] - t[:, 0, 0]))
        assert area.sum() == pytest.approx(47.0, abs=1e-9)
        assert len(tri) == 10 - 2 + 2  # n - 2 + 2·holes


def test_wall_with_window_hole_in_3d():
    v, shell, values = box_parts()
    base = len(v)
    v += [[X0 + 2, Y0, 2], [X0 + 2, Y0, 4], [X0 + 5, Y0, 4], [X0 + 5, Y0, 2]]  # clockwise seen from the south
    shell[2] = [shell[2][0], [base, base + 1, base + 2, base + 3]]
    geom = {"type": "Solid", "lod": "3", "boundaries": [shell], "semantics": dict(SEM, values=[values])}
    model = load_city_model_from_dict(make_doc({"w": {"type": "Building", "geometry": [geom]}}, v))
    mesh = building_triangles(model)
    assert mesh.triangle_areas().sum() == pytest.approx(376.0 - 6.0, abs=1e-6)


def test_tower_mesh_volume():
    model, ring, perimeter, h = tower_model(24)
    mesh = building_triangles(model)
    n = 24
    assert mesh.n_triangles == 2 * (n - 2) + 2 * n
    area_polygon = 0.5 * n * 36.0 * np.sin(2 * np.pi / n)
    assert _volume(mesh.triangles) == pytest.approx(area_polygon * h, rel=1e-4)


def test_lod_option_and_errors():
    model = box_model()
    # a building without the asked LOD still occludes: drawn at its preferred LOD
    assert building_triangles(model, lod="1.2").n_triangles == 12
    with pytest.raises(CityModelError, match="no city object"):
        building_triangles(model, ["ghost"])


def test_lod_choice_in_mesh():
    v, shell, values = box_parts()
    v2, shell2, _ = box_parts(h=3.0)
    shell2 = [[[i + len(v) for i in r] for r in s] for s in shell2]
    geoms = [{"type": "Solid", "lod": "1.2", "boundaries": [shell2]}, {"type": "Solid", "lod": "2.2", "boundaries": [shell]}]
    model = load_city_model_from_dict(make_doc({"b": {"type": "Building", "geometry": geoms}}, v + v2))
    assert _volume(building_triangles(model).triangles) == pytest.approx(480.0, abs=1e-6)
    assert _volume(building_triangles(model, lod=1.2).triangles) == pytest.approx(180.0, abs=1e-6)


BAG = [
    "cityjson/cjdb_3dbag_v2021/tile_901_trimmed.jsonl",
    "cityjson/duckdb_3dbag_delft_v2/delft_subset.city.jsonl",
    "cityjson/cjio_tests/multi_lod.json",
]


@pytest.mark.parametrize("rel", BAG)
def test_3dbag_meshes_are_closed_and_outward(shared_data, rel):
    model = load_city_model(shared_data / rel)
    mesh = building_triangles(model)
    ids = building_ids(model)
    assert mesh.building_ids == tuple(ids)
    assert np.isfinite(mesh.triangles).all()
    assert set(np.unique(mesh.building_index)) == set(range(len(ids)))
    vols = np.array([_volume(mesh.triangles[mesh.building_index == k]) for k in range(len(ids))])
    # every LOD 2.2 solid encloses a positive volume between a shed and a large block
    assert np.all(vols > 5.0) and np.all(vols < 2e6)
    assert np.abs(mesh.triangles).max() < 5000  # local frame


def test_real_files_mesh(shared_data):
    kattenburg = load_city_model(shared_data / "amsterdam" / "kattenburg_0363100012143961.city.json")
    mesh = building_triangles(kattenburg)
    assert 300 <= mesh.n_triangles <= 600
    # a ~12 × 14 m footprint, ~30 m high
    lo, hi = mesh.triangles.reshape(-1, 3).min(axis=0), mesh.triangles.reshape(-1, 3).max(axis=0)
    assert 12 <= hi[0] - lo[0] <= 16 and 12 <= hi[1] - lo[1] <= 18 and 30 <= hi[2] - lo[2] <= 36
    zurich = load_city_model(shared_data / "cityjson" / "cjio_tests" / "zurich_subset_lod2.json")
    zmesh = building_triangles(zurich)
    assert zmesh.building_ids == tuple(building_ids(zurich))
    assert 3000 <= zmesh.n_triangles <= 10000
