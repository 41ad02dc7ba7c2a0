"""Perspective rectification: a photo rendered from a textured façade plane is rectified back."""

import numpy as np
import pytest

from facadex.citymodel.facade import Facade, FacadeSegment
from facadex.geometry.perspective import BrownIntrinsics, PerspectiveCamera, RadialIntrinsics
from facadex.panorama.rectify_perspective import rectify_perspective

WIDTH_M, HEIGHT_M = 12.0, 9.0


def _facade():
    # a wall along +x at y = 0, seen from the south (outward normal -y)
    seg = FacadeSegment(np.zeros(3), np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), np.array([0, -1.0, 0]), 0.0, WIDTH_M)
    poly = np.array([[0, 0], [WIDTH_M, 0], [WIDTH_M, HEIGHT_M], [0, HEIGHT_M]], float)
    return Facade("b/0", "b", ("b",), "2.2", (seg,), poly)


def _texture(u, v):
    """A smooth RGB pattern on the wall (values 0–255)."""
    return np.stack([127 + 100 * np.sin(u * 1.3), 127 + 100 * np.cos(v * 1.7), 127 + 60 * np.sin((u + v) * 0.7)], -1)


def _photo(cam: PerspectiveCamera):
    """Render the wall: each photo pixel's ray meets y = 0 at (u, v); outside the wall: black."""
    cols, rows = np.meshgrid(np.arange(cam.width), np.arange(cam.height))
    d = cam.pixel_to_ray(cols, rows)
    t = -cam.position[1] / d[..., 1]
    hit = cam.position + t[..., None] * d
    u, v = hit[..., 0], hit[..., 2]
    on = (t > 0) & (u >= 0) & (u <= WIDTH_M) & (v >= 0) & (v <= HEIGHT_M)
    img = np.where(on[..., None], _texture(u, v), 0.0)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("k", [
    RadialIntrinsics(0.9, 800, 600, k1=-0.15, k2=0.03),
    BrownIntrinsics(0.9, 0.88, 800, 600, cx=0.01, cy=-0.015, k1=-0.15, k2=0.03, p1=0.002, p2=-0.001, k3=0.01),
], ids=["radial", "brown"])
def test_oblique_distorted_photo_rectifies_to_the_wall_texture(k):
    cam = PerspectiveCamera.from_pose([2.0, -7.0, 1.6], 25.0, 8.0, 0.0, k)  # oblique, tilted up
    rect = rectify_perspective(_facade(), _photo(cam), cam, px_per_m=20.0)
    assert rect.image.shape == (180, 240, 3)
    uv = rect.px_to_uv(np.stack(np.meshgrid(np.arange(240), np.arange(180)), -1))
    want = _texture(uv[..., 0], uv[..., 1])
    err = np.abs(rect.image.astype(float) - want)[rect.valid]
    assert 0.3 < rect.valid.mean() < 1.0  # the wall's left part is outside the frame
    assert err.mean() < 1.0 and np.percentile(err, 99) < 3.0  # rounding and bilinear sampling only
    # where the photo does not reach, pixels are invalid: the frustum, not a guess
    col, row, _ = cam.project(_facade().to_local(uv))
    assert not np.any(rect.valid & ~cam.in_image(col, row))


def test_resolution_and_back_side():
    k = RadialIntrinsics(0.8, 1000, 750)
    cam = PerspectiveCamera.from_pose([6.0, -10.0, 4.5], 0.0, 0.0, 0.0, k)  # square on, 10 m away
    rect = rectify_perspective(_facade(), _photo(cam), cam, px_per_m=10.0)
    centre = rect.m_per_px_source[rect.shape[0] // 2, rect.shape[1] // 2]
    assert abs(centre - 10.0 / (0.8 * 1000)) < 1e-4  # distance / (focal · larger side)
    behind = PerspectiveCamera.from_pose([6.0, 10.0, 4.5], 180.0, 0.0, 0.0, k)  # the wall's back
    assert not rectify_perspective(_facade(), np.zeros((750, 1000, 3), np.uint8), behind).valid.any()
    # a camera made for another image size is rescaled to the image it is given
    half = rectify_perspective(_facade(), _photo(cam.with_size(500, 375)), cam, px_per_m=10.0)
    assert abs(half.valid.mean() - rect.valid.mean()) < 0.02


def test_a_building_in_front_hides_its_shadow_on_the_wall():
    from facadex.geometry.raycast import RayCaster

    k = RadialIntrinsics(0.45, 1000, 750)
    cam = PerspectiveCamera.from_pose([6.0, -10.0, 4.5], 0.0, 0.0, 0.0, k)
    a, b, c, d = [5.0, -5.0, 0.0], [7.0, -5.0, 0.0], [7.0, -5.0, 9.0], [5.0, -5.0, 9.0]  # a panel 5 m before the wall
    rc = RayCaster(np.array([[a, b, c], [a, c, d]]), np.array([1, 1]))
    rect = rectify_perspective(_facade(), _photo(cam), cam, px_per_m=10.0, raycaster=rc, facade_building_id=0)
    u = rect.px_to_uv(np.stack([np.arange(rect.shape[1]), np.zeros(rect.shape[1])], -1))[:, 0]
    row = rect.valid[rect.shape[0] // 2]
    assert not row[(u > 4.3) & (u < 7.7)].any()  # the shadow: x in [4, 8] seen from 10 m through 5 m
    assert row[(u < 3.7) | (u > 8.3)].all()
