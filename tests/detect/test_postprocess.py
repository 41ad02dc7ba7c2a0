"""Masks to openings on hand-made probability maps with known answers."""

from dataclasses import replace

import numpy as np
import pytest

from facadex.detect.onnx_backend import ONNX_POSTPROCESS
from facadex.detect.postprocess import (
    SIZE_LIMITS_M,
    PostprocessConfig,
    judge_kind,
    polygon_area,
    probabilities_to_detections,
    rectangle_px,
    split_component,
)
from facadex.errors import InputError

M = 0.05  # 20 px/m


def probs_from(window=None, door=None, shape=(120, 200), p=0.95):
    pr = np.zeros((3, *shape), np.float32)
    pr[0] = 1
    for k, m in ((1, window), (2, door)):
        if m is not None:
            pr[k][m] = p
            pr[0][m] = 1 - p
    return pr


def bounds(d):
    return (*d.polygon_px.min(axis=0), *d.polygon_px.max(axis=0))


def test_rectangle_exact_pixel_edges():
    m = np.zeros((120, 200), bool)
    m[20:60, 30:70] = True  # 2.0 m × 2.0 m
    (d,) = probabilities_to_detections(probs_from(m), np.ones_like(m), M)
    assert d.kind == "window"
    assert bounds(d) == (29.5, 19.5, 69.5, 59.5)
    assert len(d.polygon_px) == 4
    assert d.score == pytest.approx(0.95, abs=1e-6)


def test_two_touching_windows_become_two_rectangles():
    m = np.zeros((120, 200), bool)
    m[20:60, 30:68] = True
    m[20:60, 72:110] = True
    m[20:26, 68:72] = True  # a lintel joins them: one component
    ds = sorted(probabilities_to_detections(probs_from(m), np.ones_like(m), M), key=lambda d: bounds(d)[0])
    assert len(ds) == 2
    assert bounds(ds[0]) == (29.5, 19.5, 67.5, 59.5)  # the lintel stub is no part of either
    assert bounds(ds[1]) == (71.5, 19.5, 109.5, 59.5)


def test_glazing_bars_inside_a_window_do_not_split_it():
    m = np.zeros((120, 200), bool)
    m[20:80, 30:90] = True
    pr = probs_from(m)
    for c in (44, 59, 74):  # vertical bars: the probability dips but stays above 0.5
        pr[1][20:80, c:c + 2], pr[0][20:80, c:c + 2] = 0.55, 0.45
    pr[1][49:51, 30:90], pr[0][49:51, 30:90] = 0.3, 0.7  # a transom below the threshold: a hole
    pr[1][49:51, 30:32], pr[0][49:51, 30:32] = 0.9, 0.1  # ... closed by the frame on both sides
    pr[1][49:51, 88:90], pr[0][49:51, 88:90] = 0.9, 0.1
    (d,) = probabilities_to_detections(pr, np.ones_like(m), M, cfg=PostprocessConfig(open_m=0))
    assert bounds(d) == (29.5, 19.5, 89.5, 79.5)


def test_stacked_windows_split_vertically_by_a_thin_bridge():
    m = np.zeros((160, 100), bool)
    m[10:60, 30:60] = True
    m[70:120, 30:60] = True
    m[60:70, 44:46] = True  # a 2 px bridge joins them
    ds = sorted(probabilities_to_detections(probs_from(m, shape=m.shape), np.ones_like(m), M,
                                            cfg=PostprocessConfig(open_m=0.0)),
                key=lambda d: bounds(d)[1])
    assert len(ds) == 2
    assert bounds(ds[0])[1] == 9.5 and bounds(ds[1])[3] == 119.5
    assert all(abs(bounds(d)[0] - 29.5) < 1e-9 and abs(bounds(d)[2] - 59.5) < 1e-9 for d in ds)


def test_arched_top_becomes_polygon():
    h, w = 160, 120
    yy, xx = np.mgrid[0:h, 0:w]
    cx, r = 60, 30
    m = ((xx >= cx - r) & (xx < cx + r) & (yy >= 60) & (yy < 140)) | (((xx - cx + 0.5) ** 2 + (yy - 60) ** 2) <= r * r)
    (d,) = probabilities_to_detections(probs_from(m, shape=(h, w)), np.ones((h, w), bool), M)
    assert len(d.polygon_px) > 4
    assert polygon_area(d.polygon_px) == pytest.approx(m.sum(), rel=0.03)
    x0, y0, x1, y1 = bounds(d)
    assert 28 <= x0 <= 31 and 88 <= x1 <= 91 and 28 <= y0 <= 32 and 138 <= y1 <= 141
    # counter-clockwise in (u, v) = negative signed area on screen (y down)
    x, y = d.polygon_px[:, 0], d.polygon_px[:, 1]
    assert 0.5 * (np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))) < 0


def test_component_under_invalid_mask_is_dropped_and_partial_one_clipped():
    m = np.zeros((120, 200), bool)
    m[20:60, 20:60] = True  # fully under the invalid area
    m[20:60, 120:160] = True  # a quarter of it invalid
    valid = np.ones_like(m)
    valid[:, :80] = False
    valid[:, 150:] = False
    (d,) = probabilities_to_detections(probs_from(m), valid, M)
    assert bounds(d) == (119.5, 19.5, 149.5, 59.5)  # not extended into the invalid part


@pytest.mark.parametrize("width_px, height_px, kept", [(5, 40, False), (8, 40, True), (110, 40, True),
                                                     (180, 30, True), (40, 125, False)])
def test_window_sizes_in_metres(width_px, height_px, kept):
    # 5 px = 0.25 m (< 0.3 m), 8 px = 0.4 m, 110 px = 5.5 m, 180 px = 9 m (a ribbon window:
    # no widest size), 125 px = 6.25 m tall (> 6 m)
    m = np.zeros((130, 200), bool)
    m[2:2 + height_px, 10:10 + width_px] = True
    ds = probabilities_to_detections(probs_from(m, shape=m.shape), np.ones_like(m), M, cfg=PostprocessConfig(open_m=0))
    assert (len(ds) == 1) == kept


def test_door_needs_vote_and_bottom_or_height():
    shape = (120, 200)
    valid = np.ones(shape, bool)
    door = np.zeros(shape, bool)
    door[70:120, 20:42] = True  # 2.5 m × 1.1 m on the bottom of the façade
    (d,) = probabilities_to_detections(probs_from(door=door), valid, M)
    assert d.kind == "door"
    short = np.zeros(shape, bool)
    short[30:60, 100:122] = True  # 1.5 m tall, floating: voted door, judged window
    (d,) = probabilities_to_detections(probs_from(door=short), valid, M)
    assert d.kind == "window"
    # the bottom of the *visible* façade counts: rows below 100 invalid
    valid2 = valid.copy()
    valid2[100:] = False
    d2 = np.zeros(shape, bool)
    d2[65:100, 20:42] = True  # 1.75 m tall, ends at the last valid row
    (d,) = probabilities_to_detections(probs_from(door=d2), valid2, M)
    assert d.kind == "door"


def test_judge_kind_limits():
    cfg = PostprocessConfig()
    assert judge_kind(10, 1, 0.0, 2.2, 1.0, cfg) == "door"
    assert judge_kind(10, 1, 3.0, 2.2, 1.0, cfg) == "door"  # tall enough
    assert judge_kind(10, 1, 3.0, 1.2, 1.0, cfg) == "window"
    assert judge_kind(1, 10, 0.0, 2.2, 1.0, cfg) == "window"
    assert judge_kind(1, 10, 0.0, 7.0, 1.0, cfg) is None
    assert judge_kind(10, 1, 0.0, 5.5, 1.0, cfg) == "window"  # too tall a door, plausible window
    assert SIZE_LIMITS_M["window"][0] == 0.3


def test_learned_models_call_a_raised_door_a_door_only_from_two_metres():
    for height_m, kind in ((1.9, "window"), (2.05, "door")):
        assert judge_kind(10, 1, 3.0, height_m, 1.0, ONNX_POSTPROCESS) == kind  # 3 m above the bottom
    assert judge_kind(10, 1, 0.2, 1.6, 1.0, ONNX_POSTPROCESS) == "door"  # at the bottom: as before
    assert judge_kind(10, 1, 3.0, 1.9, 1.0, PostprocessConfig()) == "door"  # the classical backend's 1.8 m


def test_edges_refine_a_loose_mask():
    h, w = 120, 160
    img = np.full((h, w, 3), 210, np.uint8)
    img[30:70, 40:90] = 40  # the true window: cols 40..89, rows 30..69
    m = np.zeros((h, w), bool)
    m[32:68, 42:88] = True  # the mask is 2 px short on every side
    (d,) = probabilities_to_detections(probs_from(m, shape=(h, w)), np.ones((h, w), bool), M, image=img)
    assert bounds(d) == (39.5, 29.5, 89.5, 69.5)
    (d0,) = probabilities_to_detections(probs_from(m, shape=(h, w)), np.ones((h, w), bool), M)
    assert bounds(d0) == (41.5, 31.5, 87.5, 67.5)


def test_edges_do_not_pull_into_invalid_pixels():
    h, w = 120, 160
    img = np.full((h, w, 3), 210, np.uint8)
    img[30:70, 40:90] = 40
    m = np.zeros((h, w), bool)
    m[32:68, 42:88] = True
    valid = np.ones((h, w), bool)
    valid[:, :42] = False
    (d,) = probabilities_to_detections(probs_from(m, shape=(h, w)), valid, M, image=img)
    assert bounds(d)[0] == 41.5 and bounds(d)[2] == 89.5


def test_split_component_known_cut_and_no_cut():
    s = np.ones((10, 30))
    assert split_component(s, 3, 0.55) == [(slice(0, 10), slice(0, 30))]
    s[:, 14:16] = 0.1
    parts = split_component(s, 3, 0.55)
    assert [(p[1].start, p[1].stop) for p in parts] == [(0, 15), (15, 30)]


def test_rectangle_px_and_errors():
    assert polygon_area(rectangle_px(0, 0, 9, 4)) == 50.0
    pr = np.zeros((3, 10, 10), np.float32)
    with pytest.raises(InputError):
        probabilities_to_detections(pr, np.ones((10, 11), bool), M)
    with pytest.raises(InputError):
        probabilities_to_detections(pr, np.ones((10, 10), bool), 0.0)
    with pytest.raises(InputError):
        probabilities_to_detections(pr[:2], np.ones((10, 10), bool), M)
    assert probabilities_to_detections(pr, np.ones((10, 10), bool), M) == []


def test_soft_split_cuts_a_merged_pier_only_when_asked():
    m = np.zeros((120, 200), bool)
    m[20:60, 30:110] = True
    pr = probs_from(m)
    pr[1][20:60, 69:71], pr[0][20:60, 69:71] = 0.5, 0.5  # a pier the mask merged over
    one = probabilities_to_detections(pr, np.ones_like(m), M)
    assert len(one) == 1 and bounds(one[0]) == (29.5, 19.5, 109.5, 59.5)
    two = sorted(probabilities_to_detections(pr, np.ones_like(m), M, cfg=PostprocessConfig(soft_split_ratio=0.6)),
                 key=lambda d: bounds(d)[0])
    assert [bounds(d) for d in two] == [(29.5, 19.5, 69.5, 59.5), (69.5, 19.5, 109.5, 59.5)]


# ---------------------------------------------------------------------------- outer outline
def brick_wall(h=200, w=200, seed=0):
    """A brick-red wall with mortar-like noise (RGB uint8)."""
    rng = np.random.default_rng(seed)
    img = np.empty((h, w, 3), np.float32)
    img[:] = (150, 80, 60)
    img += rng.normal(0, 3, (h, w, 1))
    img[::6] += 10  # mortar courses: finer than the smoothing, so still wall
    return np.clip(img, 0, 255).astype(np.uint8)


def framed_window(img, c0=60, c1=100, top=40, glass_bottom=90, bottom=112, frame=3):
    """A white frame holding dark glass above a grey panel; returns the glass rows/cols."""
    img[top:bottom, c0:c1] = (235, 235, 235)
    img[top + frame:glass_bottom, c0 + frame:c1 - frame] = (60, 70, 80)
    img[glass_bottom + frame:bottom - frame, c0 + frame:c1 - frame] = (125, 125, 130)
    return (slice(top + frame, glass_bottom), slice(c0 + frame, c1 - frame))


def test_glass_pane_grows_to_its_frame():
    img = brick_wall()
    rs, cs = framed_window(img)
    m = np.zeros(img.shape[:2], bool)
    m[rs, cs] = True  # the detector saw the glass only
    (d,) = probabilities_to_detections(probs_from(m, shape=m.shape), np.ones_like(m), M, image=img)
    # the hole in the wall: columns 60..99, rows 40..111, to a pixel (the wall's mortar
    # and noise let an edge step one pixel beyond the frame)
    assert bounds(d) == pytest.approx((59.5, 39.5, 99.5, 111.5), abs=1.0)
    x0, y0, x1, y1 = bounds(d)
    glass = (rs.stop - rs.start) * (cs.stop - cs.start)
    assert d.glazing_fraction == pytest.approx(glass / ((x1 - x0) * (y1 - y0)), abs=1e-6)
    off = PostprocessConfig(grow_to_frame=False)
    (d0,) = probabilities_to_detections(probs_from(m, shape=m.shape), np.ones_like(m), M, image=img, cfg=off)
    assert bounds(d0) == (62.5, 42.5, 96.5, 89.5) and d0.glazing_fraction is None


def test_a_band_running_on_stops_the_growth():
    img = brick_wall()
    rs, cs = framed_window(img, bottom=94)  # no panel: the frame ends 0.2 m under the glass
    img[94:106, :] = (230, 225, 200)  # a stone string course across the whole wall
    m = np.zeros(img.shape[:2], bool)
    m[rs, cs] = True
    (d,) = probabilities_to_detections(probs_from(m, shape=m.shape), np.ones_like(m), M, image=img)
    assert bounds(d)[3] <= 94.5  # not down the course
    assert bounds(d) == pytest.approx((59.5, 39.5, 99.5, 93.5), abs=1.0)


def test_glass_and_panel_found_apart_become_one_opening():
    img = brick_wall()
    framed_window(img)
    m = np.zeros(img.shape[:2], bool)
    m[43:90, 63:97] = True   # glass
    m[96:109, 63:97] = True  # panel, found as a second piece
    dets = probabilities_to_detections(probs_from(m, shape=m.shape), np.ones_like(m), M, image=img)
    assert len(dets) == 1
    assert bounds(dets[0]) == pytest.approx((59.5, 39.5, 99.5, 111.5), abs=1.0)
    x0, y0, x1, y1 = bounds(dets[0])
    assert dets[0].glazing_fraction == pytest.approx((47 + 13) * 34 / ((x1 - x0) * (y1 - y0)), abs=1e-6)


def test_flat_wall_and_sharp_edges_do_not_grow():
    img = np.full((120, 160, 3), 210, np.uint8)
    img[30:70, 40:90] = 40
    m = np.zeros((120, 160), bool)
    m[30:70, 40:90] = True
    (d,) = probabilities_to_detections(probs_from(m, shape=(120, 160)), np.ones((120, 160), bool), M, image=img)
    assert bounds(d) == (39.5, 29.5, 89.5, 69.5)
    assert d.glazing_fraction == pytest.approx(1.0)


def two_pane_window(img, bar_rgb, c0=50, c1=130, top=40, bottom=100, bar=2):
    """Two glass panes side by side, split by a vertical bar of ``bar_rgb`` ``bar`` px wide
    in the middle, inside a white frame; returns the two panes' (rows, cols) slices."""
    img[top:bottom, c0:c1] = (235, 235, 235)
    mid = (c0 + c1) // 2
    left = (slice(top + 3, bottom - 3), slice(c0 + 3, mid - bar // 2))
    right = (slice(top + 3, bottom - 3), slice(mid + bar - bar // 2, c1 - 3))
    for rs, cs in (left, right):
        img[rs, cs] = (60, 70, 80)
    img[top + 3:bottom - 3, mid - bar // 2:mid + bar - bar // 2] = bar_rgb
    return left, right


def test_panes_cut_apart_at_a_glazing_bar_become_one_opening():
    img = brick_wall()
    left, right = two_pane_window(img, bar_rgb=(235, 235, 235))  # a white bar of the frame
    m = np.zeros(img.shape[:2], bool)
    m[left] = m[right] = True  # the mask found the two panes, not the bar
    valid = np.ones_like(m)
    dets = probabilities_to_detections(probs_from(m, shape=m.shape), valid, M, image=img)
    assert len(dets) == 1
    assert bounds(dets[0]) == pytest.approx((49.5, 39.5, 129.5, 99.5), abs=1.0)  # the frame's outline
    off = PostprocessConfig(frame_merge_gap_m=0.0)
    assert len(probabilities_to_detections(probs_from(m, shape=m.shape), valid, M, image=img, cfg=off)) == 2


def test_windows_apart_by_a_pier_of_wall_stay_two():
    img = brick_wall()
    left, right = two_pane_window(img, bar_rgb=(150, 80, 60), bar=4)  # the bar is brick: a pier
    img[40:43, 88:92] = img[97:100, 88:92] = (150, 80, 60)  # and the frame is broken at the pier
    m = np.zeros(img.shape[:2], bool)
    m[left] = m[right] = True
    dets = sorted(probabilities_to_detections(probs_from(m, shape=m.shape), np.ones_like(m), M, image=img),
                  key=lambda d: bounds(d)[0])
    assert len(dets) == 2
    assert bounds(dets[0])[2] <= 88.5 and bounds(dets[1])[0] >= 91.5  # neither crosses the pier


def test_panes_cut_by_the_soft_split_are_joined_where_the_bar_is_frame():
    img = brick_wall()
    left, right = two_pane_window(img, bar_rgb=(235, 235, 235))
    m = np.zeros(img.shape[:2], bool)
    m[43:97, 53:127] = True  # one mask over both panes and the bar
    pr = probs_from(m, shape=m.shape)
    pr[1][43:97, 89:91], pr[0][43:97, 89:91] = 0.55, 0.45  # the bar dips in probability
    cfg = PostprocessConfig(soft_split_ratio=0.75)
    dets = probabilities_to_detections(pr, np.ones_like(m), M, image=img, cfg=cfg)
    assert len(dets) == 1 and bounds(dets[0]) == pytest.approx((49.5, 39.5, 129.5, 99.5), abs=1.0)
    cut = probabilities_to_detections(pr, np.ones_like(m), M, image=img, cfg=replace(cfg, frame_merge_gap_m=0.0))
    assert len(cut) == 2


def test_pieces_join_across_a_gap_the_model_nearly_saw_as_glass():
    # a light wall, so a light bar looks like wall: only the probability tells bar from pier
    img = np.full((140, 180, 3), 225, np.uint8)
    img[40:100, 50:130] = (60, 70, 80)
    img[40:100, 88:92] = (225, 225, 225)  # the bar
    m = np.zeros(img.shape[:2], bool)
    m[40:100, 50:88] = m[40:100, 92:130] = True  # two pieces
    for gap_prob, joined in ((0.45, 1), (0.05, 2)):  # a bar just under the mask's 0.5; a pier
        pr = probs_from(m, shape=m.shape)
        pr[1][40:100, 88:92], pr[0][40:100, 88:92] = gap_prob, 1 - gap_prob
        cfg = PostprocessConfig(frame_merge_prob=0.4)
        dets = probabilities_to_detections(pr, np.ones_like(m), M, image=img, cfg=cfg)
        assert len(dets) == joined
        if joined == 1:
            assert bounds(dets[0]) == pytest.approx((49.5, 39.5, 129.5, 99.5), abs=0.01)
        off = probabilities_to_detections(pr, np.ones_like(m), M, image=img, cfg=replace(cfg, frame_merge_prob=None))
        assert len(off) == 2  # the wall-coloured bar alone keeps them apart


def test_a_door_and_the_window_beside_it_do_not_join_on_probability():
    img = np.full((140, 180, 3), 225, np.uint8)
    img[60:140, 50:130] = (60, 70, 80)
    img[60:140, 88:92] = (225, 225, 225)
    door, window = np.zeros((140, 180), bool), np.zeros((140, 180), bool)
    door[60:140, 50:88] = True  # reaches the bottom of the façade
    window[60:140, 92:130] = True
    pr = probs_from(window, door, shape=door.shape)
    pr[1][60:140, 88:92], pr[0][60:140, 88:92] = 0.45, 0.55  # a gap the model half saw
    dets = probabilities_to_detections(pr, np.ones_like(door), M, image=img,
                                       cfg=PostprocessConfig(frame_merge_prob=0.4))
    assert sorted(d.kind for d in dets) == ["door", "window"]
