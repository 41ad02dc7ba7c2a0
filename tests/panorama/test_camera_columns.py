"""Mapillary's camera fields in a panorama table: perspective and fisheye photos beside panoramas."""

import json

import numpy as np
import pytest
from PIL import Image

from facadex.errors import MetadataError
from facadex.geometry.perspective import BrownIntrinsics
from facadex.panorama.metadata import read_panorama_table
from facadex.panorama.record import PlacedPanorama

HEAD = "id,image_path,lat,lon,computed_compass_angle,camera_type,camera_parameters,width,height,camera_z_m\n"


def _write(tmp_path, body, name="t.csv"):
    p = tmp_path / name
    p.write_text(body)
    return p


def _jpeg(path, size=(640, 480), focal_35mm=None):
    exif = Image.Exif()
    if focal_35mm is not None:
        exif.get_ifd(0x8769)[0xA405] = focal_35mm
    Image.new("RGB", size, (90, 90, 90)).save(path, exif=exif)
    return path


def test_mapillary_fields_in_csv_read_as_they_are(tmp_path):
    t = read_panorama_table(_write(tmp_path, HEAD
                                   + '1,1.jpg,52.0,4.3,91.5,perspective,"[0.8, -0.12, 0.03]",4000,3000,3.0\n'
                                   + '2,2.jpg,52.0,4.3,10.0,fisheye,"[0.5,0.1]",2000,1500,3.0\n'
                                   + '3,3.jpg,52.0,4.3,0.0,spherical,,,,3.0\n'))
    a, b, c = t.records
    assert a.camera_type == "perspective" and a.heading_deg == pytest.approx(91.5)
    k = a.intrinsics
    assert (k.focal, k.k1, k.k2, k.width, k.height) == (0.8, -0.12, 0.03, 4000, 3000)
    assert b.camera_type == "fisheye" and (b.intrinsics.k1, b.intrinsics.k2) == (0.1, 0.0)
    assert c.camera_type == "spherical" and c.intrinsics is None
    assert any("2 perspective/fisheye photo(s), 1 panorama(s)" in n for n in t.notes)


def test_mapillary_json_with_a_list_and_geometry(tmp_path):
    doc = {"data": [{"id": "77", "image_path": "77.jpg", "computed_geometry": {"type": "Point", "coordinates": [4.3, 52.0]},
                     "computed_compass_angle": 200.0, "camera_type": "perspective",
                     "camera_parameters": [0.62, 0.0, 0.0], "width": 2048, "height": 1536, "camera_z_m": 2.5}]}
    t = read_panorama_table(_write(tmp_path, json.dumps(doc), "m.json"))
    (r,) = t.records
    assert r.intrinsics.focal == 0.62 and (r.intrinsics.width, r.intrinsics.height) == (2048, 1536)
    assert r.lon == 4.3 and r.heading_deg == 200.0


def test_no_camera_type_column_means_panoramas(tmp_path):
    t = read_panorama_table(_write(tmp_path, "id,image_path,lat,lon,heading\n1,1.jpg,52,4.3,0\n"))
    assert t.records[0].intrinsics is None and t.records[0].camera_type == "spherical"


@pytest.mark.parametrize("kind, params, words", [
    ("perspective", '"[0.8, -0.1, 0.0, 0.2]"', "[focal, k1, k2]"),
    ("perspective", '"[abc]"', "not a list of numbers"),
    ("perspective", '"[-0.8]"', "positive"),
    ("perspective", '"[1200, 0, 0]"', "not normalised"),
    ("brown", '"[0.8, -0.1, 0.02]"', "[fx, fy, cx, cy, k1, k2, p1, p2, k3]"),
    ("brown", '"[0.8, -0.8, 0, 0, 0, 0, 0, 0, 0]"', "positive"),
    ("brown", "", "needs camera_parameters"),
])
def test_unreadable_camera_parameters_are_refused(tmp_path, kind, params, words):
    with pytest.raises(MetadataError, match=r"row 1 \(id 1\)") as e:
        read_panorama_table(_write(tmp_path, HEAD + f"1,1.jpg,52,4.3,0,{kind},{params},4000,3000,3\n"))
    assert words in str(e.value)


def test_unknown_camera_type_is_refused(tmp_path):
    with pytest.raises(MetadataError, match="camera_type 'dual' is not read"):
        read_panorama_table(_write(tmp_path, HEAD + '1,1.jpg,52,4.3,0,dual,"[0.8]",4000,3000,3\n'))


def test_brown_photo_reads_its_nine_parameters(tmp_path):
    params = "[0.81, 0.8, 0.012, -0.004, -0.12, 0.03, 0.0005, -0.0007, 0.002]"
    t = read_panorama_table(_write(tmp_path, HEAD + f'7,7.jpg,52,4.3,40,brown,"{params}",4000,3000,3\n'))
    (rec,) = t.records
    k = rec.intrinsics
    assert isinstance(k, BrownIntrinsics) and rec.camera_type == "brown"
    assert (k.fx, k.fy, k.cx, k.cy, k.k1, k.k2, k.p1, k.p2, k.k3) == tuple(json.loads(params))
    assert (k.width, k.height) == (4000, 3000)


def test_phone_photo_focal_from_exif_and_size_from_header(tmp_path):
    _jpeg(tmp_path / "p1.jpg", (640, 480), focal_35mm=27)
    t = read_panorama_table(_write(tmp_path, "image_path,lat,lon,heading,camera_type,camera_z_m\np1.jpg,52,4.3,45,perspective,1.6\n"))
    k = t.records[0].intrinsics
    assert k.focal == pytest.approx(27 / 36) and (k.width, k.height, k.k1, k.k2) == (640, 480, 0.0, 0.0)


def test_phone_photo_without_any_focal_is_refused(tmp_path):
    _jpeg(tmp_path / "p1.jpg")
    with pytest.raises(MetadataError, match="FocalLengthIn35mmFilm"):
        read_panorama_table(_write(tmp_path, "image_path,lat,lon,heading,camera_type\np1.jpg,52,4.3,45,perspective\n"))


def test_placed_photo_camera_rescales_with_the_decoded_size(tmp_path):
    t = read_panorama_table(_write(tmp_path, HEAD + '1,1.jpg,52,4.3,90,perspective,"[0.8]",4000,3000,3\n'))
    p = PlacedPanorama(t.records[0], np.zeros(3), 90.0, "camera_z_m")
    cam = p.photo_camera(1000, 750)
    col, row, z = cam.project(np.array([[10.0, 0.0, 0.0]]))  # straight along the optical axis (east)
    assert (cam.width, cam.height) == (1000, 750)
    assert col[0] == pytest.approx(499.5) and row[0] == pytest.approx(374.5) and z[0] == pytest.approx(10.0)


def _phone_jpeg(path, lat, lon, bearing, ref="T"):
    exif = Image.Exif()
    exif.get_ifd(0x8769)[0xA405] = 26
    exif.get_ifd(0x8769)[0x9003] = "2024:05:17 14:03:21"
    gps = exif.get_ifd(0x8825)
    def dms(x):
        d = int(x)
        m = int((x - d) * 60)
        return (d, m, round(((x - d) * 60 - m) * 60, 4))
    gps.update({1: "N" if lat >= 0 else "S", 2: dms(abs(lat)), 3: "E" if lon >= 0 else "W", 4: dms(abs(lon)),
                16: ref, 17: bearing})
    Image.new("RGB", (400, 300), (80, 80, 80)).save(path, exif=exif)
    return path


def test_phone_photos_take_position_compass_and_time_from_exif(tmp_path):
    _phone_jpeg(tmp_path / "a.jpg", 52.0116, 4.3571, 123.5)
    _phone_jpeg(tmp_path / "b.jpg", 52.0117, -4.3572, 10.0, ref="M")
    t = read_panorama_table(_write(tmp_path, "image_path,lat,lon,heading,camera_type,camera_z_m\n"
                                             "a.jpg,,,,perspective,1.6\nb.jpg,52.5,,,perspective,1.6\n"))
    a, b = t.records
    assert a.lat == pytest.approx(52.0116, abs=1e-6) and a.lon == pytest.approx(4.3571, abs=1e-6)
    assert a.heading_deg == pytest.approx(123.5) and a.captured_at.startswith("2024-05-17T14:03:21")
    assert a.intrinsics.focal == pytest.approx(26 / 36) and (a.intrinsics.width, a.intrinsics.height) == (400, 300)
    assert b.lat == 52.5 and b.lon == pytest.approx(-4.3572, abs=1e-6)  # the table's value wins where it has one
    assert any("magnetic" in n for n in t.notes) and any("lat: 1 photo(s) from EXIF" in n for n in t.notes)


def test_panorama_rows_never_read_exif(tmp_path):
    _phone_jpeg(tmp_path / "a.jpg", 52.0, 4.3, 10.0)
    with pytest.raises(MetadataError, match="no position"):
        read_panorama_table(_write(tmp_path, "image_path,lat,lon,heading,camera_type\na.jpg,,,0,spherical\n"))
