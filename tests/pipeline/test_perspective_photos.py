"""Perspective photos through reconstruct: a street seen in photos scores like the same street in panoramas.

One rendering per camera position serves both inputs (:func:`write_street_views`): the
panorama table (canonical columns) and a photo table in Mapillary's field names, several
photos per position, each aimed at a façade, with barrel distortion. The two runs differ
only in the camera.
"""

import csv
import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

from facadex.apps.photo_inputs import write_street_views
from facadex.citymodel.reader import load_city_model
from facadex.evaluate.metrics import evaluate_files
from facadex.geometry.perspective import RadialIntrinsics
from facadex.panorama.metadata import read_panorama_table
from facadex.pipeline.job import ReconstructOptions, prepare_job
from facadex.pipeline.run import reconstruct
from facadex.synthetic.street import make_street

# 0.5 × 704 px = 352 px per radian at the photo's centre; a 2048 px panorama has 326
PHOTO = RadialIntrinsics(0.5, 704, 528, k1=-0.05, k2=0.005)


@pytest.fixture(scope="module")
def views(tmp_path_factory):
    return write_street_views(make_street(5, 3, kind="mixed"), tmp_path_factory.mktemp("views"), width=2048,
                              intrinsics=PHOTO, seed=3)


def _scores(views, table, out, detector):
    run = reconstruct(views.city_model, table, out, options=ReconstructOptions(detector=detector), resume=False)
    return evaluate_files(views.truth, run.city_model).overall.as_dict(), run


def test_the_photo_table_reads_as_photos_and_selects_photo_views(views):
    table = read_panorama_table(views.photos)
    assert len(table) == views.n_photos >= 2 * views.n_panoramas  # several photos per position
    assert all(r.camera_type == "perspective" and r.intrinsics == PHOTO for r in table)
    job = prepare_job(load_city_model(views.city_model), table, ReconstructOptions(detector="oracle"))
    assert not any("left out" in n for n in job.notes)  # 704 × 528 images are not refused as "not 2:1"
    chosen = [c for cands in job.views.values() for c in cands]
    # the pose step fits every photo in use (exact poses here: few or no corrections accepted)
    (pose,) = [n for n in job.notes if n.startswith("pose refined for")]
    k, n = (int(x) for x in re.match(r"pose refined for (\d+) of (\d+) ", pose).groups())
    assert 0 <= k <= n and n >= len({c.image_id for c in chosen}) // 2 and not any("not refined" in x for x in job.notes)
    assert chosen and all(job.panoramas[c.image_id].is_perspective for c in chosen)
    # the pinhole resolution: 10-30 m away at 352 px/rad is 0.03-0.09 m per pixel head-on,
    # up to 1 / cos 70° = 2.9 times coarser across at the most oblique views chosen
    assert all(0.02 <= c.m_per_px <= 0.25 for c in chosen)
    # several photos of a position count as one viewpoint: at most max_views (2) per façade
    for cands in job.views.values():
        assert len({job.panoramas[c.image_id].position.round(2).tobytes() for c in cands}) <= 2


def test_a_photo_of_another_shape_than_its_parameters_is_left_out(views, tmp_path):
    rows = list(csv.DictReader(views.photos.open()))
    rows[0]["width"], rows[0]["height"] = "800", "800"
    for r in rows:
        r["image_path"] = str(views.photos.parent / r["image_path"])
    path = tmp_path / "photos.json"
    path.write_text(json.dumps(rows))
    job = prepare_job(load_city_model(views.city_model), read_panorama_table(path, images_dir=views.photos.parent), ReconstructOptions())
    bad = [n for n in job.notes if "left out" in n]
    assert len(bad) == 1 and rows[0]["id"] in bad[0] and "aspect ratio" in bad[0]


@pytest.mark.parametrize("detector", ["oracle", "default"])
def test_photos_score_within_a_tenth_of_panoramas_of_the_same_street(views, tmp_path, detector):
    pano, _ = _scores(views, views.panoramas, tmp_path / "pano.city.json", detector)
    photo, run = _scores(views, views.photos, tmp_path / "photo.city.json", detector)
    assert 0.75 <= pano["f1"] <= 1.0 and 0.75 <= photo["f1"] <= 1.0
    assert abs(photo["f1"] - pano["f1"]) <= 0.10
    assert 0.0 < photo["corner_error_median_m"] <= 0.08
    used = {v["panorama_id"] for b in run.summary["buildings"] for f in b["facades"] for v in f.get("views") or []}
    assert used and all("_photo" in u for u in used)


def test_photos_and_panoramas_of_one_facade_fuse(views, tmp_path):
    rows = []
    for table in (views.panoramas, views.photos):
        for r in csv.DictReader(table.open()):
            rows.append({"image_id": r.get("image_id") or r["id"], "image_path": str(table.parent / r["image_path"]),
                         "lat": r["lat"], "lon": r["lon"],
                         "heading_deg": r.get("heading_deg") or r["computed_compass_angle"],
                         "pitch_deg": r.get("pitch_deg") or 0.0, "camera_z_m": r["camera_z_m"],
                         "camera_type": r.get("camera_type") or "equirectangular",
                         "camera_parameters": json.loads(r["camera_parameters"]) if r.get("camera_parameters") else None,
                         "width": r.get("width"), "height": r.get("height")})
    # in the folder above both image folders: image paths may not leave the table's folder
    path = Path(os.path.commonpath([views.panoramas.parent, views.photos.parent])) / "both.json"
    path.write_text(json.dumps(rows))
    scores, run = _scores(views, path, tmp_path / "both.city.json", "oracle")
    assert 0.75 <= scores["f1"] <= 1.0
    mixed = [f for b in run.summary["buildings"] for f in b["facades"]
             if len({"_photo" in v["panorama_id"] for v in f.get("views") or []}) == 2]
    assert mixed and all(f["status"] == "done" for f in mixed)
    assert np.isfinite(scores["corner_error_median_m"]) and scores["corner_error_median_m"] <= 0.08
