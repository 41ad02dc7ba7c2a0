"""Perspective photos of a synthetic street, rectified onto a façade: metric openings against truth."""

import numpy as np
import pytest

from facadex.citymodel.opening import Opening
from facadex.detect.oracle import OracleDetector
from facadex.evaluate.metrics import match_openings
from facadex.geometry.perspective import PerspectiveCamera, RadialIntrinsics
from facadex.panorama.rectify import rectify_facade
from facadex.panorama.rectify_perspective import rectify_perspective, rectify_perspective_labels
from facadex.synthetic.photo import render_photo
from facadex.synthetic.render import render_panorama
from facadex.synthetic.street import make_street


def _aim(scene):
    """The (camera spot, façade) pair with the most openings seen within 40° of square on, ≤ 25 m."""
    best = None
    for spot in scene.cameras:
        for f in scene.facades:
            n_open = sum(o.facade_id == f.facade_id for o in scene.openings)
            to_cam = spot.position - f.centroid_local
            dist = float(np.linalg.norm(to_cam[:2]))
            normal = f.segments[0].normal
            cos = float(normal[:2] @ to_cam[:2]) / max(dist, 1e-9)
            if n_open and dist < 25 and cos > np.cos(np.radians(40)) and (best is None or n_open > best[0]):
                best = (n_open, spot, f)
    return best[1], best[2]


@pytest.fixture(scope="module")
def shot():
    scene = make_street(5, 3, kind="mixed")
    spot, facade = _aim(scene)
    d = facade.centroid_local - spot.position
    heading = float(np.degrees(np.arctan2(d[0], d[1])))
    pitch = float(np.degrees(np.arctan2(d[2], np.linalg.norm(d[:2]))))
    cam = PerspectiveCamera.from_pose(spot.position, heading, pitch, 0.0,
                                      RadialIntrinsics(0.45, 960, 720, k1=-0.08, k2=0.01))
    return scene, facade, cam, render_photo(scene, cam, seed=2, oversample=1.2, shadows=False)


def test_oracle_on_a_rectified_photo_finds_the_openings_in_place(shot):
    scene, facade, cam, photo = shot
    rect = rectify_perspective(facade, photo.rgb, cam, px_per_m=20.0)
    both = rectify_perspective_labels(facade, photo.instance_ids.astype(np.int64) * 4 + photo.classes, cam,
                                      px_per_m=20.0)
    ids, classes = both // 4, both % 4
    dets = OracleDetector().detect_labels(ids, classes, rect.valid, rect.m_per_px)
    pred = []
    for d in dets:
        uv = rect.px_to_uv(np.asarray(d.polygon_px, float))
        x, y = uv[:, 0], uv[:, 1]
        pred.append(Opening(facade.facade_id, d.kind, uv[::-1] if x @ np.roll(y, -1) - y @ np.roll(x, -1) < 0 else uv))
    # truth: the façade's openings that the photo shows whole (≥ 95 % of their area)
    shown = []
    for k, o in enumerate(scene.openings):
        if o.facade_id != facade.facade_id:
            continue
        x, y = o.polygon_uv[:, 0], o.polygon_uv[:, 1]
        area_px = 0.5 * abs(x @ np.roll(y, -1) - y @ np.roll(x, -1)) * rect.px_per_m**2
        if np.sum(ids == k + 1) >= 0.95 * area_px:
            shown.append(o)
    assert len(shown) >= 8
    matches = match_openings(shown, pred)
    corners = np.concatenate([m.corner_errors_m for m in matches])
    assert len(matches) >= 0.9 * len(shown)
    assert 0.0 <= np.median(corners) <= 0.05 and np.percentile(corners, 90) <= 0.12


def test_photo_and_panorama_rectify_to_the_same_facade(shot):
    scene, facade, cam, photo = shot
    pano = render_panorama(scene, cam.position, 0.0, 0.0, 0.0, 2048, seed=2, shadows=False)
    from_pano = rectify_facade(facade, pano.rgb, pano.camera, px_per_m=10.0)
    from_photo = rectify_perspective(facade, photo.rgb, cam, px_per_m=10.0)
    both = from_pano.valid & from_photo.valid
    assert both.mean() > 0.2
    diff = np.abs(from_pano.image.astype(float) - from_photo.image.astype(float))[both]
    assert np.median(diff) < 6.0 and diff.mean() < 12.0
