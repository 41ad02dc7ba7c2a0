"""The classical backend on drawn façades."""

import numpy as np

from facadex.detect import get_detector
from facadex.detect.metrics import ScoreAccumulator
from facadex.detect.toy import grid_facade


def score(f, det):
    acc = ScoreAccumulator(det.name)
    acc.add(det.detect(f.image, f.valid, f.m_per_px), f.classes, f.instances, f.instance_kinds, f.valid)
    return acc.result()


def test_grid_of_dark_windows_found():
    f = grid_facade(rows=4, cols=5, seed=0)
    r = score(f, get_detector("classical"))
    assert r["window_n_true"] == 19 and r["door_n_true"] == 1
    assert r["window_f1"] >= 0.9
    assert 0.75 <= r["window_iou"] <= 1.0
    assert r["door_f1"] == 1.0


def test_other_scale_and_colours():
    f = grid_facade(rows=3, cols=4, m_per_px=0.04, glass_rgb=(90, 110, 120), door=False, seed=3)
    r = score(f, get_detector("classical"))
    assert r["window_f1"] >= 0.85


def test_invalid_half_not_invented():
    f = grid_facade(rows=3, cols=4, door=False, seed=1)
    valid = f.valid.copy()
    valid[:, : valid.shape[1] // 2] = False
    img = f.image.copy()
    img[~valid] = 0
    ds = get_detector("classical").detect(img, valid, f.m_per_px)
    assert 4 <= len(ds) <= 6  # the 6 windows of the visible half
    assert all(d.polygon_px[:, 0].min() >= valid.shape[1] // 2 - 0.5 for d in ds)


def test_blank_wall_gives_nothing_much():
    img = np.full((200, 300, 3), 200, np.uint8)
    img += np.random.default_rng(0).integers(0, 6, img.shape, dtype=np.uint8)
    ds = get_detector("classical").detect(img, np.ones((200, 300), bool), 0.05)
    assert len(ds) <= 1
