import re

from facadex.pipeline.report import write_report, wwr_histogram_svg


def test_histogram_counts():
    svg = wwr_histogram_svg([0.05, 0.07, 0.55, 0.95], bins=10)
    titles = re.findall(r"<title>([^<]*)</title>", svg)
    counts = [int(t.split(": ")[1]) for t in titles]
    assert counts == [2, 0, 0, 0, 0, 1, 0, 0, 0, 1]


def test_report_page(tmp_path):
    outcomes = [
        {"building_id": "A", "status": "done", "reason": None, "payload": {"facades": [
            {"facade_id": "A/0", "status": "done", "wwr": 0.25, "n_windows": 6, "n_doors": 1,
             "views": [{"panorama_id": "p1", "distance_m": 12.0, "angle_deg": 20, "visible_fraction": 0.9,
                        "score": 0.8, "frds": 0.91, "n_detections": 7, "image_rectified": "img/A_0_p1.jpg"}]},
            {"facade_id": "A/1", "status": "skipped", "reason": "too oblique (81°)"}]}},
        {"building_id": "B", "status": "failed", "reason": "ImageError: truncated", "payload": {}},
    ]
    page = write_report(tmp_path, {"camera model": "spherical"}, outcomes).read_text()
    assert "buildings done</th><td>1" in page and "buildings failed</th><td>1" in page
    assert "windows</th><td>6" in page and "too oblique (81°)" in page
    assert 'src="img/A_0_p1.jpg"' in page and "0.910" in page
    assert "ImageError: truncated" in page


def test_histogram_axes_are_labelled_with_units():
    svg = wwr_histogram_svg([0.1, 0.2, 0.2])
    assert "window-to-wall ratio (window area / wall area, –)" in svg and "façades (count)" in svg


def test_plurals_on_the_page(tmp_path):
    outcomes = [{"building_id": "A", "status": "done", "reason": None, "payload": {"facades": [
        {"facade_id": "A/0", "status": "done", "wwr": 0.2, "n_windows": 1, "n_doors": 1, "views": []},
        {"facade_id": "A/1", "status": "done", "wwr": 0.3, "n_windows": 2, "n_doors": 0, "views": []}]}}]
    page = write_report(tmp_path, {}, outcomes).read_text()
    assert "1 window, 1 door, WWR 0.200" in page and "2 windows, 0 doors, WWR 0.300" in page
    assert "1 doors" not in page and "1 windows" not in page


def test_one_colour_legend_names_every_drawing_colour(tmp_path):
    from facadex.pipeline.drawing import COLOURS, LEGEND

    page = write_report(tmp_path, {}, []).read_text()
    assert page.count('class="legend"') == 1  # no map without a tile map: the pictures' legend only
    for rgb in COLOURS.values():
        assert f"rgb{rgb}" in page
    assert len(LEGEND) == len(COLOURS) + 1  # + the dimmed (hidden) pixels


def test_output_files_are_named_and_report_json_matches(tmp_path):
    import json

    outcomes = [{"building_id": "A", "status": "done", "reason": None, "payload": {"facades": [
        {"facade_id": "A/0", "status": "done", "wwr": 0.25, "n_windows": 6, "n_doors": 1, "area_m2": 40.0,
         "views": [{"panorama_id": "p1", "image_rectified": "img/a.jpg", "image_panorama": "img/b.jpg"}],
         "openings": [{"kind": "window"}]}]}},
                {"building_id": "B", "status": "skipped", "reason": "no usable view", "payload": {"facades": []}}]
    page = write_report(tmp_path, {}, outcomes, files={"LOD3 model": "t.city.json",
                                                       "openings table": "t.openings.csv"}).read_text()
    assert "LOD3 model</th><td>t.city.json" in page and "openings table</th><td>t.openings.csv" in page
    assert "openings file" not in page
    doc = json.loads((tmp_path / "report.json").read_text())
    assert doc["format"] == "facadex-report" and [b["building_id"] for b in doc["buildings"]] == ["A", "B"]
    f = doc["buildings"][0]["facades"][0]
    assert f["views"][0]["image_rectified"] == "img/a.jpg" and f["n_doors"] == 1 and "openings" not in f
    assert doc["buildings"][1]["reason"] == "no usable view"


def test_tile_map_colours_footprints_and_draws_view_lines():
    import numpy as np

    from facadex.pipeline.report import STATUS_FILL, TileMap, tile_map_svg, wwr_colour

    square = np.array([[0, 0], [10, 0], [10, 10], [0, 10.]])
    tile = TileMap({"A": [square], "B": [square + [30, 0]], "C": [square + [60, 0]]},
                   {"p1": np.array([15.0, -10.0]), "p2": np.array([45.0, -10.0])},
                   {"A/0": np.array([5.0, 0.0])}, origin=np.array([120000.0, 486000.0]), crs="EPSG:7415")
    outcomes = [{"building_id": "A", "status": "done", "payload": {"facades": [
        {"facade_id": "A/0", "status": "done", "wwr": 0.3, "area_m2": 50.0,
         "views": [{"panorama_id": "p1"}, {"panorama_id": "p2"}]}]}},
                {"building_id": "B", "status": "skipped", "payload": {}},
                {"building_id": "C", "status": "failed", "payload": {}}]
    svg = tile_map_svg(tile, outcomes)
    assert svg.count("<path") == 3 and svg.count("<circle") == 2 and svg.count("<line") == 2 + 2  # 2 views + 2 axes
    assert f'fill="{wwr_colour(0.3)}"' in svg and f'fill="{STATUS_FILL["skipped"]}"' in svg
    assert f'fill="{STATUS_FILL["failed"]}" stroke="#c00"' in svg
    assert "easting (m, EPSG:7415)" in svg and "northing (m, EPSG:7415)" in svg
    assert ">120000<" in svg and ">486000<" in svg  # ticks in model-CRS metres
    assert 'href="#A"' in svg


def test_each_building_links_to_its_3d_view(tmp_path):
    from facadex.citymodel.lod3 import write_lod3
    from facadex.synthetic.street import make_street

    scene = make_street(3, 1, kind="modern")
    model = write_lod3(scene.model, [], [], tmp_path / "m.city.json")
    bid = scene.facades[0].building_id
    outcomes = [{"building_id": bid, "status": "skipped", "reason": "no usable view", "payload": {"facades": []}}]
    page = write_report(tmp_path / "r", {}, outcomes, model_path=model).read_text()
    assert f'href="viewer/index.html#building={bid}"' in page
    assert (tmp_path / "r" / "viewer" / "index.html").is_file() and (tmp_path / "r" / "viewer" / "scene.js").is_file()
