"""Panoramas and city models read from fsspec URLs (``memory://``, ``file://``): the same
pixels and the same model as from the local file, and the same errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
from PIL import Image

from facadex.citymodel.reader import load_city_model
from facadex.errors import CityModelError, ImageError, InputError
from facadex.fileio import input_exists, is_url, open_input, read_input_bytes
from facadex.panorama.decode import PanoramaCache, decode_panorama, read_panorama_size

fsspec = pytest.importorskip("fsspec")


@pytest.fixture
def memory():
    fs = fsspec.filesystem("memory")
    yield fs
    fs.rm("/facadex-test", recursive=True) if fs.exists("/facadex-test") else None


def _jpeg(path, w=256, h=128):
    rng = np.random.default_rng(5)
    img = (rng.random((h, w, 3)) * 255).astype(np.uint8)
    Image.fromarray(img).save(path, quality=90)
    return path


def test_a_panorama_from_memory_and_file_urls_decodes_as_the_local_file(tmp_path, memory):
    local = _jpeg(tmp_path / "p.jpg")
    memory.pipe("/facadex-test/p.jpg", local.read_bytes())
    for url in ("memory://facadex-test/p.jpg", local.as_uri()):
        assert is_url(url)
        assert read_panorama_size(url) == (256, 128)
        for w in (None, 128, 64):
            np.testing.assert_array_equal(decode_panorama(url, min_width=w), decode_panorama(local, min_width=w))
    cache = PanoramaCache(1 << 20)
    a = cache.decode("memory://facadex-test/p.jpg", min_width=64)
    assert cache.decode("memory://facadex-test/p.jpg", min_width=64) is a and a.shape == (32, 64, 3)


def test_a_truncated_or_missing_panorama_url_is_an_image_error(tmp_path, memory):
    data = _jpeg(tmp_path / "p.jpg").read_bytes()
    memory.pipe("/facadex-test/cut.jpg", data[: len(data) // 2])
    with pytest.raises(ImageError, match="truncated"):
        decode_panorama("memory://facadex-test/cut.jpg")
    with pytest.raises(ImageError, match="does not exist"):
        decode_panorama("memory://facadex-test/none.jpg")
    with pytest.raises(ImageError, match="does not exist"):
        read_panorama_size("memory://facadex-test/none.jpg")
    assert not input_exists("memory://facadex-test/none.jpg") and input_exists("memory://facadex-test/cut.jpg")


def test_a_city_model_from_a_url_is_the_local_one(tmp_path, memory):
    doc = {"type": "CityJSON", "version": "2.0", "transform": {"scale": [0.001] * 3, "translate": [0, 0, 0]},
           "CityObjects": {"B": {"type": "Building", "geometry": [{"type": "MultiSurface", "lod": "1.2",
                                                                    "boundaries": [[[0, 1, 2, 3]]]}]}},
           "vertices": [[0, 0, 0], [1000, 0, 0], [1000, 0, 3000], [0, 0, 3000]]}
    text = json.dumps(doc)
    (tmp_path / "m.city.json").write_text(text)
    memory.pipe("/facadex-test/m.city.json", text.encode())
    here = load_city_model(tmp_path / "m.city.json")
    there = load_city_model("memory://facadex-test/m.city.json")
    np.testing.assert_array_equal(there.vertices, here.vertices)
    assert there.city_objects == here.city_objects and there.source_path == "memory://facadex-test/m.city.json"
    with pytest.raises(CityModelError, match="not found"):
        load_city_model("memory://facadex-test/none.city.json")


def test_local_paths_and_unknown_protocols(tmp_path):
    (tmp_path / "a.bin").write_bytes(b"abc")
    assert read_input_bytes(tmp_path / "a.bin") == b"abc" and read_input_bytes(str(tmp_path / "a.bin")) == b"abc"
    assert not is_url(str(tmp_path / "a.bin")) and not is_url(tmp_path / "a.bin")
    with pytest.raises(InputError, match="cannot read nosuchproto://x"):
        open_input("nosuchproto://x")


def test_a_table_may_name_its_images_by_url(tmp_path, memory):
    from facadex.panorama.metadata import read_panorama_table

    memory.pipe("/facadex-test/p1.jpg", _jpeg(tmp_path / "p.jpg").read_bytes())
    (tmp_path / "t.csv").write_text("image_id,image_path,lat,lon,heading_deg\n"
                                    "p1,memory://facadex-test/p1.jpg,52.0,4.3,10\n"
                                    "p2,p.jpg,52.0,4.3,20\n")
    recs = read_panorama_table(tmp_path / "t.csv").records
    assert recs[0].image_path == "memory://facadex-test/p1.jpg"  # kept as the URL, not folded into a path
    assert recs[1].image_path == tmp_path / "p.jpg"
    assert read_panorama_size(recs[0].image_path) == read_panorama_size(recs[1].image_path)


def test_a_table_at_a_url_names_its_images_beside_it(tmp_path, memory):
    from facadex.errors import MetadataError
    from facadex.panorama.metadata import read_panorama_table

    memory.pipe("/facadex-test/svi/img/p1.jpg", _jpeg(tmp_path / "p.jpg").read_bytes())
    memory.pipe("/facadex-test/svi/t.csv", b"image_id,image_path,lat,lon,heading_deg\np1,img/p1.jpg,52.0,4.3,10\n")
    table = read_panorama_table("memory://facadex-test/svi/t.csv")
    assert table.records[0].image_path == "memory://facadex-test/svi/img/p1.jpg"
    assert read_panorama_size(table.records[0].image_path) == (256, 128)
    memory.pipe("/facadex-test/svi/bad.csv", b"image_id,image_path,lat,lon,heading_deg\np1,../../x.jpg,52.0,4.3,10\n")
    with pytest.raises(MetadataError, match="outside the table's folder"):
        read_panorama_table("memory://facadex-test/svi/bad.csv")
    with pytest.raises(MetadataError, match="does not exist"):
        read_panorama_table("memory://facadex-test/svi/none.csv")
