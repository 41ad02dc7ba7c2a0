"""Pose refinement of perspective photos through the panoramas' edge fit."""

from pathlib import Path

import numpy as np
import pytest

from facadex.citymodel.mesh import building_triangles
from facadex.geometry.perspective import RadialIntrinsics
from facadex.geometry.raycast import RayCaster
from facadex.panorama.record import PanoramaRecord, PlacedPanorama
from facadex.reconstruct.photo_pose import photo_as_panorama, refine_photo_pose
from facadex.synthetic.photo import aim_photos, resample_photo
from facadex.synthetic.render import render_panorama
from facadex.synthetic.street import make_street

K = RadialIntrinsics(0.5, 704, 528, k1=-0.05, k2=0.005)


@pytest.fixture(scope="module")
def shots():
    scene = make_street(5, 3, kind="mixed")
    spot = scene.cameras[1]
    pano = render_panorama(scene, spot.position, 0.0, 0.0, 0.0, 2048, seed=1)
    photos = [resample_photo(pano, cam) for cam in aim_photos(scene, spot.position, K)]
    return scene, RayCaster.from_building_mesh(building_triangles(scene.model)), photos


def _placed(cam, dxyz=(0.0, 0.0, 0.0), dheading=0.0):
    axis = cam.R_local_from_cam[:, 1]
    heading = float(np.degrees(np.arctan2(axis[0], axis[1])))
    pitch = float(np.degrees(np.arcsin(axis[2])))
    rec = PanoramaRecord("p", Path("p.jpg"), 0.0, 0.0, heading, pitch, intrinsics=K)
    return PlacedPanorama(rec, cam.position + np.asarray(dxyz), heading + dheading, "camera_z_m"), heading


def test_the_photo_as_a_panorama_has_the_photo_in_its_frame(shots):
    _, _, photos = shots
    ph = photos[0]
    pano, usable = photo_as_panorama(ph.rgb, ph.camera, 2048)
    # the optical axis is the panorama's centre column at the horizon (camera frame)
    assert pano.shape == (1024, 2048, 3) and usable[511:513, 1023:1025].all()
    assert np.abs(pano[512, 1024].astype(int) - ph.rgb[263, 351].astype(int)).max() <= 12
    # 90° across the larger side (a little more with barrel distortion): about a quarter of the columns
    assert 0.24 <= usable[512].mean() <= 0.27 and not usable[:, :600].any()


def test_a_wrong_photo_pose_is_corrected(shots):
    scene, rc, photos = shots
    for ph in photos[:3]:
        bad, heading = _placed(ph.camera, (0.8, -0.6, 0.0), 1.5)
        r = refine_photo_pose(ph.rgb, bad, list(scene.facades), raycaster=rc)
        new = r.apply(bad)
        assert r.accepted and r.cost_after < r.cost_before
        assert abs(new.heading_grid_deg - heading) <= 0.6  # from 1.5°
        assert np.linalg.norm(new.position[:2] - ph.camera.position[:2]) <= 0.35  # from 1.0 m
        assert new.record.intrinsics == K


def test_a_right_photo_pose_stays_about_where_it_is(shots):
    scene, rc, photos = shots
    good, heading = _placed(photos[0].camera)
    new = refine_photo_pose(photos[0].rgb, good, list(scene.facades), raycaster=rc).apply(good)
    assert abs(new.heading_grid_deg - heading) <= 0.5
    assert np.linalg.norm(new.position - photos[0].camera.position) <= 0.3
