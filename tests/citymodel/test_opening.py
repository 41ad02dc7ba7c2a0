"""The opening record refuses what is not an opening with a FacadexError that is also a ValueError."""

import numpy as np
import pytest

from facadex.citymodel.opening import Opening, rectangle_uv
from facadex.errors import FacadexError, InputError


def test_a_rectangle_reads_back():
    op = Opening("f", "door", rectangle_uv(1.0, 0.0, 2.0, 2.2))
    assert op.bounds == (1.0, 0.0, 2.0, 2.2)
    assert op.area_m2 == pytest.approx(2.2) and op.sill_m == 0.0


@pytest.mark.parametrize("kind, polygon, message", [
    ("skylight", rectangle_uv(0, 0, 1, 1), "opening kind must be one of ('window', 'door'); got 'skylight'"),
    ("window", [[0, 0], [1, 0]], "opening window on façade 'f': polygon_uv must be (N>=3, 2) finite (u, v) metres; got shape (2, 2)"),
    ("window", [[0, 0, 0], [1, 0, 0], [1, 1, 0]], "got shape (3, 3)"),
    ("window", [[0, 0], [1, np.nan], [1, 1]], "got shape (3, 2), with NaN or inf"),
    ("door", [[0, 0], [1], [1, 1]], "polygon_uv is not an array of (u, v) numbers"),
    ("door", "abc", "polygon_uv is not an array of (u, v) numbers"),
])
def test_bad_openings_raise_a_facadex_error(kind, polygon, message):
    with pytest.raises(InputError) as info:
        Opening("f", kind, polygon)
    assert isinstance(info.value, FacadexError) and isinstance(info.value, ValueError)
    assert message in str(info.value)
