"""The fast paths of the post-processing give what the plain numpy / scipy formulas give."""

import cv2
import numpy as np
import pytest
from scipy import ndimage

from facadex.detect import postprocess as pp


@pytest.mark.parametrize("n", [1, 2, 7, 10, 1001])
def test_median_of_histogram_is_numpys_median(n):
    values = np.random.default_rng(n).integers(0, 256, n)
    assert pp._median_of_histogram(np.bincount(values, minlength=256)) == np.median(values)


def test_median_int_is_numpys_median():
    for v in ([5], [3, 9], [4, 4, 4], [7, 1, 3, 2], list(range(11))):
        assert pp._median_int(np.array(v)) == np.median(v)


def test_fill_holes_is_scipys():
    rng = np.random.default_rng(0)
    for _ in range(20):
        mask = ndimage.binary_dilation(rng.random((40, 30)) > 0.7, iterations=1)
        assert np.array_equal(pp.fill_holes(mask), ndimage.binary_fill_holes(mask))
    ring = np.ones((5, 5), bool)
    ring[2, 2] = False
    ring[0, 2] = False  # a notch on the border is not a hole
    filled = pp.fill_holes(ring)
    assert filled[2, 2] and not filled[0, 2]


def test_box_sums_count_what_a_slice_holds():
    mask = np.random.default_rng(1).random((23, 17)) > 0.5
    sums = pp._BoxSums(mask)
    for r0, r1, c0, c1 in [(0, 23, 0, 17), (3, 9, 2, 5), (-4, 5, 10, 30), (5, 5, 0, 17), (20, 40, -3, 2)]:
        assert sums.count(r0, r1, c0, c1) == int(mask[max(r0, 0):max(r1, 0), max(c0, 0):max(c1, 0)].sum())


def _wall_colour_reference(image, valid, openings_mask, m_per_px, smooth_m, factor):
    """The formula with float Lab images, numpy medians and norms (the slow form)."""
    k = max(1, int(round(smooth_m / m_per_px))) | 1
    lab = cv2.cvtColor(cv2.blur(image, (k, k)), cv2.COLOR_RGB2LAB).astype(np.float32)
    raw = cv2.cvtColor(cv2.medianBlur(image, 3), cv2.COLOR_RGB2LAB).astype(np.float32)
    d = max(1, int(round(0.2 / m_per_px))) | 1
    near = cv2.dilate(openings_mask.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_RECT, (d, d))).astype(bool)
    wall = valid & ~near
    median = np.median(lab[wall], axis=0)
    dist = np.minimum(np.linalg.norm(lab - median, axis=2), np.linalg.norm(raw - median, axis=2))
    return dist, max(factor * float(np.median(dist[wall])), pp.MIN_WALL_DISTANCE)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_wall_colour_distance_is_the_plain_formula_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    image = cv2.GaussianBlur(rng.integers(0, 256, (120, 90, 3), dtype=np.uint8), (0, 0), 1.0 + seed)
    valid = np.ones((120, 90), bool)
    valid[:, : 10 * seed] = False
    openings = np.zeros((120, 90), bool)
    openings[20:50, 20:40] = True
    dist, limit = pp.wall_colour_distance(image, valid, openings, 0.05, 0.15, 2.5)
    ref_dist, ref_limit = _wall_colour_reference(image, valid, openings, 0.05, 0.15, 2.5)
    assert dist.dtype == ref_dist.dtype and np.array_equal(dist, ref_dist)
    assert limit == ref_limit


def test_onnx_normalisation_table_is_the_contracts_arithmetic():
    from facadex.detect.onnx_backend import _NORMALISED, MEAN, STD

    image = np.random.default_rng(3).integers(0, 256, (7, 5, 3), dtype=np.uint8)
    assert np.array_equal(cv2.LUT(image, _NORMALISED), (image.astype(np.float32) / 255.0 - MEAN) / STD)


@pytest.mark.parametrize("shape", [(7, 5), (64, 96), (1, 1)])
def test_onnx_input_planes_are_the_contracts_arithmetic(shape):
    from facadex.detect.onnx_backend import MEAN, STD, normalised_planes

    image = np.random.default_rng(4).integers(0, 256, (*shape, 3), dtype=np.uint8)
    planes = normalised_planes(image[:, ::-1])  # a strided view is read as its pixels
    ref = ((image[:, ::-1].astype(np.float32) / 255.0 - MEAN) / STD).transpose(2, 0, 1)
    assert planes.flags.c_contiguous and planes.dtype == np.float32 and planes.shape == (3, *shape)
    assert np.array_equal(planes, ref)
