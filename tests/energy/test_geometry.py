"""Shell reading, storey cutting and party walls: no EnergyPlus run."""

from __future__ import annotations

import numpy as np
import pytest

from facadex.citymodel.lod import building_ids
from facadex.citymodel.opening import DEFAULT_GLAZING_FRACTION as OPENING_GLAZING_DEFAULT
from facadex.citymodel.reader import load_city_model, load_city_model_from_dict
from facadex.energy.shell import MIN_SURFACE_AREA_M2, ShellError, read_shell
from facadex.energy.zoning import (
    DEFAULT_STOREY_HEIGHT_M,
    party_wall_regions,
    split_storeys,
    storey_levels,
)
from tests.energy.extra import require_energy_extra

require_energy_extra()


@pytest.fixture(scope="module")
def shells(lod3_street):
    model = load_city_model(lod3_street)
    return model, {b: read_shell(model, b) for b in building_ids(model)}


def _box_doc(h=9.0, drop=None, tiny=False, attrs=None):
    """A 10 x 8 m box building as CityJSON (optionally without one wall, or with a sliver)."""
    v = [[0, 0, 0], [10, 0, 0], [10, 8, 0], [0, 8, 0], [0, 0, h], [10, 0, h], [10, 8, h], [0, 8, h]]
    shell = [[[0, 3, 2, 1]], [[4, 5, 6, 7]], [[0, 1, 5, 4]], [[1, 2, 6, 5]], [[2, 3, 7, 6]], [[3, 0, 4, 7]]]
    values = [0, 1, 2, 2, 2, 2]
    if tiny:  # the roof cut into a big piece and a 0.005 m² sliver along the south edge
        v.append([10, 0.001, h])
        shell[1] = [[4, 8, 6, 7]]
        shell.append([[4, 5, 8]])
        values.append(1)
    if drop is not None:
        del shell[drop], values[drop]
    geom = {"type": "Solid", "lod": "2.2", "boundaries": [shell],
            "semantics": {"surfaces": [{"type": "GroundSurface"}, {"type": "RoofSurface"}, {"type": "WallSurface"}],
                          "values": [values]}}
    return {"type": "CityJSON", "version": "2.0", "transform": {"scale": [0.001] * 3, "translate": [0, 0, 0]},
            "CityObjects": {"b": {"type": "Building", "attributes": attrs or {}, "geometry": [geom]}},
            "vertices": [[round(c * 1000) for c in p] for p in v]}


def test_storeys_from_default_and_3dbag_count():
    model = load_city_model_from_dict(_box_doc(9.0))
    shell = read_shell(model, "b")
    levels = storey_levels(shell)
    assert (levels.n_storeys, levels.source, levels.storey_height_m) == (3, "default", DEFAULT_STOREY_HEIGHT_M)
    np.testing.assert_allclose(levels.cuts, [3.0, 6.0])
    shell4 = read_shell(load_city_model_from_dict(_box_doc(9.0, attrs={"b3_bouwlagen": 4})), "b")
    levels4 = storey_levels(shell4)
    assert (levels4.n_storeys, levels4.source) == (4, "b3_bouwlagen")
    assert levels4.storey_height_m == pytest.approx(2.25)


def test_storeys_are_closed_and_conserve_areas():
    shell = read_shell(load_city_model_from_dict(_box_doc(9.0)), "b")
    zones, notes = split_storeys(shell, storey_levels(shell))
    assert notes == []
    assert [round(z.floor_area_m2, 6) for z in zones] == [80.0] * 3
    walls = sum(np.linalg.norm(np.cross(f.points[1] - f.points[0], f.points[2] - f.points[0]))
                for z in zones for f in z.faces if f.kind == "wall")
    assert walls == pytest.approx(shell.area_of("wall"), rel=1e-9)  # 4 rectangles per storey
    assert shell.area_of("wall") == pytest.approx(2 * (10 + 8) * 9.0)
    kinds = [sorted(f.kind for f in z.faces) for z in zones]
    assert kinds[0] == ["ceiling", "ground"] + ["wall"] * 4
    assert kinds[1] == ["ceiling", "floor"] + ["wall"] * 4
    assert kinds[2] == ["floor", "roof"] + ["wall"] * 4


def test_open_shell_is_refused_with_the_reason():
    with pytest.raises(ShellError, match="not closed"):
        read_shell(load_city_model_from_dict(_box_doc(drop=3)), "b")


def test_sliver_surface_dropped_with_a_note():
    # the closed shell (a T-junction where the roof's cut meets the east wall) loses its sliver
    shell = read_shell(load_city_model_from_dict(_box_doc(tiny=True)), "b")
    assert shell.notes == ("1 surface(s) under 0.01 m² dropped (too small for EnergyPlus; 50 cm² in all)",)
    assert all(s.area_m2 >= MIN_SURFACE_AREA_M2 for s in shell.surfaces)
    assert len(shell.surfaces) == 6
    assert shell.area_of("roof") == pytest.approx(80.0 - 0.005)


def test_openings_take_the_lod3_glazing_attribute(shells):
    # facadex's LOD3 writer records facadex_glazing_fraction on every opening (measured, else
    # the convention's default per kind); the energy default (0.75) is for models without it
    _, by_id = shells
    for shell in by_id.values():
        assert shell.openings, shell.building_id
        assert all(o.glazing_from_attribute for o in shell.openings)
        assert {(o.kind, o.glazing_fraction) for o in shell.openings} <= {
            ("window", OPENING_GLAZING_DEFAULT["window"]), ("door", OPENING_GLAZING_DEFAULT["door"])}


def test_party_walls_found_between_neighbours(shells):
    _, by_id = shells
    ids = list(by_id)
    found = {}
    for b in ids:
        party = party_wall_regions(by_id[b], [by_id[o] for o in ids if o != b])
        found[b] = sum(p.area for p in party.values())
    # L00 and L01 stand side by side on one side of the street, R00 alone across it: the shared
    # wall has the same area seen from either side
    assert found["NL.FACADEX.3.L00"] > 10.0
    assert found["NL.FACADEX.3.L00"] == pytest.approx(found["NL.FACADEX.3.L01"], rel=1e-6)
    assert found["NL.FACADEX.3.R00"] == 0
    lone = party_wall_regions(by_id[ids[0]], [])
    assert lone == {}


def test_non_planar_roof_split_into_triangles_with_area_kept():
    doc = _box_doc(9.0)
    doc["vertices"][5][2] += 200  # lift one roof corner by 20 cm: the roof is no longer planar
    shell = read_shell(load_city_model_from_dict(doc), "b")
    assert any("non-planar surface split into 2 triangles" in n for n in shell.notes)
    roofs = [s for s in shell.surfaces if s.kind == "roof"]
    assert len(roofs) == 2 and len([s for s in shell.surfaces if s.kind == "wall"]) == 4
    for s in shell.surfaces:
        assert np.abs((s.points - s.points.mean(axis=0)) @ s.normal).max() < 0.01
    assert all(s.normal[2] > 0.99 for s in roofs)  # still facing up
    # the plan view of the roof is still the 10 x 8 m footprint
    assert sum(s.area_m2 * s.normal[2] for s in roofs) == pytest.approx(80.0, rel=1e-9)
    zones, _ = split_storeys(shell, storey_levels(shell))
    assert zones[-1].floor_area_m2 == pytest.approx(80.0, abs=1e-3)  # the slab: the union of the triangles


def test_glazing_fraction_read_from_the_opening(lod3_street, tmp_path):
    import json

    doc = json.loads(lod3_street.read_text())
    obj = doc["CityObjects"]["NL.FACADEX.3.R00"]
    surfaces = next(g for g in obj["geometry"] if str(g["lod"]).startswith("3"))["semantics"]["surfaces"]
    windows = [s for s in surfaces if s["type"] == "Window"]
    for o in surfaces:  # as a model from elsewhere, without the attribute
        o.pop("facadex_glazing_fraction", None)
    windows[0]["facadex_glazing_fraction"] = 0.6
    windows[1]["facadex_glazing_fraction"] = 1.7  # out of range: the default is used, with a note
    path = tmp_path / "glazing.city.json"
    path.write_text(json.dumps(doc))
    shell = read_shell(load_city_model(path), "NL.FACADEX.3.R00", default_glazing_fraction=0.8)
    fractions = sorted(o.glazing_fraction for o in shell.openings if o.kind == "window")
    assert fractions.count(0.6) == 1 and fractions.count(0.8) == len(fractions) - 1
    assert sum(o.glazing_from_attribute for o in shell.openings) == 1
    assert any("not in [0, 1]" in n for n in shell.notes)


def test_real_3dbag_shells_are_closed_and_storeys_follow_bouwlagen(shared_data):
    """3DBAG LOD2.2 (Delft): every shell closed, storeys from b3_bouwlagen, walls conserved."""
    from facadex.energy.shell import read_shells

    model = load_city_model(shared_data / "cityjson" / "duckdb_3dbag_delft_v2" / "delft_subset.city.jsonl")
    shells, reasons = read_shells(model)
    assert reasons == {} and len(shells) == 10
    with_count = 0
    for shell in shells.values():
        levels = storey_levels(shell)
        zones, notes = split_storeys(shell, levels)
        assert notes == []
        count = shell.attributes.get("b3_bouwlagen")
        if count:
            with_count += 1
            assert levels.source == "b3_bouwlagen"
            # the count, unless storeys would be lower than 2.2 m
            assert levels.n_storeys == count or levels.storey_height_m * (levels.n_storeys + 1) > 2.2 * count
        wall_pieces = sum(np.linalg.norm(np.cross(f.points[1:-1] - f.points[0], f.points[2:] - f.points[0]).sum(axis=0)) / 2
                          for z in zones for f in z.faces if f.kind == "wall")
        assert wall_pieces == pytest.approx(shell.area_of("wall"), rel=1e-4)
        assert zones[0].floor_area_m2 == pytest.approx(shell.area_of("ground"), rel=1e-6)
        assert all(z.floor_area_m2 <= zones[0].floor_area_m2 * (1 + 1e-4) for z in zones)  # 0.1 mm grid of the cuts
    assert with_count == 6
