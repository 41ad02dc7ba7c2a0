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
