"""Detector metrics on cases with known answers."""

import numpy as np
import pytest

from facadex.detect.base import Detection
from facadex.detect.metrics import (
    ScoreAccumulator,
    average_precision,
    detections_to_labels,
    rasterize_polygon,
)
from facadex.detect.postprocess import rectangle_px


def test_rasterize_rectangle_and_triangle():
    m, o = rasterize_polygon(rectangle_px(2, 3, 5, 4), (10, 10))
    assert o == (3, 2) and m.shape == (2, 4) and m.all()
    tri = np.array([[0.0, 0.0], [9.0, 0.0], [0.0, 9.0]])
    m, o = rasterize_polygon(tri, (20, 20))
    assert 36 <= m.sum() <= 50  # area 40.5
    m, _ = rasterize_polygon(rectangle_px(30, 30, 35, 35), (10, 10))
    assert m.size == 0


def test_average_precision_known_values():
    assert average_precision([0.9, 0.8], [True, True], 2) == pytest.approx(1.0)
    assert average_precision([0.9, 0.8, 0.7], [True, False, True], 2) == pytest.approx(5 / 6)
    assert average_precision([0.9], [False], 1) == 0.0
    assert average_precision([], [], 3) == 0.0
    assert np.isnan(average_precision([0.5], [False], 0))


def test_accumulator_counts_tp_fp_fn_and_iou():
    shape = (100, 100)
    true_cls = np.zeros(shape, np.uint8)
    true_inst = np.zeros(shape, np.int32)
    true_cls[10:30, 10:30] = 1
    true_inst[10:30, 10:30] = 1
    true_cls[10:30, 60:80] = 1
    true_inst[10:30, 60:80] = 2
    true_cls[60:100, 40:55] = 2
    true_inst[60:100, 40:55] = 3
    dets = [
        Detection("window", rectangle_px(10, 10, 29, 29), 0.9),  # exact: TP
        Detection("window", rectangle_px(60, 10, 69, 29), 0.8),  # IoU 0.5 with #2: TP (≥ 0.5)
        Detection("window", rectangle_px(85, 85, 95, 95), 0.7),  # nothing there: FP
        Detection("window", rectangle_px(40, 60, 54, 99), 0.6),  # the door, wrong class
    ]
    acc = ScoreAccumulator("t")
    acc.add(dets, true_cls, true_inst, ("window", "window", "door"))
    r = acc.result()
    assert r["window_n_true"] == 2 and r["window_n_pred"] == 4
    assert r["window_precision"] == pytest.approx(0.5)
    assert r["window_recall"] == pytest.approx(1.0)
    assert r["window_f1"] == pytest.approx(2 / 3)
    assert r["door_recall"] == 0.0
    assert r["opening_precision"] == pytest.approx(0.75) and r["opening_recall"] == pytest.approx(1.0)
    # pixel IoU of windows: true 800 px, predicted 400 + 200 + 121 + 600, intersection 600
    assert r["window_iou"] == pytest.approx(600 / (800 + 1321 - 600))
    assert r["door_iou"] == 0.0


def test_doors_drawn_over_windows():
    dets = [Detection("door", rectangle_px(0, 0, 4, 4), 1.0), Detection("window", rectangle_px(0, 0, 9, 9), 1.0)]
    cls, inst = detections_to_labels(dets, (10, 10))
    assert (cls == 2).sum() == 25 and (cls == 1).sum() == 75
    assert inst[0, 0] == 1 and inst[9, 9] == 2


def test_invalid_truth_not_counted():
    shape = (50, 50)
    cls = np.zeros(shape, np.uint8)
    inst = np.zeros(shape, np.int32)
    cls[5:20, 5:20] = 1
    inst[5:20, 5:20] = 1
    valid = np.ones(shape, bool)
    valid[:, :25] = False
    acc = ScoreAccumulator("t")
    acc.add([], cls, inst, ("window",), valid)
    assert acc.result()["window_n_true"] == 0
