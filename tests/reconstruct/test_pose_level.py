"""A measured levelling tried by the pose fit: used where the outline confirms it, else not.

A synthetic street rendered from a camera pitched 1.0° and rolled 0.5° (its true pose
exactly known), handed to :func:`refine_pose` as if level: the right levelling brings the
outline onto the image (held-out edges fall by pixels) and is applied; a wrong one (the
opposite tilt) is not, and the panorama keeps the table's pitch and roll.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from facadex.panorama.record import PanoramaRecord, PlacedPanorama
from facadex.reconstruct.level import level_worth_measuring
from facadex.reconstruct.pose import refine_pose

WIDTH = 2048
PITCH, ROLL = 1.0, 0.5


@pytest.fixture(scope="module")
def tilted():
    from facadex.synthetic.render import render_panorama
    from facadex.synthetic.street import make_street

    sc = make_street(3, 8, "modern")
    cam = sc.cameras[len(sc.cameras) // 2]
    img = render_panorama(sc, cam.position, cam.heading_deg, PITCH, ROLL, WIDTH, seed=3, threads=1).rgb
    rec = PanoramaRecord("pano", Path("pano.jpg"), 52.37, 4.90, float(cam.heading_deg))
    return sc, img, PlacedPanorama(rec, np.asarray(cam.position, float), float(cam.heading_deg), "camera_z_m")


def test_a_confirmed_levelling_is_applied(tilted):
    sc, img, placed = tilted
    r = refine_pose(img, placed, sc.facades, level=(PITCH, ROLL))
    assert r.levelled and r.level_deg == (PITCH, ROLL)
    assert r.level_table_held_out - r.level_held_out > 1.0  # pixels at 2048 px: 1° is 5.7 px
    out = r.apply(placed)
    assert (out.record.pitch_deg, out.record.roll_deg) == (PITCH, ROLL)
    assert np.linalg.norm(out.position - placed.position) < 0.2  # the position was right: it stays (±0.2 m)
    assert "levelled: measured pitch +1.00°, roll +0.50°" in r.note("pano")


def test_a_levelling_the_outline_does_not_confirm_is_not_applied(tilted):
    sc, img, placed = tilted
    r = refine_pose(img, placed, sc.facades, level=(-PITCH, -ROLL), rescue=False)
    assert not r.levelled and not r.accepted
    assert r.level_held_out > r.level_table_held_out  # the wrong tilt doubles the error
    out = r.apply(placed)
    assert (out.record.pitch_deg, out.record.roll_deg) == (0.0, 0.0)
    assert "levelling not applied" in r.note("pano")


def test_the_rescue_levels_the_camera_by_its_vertical_edges(tilted):
    """The same refused fit, rescued: the vertical edges (1.1° off the table's level, far
    beyond the lean of walls) give the true pitch and roll, and from there the given
    position fits the outline and is confirmed."""
    sc, img, placed = tilted
    r = refine_pose(img, placed, sc.facades, level=(-PITCH, -ROLL))
    assert r.accepted and r.levelled, r.reason
    # at 2048 px a rendered street's staircase edges make the tilt depend on the detector's
    # scale by about 0.1° (pitch 0.91° at its 0.78 here, 0.98° at 0.8, 1.02° at 0.6)
    assert abs(r.level_deg[0] - PITCH) < 0.12 and abs(r.level_deg[1] - ROLL) < 0.12
    assert r.level_table_held_out - r.level_held_out > 1.0
    out = r.apply(placed)
    assert np.linalg.norm(out.position - placed.position) < 0.2
    assert "vertical edges: pitch +0.9" in r.rescue and "levelled" in r.rescue and "rescue: roofline " in r.note("pano")


def test_levelling_is_measured_only_where_it_can_move_openings():
    # 0.3° (LEVEL_ACCURACY_DEG) moves a wall's openings 0.1 m (LEVEL_TOLERANCE_M) at 19.1 m
    assert not level_worth_measuring(19.0) and level_worth_measuring(19.2)
    assert level_worth_measuring(5.0, accuracy_deg=2.0) and not level_worth_measuring(50.0, tolerance_m=0.3)
