import numpy as np
import pytest
from hypothesis import given, settings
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
def test_rasterised_rectangle_counts_its_pixel_centres(x0, y0, w, h):
    rect = np.array([[x0, y0], [x0 + w, y0], [x0 + w, y0 + h], [x0, y0 + h]])
    mask = fill_polygons([rect], (40, 40))
    cols = np.arange(np.ceil(x0), np.ceil(x0 + w))
    rows = np.arange(np.ceil(y0), np.ceil(y0 + h))
    assert mask.sum() == len(cols[cols < 40]) * len(rows[rows < 40])
    yy, xx = np.nonzero(mask)
    assert points_in_polygon(xx + 1e-9, yy + 1e-9, rect).all()


def test_shared_edge_is_claimed_once():
    a = np.array([[0, 0], [5, 0], [5, 5], [0, 5]], float)
    b = a + [5, 0]
    both = fill_polygons([a], (10, 12)) & fill_polygons([b], (10, 12))
    assert not both.any()


def test_degenerate_polygon_refused():
    with pytest.raises(GeometryError):
        fill_polygons([np.array([[0, 0], [1, 1]], float)], (4, 4))
