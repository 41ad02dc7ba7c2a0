"""CityJSON tiles → one CityJSONSeq: features per building, vertices on one shared grid.

3DBAG publishes each tile as one CityJSON document with its own ``transform``. To hand
several tiles to ``facadex reconstruct`` as one file, every top-level city object (no
``parents``) becomes a ``CityJSONFeature`` holding it and its descendants (``children``,
recursively) with only the vertices they use, re-indexed from 0, and quantised with the
stream's one transform: ``q = round((v_world - translate) / scale)``. With the same
``scale`` in every tile and translations on that grid (3DBAG's are) this is exact; else
the error is at most half a ``scale`` step.

Not carried: ``appearance`` and ``geometry-templates`` (3DBAG tiles have neither; a tile
with templates is refused rather than written with dangling references).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from facadex.errors import CityModelError

__all__ = ["StreamTransform", "document_features", "feature_extent", "stream_header"]


@dataclass(frozen=True)
class StreamTransform:
    """The ``transform`` of a CityJSONSeq stream."""

    scale: tuple[float, float, float]
    translate: tuple[float, float, float]

    def as_dict(self) -> dict:
        return {"scale": list(self.scale), "translate": list(self.translate)}


def _world_vertices(doc: dict, where: str) -> np.ndarray:
    raw = doc.get("vertices") or []
    v = np.asarray(raw, dtype=np.float64).reshape(-1, 3) if len(raw) else np.zeros((0, 3))
    tr = doc.get("transform")
    if tr is not None:
        try:
            v = v * np.asarray(tr["scale"], dtype=np.float64) + np.asarray(tr["translate"], dtype=np.float64)
        except (KeyError, TypeError, ValueError) as exc:
            raise CityModelError(f"{where}: 'transform' needs 'scale' and 'translate' of 3 numbers ({exc})") from None
    return v


def _indices(boundary, out: list[int]) -> None:
    if isinstance(boundary, int):
        out.append(boundary)
        return
    for b in boundary:
        _indices(b, out)


def _remap(boundary, lookup: dict[int, int]):
    if isinstance(boundary, int):
        return lookup[boundary]
    return [_remap(b, lookup) for b in boundary]


def _family(objects: dict, root: str) -> list[str]:
    """``root`` and its descendants present in ``objects``, depth first, each once."""
    order, stack, seen = [], [root], set()
    while stack:
        oid = stack.pop()
        if oid in seen or oid not in objects:
            continue
        seen.add(oid)
        order.append(oid)
        stack.extend(reversed(objects[oid].get("children") or []))
    return order


def document_features(doc: dict, transform: StreamTransform, where: str) -> Iterator[dict]:
    """The ``CityJSONFeature`` of each top-level object of a CityJSON document.

    Parameters
    ----------
    doc : dict
        A ``CityJSON`` document (its ``transform``, if any, is undone).
    transform : StreamTransform
        The stream's transform the feature vertices are quantised with.
    where : str
        Names the document in error messages.
    """
    if doc.get("geometry-templates"):
        raise CityModelError(f"{where} uses geometry templates, which a merged CityJSONSeq cannot carry")
    objects = doc.get("CityObjects")
    if not isinstance(objects, dict):
        raise CityModelError(f"{where}: 'CityObjects' must map ids to city objects")
    world = _world_vertices(doc, where)
    scale = np.asarray(transform.scale, dtype=np.float64)
    translate = np.asarray(transform.translate, dtype=np.float64)
    for root, obj in objects.items():
        if obj.get("parents"):
            continue
        ids = _family(objects, root)
        used: list[int] = []
        for oid in ids:
            for geom in objects[oid].get("geometry") or []:
                _indices(geom.get("boundaries", []), used)
        order = np.unique(np.asarray(used, dtype=np.int64)) if used else np.zeros(0, dtype=np.int64)
        if len(order) and (order[0] < 0 or order[-1] >= len(world)):
            raise CityModelError(f"{where}: object {root!r} uses vertex {int(order[-1])}, "
                                 f"but the document has {len(world)} vertices")
        lookup = {int(old): new for new, old in enumerate(order)}
        feature_objects = {}
        for oid in ids:
            o = dict(objects[oid])
            if o.get("geometry"):
                o["geometry"] = [dict(g, boundaries=_remap(g.get("boundaries", []), lookup)) for g in o["geometry"]]
            feature_objects[oid] = o
        quantised = np.rint((world[order] - translate) / scale).astype(np.int64) if len(order) else np.zeros((0, 3), np.int64)
        yield {"type": "CityJSONFeature", "id": root, "CityObjects": feature_objects,
               "vertices": quantised.tolist()}


def feature_extent(feature: dict, transform: StreamTransform) -> tuple[float, float, float, float] | None:
    """``(min_x, min_y, max_x, max_y)`` of a feature's vertices in world units, None if it has none."""
    v = np.asarray(feature.get("vertices") or [], dtype=np.float64).reshape(-1, 3)
    if not len(v):
        return None
    xy = v[:, :2] * np.asarray(transform.scale[:2]) + np.asarray(transform.translate[:2])
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def stream_header(version: str, transform: StreamTransform, metadata: dict) -> dict:
    """The first line of a CityJSONSeq: a CityJSON document with no objects."""
    meta = dict(metadata)
    return {"type": "CityJSON", "version": version, "transform": transform.as_dict(),
            "CityObjects": {}, "vertices": [], "metadata": meta}
