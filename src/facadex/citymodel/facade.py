"""The façade record: a wall of a building with its own metric (u, v) frame.

A façade is a chain of one or more planar segments laid side by side along ``u``:

* a flat wall is one segment;
* a curved wall drawn as many narrow pieces (a round tower) is a chain whose frame is
  *unrolled*: ``u`` is the distance along the footprint polyline, ``v`` the height.

For segment ``k`` with origin ``o_k`` (the 3D point at ``u = u_start_k``, ``v = 0``) and
axes ``u_k``, ``v_k``, ``n_k``::

    X(u, v) = o_k + (u - u_start_k) · u_k + v · v_k        for u_start_k <= u <= u_end_k

with ``n_k`` the outward normal, ``u_k = normalize(up × n_k)`` (to the right when seen
from outside) and ``v_k = n_k × u_k`` (up). ``v = 0`` is the lowest point of the façade,
``u = 0`` its left end seen from outside. All coordinates are in the *local* frame
(world minus ``CityModel.origin``), metres, float64.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from facadex.errors import GeometryError
from facadex.geometry.checks import as_points


@dataclass(frozen=True)
class SurfaceRef:
    """Where a surface sits in the source CityJSON.

    ``path`` indexes the geometry's ``boundaries`` down to one surface: ``(s,)`` for a
    MultiSurface/CompositeSurface, ``(shell, s)`` for a Solid, ``(solid, shell, s)`` for a
    MultiSolid/CompositeSolid.
    """

    object_id: str
    geometry_index: int
    path: tuple[int, ...]


@dataclass(frozen=True)
class FacadeSegment:
    """One planar piece of a façade, valid for ``u_start <= u <= u_end``."""

    origin: np.ndarray  # (3,) local point at (u_start, v=0)
    u_axis: np.ndarray  # (3,) unit
    v_axis: np.ndarray  # (3,) unit
    normal: np.ndarray  # (3,) unit, outward
    u_start: float
    u_end: float
    surfaces: tuple[SurfaceRef, ...] = ()

    def to_local(self, uv) -> np.ndarray:
        uv = as_points(uv, 2, "uv")
        return (self.origin + (uv[..., :1] - self.u_start) * self.u_axis + uv[..., 1:] * self.v_axis)


@dataclass(frozen=True)
class Facade:
    """A wall of a building, with its (u, v) frame and outline.

    Attributes
    ----------
    facade_id : str
        ``"<building_id>/<index>"``, stable for a given model and LOD.
    building_id : str
        Id of the top-level Building (attributes live there in 3DBAG).
    object_ids : tuple of str
        City objects (Building or BuildingPart) whose geometry holds the wall surfaces.
    lod : str
        The LOD of the geometry the façade came from.
    segments : tuple of FacadeSegment
        At least one; ordered by ``u``; contiguous (``u_end`` of one = ``u_start`` of next).
    polygon_uv : (N, 2) float64
        Outer outline in (u, v) metres, counter-clockwise, not closed (last != first).
    """

    facade_id: str
    building_id: str
    object_ids: tuple[str, ...]
    lod: str
    segments: tuple[FacadeSegment, ...]
    polygon_uv: np.ndarray

    @property
    def is_planar(self) -> bool:
        return len(self.segments) == 1

    @property
    def surfaces(self) -> tuple[SurfaceRef, ...]:
        return tuple(s for seg in self.segments for s in seg.surfaces)

    @property
    def u_range(self) -> tuple[float, float]:
        return float(self.polygon_uv[:, 0].min()), float(self.polygon_uv[:, 0].max())

    @property
    def v_range(self) -> tuple[float, float]:
        return float(self.polygon_uv[:, 1].min()), float(self.polygon_uv[:, 1].max())

    @property
    def area_m2(self) -> float:
        x, y = self.polygon_uv[:, 0], self.polygon_uv[:, 1]
        return float(0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))

    def segment_index(self, u) -> np.ndarray:
        """Index of the segment that holds each ``u`` (clamped to the ends)."""
        starts = np.array([s.u_start for s in self.segments])
        return np.clip(np.searchsorted(starts, np.asarray(u, float), side="right") - 1, 0, len(self.segments) - 1)

    def to_local(self, uv) -> np.ndarray:
        """(u, v) → local 3D points, ``(..., 3)``; vectorised over leading axes."""
        uv = as_points(uv, 2, "uv")
        if self.is_planar:
            return self.segments[0].to_local(uv)
        k = self.segment_index(uv[..., 0])
        origin = np.stack([s.origin for s in self.segments])[k]
        ua = np.stack([s.u_axis for s in self.segments])[k]
        va = np.stack([s.v_axis for s in self.segments])[k]
        u0 = np.array([s.u_start for s in self.segments])[k]
        return origin + (uv[..., 0] - u0)[..., None] * ua + uv[..., 1:2] * va

    def normal_at(self, u) -> np.ndarray:
        """Outward normal at each ``u``, ``(..., 3)``."""
        k = self.segment_index(u)
        return np.stack([s.normal for s in self.segments])[k]

    def to_uv(self, points) -> np.ndarray:
        """Local 3D points → (u, v) for a planar façade (orthogonal projection)."""
        if not self.is_planar:
            raise GeometryError(f"façade {self.facade_id} is a chain; project per segment instead")
        seg = self.segments[0]
        d = as_points(points, 3, "points") - seg.origin
        return np.stack([d @ seg.u_axis + seg.u_start, d @ seg.v_axis], axis=-1)

    @property
    def centroid_local(self) -> np.ndarray:
        """3D point at the centre of the (u, v) bounding box."""
        (u0, u1), (v0, v1) = self.u_range, self.v_range
        return self.to_local([(u0 + u1) / 2, (v0 + v1) / 2])
