"""The fast paths of the post-processing give what the plain numpy / scipy formulas give."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy import ndimage

from facadex.detect import postprocess as pp
from facadex.detect.onnx_backend import ONNX_POSTPROCESS, softmax_in_place
from facadex.detect.toy import grid_facade

#: The openings that the post-processing of commit 81bf69e (before round 5's fast paths)
#: returned for :func:`_probability_cases`, both configurations.
GOLDEN = Path(__file__).parents[1] / "data" / "detect" / "postprocess_81bf69e.json"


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


def _box_blur(a, k):
    """Mean over a k × k window (edge-padded), by cumulative sums: numpy only."""
    p = np.pad(a, k // 2, mode="edge").cumsum(0).cumsum(1)
    p = np.pad(p, ((1, 0), (1, 0)))
    return (p[k:, k:] - p[:-k, k:] - p[k:, :-k] + p[:-k, :-k]) / (k * k)


def _probability_cases():
    """(name, probs, valid, m_per_px, image): drawn façades with soft class maps made from their truth."""
    cases = []
    for seed, (rows, cols, m) in enumerate([(4, 5, 0.05), (3, 6, 0.04), (5, 4, 0.06)]):
        f = grid_facade(rows=rows, cols=cols, m_per_px=m, seed=seed)
        rng = np.random.default_rng(seed)
        win = (f.classes == 1).astype(np.float64)
        door = (f.classes == 2).astype(np.float64)
        h, w = win.shape
        # the model's habits: a dip at glazing bars, bridges between neighbours, blurred edges, noise
        bars = rng.choice(w, size=cols, replace=False)
        for c in bars:
            win[:, c:c + 2] *= 0.55
        ys, xs = np.nonzero(f.classes == 1)
        band = ys[xs == xs[0]]  # the rows of one floor's windows
        r = int(band.mean())
        win[r:r + 8, :] = np.maximum(win[r:r + 8, :], 0.85)  # a sill-like bridge along that floor
        ys2, xs2 = np.nonzero(f.instances == f.instances.max())  # the last window
        pier = (slice(ys2.min(), ys2.max() + 1), slice(max(xs2.min() - int(1.0 / m), 0), xs2.min()))
        win[pier] = np.maximum(win[pier], 0.62)  # the pier left of it, half seen by the model
        door[-int(0.4 / m):, :] *= 0.6 + 0.4 * seed / 2
        win, door = _box_blur(win, 5), _box_blur(door, 5)
        noise = _box_blur(rng.normal(0, 0.25, (h, w)), 3)
        p_win = np.clip(win + noise * (win > 0.05), 0, 1)
        p_door = np.clip(door + noise[::-1] * (door > 0.05), 0, 1)
        total = np.maximum(p_win + p_door, 1)
        p_win, p_door = p_win / total, p_door / total
        probs = np.stack([1 - p_win - p_door, p_win, p_door]).astype(np.float32)
        valid = np.ones((h, w), bool)
        if seed == 1:
            valid[:, : w // 7] = False  # a band not seen
            valid[h // 3: h // 2, w // 2: w // 2 + 20] = False  # an occluder
        cases.append((f"grid{seed}", probs, valid, m, f.image))
    return cases


@pytest.mark.parametrize("config", ["onnx", "classical"])
def test_openings_are_those_of_the_plain_code_before_the_fast_paths(config):
    """Round 5's fast paths (hole fills skipped where the façade has no hole, class votes
    counted only where a door is possible, integral-image look-ups as Python ints, the wall
    distance's median from a histogram, ...) give the same openings as the code before them,
    bit for bit, on drawn façades with the model's habits (splits, joins, an unseen band)."""
    cfg = ONNX_POSTPROCESS if config == "onnx" else pp.PostprocessConfig()
    golden = json.loads(GOLDEN.read_text())
    for name, probs, valid, m, image in _probability_cases():
        dets = pp.probabilities_to_detections(probs, valid, m, image, cfg)
        want = golden[f"{name}/{config}"]
        assert len(dets) == len(want) > 10, name
        for d, g in zip(dets, want):
            assert d.kind == g["kind"] and np.array_equal(d.polygon_px, np.array(g["polygon_px"])), name
            # equal here; within a float32 step elsewhere, where numpy may sum a part's
            # probabilities in another order (its SIMD width)
            assert d.score == pytest.approx(g["score"], abs=1e-6), name
            assert d.glazing_fraction == pytest.approx(g["glazing_fraction"], abs=1e-9), name


def test_the_golden_cases_split_and_join():
    """The golden cases go through the splits: the two configurations find different openings."""
    golden = json.loads(GOLDEN.read_text())
    assert any(len(golden[f"{n}/onnx"]) != len(golden[f"{n}/classical"]) for n in ("grid0", "grid1", "grid2"))
    assert {d["kind"] for d in golden["grid0/onnx"]} == {"window", "door"}


@pytest.mark.parametrize("wall_value", [None, 0, 3])
@pytest.mark.parametrize("n_extra", [0, 1])
def test_median_distance_is_numpys_median(wall_value, n_extra):
    """From the quarter-unit histogram or by the partition, odd and even counts, a flat wall."""
    rng = np.random.default_rng(n_extra)
    lab = rng.integers(0, 256, (41 + n_extra, 30, 3)).astype(np.float32)
    if wall_value is not None:
        lab[:] = wall_value
        lab[:5] = 200
    median = np.array([120.5, 128, 127.5], np.float32)  # halves: squared distances in quarters
    squared = ((lab - median) ** 2).sum(axis=2, dtype=np.float32)
    dist = cv2.sqrt(squared)
    wall = rng.random(squared.shape) < 0.7
    got = pp._median_distance(squared, dist, wall, int(wall.sum()))
    want = np.median(dist[wall])
    assert got == want and got.dtype == want.dtype


def test_median_distance_beyond_the_histogram_falls_back():
    squared = np.full((10, 10), 10000.25, np.float32)  # 100 Lab units: past the histogram's top
    dist = cv2.sqrt(squared)
    wall = np.ones((10, 10), bool)
    assert pp._median_distance(squared, dist, wall, 100) == np.median(dist)


def test_components_without_a_hole_in_the_facade_need_no_fill():
    """A component has a hole only where the whole mask has one, components nested in a ring too."""
    rng = np.random.default_rng(5)
    for k in range(30):
        mask = ndimage.binary_opening(rng.random((60, 50)) > 0.45 - 0.01 * k)
        mask[20:40, 10:30] = True
        mask[22:38, 12:28] = False  # a ring
        mask[28:32, 18:22] = True  # with a component inside
        labels, _ = ndimage.label(mask)
        holes = pp.fill_holes(mask) & ~mask
        for lab_id, sl in enumerate(ndimage.find_objects(labels), start=1):
            comp = labels[sl] == lab_id
            if not holes[sl].any():
                assert np.array_equal(pp.fill_holes(comp), comp)


def test_robust_extent_is_the_plain_span():
    rng = np.random.default_rng(6)
    for _ in range(50):
        mask = rng.random(tuple(rng.integers(1, 15, 2))) > 0.4
        if not mask.any():
            assert pp.robust_extent(mask, 0.5) is None
            continue
        rows, cols = mask.sum(axis=1), mask.sum(axis=0)
        r, c = np.flatnonzero(rows >= 0.5 * rows.max()), np.flatnonzero(cols >= 0.5 * cols.max())
        assert pp.robust_extent(mask, 0.5) == (r[0], r[-1], c[0], c[-1])


def _valley_cut_reference(profile, ratio, min_part):
    """The valley search with numpy's float32 early exit (the form before round 5)."""
    n = len(profile)
    if n < 2 * min_part + 1 or profile[min_part:n - min_part].min() >= ratio * profile.max():
        return None
    left_max = np.maximum.accumulate(profile)
    right_max = np.maximum.accumulate(profile[::-1])[::-1]
    idx = np.arange(n)
    depth = np.minimum(left_max, right_max)
    ok = (idx >= min_part) & (idx < n - min_part) & (profile < ratio * depth)
    if not ok.any():
        return None
    score = np.where(ok, profile / np.maximum(depth, 1e-9), np.inf)
    best = np.flatnonzero(score <= score.min() + 1e-6)
    run = best[best - best[0] == np.arange(len(best))]
    return int((run[0] + run[-1] + 1) // 2)


def test_valley_cut_early_exit_is_numpys_float32_test():
    rng = np.random.default_rng(7)
    n_cuts = 0
    for _ in range(400):
        profile = (rng.random(rng.integers(3, 40)) * rng.choice([1, 1e-3, 300])).astype(np.float32)
        if rng.random() < 0.5:  # near the ratio: where a float64 product would decide otherwise
            profile[len(profile) // 2] = np.float32(0.55) * profile.max()
        cut = pp._valley_cut(profile, 0.55, 2)
        assert cut == _valley_cut_reference(profile, 0.55, 2)
        n_cuts += cut is not None
    assert 50 < n_cuts < 390


def test_softmax_in_place_is_the_plain_formula():
    logits = (np.random.default_rng(8).standard_normal((3, 33, 17)) * 6).astype(np.float32)
    ref = logits - logits.max(axis=0, keepdims=True)
    np.exp(ref, out=ref)
    ref /= ref.sum(axis=0, keepdims=True)
    got = softmax_in_place(logits.copy())
    assert got.dtype == np.float32 and np.array_equal(got, ref)
    assert np.allclose(got.sum(axis=0), 1, atol=1e-6)
