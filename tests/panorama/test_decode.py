import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from PIL import Image, ImageFile

from facadex.errors import ImageError
from facadex.panorama.decode import (
    PanoramaCache,
    decode_panorama,
    decoded_width,
    read_panorama_size,
    reduction_for,
)


def pattern(w: int, h: int) -> np.ndarray:
    """Smooth colour ramps (JPEG-friendly) so reduced decodes can be compared by value."""
    yy, xx = np.mgrid[0:h, 0:w]
    r = (xx * 255 // max(w - 1, 1)).astype(np.uint8)
    g = (yy * 255 // max(h - 1, 1)).astype(np.uint8)
    b = ((xx + yy) * 255 // (w + h)).astype(np.uint8)
    return np.stack([r, g, b], axis=-1)


@pytest.fixture
def jpeg(tmp_path):
    p = tmp_path / "pano.jpg"
    Image.fromarray(pattern(800, 400)).save(p, quality=95)
    return p


def _pil_decode(path, factor: int) -> np.ndarray:
    """PIL's DCT-scaled decode (sizes that divide by ``factor``), as decode_panorama did it
    before OpenCV took JPEGs over."""
    with Image.open(path) as im:
        if factor > 1:
            im.draft("RGB", (im.size[0] // factor, im.size[1] // factor))
        return np.asarray(im.convert("RGB"))


def _noisy(w: int, h: int, seed: int) -> np.ndarray:
    """Ramps plus noise: real JPEG work for the decoder (every block has AC coefficients)."""
    noise = np.random.default_rng(seed).integers(0, 60, (h, w, 3))
    return np.clip(pattern(w, h).astype(int) + noise, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("subsampling", [0, 2])  # 4:4:4 and 4:2:0
@pytest.mark.parametrize("progressive", [False, True])
def test_jpeg_decode_gives_pils_pixels_at_every_reduction(tmp_path, subsampling, progressive):
    p = tmp_path / "pano.jpg"
    Image.fromarray(_noisy(1024, 512, 1)).save(p, quality=90, subsampling=subsampling, progressive=progressive)
    for factor in (1, 2, 4, 8):
        got = decode_panorama(p, min_width=1024 // factor)
        want = _pil_decode(p, factor)
        assert got.shape == want.shape == (512 // factor, 1024 // factor, 3)
        assert np.array_equal(got, want), factor
        assert not got.flags.writeable


def test_jpeg_of_odd_size_reduces_to_the_rounded_up_size(tmp_path):
    p = tmp_path / "pano.jpg"
    img = pattern(1030, 515)
    Image.fromarray(img).save(p, quality=95)
    for factor in (2, 4, 8):
        got = decode_panorama(p, min_width=-(-1030 // factor))
        assert got.shape == (-(-515 // factor), -(-1030 // factor), 3)
        # smooth ramps: the DCT-scaled image is the block mean of the full one, within JPEG's error
        full = decode_panorama(p).astype(float)
        h, w = 515 // factor, 1030 // factor
        box = full[: h * factor, : w * factor].reshape(h, factor, w, factor, 3).mean(axis=(1, 3))
        err = np.abs(got[:h, :w].astype(float) - box)
        assert err.mean() < 2.0 and err.max() < 40


def test_grey_cmyk_and_rotated_jpegs_decode_as_pil_does(tmp_path):
    grey, cmyk, rotated = tmp_path / "grey.jpg", tmp_path / "cmyk.jpg", tmp_path / "rot.jpg"
    img = _noisy(600, 300, 2)
    Image.fromarray(img[..., 0]).save(grey, quality=90)
    Image.fromarray(img).convert("CMYK").save(cmyk, quality=90)
    exif = Image.Exif()
    exif[0x0112] = 6  # "rotate 90°": PIL's load leaves the pixels as stored, so must we
    Image.fromarray(img).save(rotated, quality=90, exif=exif)
    for path in (grey, cmyk, rotated):
        for factor in (1, 2):
            got = decode_panorama(path, min_width=600 // factor)
            assert got.shape == (300 // factor, 600 // factor, 3), path.name
            assert np.array_equal(got, _pil_decode(path, factor)), (path.name, factor)
    g = decode_panorama(grey)
    assert np.array_equal(g[..., 0], g[..., 2])


def test_size_from_header(jpeg):
    assert read_panorama_size(jpeg) == (800, 400)


@pytest.mark.parametrize("min_width,expected", [(None, 800), (800, 800), (401, 800), (400, 400), (201, 400), (200, 200), (100, 100), (1, 100), (5000, 800)])
def test_reduction_choice(jpeg, min_width, expected):
    assert decoded_width(800, min_width) == expected
    img = decode_panorama(jpeg, min_width=min_width)
    assert img.shape == (expected // 2, expected, 3) and img.dtype == np.uint8
    assert not img.flags.writeable


def test_reduced_decode_matches_box_downsample(jpeg):
    full = decode_panorama(jpeg).astype(float)
    quarter = decode_panorama(jpeg, min_width=200).astype(float)
    box = full.reshape(100, 4, 200, 4, 3).mean(axis=(1, 3))
    err = np.abs(quarter - box)
    assert err.mean() < 2.0 and np.percentile(err, 99) < 8.0


def test_png_and_grayscale_follow_the_same_sizes(tmp_path):
    png = tmp_path / "p.png"
    Image.fromarray(pattern(800, 400)).save(png)
    assert decode_panorama(png, min_width=150).shape == (100, 200, 3)
    gray = tmp_path / "g.jpg"
    Image.fromarray(pattern(800, 400)[..., 0]).save(gray)
    img = decode_panorama(gray, min_width=400)
    assert img.shape == (200, 400, 3)
    assert np.array_equal(img[..., 0], img[..., 1])


def test_wrong_aspect_names_file_and_size(tmp_path):
    p = tmp_path / "wide.jpg"
    Image.fromarray(pattern(600, 400)).save(p)
    with pytest.raises(ImageError, match=r"wide\.jpg: 600×400 is not a 2:1"):
        decode_panorama(p)
    ok = tmp_path / "odd.jpg"
    Image.fromarray(pattern(801, 400)).save(ok)
    assert decode_panorama(ok).shape == (400, 801, 3)  # ±1 px tolerated


@pytest.mark.parametrize("load_truncated", [False, True])
def test_truncated_jpeg_refused_even_when_pil_would_pad_it(jpeg, tmp_path, monkeypatch, load_truncated):
    monkeypatch.setattr(ImageFile, "LOAD_TRUNCATED_IMAGES", load_truncated)
    data = jpeg.read_bytes()
    cut = tmp_path / "cut.jpg"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(ImageError, match="truncated"):
        decode_panorama(cut, min_width=200)


def test_missing_and_corrupt_files(tmp_path):
    with pytest.raises(ImageError, match="does not exist"):
        decode_panorama(tmp_path / "none.jpg")
    junk = tmp_path / "junk.jpg"
    junk.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    with pytest.raises(ImageError, match="not an image"):
        read_panorama_size(junk)
    with pytest.raises(ImageError):
        decode_panorama(junk)


def test_reduction_for_bounds():
    assert [reduction_for(8000, w) for w in (8000, 4000, 2000, 1000, 999)] == [1, 2, 4, 8, 8]
    with pytest.raises(ImageError):
        reduction_for(8000, 0)


def test_cache_hits_misses_and_eviction_by_bytes(tmp_path):
    paths = []
    for i in range(3):
        p = tmp_path / f"p{i}.jpg"
        Image.fromarray(pattern(400, 200)).save(p)
        paths.append(p)
    one = 200 * 100 * 3  # a 200-wide decode
    cache = PanoramaCache(max_bytes=2 * one + 10)
    a = cache.decode(paths[0], min_width=200)
    assert a.shape == (100, 200, 3)
    assert cache.decode(paths[0], min_width=150) is a  # same decoded width → same key
    cache.decode(paths[1], min_width=200)
    assert (cache.hits, cache.misses, len(cache), cache.current_bytes) == (1, 2, 2, 2 * one)
    cache.decode(paths[0], min_width=200)  # touch p0: p1 is now least recent
    cache.decode(paths[2], min_width=200)  # evicts p1
    s = cache.stats()
    assert (s.entries, s.evictions, s.bytes) == (2, 1, 2 * one)
    assert cache.get(paths[1], 200) is None and cache.get(paths[0], 200) is a
    # A different width is a different entry; one too large to keep is returned, not kept.
    big = cache.decode(paths[0])
    assert big.shape == (200, 400, 3) and cache.get(paths[0], 400) is None


def test_cache_decodes_each_key_once_across_threads(tmp_path):
    p = tmp_path / "p.jpg"
    Image.fromarray(pattern(800, 400)).save(p)
    cache = PanoramaCache(max_bytes=10 * 2**20)
    barrier = threading.Barrier(8)

    def work(_):
        barrier.wait()
        return cache.decode(p, min_width=400)

    with ThreadPoolExecutor(8) as ex:
        out = list(ex.map(work, range(8)))
    assert all(o is out[0] for o in out)
    assert cache.misses == 1 and cache.hits == 7


AMS = [
    "TMX7316010203-000724_pano_0000_000149.jpg",
    "TMX7316010203-000716_pano_0000_001622.jpg",
]


@pytest.mark.parametrize("name", AMS)
def test_amsterdam_reduced_decodes(shared_data, name):
    p = shared_data / "amsterdam" / name
    assert read_panorama_size(p) == (8000, 4000)
    assert decode_panorama(p, min_width=2000).shape == (1000, 2000, 3)
    assert decode_panorama(p, min_width=2001).shape == (2000, 4000, 3)
