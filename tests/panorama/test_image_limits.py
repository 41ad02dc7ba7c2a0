"""Absurd sizes and decompression bombs are refused from the header, before any decoding."""

import struct
import zlib

import numpy as np
import pytest
from PIL import Image

from facadex.errors import ImageError
from facadex.panorama.decode import decode_panorama, read_panorama_size
from facadex.panorama.image_limits import MAX_PANORAMA_PIXELS, MAX_PANORAMA_WIDTH_PX, check_image_size


def png_header_only(path, width: int, height: int):
    """A PNG whose header claims ``width × height`` and whose pixels would fill gigabytes."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    idat = zlib.compress(b"\x00" * 1024)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", idat) + chunk(b"IEND", b""))
    return path


def test_the_limit_is_16384_by_8192():
    assert (MAX_PANORAMA_WIDTH_PX, MAX_PANORAMA_PIXELS) == (16384, 16384 * 8192)
    check_image_size(16384, 8192)
    check_image_size(8000, 4000)
    for w, h in ((16385, 8192), (16384, 8193), (12000, 12000)):
        with pytest.raises(ImageError, match=rf"^p.jpg: {w}×{h} px is larger than the 16384×8192 px \(134 megapixel\)"):
            check_image_size(w, h, "p.jpg")
    with pytest.raises(ImageError, match="empty size 0×10"):
        check_image_size(0, 10)


@pytest.mark.filterwarnings("ignore::PIL.Image.DecompressionBombWarning")
def test_an_oversized_header_is_refused_before_decoding(tmp_path):
    path = png_header_only(tmp_path / "big.png", 16400, 8200)  # under Pillow's error limit, over ours
    for read in (read_panorama_size, decode_panorama):
        with pytest.raises(ImageError) as info:
            read(path)
        assert str(info.value).startswith(f"{path}: 16400×8200 px is larger than the 16384×8192 px")


def test_a_decompression_bomb_is_an_image_error(tmp_path):
    path = png_header_only(tmp_path / "bomb.png", 60000, 30000)  # 1.8 gigapixels in a 100-byte file
    assert path.stat().st_size < 200
    for read in (read_panorama_size, decode_panorama):
        with pytest.raises(ImageError, match=rf"^{path}: .*decompression bomb"):
            read(path)


def test_a_real_panorama_under_the_limit_decodes(tmp_path):
    path = tmp_path / "p.png"
    Image.fromarray(np.full((64, 128, 3), 90, np.uint8)).save(path)
    assert read_panorama_size(path) == (128, 64)
    assert decode_panorama(path).shape == (64, 128, 3)
