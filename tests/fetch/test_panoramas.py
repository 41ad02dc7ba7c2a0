"""Panorama fetchers against local fakes of the Amsterdam and Mapillary APIs."""

import csv
import io
import json

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

from facadex.cli.main import cli
from facadex.errors import AuthError, EmptyAreaError
from facadex.fetch.bbox import BBox
from facadex.fetch.sources import fetch_panoramas
from facadex.panorama.metadata import read_panorama_table
from tests.fetch.conftest import AMS_RECORD, FAST, AmsterdamAPI, MapillaryAPI
from tests.fetch.server import Reply

TOKEN = "MLY|4242|0123456789abcdef"


def _around(panos, pad=1e-4):
    lon = [p["lon"] for p in panos]
    lat = [p["lat"] for p in panos]
    return BBox(min(lon) - pad, min(lat) - pad, max(lon) + pad, max(lat) + pad, "EPSG:4326")


@pytest.fixture
def template(shared_data):
    return json.loads((shared_data / AMS_RECORD).read_text())


def test_amsterdam_pages_images_and_table(server, sleeps, street, template, tmp_path):
    panos = street["panos"]
    api = AmsterdamAPI(server, template, [dict(p, h=45.0 + k) for k, p in enumerate(panos)])
    got = fetch_panoramas("amsterdam", _around(panos), tmp_path, base_url=api.url, policy=FAST, sleep=sleeps.append)
    assert got.listed == len(panos) == got.result.images == len(got.result.downloaded)
    assert len(server.hits("/panorama/panoramas/")) == -(-len(panos) // 2)  # every page followed
    assert server.hits("/panorama/panoramas/")[0].query["srid"] == "4326"
    table = read_panorama_table(got.result.table)
    assert [r.image_id for r in table] == [p["image_id"] for p in panos]
    for rec, p in zip(table, panos):
        assert rec.heading_deg == 0.0 and rec.pitch_deg == 0.0 and rec.roll_deg == 0.0
        assert abs(rec.lat - p["lat"]) < 1e-9 and abs(rec.lon - p["lon"]) < 1e-9
        assert rec.source == "amsterdam" and rec.image_path.read_bytes() == p["jpeg"]
    assert [r.altitude_ellipsoidal_m for r in table] == pytest.approx([45.0 + k for k in range(len(panos))])
    assert all("medium" in h.path for h in server.requests if h.path.endswith(".jpg"))

    again = fetch_panoramas("amsterdam", _around(panos), tmp_path, base_url=api.url, policy=FAST, sleep=sleeps.append)
    assert again.result.downloaded == () and len(again.result.reused) == len(panos)


def test_amsterdam_real_record_reads_as_the_shared_table_does(server, sleeps, street, template, tmp_path):
    lon, lat, h = template["geometry"]["coordinates"]
    api = AmsterdamAPI(server, template, [{"image_id": template["pano_id"], "jpeg": street["panos"][0]["jpeg"],
                                           "lon": lon, "lat": lat, "h": h, "timestamp": template["timestamp"]}])
    got = fetch_panoramas("amsterdam", BBox(lon - 1e-3, lat - 1e-3, lon + 1e-3, lat + 1e-3, "EPSG:4326"), tmp_path,
                          base_url=api.url, size="small", policy=FAST, sleep=sleeps.append)
    (rec,) = read_panorama_table(got.result.table)
    assert rec.image_id == "TMX7316010203-000716_pano_0000_001622"
    assert rec.altitude_ellipsoidal_m == pytest.approx(47.0113, abs=1e-3) and rec.captured_at.startswith("2018-05-14")


def test_amsterdam_empty_area_and_a_broken_image(server, sleeps, street, template, tmp_path):
    panos = street["panos"]
    api = AmsterdamAPI(server, template, panos)
    with pytest.raises(EmptyAreaError, match="no panorama in bbox .*longitude first"):
        fetch_panoramas("amsterdam", BBox(5.5, 53.0, 5.6, 53.1, "EPSG:4326"), tmp_path, base_url=api.url,
                        policy=FAST, sleep=sleeps.append)
    broken = f"/panorama/{panos[0]['image_id']}/equirectangular/medium.jpg"
    server.routes[broken] = Reply(200, b"<html>maintenance</html>", {"Content-Type": "text/html"})
    got = fetch_panoramas("amsterdam", _around(panos), tmp_path, base_url=api.url, policy=FAST, sleep=sleeps.append)
    assert [f[0] for f in got.result.failed] == [panos[0]["image_id"]] and "not a readable image" in got.result.failed[0][1]
    rows = list(csv.DictReader(open(got.result.table)))
    assert [r["image_id"] for r in rows] == [p["image_id"] for p in panos[1:]]
    assert not any(p.name.startswith(".") for p in (tmp_path / "images").iterdir())  # no partial file left


def _mly_images(street):
    ims = [{"id": str(1000 + k), "jpeg": p["jpeg"], "lon": p["lon"], "lat": p["lat"], "heading": 30.0 * k}
           for k, p in enumerate(street["panos"])]
    ims.append({"id": "2000", "lon": ims[0]["lon"], "lat": ims[0]["lat"], "heading": 10.0, "camera_type": "perspective"})
    return ims


def test_mapillary_token_in_header_only_and_fields_read(server, sleeps, street, tmp_path):
    ims = _mly_images(street)
    api = MapillaryAPI(server, TOKEN, ims)
    got = fetch_panoramas("mapillary", _around(street["panos"]), tmp_path, base_url=api.base_url, token=TOKEN,
                          cameras="spherical", policy=FAST, sleep=sleeps.append)
    assert got.skipped == {"perspective": 1} and got.result.images == len(street["panos"])
    table = read_panorama_table(got.result.table)
    by_id = {r.image_id: r for r in table}
    for im in ims[:-1]:
        r = by_id[im["id"]]
        assert r.heading_deg == pytest.approx(im["heading"]) and r.lon == pytest.approx(im["lon"], abs=1e-9)
        assert r.captured_at == "2024-06-01T10:00:00Z" and r.source == "mapillary"
    api_hits = server.hits("/images")
    assert api_hits and all(h.headers["authorization"] == f"OAuth {TOKEN}" for h in api_hits)
    assert all(TOKEN not in h.raw for h in server.requests)  # never in a URL
    assert all("authorization" not in h.headers for h in server.requests if h.path.startswith("/cdn/"))
    assert all(TOKEN not in p.read_text(errors="ignore") for p in tmp_path.rglob("*") if p.is_file())
    assert api_hits[0].query["fields"].split(",")[:3] == ["id", "captured_at", "computed_compass_angle"]


def test_mapillary_photos_are_kept_with_their_camera(server, sleeps, street, tmp_path):
    """Perspective, fisheye and Brown photos come back as records with their intrinsics."""
    jpeg = street["panos"][0]["jpeg"]
    with Image.open(io.BytesIO(jpeg)) as im:  # a photo of the aspect its width/height announce
        buf = io.BytesIO()
        im.resize((400, 300)).save(buf, format="JPEG")
    lon, lat = street["panos"][0]["lon"], street["panos"][0]["lat"]
    ims = _mly_images(street)[:-1] + [
        {"id": "3000", "jpeg": buf.getvalue(), "lon": lon, "lat": lat, "heading": 75.0, "camera_type": "perspective",
         "camera_parameters": [0.62, -0.08, 0.011], "width": 4000, "height": 3000},
        {"id": "3001", "jpeg": buf.getvalue(), "lon": lon, "lat": lat, "heading": 200.0, "camera_type": "fisheye",
         "camera_parameters": [0.31, 0.02, -0.004], "width": 4000, "height": 3000},
        {"id": "3002", "jpeg": buf.getvalue(), "lon": lon, "lat": lat, "heading": 5.0, "camera_type": "perspective"},
        {"id": "3003", "jpeg": buf.getvalue(), "lon": lon, "lat": lat, "heading": 120.0, "camera_type": "brown",
         "camera_parameters": [0.6, 0.61, 0.01, -0.02, -0.1, 0.02, 0.001, -0.002, 0.003], "width": 4000,
         "height": 3000}]
    api = MapillaryAPI(server, TOKEN, ims)
    got = fetch_panoramas("mapillary", _around(street["panos"]), tmp_path, base_url=api.base_url, token=TOKEN,
                          policy=FAST, sleep=sleeps.append)
    assert got.skipped == {"perspective without position/heading/image/camera_parameters": 1}  # no parameters
    assert got.result.images == len(street["panos"]) + 3
    fields = server.hits("/images")[0].query["fields"].split(",")
    assert {"camera_type", "camera_parameters", "width", "height"} <= set(fields)
    by_id = {r.image_id: r for r in read_panorama_table(got.result.table)}
    persp, fish = by_id["3000"], by_id["3001"]
    assert persp.intrinsics.projection == "perspective" and fish.intrinsics.projection == "fisheye"
    assert (persp.intrinsics.focal, persp.intrinsics.k1, persp.intrinsics.k2) == (0.62, -0.08, 0.011)
    assert (fish.intrinsics.focal, fish.intrinsics.k1, fish.intrinsics.k2) == (0.31, 0.02, -0.004)
    assert (persp.intrinsics.width, persp.intrinsics.height) == (4000, 3000)
    brown = by_id["3003"].intrinsics
    assert brown.projection == "brown" and (brown.fx, brown.fy, brown.cx, brown.p2, brown.k3) == (0.6, 0.61, 0.01,
                                                                                                 -0.002, 0.003)
    assert persp.heading_deg == pytest.approx(75.0) and fish.heading_deg == pytest.approx(200.0)
    assert all(by_id[im["id"]].intrinsics is None for im in ims[:len(street["panos"])])  # the panoramas stay 360°
    row = next(r for r in csv.DictReader(open(got.result.table)) if r["image_id"] == "3000")
    assert json.loads(row["camera_parameters"]) == [0.62, -0.08, 0.011]
    with pytest.raises(EmptyAreaError, match="no 360° image in bbox .*found only 2 fisheye, 3 perspective"):
        only = MapillaryAPI(server, TOKEN, [dict(im, camera_type="fisheye" if k % 2 else "perspective")
                                            for k, im in enumerate(ims[-5:])])
        fetch_panoramas("mapillary", _around(street["panos"]), tmp_path / "s", base_url=only.base_url, token=TOKEN,
                        cameras="spherical", policy=FAST, sleep=sleeps.append)


def test_mapillary_expired_token_missing_token_and_empty_area(server, sleeps, street, tmp_path, monkeypatch):
    api = MapillaryAPI(server, TOKEN, _mly_images(street))
    box = _around(street["panos"])
    with pytest.raises(AuthError) as err:
        fetch_panoramas("mapillary", box, tmp_path, base_url=api.base_url, token="MLY|expired|x", policy=FAST,
                        sleep=sleeps.append)
    msg = str(err.value)
    assert "invalid or expired" in msg and "code 190" in msg and "MLY|expired|x" not in msg and "MAPILLARY_ACCESS_TOKEN" in msg
    assert sleeps == [] and len(server.hits("/images")) == 1  # not retried
    monkeypatch.delenv("MAPILLARY_ACCESS_TOKEN", raising=False)
    with pytest.raises(AuthError, match="no Mapillary access token"):
        fetch_panoramas("mapillary", box, tmp_path, base_url=api.base_url, policy=FAST, sleep=sleeps.append)
    only_photos = MapillaryAPI(server, TOKEN, [im for im in _mly_images(street) if im.get("camera_type")])
    with pytest.raises(EmptyAreaError, match="no 360° image .*found only 1 perspective"):
        fetch_panoramas("mapillary", box, tmp_path, base_url=only_photos.base_url, token=TOKEN, policy=FAST,
                        sleep=sleeps.append)


def test_mapillary_rate_limit_is_waited_out(server, sleeps, street, tmp_path):
    api = MapillaryAPI(server, TOKEN, _mly_images(street))
    answer = server.routes["/images"]
    server.routes["/images"] = [Reply(429, headers={"Retry-After": "5"}), Reply(500), answer]
    got = fetch_panoramas("mapillary", _around(street["panos"]), tmp_path, base_url=api.base_url, token=TOKEN,
                          policy=FAST, sleep=sleeps.append)
    assert got.result.images == len(street["panos"]) and sleeps == [5.0, 1.0]


def test_cli_fetch_panoramas(server, street, template, tmp_path, monkeypatch):
    api = AmsterdamAPI(server, template, street["panos"])
    monkeypatch.setenv("FACADEX_AMSTERDAM_URL", api.url)
    box = _around(street["panos"])
    out = CliRunner().invoke(cli, ["fetch", "panoramas", "--source", "amsterdam", "--bbox", box.text(7),
                                   "--out", str(tmp_path / "p")])
    assert out.exit_code == 0, out.output
    assert f"{len(street['panos'])} panoramas ({len(street['panos'])} downloaded" in out.output
    rd = box.to_crs("EPSG:28992")
    out = CliRunner().invoke(cli, ["fetch", "panoramas", "--source", "amsterdam", "--bbox", rd.text(2), "--crs",
                                   "28992", "--out", str(tmp_path / "p")])
    assert out.exit_code == 0 and "0 downloaded" in out.output
    monkeypatch.setenv("MAPILLARY_ACCESS_TOKEN", "MLY|wrong|1")
    MapillaryAPI(server, TOKEN, _mly_images(street))
    out = CliRunner().invoke(cli, ["fetch", "panoramas", "--source", "mapillary", "--bbox", box.text(7),
                                   "--base-url", server.url(""), "--out", str(tmp_path / "m")])
    assert out.exit_code == 3 and "Mapillary refused the access token" in out.output and "MLY|wrong|1" not in out.output
    assert np.isfinite(box.min_x)


def test_since_is_sent_as_each_api_names_it(server, sleeps, street, template, tmp_path, monkeypatch):
    api = AmsterdamAPI(server, template, street["panos"])
    fetch_panoramas("amsterdam", _around(street["panos"]), tmp_path / "a", base_url=api.url, since="2020-01-31",
                    policy=FAST, sleep=sleeps.append)
    first = server.hits("/panorama/panoramas/")[0]
    assert first.query["timestamp_after"] == "2020-01-31" and first.headers["accept"] == "application/json"
    mly = MapillaryAPI(server, TOKEN, _mly_images(street))
    fetch_panoramas("mapillary", _around(street["panos"]), tmp_path / "m", base_url=mly.base_url, token=TOKEN,
                    since="2021-05-01", policy=FAST, sleep=sleeps.append)
    assert server.hits("/images")[0].query["start_captured_at"] == "2021-05-01T00:00:00Z"
    monkeypatch.setenv("FACADEX_AMSTERDAM_URL", api.url)  # never the public API, even if the check failed
    out = CliRunner().invoke(cli, ["fetch", "panoramas", "--source", "amsterdam", "--bbox", "4.9,52.3,4.91,52.31",
                                   "--since", "last year", "--out", str(tmp_path / "x")])
    assert out.exit_code == 2 and "give a date as YYYY-MM-DD" in out.output
