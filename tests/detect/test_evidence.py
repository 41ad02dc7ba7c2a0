"""The model card's pictures and per-image ranking (facadex.training.evidence)."""

import cv2
import numpy as np

from facadex.detect.base import Detection
from facadex.detect.postprocess import rectangle_px
from facadex.training.evidence import ImageResult, training_curve, worst_images_grid, write_png


def test_lost_counts_missed_and_spurious_windows():
    # 10 true, 12 found, F1 = 2·8 / 22: 8 matched, so 2 missed + 4 spurious
    r = ImageResult("a", np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4), np.int32), (), 10, 12, 16 / 22)
    assert r.lost == 6


def test_grid_draws_truth_green_and_detections_red():
    img = np.full((100, 80, 3), 128, np.uint8)
    inst = np.zeros((100, 80), np.int32)
    inst[20:40, 10:30] = 1
    det = Detection(kind="window", polygon_px=rectangle_px(50, 20, 69, 39), score=0.9)
    grid = worst_images_grid([ImageResult("x", img, inst, (det,), 1, 1, 0.0)], height=100)
    assert grid.shape[0] == 100 + 18 + 6 and grid.shape[1] == 80 + 6 + 80
    truth, pred = grid[18:118, :80], grid[18:118, 86:]
    green = (truth[..., 1] > 200) & (truth[..., 0] < 100)
    red = (pred[..., 0] > 200) & (pred[..., 1] < 100)
    assert green[20:40, 8:32].any() and not green[:, 40:].any()
    assert red[18:42, 48:72].any() and not red[:, :40].any()


def test_training_curve_and_png(tmp_path):
    hist = [{"epoch": e, "loss": 1.0 / e} for e in range(1, 11)]
    for r in hist[4::5]:
        r["window_iou"] = 0.5 + 0.01 * r["epoch"]
    img = training_curve(hist, size=(400, 200))
    assert img.shape == (200, 400, 3) and img.dtype == np.uint8
    assert (img[..., 0] > 200).sum() > 0 and (img.min(axis=2) < 50).sum() > 100  # red points, black line
    path = write_png(tmp_path / "c.png", img, levels=16)
    assert path.stat().st_size > 0
    back = cv2.imread(str(path))[..., ::-1]
    assert back.shape == img.shape and np.abs(back.astype(int) - img).max() <= 8  # posterised by 16 levels
