"""End to end on real City of Amsterdam panoramas (../shared/data/amsterdam; docs/amsterdam.md).

* **Kattenburg** — the 3D Amsterdam LoD2 building 0363100012143961 with panoramas 000063
  (west façade, ~11 m) and 000149 (south façade, ~11 m). No façade of this building is
  seen by both (each stands behind the other's façade), so the cross-view agreement is
  measured on the west façade between 000063 and 000215 (68 m to the north-west, taken in
  with ``max_distance_m=80``).
* **Far panoramas** — 000215 (68 m) and 001622 (the Dam, 2.2 km) are rejected by view
  selection at the default 60 m.
* **Dam** — LOD1 blocks built from ``facade_outlines.json`` and panorama 001622, 86–97 m
  from the Royal Palace front.

Where the table has an ellipsoidal height but no geoid grid is installed, the camera
elevation is given as ``camera_z_m = h − 43.4 m`` (the NLGEO2018 quasi-geoid height in
Amsterdam, an assumption good to a few decimetres). The others get local ground + 2.5 m.

Counts of openings that are really there were made by eye on the rectified façades
(docs/amsterdam.md); the bands around them apply to the shipped detector. The classical
fallback is far below them, so with it (before the shipped model exists) only the
pipeline's geometry and bookkeeping are checked.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np
import pytest

from facadex.citymodel.blocks import blocks_from_outlines
from facadex.citymodel.facades import extract_facades
from facadex.citymodel.reader import load_city_model
from facadex.citymodel.validate import validate
from facadex.detect.onnx_backend import DEFAULT_MODEL
from facadex.evaluate.agreement import cross_view_agreement
from facadex.pipeline.job import ReconstructOptions, opening_from_dict, prepare_job
from facadex.pipeline.run import reconstruct
from facadex.pipeline.store import ResultStore

P063 = "TMX7316010203-000724_pano_0000_000063"
P149 = "TMX7316010203-000724_pano_0000_000149"
P215 = "TMX7316010203-000724_pano_0000_000215"
P1622 = "TMX7316010203-000716_pano_0000_001622"
KATTENBURG = "NL.IMBAG.Pand.0363100012143961"
GEOID_HEIGHT_M = 43.4  # NLGEO2018 in Amsterdam, approximately (NAP = h_ellipsoidal − N)
#: The detector of every run: the shipped model when it is in the package, else the classical
#: fallback; ``FACADEX_AMSTERDAM_DETECTOR=onnx:PATH`` tries a candidate model on this data.
DETECTOR = os.environ.get("FACADEX_AMSTERDAM_DETECTOR") or ("default" if DEFAULT_MODEL.is_file() else "classical")
LEARNED = DETECTOR != "classical"

# openings really there, counted by eye on the rectified façades (docs/amsterdam.md), as a
# range where what counts is a matter of definition
TRUTH = {
    # 7 windows (right column) + shop window + entrance (+ 1–2 doors in it) = 10; with the
    # 2 × 7 loggias (recessed balconies: the wall plane is open, the glazing set back) 24
    "west": (10, 24),
    # 8 × 7 windows + first-floor bay window + 2 glazed fronts + 3 ground-floor doors/gates
    "south": (62, 62),
}
BAND = (0.6, 1.3)  # accepted count / truth with the shipped detector
DAM_TRUTH = 35  # each front part of the palace: 7 window columns × 5 rows (attic, tall, small, tall, ground)
DAM_BAND = (0.6, 1.6)  # more room above: pedestrians, umbrellas and a van stand in front of it


def amsterdam(shared_data) -> Path:
    d = shared_data / "amsterdam"
    if not (d / "kattenburg_0363100012143961.city.json").is_file():
        pytest.skip(f"no Kattenburg model in {d}")
    return d


def write_table(src: Path, dst: Path, ids, *, camera_z: bool = False) -> Path:
    """Rows of ``src`` for ``ids``; with ``camera_z``, camera_z_m = h_ellipsoidal − N."""
    with open(src, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["pano_id"] in set(ids)]
    assert {r["pano_id"] for r in rows} == set(ids)
    fields = list(rows[0])
    if camera_z:
        fields.append("camera_z_m")
        for r in rows:
            h = r["h_ellipsoidal_m"]
            r["camera_z_m"] = f"{float(h) - GEOID_HEIGHT_M:.3f}" if h else ""
    with open(dst, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    return dst


def facade_rows(out, building_id) -> list[dict]:
    oc = ResultStore(out.work_dir / "results").get(building_id)
    assert oc is not None, f"no stored result for {building_id}"
    return oc.payload["facades"]


def horizontal_normal(f) -> np.ndarray:
    n = f.normal_at(np.array([0.5 * sum(f.u_range)]))[0][:2]
    return n / np.linalg.norm(n)


def polygon_area(p) -> float:
    p = np.asarray(p, float)
    return 0.5 * abs(np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(p[:, 1], np.roll(p[:, 0], -1)))


def by_panorama(rows, pano) -> dict:
    """The largest done façade whose (only) view is ``pano``."""
    cands = [r for r in rows if r["status"] == "done" and [v["panorama_id"] for v in r["views"]] == [pano]]
    assert cands, f"no façade done with {pano} alone"
    return max(cands, key=lambda r: r["area_m2"])


# ----------------------------------------------------------------------------- runs


def run_kattenburg(d: Path, tmp: Path, detector: str = DETECTOR):
    """000063 + 000149 on the Kattenburg building, with a report."""
    table = write_table(d / "panoramas.csv", tmp / "panoramas.csv", [P063, P149])
    out = reconstruct(d / "kattenburg_0363100012143961.city.json", table, tmp / "out.city.json", images_dir=d,
                      options=ReconstructOptions(detector=detector), report_dir=tmp / "report", workers=1)
    model = load_city_model(d / "kattenburg_0363100012143961.city.json")
    facades = {f.facade_id: f for f in extract_facades(model)}
    return out, facade_rows(out, KATTENBURG), facades


def run_kattenburg_215(d: Path, tmp: Path, detector: str = DETECTOR):
    """000215 alone (68 m away: max_distance_m=80), one view per façade."""
    table = write_table(d / "panoramas.csv", tmp / "p215.csv", [P215], camera_z=True)
    out = reconstruct(d / "kattenburg_0363100012143961.city.json", table, tmp / "out.city.json", images_dir=d,
                      options=ReconstructOptions(detector=detector, max_distance_m=80.0, max_views=1), workers=1)
    return out, facade_rows(out, KATTENBURG)


def run_dam(d: Path, tmp: Path, detector: str = DETECTOR):
    """001622 against LOD1 blocks of the Royal Palace and Madame Tussauds (max_distance_m=100)."""
    outlines = json.loads((d / "facade_outlines.json").read_text())
    blocks = blocks_from_outlines(outlines, ground_z=1.0, buildings=["paleis", "tussauds"])
    model_path = tmp / "dam_blocks.city.json"
    model_path.write_text(json.dumps(blocks))
    table = write_table(d / "panoramas.csv", tmp / "p1622.csv", [P1622], camera_z=True)
    out = reconstruct(model_path, table, tmp / "out.city.json", images_dir=d,
                      options=ReconstructOptions(detector=detector, max_distance_m=100.0), report_dir=tmp / "report",
                      workers=1)
    facades = {f.facade_id: f for f in extract_facades(load_city_model(model_path))}
    return out, facade_rows(out, "paleis"), facades, model_path, table


def west_agreement(kattenburg_run, run_215):
    """Cross-view agreement on the west façade: 000063 vs 000215, inside the façade outline."""
    _, rows, facades = kattenburg_run
    west = by_panorama(rows, P063)
    far = {r["facade_id"]: r for r in run_215[1]}[west["facade_id"]]
    a = [opening_from_dict(west["facade_id"], o) for o in west["openings"]]
    b = [opening_from_dict(west["facade_id"], o) for o in far.get("openings", [])]
    f = facades[west["facade_id"]]
    return cross_view_agreement(a, b, region_uv=f.polygon_uv, facade_id=f.facade_id, view_a=P063, view_b=P215)


@pytest.fixture(scope="module")
def kattenburg(shared_data, tmp_path_factory):
    return run_kattenburg(amsterdam(shared_data), tmp_path_factory.mktemp("kattenburg"))


@pytest.fixture(scope="module")
def kattenburg_215(shared_data, tmp_path_factory):
    return run_kattenburg_215(amsterdam(shared_data), tmp_path_factory.mktemp("kattenburg215"))


@pytest.fixture(scope="module")
def dam(shared_data, tmp_path_factory):
    return run_dam(amsterdam(shared_data), tmp_path_factory.mktemp("dam"))


# ----------------------------------------------------------------------------- Kattenburg


def test_kattenburg_views_are_the_facades_each_panorama_faces(kattenburg):
    out, rows, facades = kattenburg
    assert out.summary["batch"]["counts"] == {"done": 1, "skipped": 0, "failed": 0}
    west, south = by_panorama(rows, P063), by_panorama(rows, P149)
    # the west façade (normal to the west-north-west) and the south one (to the south-south-west)
    nw, ns = horizontal_normal(facades[west["facade_id"]]), horizontal_normal(facades[south["facade_id"]])
    assert np.degrees(np.arctan2(nw[0], nw[1])) % 360 == pytest.approx(286, abs=10)
    assert np.degrees(np.arctan2(ns[0], ns[1])) % 360 == pytest.approx(200, abs=10)
    assert west["area_m2"] == pytest.approx(343.6, rel=0.03) and south["area_m2"] == pytest.approx(305.5, rel=0.03)
    for r, (d_lo, d_hi) in ((west, (10.0, 12.5)), (south, (9.5, 12.0))):
        (v,) = r["views"]
        assert d_lo <= v["distance_m"] <= d_hi
        assert 40.0 <= v["angle_deg"] <= 60.0
        assert v["visible_fraction"] >= 0.85
    # the two big façades facing north and east are behind both cameras
    behind = [r for r in rows if r["status"] == "skipped" and r["area_m2"] > 200]
    assert len(behind) == 2 and all(r["reason"] == "behind" for r in behind)


def test_kattenburg_openings_frds_and_sizes(kattenburg):
    out, rows, facades = kattenburg
    done = [r for r in rows if r["status"] == "done"]
    for r in done:
        f = facades[r["facade_id"]]
        for v in r["views"]:
            assert v["frds"] is None if v["n_detections"] == 0 else 0.0 <= v["frds"] <= 1.0
        (u0, u1), (v0, v1) = f.u_range, f.v_range
        for o in r["openings"]:
            p = np.asarray(o["polygon_uv"])
            assert np.all(p[:, 0] >= u0 - 0.01) and np.all(p[:, 0] <= u1 + 0.01)
            assert np.all(p[:, 1] >= v0 - 0.01) and np.all(p[:, 1] <= v1 + 0.01)
            assert 0.05 <= polygon_area(p) <= 40.0  # no opening of a house wall is smaller or larger
        wwr = sum(polygon_area(o["polygon_uv"]) for o in r["openings"] if o["kind"] == "window") / r["area_m2"]
        assert r["wwr"] == pytest.approx(wwr, abs=1e-3)
    for r in (by_panorama(rows, P063), by_panorama(rows, P149)):
        assert len(r["openings"]) >= 3
        assert 0.0 < r["wwr"] < 0.6
    c = out.summary["counts"]
    assert c["openings"] == sum(len(r["openings"]) for r in done) == c["windows"] + c["doors"]


@pytest.mark.skipif(not LEARNED, reason="count bands hold for the shipped detector; the classical fallback "
                    "finds a fraction of the openings (docs/amsterdam.md)")
def test_kattenburg_counts_near_what_is_there(kattenburg):
    _, rows, _ = kattenburg
    for name, pano in (("west", P063), ("south", P149)):
        n = len(by_panorama(rows, pano)["openings"])
        lo, hi = TRUTH[name]
        assert BAND[0] * lo <= n <= BAND[1] * hi, (name, n, TRUTH[name])


def test_kattenburg_report_and_rectified_sizes(kattenburg):
    out, rows, facades = kattenburg
    from PIL import Image

    report = Path(out.report).parent if Path(out.report).suffix else Path(out.report)
    html = (report / "index.html").read_text()
    for r in (by_panorama(rows, P063), by_panorama(rows, P149)):
        (v,) = r["views"]
        assert v["image_rectified"] in html
        w, h = Image.open(report / v["image_rectified"]).size
        f = facades[r["facade_id"]]
        # 20 px per metre of wall (the report may shrink large pictures, never distort them)
        (u0, u1), (v0, v1) = f.u_range, f.v_range
        assert w / h == pytest.approx((u1 - u0) / (v1 - v0), rel=0.03)
        assert h <= (v1 - v0) * 20 + 2


def test_kattenburg_output_is_valid_cityjson(kattenburg):
    out, _, _ = kattenburg
    errors = validate(out.city_model)
    assert errors == [], [str(e) for e in errors[:10]]


def test_kattenburg_summary_timings(kattenburg):
    out, _, _ = kattenburg
    s = json.loads(out.summary_json.read_text())
    stages = s["stage_seconds_total"]
    assert {"decode", "rectify", "detect", "regularise"} <= set(stages)
    assert all(0.0 <= t < 60.0 for t in stages.values())
    assert 0.0 < s["seconds"]["total"] < 120.0


# ----------------------------------------------------------------------------- far panoramas


def test_far_panoramas_are_rejected_by_view_selection(shared_data, tmp_path):
    d = amsterdam(shared_data)
    model = load_city_model(d / "kattenburg_0363100012143961.city.json")
    from facadex.panorama.metadata import read_panorama_table

    every = read_panorama_table(write_table(d / "panoramas.csv", tmp_path / "all.csv", [P063, P149, P215, P1622],
                                            camera_z=True), images_dir=d)
    job = prepare_job(model, every, ReconstructOptions(detector="classical"))
    used = {c.image_id for views in job.views.values() for c in views}
    assert used == {P063, P149}
    far = read_panorama_table(write_table(d / "panoramas.csv", tmp_path / "far.csv", [P215, P1622], camera_z=True),
                              images_dir=d)
    job = prepare_job(model, far, ReconstructOptions(detector="classical"))
    assert job.views == {}
    assert set(job.rejections.values()) == {"no panorama within 60 m"}
    assert len(job.rejections) == len(job.facades)


def test_shipped_table_as_it_is(shared_data):
    """Without a geoid grid the far panoramas have no elevation: left out with a note."""
    d = amsterdam(shared_data)
    from facadex.panorama.metadata import read_panorama_table

    model = load_city_model(d / "kattenburg_0363100012143961.city.json")
    job = prepare_job(model, read_panorama_table(d / "panoramas.csv", images_dir=d), ReconstructOptions(detector="classical"))
    assert set(job.panoramas) == {P063, P149}
    assert {c.image_id for views in job.views.values() for c in views} == {P063, P149}
    notes = " ".join(job.notes)
    assert P215 in notes and P1622 in notes


def test_a_far_camera_without_elevation_is_placed_and_its_height_searched(shared_data):
    """With the reach widened to 80 m, 000215 (68 m from the west façade, no camera_z_m, no
    geoid) stands on that building's ground at the assumed height, and the pose fit searches
    its height; every panorama in use has a note saying whether its fit was accepted and why."""
    d = amsterdam(shared_data)
    from facadex.panorama.metadata import read_panorama_table

    model = load_city_model(d / "kattenburg_0363100012143961.city.json")
    job = prepare_job(model, read_panorama_table(d / "panoramas.csv", images_dir=d),
                      ReconstructOptions(detector="classical", max_distance_m=80.0))
    assert P215 in job.panoramas and job.panoramas[P215].z_source == "ground+height"
    assert 3.0 < job.panoramas[P215].position[2] + model.origin[2] < 4.0  # 1.0 m NAP ground + 2.5 m, as given
    used = {c.image_id for views in job.views.values() for c in views}
    assert P215 in used
    for pid in used:
        (note,) = [n for n in job.notes if n.startswith(f"pose of {pid} ")]
        assert "height searched" in note and ("accepted:" in note or "refused (" in note), note
        assert "held-out edges" in note
    assert set(job.pose_residual_px) == used and all(0.0 < r < 10.0 for r in job.pose_residual_px.values())


# ----------------------------------------------------------------------------- cross-view agreement


def test_cross_view_agreement_on_the_west_facade(kattenburg, kattenburg_215):
    _, rows, facades = kattenburg
    _, rows215 = kattenburg_215
    west = by_panorama(rows, P063)
    far = {r["facade_id"]: r for r in rows215}[west["facade_id"]]
    assert far["status"] == "done"
    (v,) = far["views"]
    assert v["panorama_id"] == P215 and 66.0 <= v["distance_m"] <= 70.0 and 50.0 <= v["angle_deg"] <= 66.0
    s = west_agreement(kattenburg, kattenburg_215)
    assert (s.n_a, s.n_b) == (len(west["openings"]), len(far["openings"]))
    for x in (s.mask_iou, s.f1, s.precision, s.recall):
        assert 0.0 <= x <= 1.0
    assert s.area_a_m2 == pytest.approx(west["wwr"] * west["area_m2"], rel=0.1, abs=0.5)
    f = facades[west["facade_id"]]
    a = [opening_from_dict(f.facade_id, o) for o in west["openings"]]
    errors = validate(kattenburg_215[0].city_model)
    assert errors == [], [str(e) for e in errors[:10]]
    # a view agrees with itself
    same = cross_view_agreement(a, a, region_uv=f.polygon_uv)
    assert same.mask_iou == pytest.approx(1.0) and same.f1 == pytest.approx(1.0)


# ----------------------------------------------------------------------------- the Dam


def test_dam_out_of_reach_at_the_default_distance(dam, shared_data):
    _, _, facades, model_path, table_path = dam
    from facadex.panorama.metadata import read_panorama_table

    d = amsterdam(shared_data)
    job = prepare_job(load_city_model(model_path), read_panorama_table(table_path, images_dir=d),
                      ReconstructOptions(detector="classical"))
    palace = [fid for fid in job.facades if fid.startswith("paleis/")]
    assert palace and all(job.rejections[fid] == "no panorama within 60 m" for fid in palace)


def test_dam_royal_palace_front_is_seen(dam):
    out, rows, facades, _, _ = dam
    done = [r for r in rows if r["status"] == "done"]
    # the three parts of the front facing the Dam: north wing, stair block, south wing
    assert len(done) == 3
    for r in done:
        n = horizontal_normal(facades[r["facade_id"]])
        assert n[0] > 0.99  # facing east, onto the Dam
        (v,) = r["views"]
        assert v["panorama_id"] == P1622
        assert 84.0 <= v["distance_m"] <= 98.0 and v["angle_deg"] <= 35.0
        assert v["visible_fraction"] >= 0.9
        assert v["frds"] is None if v["n_detections"] == 0 else 0.0 <= v["frds"] <= 1.0
        assert len(r["openings"]) >= 5
    errors = validate(out.city_model)
    assert errors == [], [str(e) for e in errors[:10]]


@pytest.mark.skipif(not LEARNED, reason="count bands hold for the shipped detector")
def test_dam_counts_near_what_is_there(dam):
    _, rows, _, _, _ = dam
    for r in rows:
        if r["status"] == "done":
            n = len(r["openings"])
            assert DAM_BAND[0] * DAM_TRUTH <= n <= DAM_BAND[1] * DAM_TRUTH, (r["facade_id"], n)


# ----------------------------------------------------------------------------- the figures


def _facade_table(rows, facades, only_done: bool = False) -> list[str]:
    lines = ["| façade | normal | area m² | status | panorama | distance m | angle ° | visible | FRDS | windows | doors | WWR |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if only_done and r["status"] != "done":
            continue
        n = horizontal_normal(facades[r["facade_id"]])
        az = f"{np.degrees(np.arctan2(n[0], n[1])) % 360:.0f}°"
        if r["status"] != "done":
            lines.append(f"| {r['facade_id']} | {az} | {r['area_m2']:.0f} | {r['reason']} | | | | | | | | |")
            continue
        for k, v in enumerate(r["views"]):
            tail = f"{r['n_windows']} | {r['n_doors']} | {r['wwr']:.3f}" if k == 0 else " | | "
            frds = "–" if v["frds"] is None else f"{v['frds']:.3f}"
            lines.append(f"| {r['facade_id']} | {az} | {r['area_m2']:.0f} | done | {v['panorama_id'][-6:]} | "
                         f"{v['distance_m']:.1f} | {v['angle_deg']:.1f} | {v['visible_fraction']:.2f} | {frds} | {tail} |")
    return lines


def _timings(out) -> str:
    s = out.summary
    st = ", ".join(f"{k} {v:.2f}" for k, v in s["stage_seconds_total"].items())
    return f"total {s['seconds']['total']:.1f} s (prepare {s['seconds']['prepare']:.2f} s; stages: {st})"


def main(argv=None) -> None:
    """Print the figures of docs/amsterdam.md: ``python -m tests.pipeline.test_amsterdam_e2e``."""
    import argparse
    import tempfile

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("--detector", default=DETECTOR)
    ap.add_argument("--out", default=None, help="keep the outputs (and the reports) in this folder")
    args = ap.parse_args(argv)
    root = Path(os.environ.get("FACADEX_DATA", Path(__file__).resolve().parents[2].parent / "shared" / "data"))
    d = root / "amsterdam"
    base = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="facadex-amsterdam-"))
    for sub in ("kattenburg", "kattenburg215", "dam"):
        (base / sub).mkdir(parents=True, exist_ok=True)
    print(f"detector: {args.detector}; outputs in {base}\n")
    k = run_kattenburg(d, base / "kattenburg", args.detector)
    print("## Kattenburg, panoramas 000063 + 000149\n")
    print("\n".join(_facade_table(k[1], k[2])))
    print(f"\nvalidate: {len(validate(k[0].city_model))} errors; {_timings(k[0])}\n")
    k215 = run_kattenburg_215(d, base / "kattenburg215", args.detector)
    print("## Kattenburg, panorama 000215 alone (max distance 80 m)\n")
    print("\n".join(_facade_table(k215[1], k[2], only_done=True)))
    print(f"\nvalidate: {len(validate(k215[0].city_model))} errors; {_timings(k215[0])}\n")
    s = west_agreement(k, k215)
    print(f"agreement on {s.facade_id} ({s.view_a[-6:]} vs {s.view_b[-6:]}): n {s.n_a} vs {s.n_b}, "
          f"mask IoU {s.mask_iou:.3f}, F1@0.5 {s.f1:.3f} (P {s.precision:.3f}, R {s.recall:.3f}, "
          f"mean IoU {s.mean_iou:.3f}), opening area {s.area_a_m2:.1f} vs {s.area_b_m2:.1f} m²\n")
    dm = run_dam(d, base / "dam", args.detector)
    print("## Dam, panorama 001622 against LOD1 blocks (max distance 100 m)\n")
    print("\n".join(_facade_table(dm[1], dm[2])))
    print(f"\nvalidate: {len(validate(dm[0].city_model))} errors; {_timings(dm[0])}")


if __name__ == "__main__":
    main()
