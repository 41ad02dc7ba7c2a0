import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from facadex.errors import GeometryError
from facadex.geometry.polygon import fill_polygons, points_in_polygon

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
