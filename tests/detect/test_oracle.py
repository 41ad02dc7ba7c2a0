"""The oracle turns truth label images into openings exactly."""

import numpy as np
import pytest

from facadex.detect import OracleDetector, get_detector
from facadex.detect.postprocess import polygon_area
from facadex.errors import DetectorError, InputError

M = 0.05


def scene():
    h, w = 120, 200
    ids = np.zeros((h, w), np.int32)
    cls = np.zeros((h, w), np.uint8)
    ids[10:40, 20:44] = 7  # window, sparse id
    cls[10:40, 20:44] = 1
    ids[60:120, 90:112] = 3  # door
    cls[60:120, 90:112] = 2
    yy, xx = np.mgrid[0:h, 0:w]
    arch = ((xx >= 140) & (xx < 180) & (yy >= 40) & (yy < 90)) | ((xx - 159.5) ** 2 + (yy - 40) ** 2 <= 400)
    ids[arch] = 12
    cls[arch] = 1
    return ids, cls


def bounds(d):
    return (*d.polygon_px.min(axis=0), *d.polygon_px.max(axis=0))


def test_rectangles_door_and_arch():
    ids, cls = scene()
    ds = OracleDetector().detect_labels(ids, cls, np.ones(ids.shape, bool), M)
    assert [d.kind for d in ds] == ["door", "window", "window"]  # ordered by id 3, 7, 12
    assert bounds(ds[0]) == (89.5, 59.5, 111.5, 119.5)
    assert bounds(ds[1]) == (19.5, 9.5, 43.5, 39.5)
    assert all(d.score == 1.0 for d in ds)
    arch = ds[2]
    assert len(arch.polygon_px) > 4
    assert polygon_area(arch.polygon_px) == pytest.approx((ids == 12).sum(), rel=0.03)


def test_invalid_pixels_drop_or_clip():
    ids, cls = scene()
    valid = np.ones(ids.shape, bool)
    valid[:, :40] = False  # the window (cols 20..43) is 83 % invalid: dropped
    valid[100:, :] = False  # the door loses its bottom third: clipped
    ds = OracleDetector().detect_labels(ids, cls, valid, M)
    assert [d.kind for d in ds] == ["door", "window"]
    assert bounds(ds[0]) == (89.5, 59.5, 111.5, 99.5)


def test_detect_with_labels_given_at_construction_and_errors():
    ids, cls = scene()
    img = np.zeros((*ids.shape, 3), np.uint8)
    assert len(OracleDetector(ids, cls).detect(img, np.ones(ids.shape, bool), M)) == 3
    with pytest.raises(DetectorError):
        get_detector("oracle").detect(img, np.ones(ids.shape, bool), M)
    with pytest.raises(InputError):
        OracleDetector().detect_labels(ids.astype(float), cls, np.ones(ids.shape, bool), M)
    with pytest.raises(InputError):
        OracleDetector().detect_labels(ids, cls[:, :10], np.ones(ids.shape, bool), M)
    assert OracleDetector().detect_labels(ids * 0, cls, np.ones(ids.shape, bool), M) == []
