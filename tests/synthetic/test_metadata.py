"""The canonical metadata table written for rendered panoramas."""

from __future__ import annotations

import csv

import numpy as np
import pyproj
import pytest

from facadex.synthetic.render import METADATA_COLUMNS, RenderedPanorama, make_metadata_table, render_panorama
from facadex.synthetic.street import make_street


def _fake(scene, n):
    rng = np.random.default_rng(0)
    out = []
    for i in range(n):
        p = scene.cameras[i % len(scene.cameras)].position + rng.normal(0, 3, 3)
        z = np.zeros((2, 4), np.int32)
        out.append(RenderedPanorama(np.zeros((2, 4, 3), np.uint8), z, z.astype(np.uint8), z.astype(np.float32), p,
                                    float(rng.uniform(0, 360)), 0.0, 0.0, f"img{i:03d}"))
    return out


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_positions_and_headings_round_trip(tmp_path):
    scene = make_street(1, 4, "canal")
    renders = _fake(scene, 5)
    path = make_metadata_table(scene, renders, tmp_path / "panos.csv", write_images=False)
    rows = _rows(path)
    assert tuple(rows[0]) == METADATA_COLUMNS
    back = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:28992", always_xy=True)
    for r, row in zip(renders, rows):
        x, y = back.transform(float(row["lon"]), float(row["lat"]))
        world = scene.model.origin + r.position
        assert x == pytest.approx(world[0], abs=1e-3) and y == pytest.approx(world[1], abs=1e-3)
        assert float(row["camera_z_m"]) == pytest.approx(world[2], abs=1e-4)
        # compass heading + meridian convergence = grid heading (≈ 0.3–0.4° in Amsterdam)
        gamma = float(row["heading_deg"]) - r.heading_deg
        gamma = (gamma + 180) % 360 - 180
        assert -0.5 < gamma < -0.2
        assert row["source"] == "facadex-synthetic"
    assert rows[0]["captured_at"] < rows[1]["captured_at"]


def test_injected_errors_have_the_requested_spread(tmp_path):
    scene = make_street(1, 4, "modern")
    renders = _fake(scene, 400)
    clean = _rows(make_metadata_table(scene, renders, tmp_path / "a.csv", write_images=False))
    noisy = _rows(make_metadata_table(scene, renders, tmp_path / "b.csv", write_images=False, gps_sigma_m=1.0,
                                      heading_sigma_deg=2.0, height_sigma_m=0.5, seed=3))
    fwd = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:28992", always_xy=True)
    dx = [np.subtract(fwd.transform(float(b["lon"]), float(b["lat"])), fwd.transform(float(a["lon"]), float(a["lat"])))
          for a, b in zip(clean, noisy)]
    dx = np.array(dx)
    assert 0.85 < dx.std(axis=0).min() and dx.std(axis=0).max() < 1.15
    dh = np.array([(float(b["heading_deg"]) - float(a["heading_deg"]) + 180) % 360 - 180 for a, b in zip(clean, noisy)])
    assert 1.7 < dh.std() < 2.3
    dz = np.array([float(b["camera_z_m"]) - float(a["camera_z_m"]) for a, b in zip(clean, noisy)])
    assert 0.42 < dz.std() < 0.58
    again = _rows(make_metadata_table(scene, renders, tmp_path / "c.csv", write_images=False, gps_sigma_m=1.0,
                                      heading_sigma_deg=2.0, height_sigma_m=0.5, seed=3))
    assert again == noisy


def test_images_are_written_beside_the_table(tmp_path):
    import cv2

    scene = make_street(2, 2, "mixed")
    spot = scene.cameras[0]
    r = render_panorama(scene, spot.position, spot.heading_deg, width=256, seed=0, image_id="p0")
    path = make_metadata_table(scene, [r], tmp_path / "t" / "panos.csv")
    row = _rows(path)[0]
    img = cv2.imread(str(path.parent / row["image_path"]))
    assert img.shape == (128, 256, 3)
    assert np.abs(img[:, :, ::-1].astype(int) - r.rgb.astype(int)).mean() < 4.0  # JPEG q95


def test_the_project_reads_the_table_back_to_the_rendered_pose(tmp_path):
    """Table → read_panorama_table → place_panoramas gives back the exact render camera."""
    from facadex.panorama import metadata as meta
    from facadex.panorama import placement

    scene = make_street(3, 4, "mixed")
    renders = _fake(scene, 6)
    path = make_metadata_table(scene, renders, tmp_path / "p.csv", write_images=False)
    table = meta.read_panorama_table(path)
    placed = placement.place_panoramas(list(table), crs=scene.crs, origin=scene.model.origin)
    for r, p in zip(renders, placed):
        assert p.image_id == r.image_id
        assert np.allclose(p.position, r.position, atol=2e-3)
        d = (p.heading_grid_deg - r.heading_deg + 180) % 360 - 180
        assert abs(d) < 1e-4


def test_elevation_columns(tmp_path):
    from facadex.errors import InputError

    scene = make_street(1, 4, "canal")
    renders = _fake(scene, 3)
    rows = _rows(make_metadata_table(scene, renders, tmp_path / "h.csv", write_images=False, elevation="camera_height_m"))
    assert "camera_z_m" not in rows[0] and all(
        float(row["camera_height_m"]) == pytest.approx(r.position[2] - scene.ground_z, abs=1e-4) for r, row in zip(renders, rows))
    rows = _rows(make_metadata_table(scene, renders, tmp_path / "n.csv", write_images=False, elevation="none"))
    assert "camera_z_m" not in rows[0] and "camera_height_m" not in rows[0] and rows[0]["source"] == "facadex-synthetic"
    with pytest.raises(InputError):
        make_metadata_table(scene, renders, tmp_path / "x.csv", write_images=False, elevation="altitude")
