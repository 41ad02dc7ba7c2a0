import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from facadex.errors import GeometryError
from facadex.geometry.polygon import exact_rectangle_bounds, fill_polygons, points_in_polygon, points_in_polygon_grid

L_SHAPE = np.array([[0, 0], [4, 0], [4, 1], [1, 1], [1, 3], [0, 3]], float)


def test_points_in_an_l_shape():
    x = np.array([0.5, 2.0, 2.0, 0.5, -0.1, 4.1])
    y = np.array([2.0, 0.5, 2.0, 0.5, 0.5, 0.5])
    assert points_in_polygon(x, y, L_SHAPE).tolist() == [True, True, False, True, False, False]


@settings(max_examples=50)
@given(x0=st.floats(0, 20), y0=st.floats(0, 20), w=st.floats(1, 10), h=st.floats(1, 10))
# the pixel centre (0, 1) lies inside [0, 1.0000000000000002): it is set, and the point test
# must agree on the centre itself (a nudge of 1e-9 pushed it out of the rectangle)
@example(x0=0.0, y0=0.0, w=1.0, h=1.0000000000000002)
def test_rasterised_rectangle_counts_its_pixel_centres(x0, y0, w, h):
    rect = np.array([[x0, y0], [x0 + w, y0], [x0 + w, y0 + h], [x0, y0 + h]])
    mask = fill_polygons([rect], (40, 40))
    cols = np.arange(np.ceil(x0), np.ceil(x0 + w))
    rows = np.arange(np.ceil(y0), np.ceil(y0 + h))
    assert mask.sum() == len(cols[cols < 40]) * len(rows[rows < 40])
    yy, xx = np.nonzero(mask)
    assert points_in_polygon(xx.astype(float), yy.astype(float), rect).all()


_COORD = st.one_of(st.integers(-2, 22).map(float), st.integers(-4, 44).map(lambda i: i / 2), st.floats(-2, 22))


@settings(max_examples=100)
@given(points=st.lists(st.tuples(_COORD, _COORD), min_size=3, max_size=7))
# a sliver whose two crossings of row 0 were 0 and 3.5e-77 for one function and both 0 for the other
@example(points=[(0.0, 0.0), (0.0, 0.0), (-2.983496590138174e-61, 3.0)])
def test_rasteriser_and_point_test_agree_on_every_pixel_centre(points):
    poly = np.array(points, float)
    mask = fill_polygons([poly], (20, 20))
    yy, xx = np.mgrid[0:20, 0:20].astype(float)
    np.testing.assert_array_equal(mask, points_in_polygon(xx, yy, poly))


def test_shared_edge_is_claimed_once():
    a = np.array([[0, 0], [5, 0], [5, 5], [0, 5]], float)
    b = a + [5, 0]
    both = fill_polygons([a], (10, 12)) & fill_polygons([b], (10, 12))
    assert not both.any()


def test_degenerate_polygon_refused():
    with pytest.raises(GeometryError):
        fill_polygons([np.array([[0, 0], [1, 1]], float)], (4, 4))


# ---- the fast paths give the general formula's answer, cell for cell

def _padded(rect: np.ndarray) -> np.ndarray:
    """The same rectangle with a repeated vertex: not an exact 4-vertex rectangle, so it takes
    the general (edge by edge) path, and the repeated vertex adds a zero-length edge that no
    row crosses."""
    return np.vstack([rect[:1], rect])


_EDGE = st.one_of(st.integers(-3, 23).map(float), st.integers(-6, 46).map(lambda i: i / 2),
                  st.floats(-3, 23), st.integers(-30, 230).map(lambda i: 0.1 * i))


@settings(max_examples=150)
@given(u0=_EDGE, v0=_EDGE, w=_EDGE, h=_EDGE, turn=st.integers(0, 3), backwards=st.booleans())
# edges exactly on pixel centres, a rectangle off the image, and tenths that are not exact
@example(u0=2.0, v0=3.0, w=4.0, h=5.0, turn=0, backwards=False)
@example(u0=-3.0, v0=-3.0, w=2.5, h=30.0, turn=1, backwards=True)
@example(u0=0.1, v0=0.30000000000000004, w=0.2, h=0.7, turn=2, backwards=False)
@example(u0=0.0, v0=-1.5, w=1.0, h=0.5, turn=0, backwards=False)  # wholly above the image
@example(u0=-2.0, v0=25.0, w=1.0, h=0.5, turn=0, backwards=False)  # wholly below it
def test_rectangle_fast_paths_equal_the_edge_by_edge_rule(u0, v0, w, h, turn, backwards):
    if w <= 0 or h <= 0:
        return
    rect = np.array([[u0, v0], [u0 + w, v0], [u0 + w, v0 + h], [u0, v0 + h]])
    rect = np.roll(rect[::-1] if backwards else rect, turn, axis=0)
    np.testing.assert_array_equal(fill_polygons([rect], (20, 20)), fill_polygons([_padded(rect)], (20, 20)))
    xs = np.linspace(-3.05, 23.05, 53)
    ys = np.linspace(23.05, -3.05, 41)  # rows top down, as the agreement grid has them
    np.testing.assert_array_equal(points_in_polygon_grid(xs, ys, rect),
                                  points_in_polygon(*np.meshgrid(xs, ys), rect))


@settings(max_examples=150)
@given(points=st.lists(st.tuples(_COORD, _COORD), min_size=3, max_size=8))
@example(points=[(0.0, 0.0), (4.0, 0.0), (4.0, 1.0), (1.0, 1.0), (1.0, 3.0), (0.0, 3.0)])  # the L
@example(points=[(0.0, 0.0), (2.0, 2.0), (2.0, 0.0), (0.0, 2.0)])  # a bow tie
def test_grid_point_test_equals_the_point_test(points):
    poly = np.array(points, float)
    xs = np.arange(-2.0, 22.5, 0.5)  # on vertices and edges as well as between
    ys = 21.0 - 0.5 * np.arange(48)
    np.testing.assert_array_equal(points_in_polygon_grid(xs, ys, poly), points_in_polygon(*np.meshgrid(xs, ys), poly))


def test_exact_rectangle_bounds():
    rect = np.array([[1.0, 2.0], [4.0, 2.0], [4.0, 3.0], [1.0, 3.0]])
    assert exact_rectangle_bounds(rect) == (1.0, 2.0, 4.0, 3.0)
    assert exact_rectangle_bounds(np.roll(rect[::-1], 1, axis=0)) == (1.0, 2.0, 4.0, 3.0)
    assert exact_rectangle_bounds(rect + [[0, 0], [0, 0], [1e-12, 0], [0, 0]]) is None  # not exact
    assert exact_rectangle_bounds(np.array([[0, 0], [0, 0], [0, 1.0], [0, 1.0]])) is None  # no width
    assert exact_rectangle_bounds(rect[:3]) is None
