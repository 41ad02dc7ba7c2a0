"""3DBAG tiles from a local tile index: query, verify, cache, resume, merge, errors."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from facadex.citymodel.lod import building_ids
from facadex.citymodel.reader import load_city_model
from facadex.cli.main import cli
from facadex.errors import CRSError, EmptyAreaError, FetchError
from facadex.fetch.bbox import BBox, parse_bbox
from facadex.fetch.http import HttpClient
from facadex.fetch.threedbag import fetch_3dbag
from tests.fetch.conftest import DELFT_SEQ, FAST, TileIndex, tiles_from_seq
from tests.fetch.server import Reply

A, B = "9/284/556", "9/284/560"


@pytest.fixture
def docs(shared_data):
    first, second = tiles_from_seq(shared_data / DELFT_SEQ, 2)
    return {A: first, B: second}


def _client(sleeps):
    return HttpClient(policy=FAST, sleep=sleeps.append)


def _box(docs, *tids):
    from tests.fetch.conftest import doc_extent_xy

    ext = np.array([doc_extent_xy(docs[t]) for t in tids])
    return BBox(ext[:, 0].min() - 1, ext[:, 1].min() - 1, ext[:, 2].max() + 1, ext[:, 3].max() + 1, "EPSG:28992")


def _world(model, bid):
    """Sorted world vertices used by a building and its parts."""
    idx = set()

    def walk(b):
        if isinstance(b, int):
            idx.add(b)
        else:
            for x in b:
                walk(x)

    objs = model.city_objects
    for oid in [bid] + list(objs[bid].get("children", [])):
        for g in objs[oid].get("geometry", []):
            walk(g["boundaries"])
    v = model.vertices[sorted(idx)]
    return v[np.lexsort(v.T[::-1])]


def test_bbox_fetch_merges_tiles_exactly(server, sleeps, docs, shared_data, tmp_path):
    index = TileIndex(server, docs)
    res = fetch_3dbag(tmp_path / "m", bbox=_box(docs, A, B), client=_client(sleeps), index_url=index.url)
    assert {t.tile_id for t in res.tiles} == {A, B} and sorted(res.downloaded) == sorted([A, B])
    original = load_city_model(shared_data / DELFT_SEQ)
    merged = load_city_model(res.city_model)
    assert merged.crs == "EPSG:7415" and merged.source_format == "cityjsonseq"
    assert sorted(building_ids(merged)) == sorted(building_ids(original)) and res.buildings == 10
    for bid in building_ids(original):
        assert np.abs(_world(merged, bid) - _world(original, bid)).max() < 1e-6  # re-quantised exactly
    q = server.hits("/api/BAG3D/wfs")[0].query
    assert q["typeNames"] == "BAG3D:Tiles" and q["bbox"].endswith(",EPSG:28992") and q["outputFormat"] == "application/json"
    manifest = json.loads(res.manifest.read_text())
    assert [t["buildings"] for t in manifest["tiles"]] == [5, 5]


def test_rerun_reuses_verified_tiles(server, sleeps, docs, tmp_path):
    index = TileIndex(server, docs)
    fetch_3dbag(tmp_path / "m", bbox=_box(docs, A, B), client=_client(sleeps), index_url=index.url)
    tile_paths = [t["path"] for t in index.tiles.values()]
    before = sum(len(server.hits(p)) for p in tile_paths)
    again = fetch_3dbag(tmp_path / "m", bbox=_box(docs, A, B), client=_client(sleeps), index_url=index.url)
    assert sum(len(server.hits(p)) for p in tile_paths) == before == 2
    assert sorted(again.reused) == sorted([A, B]) and again.downloaded == ()
    # a damaged cached tile is fetched again
    cached = tmp_path / "m" / "tiles" / "9-284-556.city.json.gz"
    cached.write_bytes(cached.read_bytes()[:100])
    third = fetch_3dbag(tmp_path / "m", bbox=_box(docs, A, B), client=_client(sleeps), index_url=index.url)
    assert third.downloaded == (A,) and third.buildings == 10


def test_bbox_clips_buildings_and_tile_keeps_all(server, sleeps, docs, tmp_path):
    index = TileIndex(server, docs)
    doc = docs[A]
    v = np.asarray(doc["vertices"], float) * doc["transform"]["scale"] + doc["transform"]["translate"]
    x0, y0 = v[:, 0].min(), v[:, 1].min()
    small = BBox(x0 - 1, y0 - 1, x0 + 30, y0 + 30, "EPSG:28992")
    res = fetch_3dbag(tmp_path / "c", bbox=small, client=_client(sleeps), index_url=index.url)
    whole = fetch_3dbag(tmp_path / "w", bbox=small, client=_client(sleeps), index_url=index.url, clip=False)
    assert whole.buildings == 5 * len(whole.tiles) and 1 <= res.buildings < whole.buildings
    kept = load_city_model(res.city_model)
    for bid in building_ids(kept):  # every building kept meets the box
        xy = _world(kept, bid)[:, :2]
        assert small.intersects(*xy.min(axis=0), *xy.max(axis=0))
    one = fetch_3dbag(tmp_path / "t", tile_id=B, client=_client(sleeps), index_url=index.url)
    assert [t.tile_id for t in one.tiles] == [B] and one.buildings == 5
    assert server.hits("/api/BAG3D/wfs")[-1].query["CQL_FILTER"] == f"tile_id='{B}'"


def test_bbox_in_wgs84_is_sent_in_rd(server, sleeps, docs, tmp_path):
    index = TileIndex(server, docs)
    lonlat = _box(docs, A, B).to_crs("EPSG:4326")
    res = fetch_3dbag(tmp_path / "m", bbox=lonlat, client=_client(sleeps), index_url=index.url)
    assert res.buildings == 10
    x0, y0, x1, y1 = (float(s) for s in server.hits("/api/BAG3D/wfs")[0].query["bbox"].split(",")[:4])
    assert 80_000 < x0 < x1 < 90_000 and 440_000 < y0 < y1 < 450_000


def test_empty_area_and_unknown_tile_say_so(server, sleeps, docs, tmp_path):
    index = TileIndex(server, docs)
    with pytest.raises(EmptyAreaError, match="no CityJSON tile for bbox .*Netherlands only"):
        fetch_3dbag(tmp_path / "e", bbox=BBox(0, 0, 10, 10, "EPSG:28992"), client=_client(sleeps), index_url=index.url)
    with pytest.raises(EmptyAreaError, match="tile '1/2/3'"):
        fetch_3dbag(tmp_path / "e", tile_id="1/2/3", client=_client(sleeps), index_url=index.url)
    with pytest.raises(FetchError, match="not a 3DBAG tile id"):
        fetch_3dbag(tmp_path / "e", tile_id="9/2'; drop", client=_client(sleeps), index_url=index.url)


def test_checksum_mismatch_fails_and_leaves_no_file(server, sleeps, docs, tmp_path):
    index = TileIndex(server, docs, wrong_sha={B})
    with pytest.raises(FetchError, match="SHA-256"):
        fetch_3dbag(tmp_path / "m", bbox=_box(docs, A, B), client=_client(sleeps), index_url=index.url)
    assert [p.name for p in (tmp_path / "m" / "tiles").iterdir()] == ["9-284-556.city.json.gz"]
    assert not (tmp_path / "m" / "3dbag.city.jsonl").exists()


def test_flaky_index_and_truncated_tile_recover(server, sleeps, docs, tmp_path):
    index = TileIndex(server, docs)
    answer = server.routes[index.index_path]
    server.routes[index.index_path] = [Reply(429, headers={"Retry-After": "2"}), Reply(200, b"<html>oops"), answer]
    t = index.tiles[A]
    server.routes[t["path"]] = [Reply(500), Reply(200, t["body"][:50], declared_length=len(t["body"])),
                                Reply(200, t["body"])]
    res = fetch_3dbag(tmp_path / "m", bbox=_box(docs, A, B), client=_client(sleeps), index_url=index.url)
    assert res.buildings == 10
    assert sleeps == [2.0, 1.0, 0.5, 1.0]  # index: Retry-After, back-off; tile: back-off twice


def test_tile_in_another_crs_is_refused(server, sleeps, docs, tmp_path):
    docs[B]["metadata"]["referenceSystem"] = "https://www.opengis.net/def/crs/EPSG/0/2056"
    index = TileIndex(server, docs)
    with pytest.raises(CRSError, match="EPSG:2056, not EPSG:7415"):
        fetch_3dbag(tmp_path / "m", bbox=_box(docs, A, B), client=_client(sleeps), index_url=index.url)


def test_cli_fetch_3dbag(server, docs, tmp_path, monkeypatch):
    index = TileIndex(server, docs)
    monkeypatch.setenv("FACADEX_3DBAG_TILE_INDEX_URL", index.url)
    box = _box(docs, A, B)
    out = CliRunner().invoke(cli, ["fetch", "3dbag", "--bbox", box.text(3), "--out", str(tmp_path / "m")])
    assert out.exit_code == 0, out.output
    assert "2 tile(s) (2 downloaded, 0 reused), 10 buildings" in out.output
    assert len(building_ids(load_city_model(tmp_path / "m" / "3dbag.city.jsonl"))) == 10
    out = CliRunner().invoke(cli, ["fetch", "3dbag", "--bbox", "0,0,10,10", "--out", str(tmp_path / "e")])
    assert out.exit_code == 3 and "facadex: error: the 3DBAG tile index has no CityJSON tile" in out.output
    out = CliRunner().invoke(cli, ["fetch", "3dbag", "--out", str(tmp_path / "e")])
    assert out.exit_code == 2 and "exactly one of --bbox and --tile" in out.output
    assert parse_bbox("1,2,3,4", "4326").crs == "EPSG:4326"


def test_tiles_without_a_building_in_the_box_say_so(server, sleeps, docs, tmp_path):
    from facadex.fetch.features import StreamTransform, document_features, feature_extent

    index = TileIndex(server, {A: docs[A]})
    tr = StreamTransform(tuple(docs[A]["transform"]["scale"]), tuple(docs[A]["transform"]["translate"]))
    extents = [feature_extent(f, tr) for f in document_features(docs[A], tr, "A")]
    x0, y0, x1, y1 = index.tiles[A]["extent"]
    free = next(BBox(x, y, x + 2, y + 2, "EPSG:28992") for x in np.linspace(x0, x1 - 2, 40)
                for y in np.linspace(y0, y1 - 2, 40)
                if not any(BBox(x, y, x + 2, y + 2, "EPSG:28992").intersects(*e) for e in extents))
    with pytest.raises(EmptyAreaError, match="hold no building inside it; widen the bbox or pass --whole-tiles"):
        fetch_3dbag(tmp_path / "m", bbox=free, client=_client(sleeps), index_url=index.url)
    assert not (tmp_path / "m" / "3dbag.city.jsonl").exists()
