"""The levelling of a panorama from its vertical edges: known tilts recovered."""

import numpy as np
import pytest

from facadex.errors import ImageError, InputError
from facadex.geometry.rotation import R_local_from_cam
from facadex.geometry.spherical import pixel_to_vector
from facadex.reconstruct.level import LEVEL_MIN_SEARCH_WIDTH, LEVEL_SEARCH_SCALE, detector_scale, measure_tilt


def poles(width: int, pitch_deg: float, roll_deg: float, heading_deg: float = 20.0) -> np.ndarray:
    """A panorama of vertical edges seen by a tilted camera: the world's azimuth cut into 72
    dark and bright sectors (each border is a vertical plane through the camera, so the
    image of a vertical line), between 10° below and 40° above the horizon, broken every
    10° of elevation; drawn smoothly (no aliasing: a real lens blurs too)."""
    h = width // 2
    rows, cols = np.mgrid[0:h, 0:width].astype(np.float64)
    d = pixel_to_vector(cols.ravel(), rows.ravel(), width) @ R_local_from_cam(heading_deg, pitch_deg, roll_deg).T
    az = np.arctan2(d[:, 0], d[:, 1])
    el = np.degrees(np.arcsin(np.clip(d[:, 2], -1, 1)))
    px = 2 * np.pi / width  # one pixel, radians
    n = 36
    edge = np.sin(n * az) / (n * px)  # ≈ signed distance to the nearest sector border, pixels
    band = (el > -10) & (el < 40) & (np.abs(((el + 10) % 10) - 5) < 4.5)
    grey = np.where(band, 128 + 90 * np.tanh(edge / 0.8), 128.0)
    return np.clip(grey, 0, 255).astype(np.uint8).reshape(h, width)


@pytest.mark.parametrize("pitch, roll", [(0.0, 0.0), (0.4, -0.25), (-0.3, 0.5)])
def test_a_known_tilt_is_recovered(pitch, roll):
    t = measure_tilt(poles(2048, pitch, roll))
    assert t is not None and t.n_edges >= 100 and t.width == 2048
    assert t.pitch_deg == pytest.approx(pitch, abs=0.03) and t.roll_deg == pytest.approx(roll, abs=0.03)
    assert 0.0 <= t.se_deg < 0.02
    assert t.tilt_deg == pytest.approx(np.hypot(pitch, roll), abs=0.04)


def test_what_a_tilt_does_to_a_far_facade():
    """Pitch up 0.5° (the true up leans forward): what lies ahead (bearing 0) looks lower,
    what lies behind higher; a wall 70 m behind the camera has its openings 0.61 m up."""
    t = measure_tilt(poles(2048, 0.5, 0.0, heading_deg=0.0))
    assert t.elevation_error_deg(0.0) == pytest.approx(-0.5, abs=0.03)
    assert t.elevation_error_deg(180.0) == pytest.approx(0.5, abs=0.03)
    assert abs(t.elevation_error_deg(90.0)) < 0.03
    assert t.wall_shift_m(180.0, 70.0) == pytest.approx(70 * np.tan(np.radians(0.5)), abs=0.04)
    assert "pitch +0.5" in t.note("p") and "vertical edges" in t.note("p")


@pytest.mark.parametrize("width", [2048, 4096])
def test_the_reduced_search_finds_the_tilt_of_the_full_one(width):
    """The line detector searches at LEVEL_SEARCH_SCALE (cheaper) and the leans are
    measured at full resolution: the tilt is the one OpenCV's own scale (0.8) gives."""
    img = poles(width, 0.4, -0.25)
    fast, full = measure_tilt(img, search_scale=LEVEL_SEARCH_SCALE), measure_tilt(img, search_scale=0.8)
    assert LEVEL_SEARCH_SCALE < 0.8 and fast.n_edges >= 100
    assert fast.pitch_deg == pytest.approx(full.pitch_deg, abs=0.01)
    assert fast.roll_deg == pytest.approx(full.roll_deg, abs=0.01)
    assert fast.pitch_deg == pytest.approx(0.4, abs=0.03) and fast.roll_deg == pytest.approx(-0.25, abs=0.03)


def test_no_edges_no_answer_and_bad_input():
    assert measure_tilt(np.full((512, 1024), 128, np.uint8)) is None
    with pytest.raises(ImageError, match="panorama"):
        measure_tilt(np.zeros((100, 100), np.uint8))
    with pytest.raises(ImageError, match="panorama"):  # the shape is checked before the scale it sets
        measure_tilt(np.zeros(2048, np.uint8))
    with pytest.raises(InputError, match="search_scale"):
        measure_tilt(poles(512, 0.0, 0.0), search_scale=0.0)


def test_a_tilt_differs_from_the_table_by_its_standard_error():
    from facadex.reconstruct.level import Tilt

    up = np.array([-np.sin(np.radians(0.2)), np.sin(np.radians(0.6)), 1.0])
    t = Tilt(up / np.linalg.norm(up), 0.6, 0.2, 0.04, 100, 4000)
    assert t.differs_from(0.0, 0.0)  # 0.63° off, 16 standard errors
    assert not t.differs_from(0.6, 0.2)  # the table already says it
    assert not t.differs_from(0.6, 0.3)  # 0.1° off: 2.5 standard errors
    assert t.differs_from(0.6, 0.4)  # 0.2° off: 5


def test_the_detector_never_searches_below_its_least_width():
    """One rule for every width: LEVEL_SEARCH_SCALE (0.6) where that leaves at least
    LEVEL_MIN_SEARCH_WIDTH (1600) px across — the pipeline's 4000-px measurement — and
    more below: 0.8 at the pose fit's 2000 px, the whole image at 1600 px and less."""
    assert detector_scale(4000) == LEVEL_SEARCH_SCALE == 0.6 and detector_scale(8000) == 0.6
    assert detector_scale(2000) == pytest.approx(0.8) and detector_scale(2048) == pytest.approx(1600 / 2048)
    assert detector_scale(LEVEL_MIN_SEARCH_WIDTH) == 1.0 and detector_scale(512) == 1.0
    img = poles(2048, 0.4, -0.25)
    assert measure_tilt(img).n_edges == measure_tilt(img, search_scale=1600 / 2048).n_edges  # the default
