"""Panorama records: one row of a metadata table, and the same panorama placed in the model.

A record is an equirectangular panorama unless it carries ``intrinsics``: then it is a
perspective (or fisheye) photo, Mapillary's ``camera_type``/``camera_parameters`` read by
:mod:`facadex.panorama.camera_columns`, and its heading is the optical axis' bearing.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from facadex.errors import ImageError
from facadex.geometry.perspective import Intrinsics, PerspectiveCamera
from facadex.geometry.rotation import R_local_from_cam
from facadex.geometry.spherical import SphericalCamera


@dataclass(frozen=True)
class PanoramaRecord:
    """A panorama as described by its metadata table (canonical columns, see docs/formats.md).

    ``heading_deg`` is the compass bearing (true north, clockwise) of the image's centre
    column (for a photo: of its optical axis); pitch and roll as in
    :mod:`facadex.geometry.rotation`. ``intrinsics`` is ``None`` for a panorama (the default)
    and the photo's camera for a perspective, fisheye or Brown photo.
    """

    image_id: str
    image_path: Path
    lat: float
    lon: float
    heading_deg: float
    pitch_deg: float = 0.0
    roll_deg: float = 0.0
    captured_at: str | None = None
    camera_z_m: float | None = None
    altitude_ellipsoidal_m: float | None = None
    camera_height_m: float | None = None
    source: str | None = None
    intrinsics: Intrinsics | None = None

    @property
    def camera_type(self) -> str:
        """``"spherical"`` for a panorama, else the photo's projection (``"perspective"``, ``"fisheye"``, ``"brown"``)."""
        return "spherical" if self.intrinsics is None else self.intrinsics.projection


@dataclass(frozen=True)
class PlacedPanorama:
    """A panorama placed in a city model's local frame.

    Attributes
    ----------
    record : PanoramaRecord
    position : (3,) float64
        Camera centre, local frame (model CRS minus the model's origin), metres.
    heading_grid_deg : float
        Heading relative to grid north of the model CRS (true heading corrected for the
        meridian convergence at the camera).
    z_source : str
        How the camera elevation was obtained: "camera_z_m", "geoid", "ground+height".
    """

    record: PanoramaRecord
    position: np.ndarray
    heading_grid_deg: float
    z_source: str

    @property
    def image_id(self) -> str:
        return self.record.image_id

    @property
    def R_local_from_cam(self) -> np.ndarray:
        return R_local_from_cam(self.heading_grid_deg, self.record.pitch_deg, self.record.roll_deg)

    @property
    def is_perspective(self) -> bool:
        """A perspective or fisheye photo (not an equirectangular panorama)."""
        return self.record.intrinsics is not None

    def camera(self, width: int) -> SphericalCamera:
        """The exact spherical camera for this panorama decoded at ``width`` pixels."""
        return SphericalCamera(self.position, self.R_local_from_cam, width)

    def with_image_size(self, width: int, height: int) -> PlacedPanorama:
        """This photo with its camera made for the image file's size (the normalised focal holds).

        Raises
        ------
        ImageError
            The file's aspect ratio is not the one the camera parameters were made for.
        """
        k = self.record.intrinsics
        if k is None or (k.width, k.height) == (width, height):
            return self
        if abs(width * k.height - height * k.width) > max(k.width, k.height):  # more than a pixel apart
            raise ImageError(f"{self.record.image_path}: {width}×{height} does not have the aspect ratio of the "
                             f"{k.width}×{k.height} its camera_parameters were made for")
        return replace(self, record=replace(self.record, intrinsics=k.with_size(width, height)))

    def photo_camera(self, width: int | None = None, height: int | None = None) -> PerspectiveCamera:
        """The photo's camera, for the image decoded at ``width × height`` (default: the table's size)."""
        k = self.record.intrinsics
        if k is None:
            raise ImageError(f"{self.image_id} is a panorama, not a perspective photo")
        if width is not None and (width, height) != (k.width, k.height):
            k = k.with_size(int(width), int(height))
        return PerspectiveCamera(self.position, self.R_local_from_cam, k)
