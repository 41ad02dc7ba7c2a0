import json
import shutil
import subprocess

import numpy as np
import pytest

from facadex.errors import CityModelError, InputError
from facadex.viewer.assets import classic_three_script
from facadex.viewer.reportdata import read_report_index
from facadex.viewer.scene import build_scene, decode_buffer
from facadex.viewer.site import export_viewer, make_page, scene_script


def _items_of(scene, group, kind):
    _, ids = decode_buffer(scene["groups"][group][kind])
    return ids


def _area(tris):
    t = tris.astype(float)
    return 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1).sum()


def test_every_true_opening_is_one_item_with_its_area(street_scene, lod3_model):
    scene = build_scene(lod3_model)
    for kind in ("window", "door"):
        truth = [o for o in street_scene.openings if o.kind == kind]
        tris, ids = decode_buffer(scene["groups"]["lod3"][kind])
        assert len(set(ids.tolist())) == len(truth)
        assert _area(tris) == pytest.approx(sum(o.area_m2 for o in truth), rel=1e-3)
        for i in set(ids.tolist()):
            item = scene["items"][i]
            assert item["t"] == kind
            assert item["f"].startswith(scene["buildings"][item["b"]]["id"] + "/")
    # the windows sit on the façades the scene put them on
    found = {scene["items"][i]["f"] for i in set(_items_of(scene, "lod3", "window").tolist())}
    assert found == {o.facade_id for o in street_scene.openings if o.kind == "window"}


def test_lod_groups_and_bounds(street_scene, lod3_model):
    scene = build_scene(lod3_model)
    assert [b["id"] for b in scene["buildings"]] == sorted({f.building_id for f in street_scene.facades})
    assert scene["groups"]["only"] == {}
    assert set(scene["groups"]["base"]) == {"wall", "roof", "ground"}
    # the LOD2 walls and the LOD3 walls + openings cover the same wall area
    base = _area(decode_buffer(scene["groups"]["base"]["wall"])[0])
    lod3 = sum(_area(decode_buffer(scene["groups"]["lod3"][k])[0]) for k in ("wall", "window", "door"))
    assert lod3 == pytest.approx(base, rel=1e-3)
    tris = decode_buffer(scene["groups"]["base"]["roof"])[0].reshape(-1, 3)
    c = np.asarray(scene["center"])
    assert np.all(np.linalg.norm(tris - c, axis=1) <= scene["radius"] + 1e-3)


def test_model_without_openings_still_shows_its_buildings(plain_model, street_scene):
    scene = build_scene(plain_model)
    assert set(scene["groups"]["base"]) == set() and set(scene["groups"]["lod3"]) == set()
    assert set(scene["groups"]["only"]) == {"wall", "roof", "ground"}
    buildings = {scene["items"][i]["b"] for i in _items_of(scene, "only", "wall").tolist()}
    assert len(buildings) == len({f.building_id for f in street_scene.facades}) == len(scene["buildings"])


def test_not_cityjson_is_refused_clearly(tmp_path):
    bad = tmp_path / "x.json"
    bad.write_text(json.dumps({"type": "FeatureCollection", "features": []}))
    with pytest.raises(CityModelError, match="not a CityJSON document"):
        build_scene(bad)
    png = tmp_path / "y.city.json"
    png.write_bytes(b"\x89PNG\r\n")
    with pytest.raises(CityModelError, match="is not CityJSON"):
        make_page(png)


def test_report_of_another_model_is_refused(report_dir, plain_model, tmp_path):
    with pytest.raises(InputError, match="does not match .*none of its 2 buildings"):
        read_report_index(report_dir, ["X1", "X2"], model_name="other.city.json")
    with pytest.raises(InputError, match="no report.json"):
        read_report_index(tmp_path, ["X1"])
    with pytest.raises(InputError, match="does not exist"):
        read_report_index(tmp_path / "missing", ["X1"])
    # a report with a building the model lacks
    doc = json.loads((report_dir / "report.json").read_text())
    doc["buildings"].append({"building_id": "ELSEWHERE", "status": "done", "facades": []})
    (tmp_path / "report.json").write_text(json.dumps(doc))
    with pytest.raises(InputError, match="1 of its buildings are not in the model .*ELSEWHERE"):
        read_report_index(tmp_path, [b["building_id"] for b in doc["buildings"][:-1]])


def test_page_attaches_the_report(lod3_model, report_dir):
    page = make_page(lod3_model, report_dir)
    rep = page.scene["report"]
    done = [b for b in rep["buildings"].values() if b["status"] == "done"]
    assert len(done) == 1 and rep["base"] == "report/"
    views = [v for f in done[0]["facades"].values() for v in f["views"]]
    assert len(page.report_files) == 2 * len(views) > 0
    assert page.files["scene.js"].startswith(b"window.FACADEX_SCENE={")


def test_scene_script_cannot_close_a_script_tag():
    text = scene_script({"name": "</script><b>"}).decode()
    assert "</script>" not in text and json.loads(text[len("window.FACADEX_SCENE="):-2]) == {"name": "</script><b>"}


def test_export_copies_the_pictures_it_shows(lod3_model, report_dir, tmp_path):
    index = export_viewer(lod3_model, tmp_path / "out", report_dir)
    out = index.parent
    assert sorted(p.name for p in out.iterdir()) == ["index.html", "report", "scene.js", "vendor", "viewer.css", "viewer.js"]
    copied = sorted(p.relative_to(out / "report").as_posix() for p in (out / "report").rglob("*") if p.is_file())
    assert copied == sorted(make_page(lod3_model, report_dir).report_files)
    # the report's own 3D view refers to the pictures in place
    inner = (report_dir / "viewer" / "scene.js").read_text()
    assert '"base":"../"' in inner and not (report_dir / "viewer" / "report").exists()


@pytest.mark.skipif(shutil.which("node") is None, reason="node is not installed (checks the classic three.js script)")
def test_classic_three_script_defines_three_and_orbit_controls(tmp_path):
    script = tmp_path / "three.js"
    script.write_text(classic_three_script())
    probe = ("global.window = {}; require(process.argv[1]);"
             "const T = window.THREE; console.log(T.REVISION, typeof T.WebGLRenderer, typeof T.BufferGeometry,"
             " typeof window.THREE_ADDONS.OrbitControls)")
    out = subprocess.run(["node", "-e", probe, str(script)], check=False, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["170", "function", "function", "function"]
