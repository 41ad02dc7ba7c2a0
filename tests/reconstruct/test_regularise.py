import numpy as np
import pytest

from facadex.citymodel.facade import Facade, FacadeSegment
from facadex.citymodel.opening import Opening, rectangle_uv
from facadex.reconstruct.regularise import (
    fit_lattice,
    is_axis_rectangle,
    regularise,
    resolve_overlaps,
    snap_rows_and_columns,
)


def wall(width=12.0, height=9.0, gable=False):
    poly = [[0, 0], [width, 0], [width, height], [0, height]]
    if gable:
        poly = [[0, 0], [width, 0], [width, height], [width / 2, height + 4], [0, height]]
    seg = FacadeSegment(
        origin=np.zeros(3), u_axis=np.array([1.0, 0, 0]), v_axis=np.array([0, 0, 1.0]),
        normal=np.array([0, -1.0, 0]), u_start=0.0, u_end=width,
    )
    return Facade("b/0", "b", ("b",), "2.2", (seg,), np.array(poly, float))


def win(u0, v0, u1, v1, kind="window", score=0.9):
    return Opening("b/0", kind, rectangle_uv(u0, v0, u1, v1), score=score)


def test_rows_and_columns_snap_to_median():
    ops = [win(1.02, 3.0, 2.0, 4.5), win(4.0, 3.08, 5.0, 4.46), win(7.0, 2.95, 8.05, 4.52)]
    out = snap_rows_and_columns(ops, 0.15)
    sills = {round(o.bounds[1], 6) for o in out}
    heads = {round(o.bounds[3], 6) for o in out}
    assert sills == {3.0} and heads == {4.5}
    # columns are not shared here: u edges unchanged
    assert [o.bounds[0] for o in out] == pytest.approx([1.02, 4.0, 7.0])


def test_isolated_edges_are_not_moved():
    ops = [win(1.0, 1.0, 2.0, 2.0), win(5.0, 5.0, 6.0, 6.5)]
    out = snap_rows_and_columns(ops, 0.15)
    assert [o.bounds for o in out] == [o.bounds for o in ops]


def test_clip_drop_and_sizes():
    f = wall()
    ops = [
        win(11.0, 3.0, 12.6, 4.5),  # 1.0 of 1.6 m on the wall: clipped
        win(11.8, 3.0, 13.5, 4.5),  # mostly outside: dropped
        win(3.0, 3.0, 3.1, 3.1),  # 0.1 m: implausible
        win(2.0, 6.0, 3.0, 7.5),
    ]
    out = regularise(ops, f)
    bounds = sorted(o.bounds for o in out)
    assert bounds == [pytest.approx((2.0, 6.0, 3.0, 7.5)), pytest.approx((11.0, 3.0, 12.0, 4.5))]


def test_door_snaps_to_ground_only_when_close():
    f = wall()
    near = regularise([win(5.0, 0.3, 6.2, 2.4, kind="door")], f)
    assert near[0].bounds[1] == pytest.approx(0.0)
    assert near[0].height_m == pytest.approx(2.4)
    high = regularise([win(5.0, 2.0, 6.2, 4.2, kind="door")], f)
    assert high[0].bounds[1] == pytest.approx(2.0)


def test_overlaps_drop_weaker_and_split_slight():
    strong = win(1.0, 1.0, 3.0, 3.0, score=0.9)
    weak_dup = win(1.1, 1.1, 3.1, 3.1, score=0.5)
    out = resolve_overlaps([weak_dup, strong], 0.3)
    assert len(out) == 1 and out[0].score == 0.9
    a, b = win(1.0, 1.0, 2.1, 3.0), win(2.0, 1.0, 3.0, 3.0)
    out = resolve_overlaps([a, b], 0.3)
    assert len(out) == 2
    assert out[0].bounds[2] == pytest.approx(2.05) and out[1].bounds[0] == pytest.approx(2.05)


def test_polygon_openings_survive_and_gable_clip():
    f = wall(gable=True)
    arch = Opening("b/0", "window", np.array([[5, 9], [7, 9], [7, 10], [6, 10.8], [5, 10]], float))
    out = regularise([arch], f)
    assert len(out) == 1 and not is_axis_rectangle(out[0].polygon_uv)
    assert out[0].area_m2 == pytest.approx(arch.area_m2)


def test_rectangle_across_a_gable_stays_on_the_wall():
    f = wall(gable=True)  # roof line from (0, 9) up to (6, 13) and down to (12, 9)
    out = regularise([win(1.0, 8.0, 3.0, 10.0)], f)
    from shapely.geometry import Polygon as P

    assert len(out) == 1
    outside = P(out[0].polygon_uv).difference(P(f.polygon_uv)).area
    assert outside == pytest.approx(0.0, abs=1e-9)
    assert 3.0 < out[0].area_m2 < 4.0  # the corner above the roof line is cut off


def test_door_is_not_lifted_by_row_snapping():
    f = wall()
    ops = [win(1.0, 0.10, 3.0, 2.5), win(4.0, 0.12, 6.0, 2.5), win(7.0, 0.02, 8.1, 2.2, kind="door")]
    out = regularise(ops, f)
    door = [o for o in out if o.kind == "door"][0]
    assert door.bounds[1] == pytest.approx(0.0)


def test_self_crossing_contour_is_repaired():
    bow = Opening("b/0", "window", np.array([[2, 2], [4, 4], [4, 2], [2, 4]], float))
    out = regularise([bow], wall())
    from shapely.geometry import Polygon as P

    assert all(P(o.polygon_uv).is_valid for o in out)


def test_dropped_candidate_does_not_shrink_a_kept_one():
    keep = win(1.0, 1.0, 2.0, 3.0, score=0.9)
    other = win(2.0, 1.0, 3.0, 3.0, score=0.8)
    dup = win(1.9, 1.0, 2.9, 3.0, score=0.5)  # overlaps `other` heavily and `keep` slightly
    out = resolve_overlaps([keep, other, dup], 0.3)
    assert len(out) == 2
    assert out[0].bounds == pytest.approx((1.0, 1.0, 2.0, 3.0))


def grid_openings(skip=(), shrink=None):
    """A 4 × 3 lattice: columns at u = 1, 3, 5, 7 (1 m wide), rows at v = 1, 4, 7 (2 m tall)."""
    out = []
    for r, v0 in enumerate((1.0, 4.0, 7.0)):
        for c, u0 in enumerate((1.0, 3.0, 5.0, 7.0)):
            if (r, c) in skip:
                continue
            b = (u0, v0, u0 + 1.0, v0 + 2.0)
            if shrink and (r, c) in shrink:
                b = shrink[(r, c)]
            out.append(win(*b))
    return out


def test_lattice_pulls_fragments_to_their_cell():
    # the glass of two windows found without its panel, one a little off; one cell empty
    shrink = {(0, 1): (3.05, 1.8, 3.95, 3.0), (2, 2): (5.1, 7.7, 5.9, 9.05)}
    ops = grid_openings(skip={(1, 3)}, shrink=shrink)
    out = fit_lattice(ops)
    assert len(out) == 11  # the empty cell stays empty
    boxes = sorted(tuple(np.round(o.bounds, 6)) for o in out)
    assert boxes == sorted(tuple(np.round(o.bounds, 6)) for o in grid_openings(skip={(1, 3)}))


def test_lattice_leaves_what_fits_no_cell():
    ops = grid_openings()
    small = win(5.3, 4.3, 5.7, 4.9)          # a small window replaces one cell's: too small for it
    wide = win(9.0, 4.0, 11.5, 6.0)          # a loggia beside the row: not of the row's width
    ops = [o for o in ops if o.bounds[:2] != (5.0, 4.0)] + [small, wide]
    out = fit_lattice(ops)
    assert any(np.allclose(o.bounds, small.bounds) for o in out)
    assert any(np.allclose(o.bounds, wide.bounds) for o in out)
    # and two short rows do not form a lattice at all
    two = [win(1, 1, 2, 3), win(3, 1.2, 4, 2.9)]
    assert [o.bounds for o in fit_lattice(two)] == [o.bounds for o in two]


def test_regularise_uses_the_lattice():
    shrink = {(1, 1): (3.05, 4.8, 3.95, 6.0)}
    out = regularise(grid_openings(shrink=shrink), wall())
    assert len(out) == 12
    assert any(np.allclose(o.bounds, (3.0, 4.0, 4.0, 6.0)) for o in out)


def test_lattice_leaves_openings_of_about_the_cells_size():
    # rows that differ on purpose by a few centimetres: the lattice moves none of them
    ops = grid_openings(shrink={(1, 2): (5.02, 4.05, 5.98, 5.97), (0, 0): (1.0, 1.0, 2.1, 3.0)})
    assert [o.bounds for o in fit_lattice(ops)] == [o.bounds for o in ops]


# ---- the fast paths give the same openings as the overlay and numpy forms

def _overlay_clip(opening, wall_polygon, min_inside_fraction):
    """clip_to_wall as it was before its fast paths: always through the shapely overlay."""
    from dataclasses import replace

    from shapely.geometry import Polygon

    from facadex.geometry.polygon import valid_polygon
    from facadex.reconstruct.regularise import _ccw

    poly = valid_polygon(opening.polygon_uv)
    if poly.geom_type != "Polygon":
        poly = max(getattr(poly, "geoms", [poly]), key=lambda g: g.area)
    if poly.is_empty or poly.area <= 0:
        return None
    inside = poly.intersection(wall_polygon)
    if inside.is_empty or inside.area < min_inside_fraction * poly.area:
        return None
    if inside.geom_type != "Polygon":
        inside = max(getattr(inside, "geoms", [inside]), key=lambda g: g.area)
        if inside.geom_type != "Polygon" or inside.area < min_inside_fraction * poly.area:
            return None
    if inside.area >= poly.area * (1 - 1e-9) and Polygon(opening.polygon_uv).is_valid:
        return opening
    ring = np.asarray(inside.exterior.coords)[:-1]
    lo, hi = ring.min(axis=0), ring.max(axis=0)
    if is_axis_rectangle(opening.polygon_uv) and inside.area >= 0.999 * np.prod(hi - lo):
        ring = rectangle_uv(lo[0], lo[1], hi[0], hi[1])
    return replace(opening, polygon_uv=_ccw(ring))


@pytest.mark.parametrize("gable", [False, True])
def test_clip_fast_paths_equal_the_overlay(gable):
    from shapely.geometry import Polygon

    from facadex.reconstruct.regularise import Wall, clip_to_wall

    f = wall(gable=gable)
    outline = Polygon(f.polygon_uv)
    rng = np.random.default_rng(7)
    kept = same = 0
    for k in range(400):
        u0, v0 = rng.uniform(-1.5, 12.5), rng.uniform(-1.5, 13.5)
        w, h = rng.choice([rng.uniform(0.2, 3.0), 0.0]), rng.uniform(0.2, 3.0)
        poly = rectangle_uv(u0, v0, u0 + w, v0 + h) if w > 0 else rectangle_uv(u0, v0, u0 + 1, v0 + h)
        if k % 5 == 0:  # a contour, a bow tie, an edge exactly on the wall's
            poly = {0: poly + rng.normal(0, 0.02, poly.shape), 1: poly[[0, 2, 1, 3]],
                    2: rectangle_uv(0.0, 0.0, 1.0, 9.0)}[k // 5 % 3]
        o = Opening("b/0", "window", poly, score=0.8)
        for frac in (0.5, 0.9, 1.0):
            want = _overlay_clip(o, outline, frac)
            got = clip_to_wall(o, Wall.of(Polygon(f.polygon_uv)), frac)
            assert (got is None) == (want is None)
            if got is not None:
                np.testing.assert_array_equal(got.polygon_uv, want.polygon_uv)
                kept += 1
                same += got is o
    assert kept > 300 and same > 150  # both paths were taken


def test_is_axis_rectangle_equals_the_numpy_form():
    from facadex.reconstruct.regularise import _is_axis_rectangle_numpy

    rng = np.random.default_rng(3)
    seen = set()
    for k in range(3000):
        p = rectangle_uv(0, 0, 2, 1) * rng.choice([1, 1e-6, 1e3, 1e7]) + rng.choice([0.0, -3.5, 1e6])
        p = p + rng.choice([0, 1e-7, 1e-6, 2e-6, 1e-5, 1e-3], size=(4, 2)) * rng.choice([-1, 0, 1], size=(4, 2))
        if k % 40 == 0:
            p[rng.integers(4), rng.integers(2)] = rng.choice([np.nan, np.inf, -np.inf])
        got = is_axis_rectangle(p)
        assert got == _is_axis_rectangle_numpy(p, 1e-6)
        seen.add(got)
    assert seen == {True, False}
