import numpy as np

from facadex.panorama.rectified import RectifiedFacade
from facadex.pipeline.drawing import (
    _MARGIN_BOTTOM,
    _MARGIN_LEFT,
    _MARGIN_TOP,
    _ticks,
    rectified_axes,
    with_axes,
)


def test_ticks_land_on_round_values_in_pixels():
    ticks = _ticks(0.3, 6.2, lambda u: (u - 0.3) * 20 - 0.5)
    assert [t[1] for t in ticks] == ["1", "2", "3", "4", "5", "6"]
    assert ticks[0][0] == 13.5 and ticks[-1][0] == 113.5
    assert next(t[1] for t in _ticks(-0.01, 2.0, lambda v: v)) == "0"  # not "-0"


def test_rectified_picture_gets_metre_axes_and_keeps_its_size():
    h, w = 80, 120
    rect = RectifiedFacade("B/0", "p", np.zeros((h, w, 3), np.uint8), np.ones((h, w), bool), 20.0, 0.0, 4.0)
    out = rectified_axes(np.full((h, w, 3), 100, np.uint8), rect)
    assert out.shape == (h, w, 3)  # 20 px per metre, as before
    assert np.all(out[20:60, 40:110] == 100)  # the middle of the picture is untouched
    # a tick at u = 2 m (pixel 39.5 → column 40) on the bottom edge; none half-way between
    assert out[h - 2, 40].max() < 60 and np.all(out[h - 2, 50] == 100)
    # on the left edge every 0.5 m (4 m of height): v = 2 m at row 40, v = 1.75 m (row 45) none
    assert out[40, 1].max() < 60 and np.all(out[45, 1] == 100)


def test_panorama_and_crop_axes_sit_in_a_margin():
    img = with_axes(np.zeros((50, 60, 3), np.uint8), [(10.0, "5")], [(20.0, "1")], "azimuth (deg)", "elevation (deg)")
    assert img.shape == (_MARGIN_TOP + 50 + _MARGIN_BOTTOM, _MARGIN_LEFT + 60, 3)
    assert np.all(img[_MARGIN_TOP:_MARGIN_TOP + 50, _MARGIN_LEFT:] == 0)
    assert img[_MARGIN_TOP + 50 + 2, _MARGIN_LEFT + 10].max() < 100  # the tick
