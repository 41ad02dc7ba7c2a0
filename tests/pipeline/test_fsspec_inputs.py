"""A run whose city model, panorama table and panoramas are fsspec URLs (``file://``, as
object storage would be read) gives the outputs of the same run on the local paths."""

from __future__ import annotations

import csv
import io

import pytest

from facadex.pipeline.job import ReconstructOptions
from facadex.pipeline.run import reconstruct

pytest.importorskip("fsspec")


def test_a_run_on_urls_is_the_run_on_local_paths(street, tmp_path):
    rows = list(csv.DictReader(io.StringIO(street.panoramas.read_text())))
    for r in rows:  # the images named by URL, the table itself read through a URL too
        r["image_path"] = (street.panoramas.parent / r["image_path"]).resolve().as_uri()
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    table = tmp_path / "table" / "panoramas.csv"
    table.parent.mkdir()
    table.write_text(buf.getvalue())
    options = ReconstructOptions(detector="classical", refine_pose=False)  # the oracle reads labels by local path
    # file:// URLs are this machine's files: held to the images folder, as paths are
    there = reconstruct(street.city_model.resolve().as_uri(), table.as_uri(), tmp_path / "url" / "out.city.json",
                        options=options, resume=False, images_dir=street.panoramas.parent)
    here = reconstruct(street.city_model, street.panoramas, tmp_path / "local" / "out.city.json",
                       options=options, resume=False)
    assert here.summary["counts"]["buildings_done"] == 4 and here.summary["counts"]["openings"] >= 10
    assert there.summary["counts"] == here.summary["counts"]
    assert there.openings_csv.read_bytes() == here.openings_csv.read_bytes()
    assert there.city_model.read_bytes() == here.city_model.read_bytes()
