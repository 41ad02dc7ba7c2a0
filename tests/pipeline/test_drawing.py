import numpy as np

from facadex.panorama.rectified import RectifiedFacade
from facadex.pipeline.drawing import (
    _MARGIN_BOTTOM,
    _MARGIN_LEFT,
    _MARGIN_TOP,
    _ticks,
    rectified_axes,
)


def test_ticks_land_on_round_values_in_pixels():
    ticks = _ticks(0.3, 6.2, lambda u: (u - 0.3) * 20 - 0.5)
    assert [t[1] for t in ticks] == ["1", "2", "3", "4", "5", "6"]
    assert ticks[0][0] == 13.5 and ticks[-1][0] == 113.5
    assert next(t[1] for t in _ticks(-0.01, 2.0, lambda v: v)) == "0"  # not "-0"


def test_rectified_picture_gets_metre_axes():
    h, w = 80, 120
    rect = RectifiedFacade("B/0", "p", np.zeros((h, w, 3), np.uint8), np.ones((h, w), bool), 20.0, 0.0, 4.0)
    out = rectified_axes(np.full((h, w, 3), 200, np.uint8), rect)
    assert out.shape == (_MARGIN_TOP + h + _MARGIN_BOTTOM, _MARGIN_LEFT + w, 3)
    assert np.all(out[_MARGIN_TOP:_MARGIN_TOP + h, _MARGIN_LEFT:] == 200)  # the picture itself is untouched
    # a tick below u = 1 m (pixel 19.5 → column 20 of the picture) and none half-way between
    row = _MARGIN_TOP + h + 2
    assert out[row, _MARGIN_LEFT + 20].max() < 100 and out[row, _MARGIN_LEFT + 30].min() == 255
