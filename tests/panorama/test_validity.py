import numpy as np
import pytest

from facadex.errors import ImageError
from facadex.panorama.validity import (
    close_notches,
    drop_small_self_occlusion,
    nadir_cutoff_el_rad,
    nadir_invalid_mask,
    usable_mask,
)


def scene(h=400, seed=0):
    """Textured 'street' panorama: random mid-grey noise, blurred a little."""
    rng = np.random.default_rng(seed)
    img = rng.integers(60, 200, (h, 2 * h, 3)).astype(np.uint8)
    return img


def wavy_band(img, base_frac=0.8, amp_px=8.0, value=(0, 0, 0)):
    h, w = img.shape[:2]
    cols = np.arange(w)
    edge = (base_frac * h + amp_px * np.sin(2 * np.pi * cols / w * 3)).astype(int)
    rows = np.arange(h)[:, None]
    band = rows >= edge[None, :]
    img = img.copy()
    img[band] = value
    return img, band, edge


@pytest.mark.parametrize("h", [400, 1000])  # 1000 high → 2000 wide: the reduced search path
def test_black_band_found_to_the_pixel(h):
    img, band, edge = wavy_band(scene(h))
    inv = nadir_invalid_mask(img, grow_px=0)
    assert np.array_equal(inv, band)
    inv2 = nadir_invalid_mask(img, grow_px=2)
    assert inv2[band].all()
    extra = inv2 & ~band
    assert 0 < extra.sum() <= 2 * img.shape[1] * 2 + 50  # at most ~2 px above the edge


def test_uniform_grey_cap_and_its_logo_are_masked():
    img, band, _ = wavy_band(scene(400), base_frac=0.85, amp_px=0.0, value=(128, 128, 128))
    img[380:390, 300:320] = (250, 10, 10)  # a logo inside the cap
    inv = nadir_invalid_mask(img, grow_px=0)
    assert inv[band].all()
    # Outside the cap only look-alike pixels of the rim (within 3 px, colour within 2·tol) go.
    extra = inv & ~band
    assert not extra[:337].any() and extra.sum() < 0.1 * 3 * 800


def test_no_blob_when_the_bottom_is_textured():
    img = scene(400)
    assert usable_mask(img).all()
    assert nadir_cutoff_el_rad(img) == pytest.approx(-np.pi / 2)


def test_dark_textured_ground_is_not_taken_for_the_mask():
    rng = np.random.default_rng(1)
    img = scene(400)
    img[300:] = rng.integers(0, 45, (100, 800, 3)).astype(np.uint8)  # dark cobbles, no band
    assert usable_mask(img).mean() > 0.98


def test_black_objects_away_from_the_bottom_stay_usable():
    img, band, _ = wavy_band(scene(400))
    img[230:280, 100:200] = 0  # a black doorway in the lower half, not touching the band
    img[50:100, 400:500] = 0  # a black window above the horizon
    m = usable_mask(img, grow_px=0)
    assert m[230:280, 100:200].all() and m[50:100, 400:500].all()
    assert not m[band].any()


def test_cutoff_elevation_matches_band_top():
    img, band, edge = wavy_band(scene(400), base_frac=0.75, amp_px=0.0)
    el = nadir_cutoff_el_rad(img, grow_px=0)
    # Band starts at row 300 of 400: el = (0.5 − 299.5/400)·π ≈ −44.9°.
    assert np.degrees(el) == pytest.approx(np.degrees((0.5 - 299.5 / 400) * np.pi), abs=1e-9)
    per_col = nadir_cutoff_el_rad(mask=usable_mask(img, grow_px=0), per_column=True)
    assert per_col.shape == (800,) and np.allclose(per_col, el)


def test_bad_input_refused():
    with pytest.raises(ImageError, match="RGB uint8"):
        usable_mask(np.zeros((10, 20), np.uint8))
    with pytest.raises(ImageError, match="needs an image or a mask"):
        nadir_cutoff_el_rad()


@pytest.mark.parametrize(
    "name",
    [
        "TMX7316010203-000724_pano_0000_000149.jpg",
        "TMX7316010203-000724_pano_0000_000063.jpg",
        "TMX7316010203-000716_pano_0000_001622.jpg",
        "TMX7316010203-000724_pano_0000_000215.jpg",
    ],
)
def test_amsterdam_black_band(shared_data, name):
    from facadex.panorama.decode import decode_panorama

    img = decode_panorama(shared_data / "amsterdam" / name, min_width=2000)
    m = usable_mask(img)
    H = img.shape[0]
    bad_rows = (~m).mean(axis=1)
    # The band: rows below ~0.84·H are all masked, rows above ~0.75·H all usable.
    assert bad_rows[int(0.84 * H):].min() == 1.0
    assert bad_rows[: int(0.75 * H)].max() == 0.0
    assert 0.79 < m.mean() < 0.82
    # Every black pixel adjacent to the band is masked (none of the band leaks through).
    black = img.max(axis=2) == 0
    assert not (black & m)[int(0.82 * H):].any()
    el = np.degrees(nadir_cutoff_el_rad(mask=m))
    assert -53.0 < el < -45.0


# ---------------------------------------------------------------------------- model defects
def _area(p):
    p = np.asarray(p, float)
    return 0.5 * abs(np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(p[:, 1], np.roll(p[:, 0], -1)))


def test_a_sliver_zigzag_from_the_top_is_closed():
    # the shape of a real 3D Amsterdam outline: a W-shaped slot 2 m wide cut from the top
    # down to 4.2 m by sliver triangles of the mesh
    outline = [[5.85, 4.19], [4.85, 22.41], [3.85, 9.71], [4.84, 30.1], [0.0, 30.43], [0.02, 0.0],
               [10.85, 0.01], [10.83, 30.37], [5.84, 30.11]]
    closed = close_notches(outline)
    assert _area(closed) == pytest.approx(10.85 * 30.3, rel=0.01)
    assert _area(closed) > _area(outline) + 20.0


def test_wide_recesses_and_gables_stay():
    # a 4 m recess of a stepped building and a gable: real shapes of a wall, kept
    recess = [[0, 0], [12, 0], [12, 9], [8, 9], [8, 5], [4, 5], [4, 9], [0, 9]]
    assert _area(close_notches(recess)) == pytest.approx(_area(recess))
    gable = [[0, 0], [8, 0], [8, 6], [4, 10], [0, 6]]
    assert _area(close_notches(gable)) == pytest.approx(_area(gable))


def test_thin_self_occlusion_is_dropped_a_wide_one_kept():
    occ = np.zeros((40, 40), bool)
    occ[:, 20:22] = True    # 0.5 m strip hidden by the façade's own mesh (0.25 m grid)
    occ[10:30, 0:8] = True  # 2 m wing of the same building in front
    occ[0:4, 30:32] = True  # a thin bit hidden by another building: stays
    others = np.zeros_like(occ)
    others[0:4, 30:32] = True
    out = drop_small_self_occlusion(occ, others, 0.25)
    assert not out[:, 20:22].any()
    assert out[10:30, 0:8].all() and out[0:4, 30:32].all()
    assert out.sum() == 20 * 8 + 8


@pytest.mark.parametrize("seed", range(6))
def test_fill_holes_is_scipy_fill_holes_with_a_true_row_below(seed):
    from scipy.ndimage import binary_fill_holes

    from facadex.panorama.validity import _fill_holes_open_below

    rng = np.random.default_rng(seed)
    mask = rng.random((40, 70)) < (0.35 + 0.1 * seed)  # from sparse specks to a mostly-True field
    mask[25:35, 10:30] = True
    mask[28:31, 15:20] = False  # a hole
    mask[33:, 48:57] = True
    mask[35:, 50:55] = False  # walled in but open to the bottom edge: filled by the True row below
    want = binary_fill_holes(np.vstack([mask, np.ones((1, 70), bool)]))[:40]
    got = _fill_holes_open_below(mask)
    assert got.dtype == bool and np.array_equal(got, want)
    assert got[28:31, 15:20].all() and got[35:, 50:55].all()


@pytest.mark.parametrize("h, max_width", [(600, 400), (600, 300), (597, 400), (400, 800)])
def test_mask_on_a_reduced_copy_is_the_mask_of_that_copy(h, max_width):
    """max_width: the mask of the area-reduced image (2:1, a whole factor), whether the
    lower half is reduced alone (whole factor both ways) or the whole image (597 rows)."""
    import cv2

    img, _, _ = wavy_band(scene(h), base_frac=0.8, amp_px=6.0)
    w = img.shape[1]
    f = -(-w // max_width)
    small = img if f == 1 else cv2.resize(img, (2 * (h // f), h // f), interpolation=cv2.INTER_AREA)
    got = usable_mask(img, max_width=max_width)
    assert got.shape == small.shape[:2]
    assert np.array_equal(got, usable_mask(small))
    assert 0.1 < (~got).mean() < 0.3  # the band (bottom fifth), found
