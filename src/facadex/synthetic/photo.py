"""Perspective photos of synthetic scenes, with per-pixel truth, for the perspective-camera path.

A perspective view from a point is a reprojection of the panorama taken at that point, so
:func:`render_photo` renders a panorama at the camera centre with the scene's renderer
(:func:`facadex.synthetic.render.render_panorama`, heading = pitch = roll = 0, so its frame is
the local frame) and samples it along every photo pixel's ray: the image bilinearly, the truth
layers (instance ids, classes) by nearest neighbour. The panorama is rendered at
``oversample`` times the photo's angular resolution (``2π · focal · max(W, H)`` pixels around),
so the photo's own resolution, not the panorama's, limits what it shows.
:func:`resample_photo` does the same from a panorama already rendered at the camera centre
(so a street's panoramas and its photos come from one rendering per position).

:func:`aim_photos` points one photo at each façade with openings that a position sees
square enough and near enough, and :func:`write_photo_table` writes the photos' table in
Mapillary's own field names (``computed_compass_angle`` = the optical axis' bearing,
``camera_type``, ``camera_parameters`` ``[focal, k1, k2]``, ``width``, ``height``).
"""

from __future__ import annotations

import csv
import datetime
import io
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from facadex.errors import InputError
from facadex.fileio import atomic_write_text
from facadex.geometry.geodesy import WGS84_2D, get_transformer, grid_bearing_of_true_north_deg, horizontal_crs
from facadex.geometry.perspective import PerspectiveCamera, RadialIntrinsics
from facadex.geometry.spherical import vector_to_pixel
from facadex.synthetic.render import RenderedPanorama, render_panorama, save_panorama
from facadex.synthetic.scene import Scene

__all__ = ["PHOTO_COLUMNS", "RenderedPhoto", "aim_photos", "render_photo", "resample_photo", "write_photo_table"]

#: The photo table's columns: Mapillary's Graph API field names, plus the camera elevation.
PHOTO_COLUMNS = ("id", "image_path", "lat", "lon", "computed_compass_angle", "pitch_deg", "camera_type",
                 "camera_parameters", "width", "height", "captured_at", "camera_z_m", "source")

MAX_PANORAMA_WIDTH = 16384


@dataclass(frozen=True)
class RenderedPhoto:
    """A rendered perspective photo and its truth (layers as in ``RenderedPanorama``)."""

    rgb: np.ndarray  # (H, W, 3) uint8
    instance_ids: np.ndarray  # (H, W) int32, k + 1 = scene.openings[k]
    classes: np.ndarray  # (H, W) uint8, 1 window, 2 door
    camera: PerspectiveCamera
    image_id: str = "photo"


def render_photo(scene: Scene, camera: PerspectiveCamera, *, seed: int, oversample: float = 1.5,
                 image_id: str = "photo", **render_kwargs) -> RenderedPhoto:
    """Render what ``camera`` sees of ``scene`` (see the module text).

    Parameters
    ----------
    scene : Scene
    camera : PerspectiveCamera
        In the scene's local frame.
    seed : int
        Sky, sun and noise of the panorama rendered underneath.
    oversample : float
        Panorama pixels per photo pixel (along the photo's centre).
    render_kwargs
        Passed to :func:`~facadex.synthetic.render.render_panorama` (``shadows``, ``noise``, ...).
    """
    k = camera.intrinsics
    width = int(np.ceil(2.0 * np.pi * k.focal * k.scale * oversample / 2.0)) * 2
    width = min(max(width, 64), MAX_PANORAMA_WIDTH)
    pano = render_panorama(scene, camera.position, 0.0, 0.0, 0.0, width, seed=seed, image_id=image_id,
                           **render_kwargs)
    return resample_photo(pano, camera, image_id=image_id)


def resample_photo(pano: RenderedPanorama, camera: PerspectiveCamera, *, image_id: str = "photo") -> RenderedPhoto:
    """The photo ``camera`` takes, resampled from a panorama rendered at its centre with heading,
    pitch and roll 0 (its frame is the local one): image bilinearly, truth by nearest neighbour."""
    if not np.allclose(pano.position, camera.position, atol=1e-6) or (pano.heading_deg, pano.pitch_deg,
                                                                       pano.roll_deg) != (0.0, 0.0, 0.0):
        raise InputError("resample_photo needs a panorama rendered at the photo's centre, heading/pitch/roll 0")
    width = pano.rgb.shape[1]
    cols, rows = np.meshgrid(np.arange(camera.width, dtype=float), np.arange(camera.height, dtype=float))
    col, row = vector_to_pixel(camera.pixel_to_ray(cols, rows), width)  # the panorama's frame is the local one
    mx = np.mod(col, width).astype(np.float32)
    my = row.astype(np.float32)
    rgb = cv2.remap(pano.rgb, mx, my, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    c = np.floor(col + 0.5).astype(np.int64) % width
    r = np.clip(np.floor(row + 0.5).astype(np.int64), 0, pano.rgb.shape[0] - 1)
    return RenderedPhoto(rgb=rgb, instance_ids=pano.instance_ids[r, c].astype(np.int32),
                         classes=pano.classes[r, c].astype(np.uint8), camera=camera, image_id=image_id)


def _facade_grid(facade, step_m: float):
    """Points on a façade's (u, v) box every ``step_m``, in the local frame, with their normals."""
    poly = np.asarray(facade.polygon_uv, float)
    (u0, v0), (u1, v1) = poly.min(axis=0), poly.max(axis=0)
    u = np.linspace(u0, u1, max(2, int(np.ceil((u1 - u0) / step_m)) + 1))
    v = np.linspace(v0, v1, max(2, int(np.ceil((v1 - v0) / step_m)) + 1))
    uv = np.stack(np.meshgrid(u, v), axis=-1).reshape(-1, 2)
    normals = np.stack([s.normal for s in facade.segments])[facade.segment_index(uv[:, 0])]
    return facade.to_local(uv), normals


def aim_photos(scene: Scene, position, intrinsics: RadialIntrinsics, *, max_distance_m: float = 30.0,
               max_angle_deg: float = 75.0, max_pitch_deg: float = 20.0, overlap: float = 0.2,
               step_m: float = 1.0) -> list[PerspectiveCamera]:
    """Photos from ``position`` that cover what it sees of each façade with openings.

    The part of a façade worth a photo: its points (a grid every ``step_m``) within
    ``max_distance_m`` horizontally whose outward normal is at most ``max_angle_deg`` (view
    selection's default limit) from the direction to the camera. Their bearings from the
    position give the part's horizontal extent; the photos' headings spread evenly across
    it, as many as the photo's horizontal field of view (less ``overlap``) needs. Pitch: up
    towards the part's mean point, at most ``max_pitch_deg``, never down. Façades come in
    the scene's order, so the photos of a position are deterministic.
    """
    pos = np.asarray(position, float).reshape(3)
    with_openings = {o.facade_id for o in scene.openings}
    k = intrinsics
    half_fov = float(np.degrees(np.arctan((k.width / 2.0) / (k.focal * k.scale))))
    cams = []
    for f in scene.facades:
        if f.facade_id not in with_openings:
            continue
        X, normals = _facade_grid(f, step_m)
        d = X - pos
        dist = np.hypot(d[:, 0], d[:, 1])
        cos = -np.einsum("sd,sd->s", normals[:, :2], d[:, :2]) / np.maximum(dist, 1e-9)
        part = (dist <= max_distance_m) & (cos >= np.cos(np.radians(max_angle_deg)))
        if not part.any():
            continue
        d = d[part]
        mean = d.mean(axis=0)
        centre = float(np.degrees(np.arctan2(mean[0], mean[1])))
        rel = (np.degrees(np.arctan2(d[:, 0], d[:, 1])) - centre + 180.0) % 360.0 - 180.0
        lo, hi = float(rel.min()), float(rel.max())
        if hi - lo <= 2.0 * half_fov:
            offsets = [0.5 * (lo + hi)]
        else:
            n = int(np.ceil((hi - lo) / (2.0 * half_fov * (1.0 - overlap))))
            offsets = list(np.linspace(lo + half_fov, hi - half_fov, max(n, 2)))
        pitch = float(np.clip(np.degrees(np.arctan2(mean[2], np.hypot(mean[0], mean[1]))), 0.0, max_pitch_deg))
        for off in offsets:
            cams.append(PerspectiveCamera.from_pose(pos, (centre + float(off)) % 360.0, pitch, 0.0, intrinsics))
    return cams


def write_photo_table(scene: Scene, photos: Sequence[RenderedPhoto], path, *, quality: int = 92,
                      start_time: str = "2024-06-01T10:00:00+00:00", source: str = "facadex-synthetic") -> Path:
    """Save each photo as ``<image_id>.jpg`` beside ``path`` and write their table (:data:`PHOTO_COLUMNS`).

    Positions go from the local frame to WGS84 as in
    :func:`facadex.synthetic.render.make_metadata_table`; ``computed_compass_angle`` is the
    optical axis' true bearing (grid heading − grid bearing of true north); ``camera_z_m``
    is the camera elevation in the model's vertical datum.
    """
    path = Path(path)
    horiz = horizontal_crs(scene.crs or "EPSG:7415")
    tr = get_transformer(horiz, WGS84_2D)
    origin = np.asarray(scene.model.origin, float)
    t0 = datetime.datetime.fromisoformat(start_time)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(PHOTO_COLUMNS)
    for i, ph in enumerate(photos):
        cam, k = ph.camera, ph.camera.intrinsics
        world = origin + cam.position
        lon, lat = tr.transform(world[0], world[1])
        axis = cam.R_local_from_cam[:, 1]  # the camera frame's forward axis, in the local frame
        heading_grid = float(np.degrees(np.arctan2(axis[0], axis[1])))
        pitch = float(np.degrees(np.arcsin(np.clip(axis[2], -1.0, 1.0))))
        heading_true = (heading_grid - float(grid_bearing_of_true_north_deg(lon, lat, horiz))) % 360.0
        name = f"{ph.image_id}.jpg"
        save_panorama(ph, path.parent / name, quality=quality)
        w.writerow([ph.image_id, name, f"{lat:.9f}", f"{lon:.9f}", f"{heading_true:.6f}", f"{pitch:.6f}",
                    k.projection, json.dumps([k.focal, k.k1, k.k2]), k.width, k.height,
                    (t0 + datetime.timedelta(seconds=i)).isoformat(), f"{world[2]:.4f}", source])
    return atomic_write_text(path, buf.getvalue())
