"""LOD1 block models: a footprint and a height become a closed, outward-oriented Solid.

Where no city model exists but façades are known (hand-measured façade quads, a footprint
from a cadastre), :func:`blocks_from_outlines` builds a CityJSON 2.0 document of LOD1
blocks that the rest of facadex reads like any other model: each building one ``Solid``
(one ``BuildingPart`` Solid per piece when its footprint falls apart) with ``GroundSurface``,
``RoofSurface`` and ``WallSurface`` semantics.

Orientation (CityJSON / val3dity): every surface's outer ring is counter-clockwise seen
from outside the solid, i.e. its right-hand normal points outward. With the footprint's
exterior counter-clockwise seen from above (holes clockwise):

* roof at ``top_z``: the footprint rings as they are (normal up);
* ground at ``base_z``: the rings reversed (normal down);
* one wall per footprint edge ``p_i → p_{i+1}``: ``[p_i@base, p_{i+1}@base, p_{i+1}@top,
  p_i@top]``, normal ``(p_{i+1} − p_i) × up`` = the right of the edge = outside.

Footprints from façade quads (:func:`footprint_from_quads`): each quad's bottom edge is a
segment of the footprint. Segments that share end points (within ``tol_m``) are chained:

* a **closed chain** is the footprint as drawn;
* an **open chain of three or more segments** is closed by a straight edge from its last
  point back to its first;
* an **open chain of two segments** (a corner, two façades seen) is completed to the
  parallelogram they span;
* a **single segment** (one façade seen) is extruded ``depth_m`` (default
  :data:`DEFAULT_DEPTH_M`) *behind* the façade: away from the nearest camera point when
  camera points are given, else against the quad's right-hand normal (the quad's ring read
  as counter-clockwise from outside).

The footprints of one building's chains are united (shapely), so a porch quad in front of
a main façade becomes a bump of the main block.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np
from shapely.geometry import MultiPolygon, Polygon
from shapely.geometry.polygon import orient
from shapely.ops import unary_union

from facadex.errors import GeometryError, InputError

#: Depth (m) of the block behind a building known by a single façade quad: a typical
#: Amsterdam house or shop depth. An assumption; pass ``depth_m`` to change it.
DEFAULT_DEPTH_M = 12.0
#: LOD value of the blocks: one flat roof on a detailed footprint (3DBAG's LoD1.2).
BLOCK_LOD = "1.2"
#: Quantisation of the written vertices (CityJSON ``transform.scale``), metres.
SCALE_M = 0.001

_GROUND, _ROOF, _WALL = 0, 1, 2
_SURFACES = [{"type": "GroundSurface"}, {"type": "RoofSurface"}, {"type": "WallSurface"}]


# ----------------------------------------------------------------------------- footprint → solid


def _ring_xy(ring, *, ccw: bool) -> np.ndarray:
    """A shapely ring as an (N, 2) array without the closing point, in the wanted sense."""
    xy = np.asarray(ring.coords, dtype=np.float64)[:-1, :2]
    area2 = np.dot(xy[:, 0], np.roll(xy[:, 1], -1)) - np.dot(xy[:, 1], np.roll(xy[:, 0], -1))
    if (area2 > 0) != ccw:
        xy = xy[::-1]
    return xy


def solid_from_footprint(footprint, base_z: float, top_z: float) -> tuple[np.ndarray, list, list]:
    """Extrude a footprint polygon into a closed Solid shell with outward-facing surfaces.

    Parameters
    ----------
    footprint : shapely Polygon or (N, 2) array_like
        Horizontal outline (holes allowed). Any orientation; it is normalised.
    base_z, top_z : float
        Ground and roof heights, ``top_z > base_z``.

    Returns
    -------
    vertices : (2N, 3) float64
        The footprint's points at ``base_z`` (first N) then at ``top_z``.
    shell : list
        CityJSON ``Solid`` boundaries ``[shell]``: a list of surfaces, each a list of rings
        of indices into ``vertices``; ground first, then roof, then one wall per edge.
    values : list
        CityJSON semantic values ``[[...]]`` indexing ground 0, roof 1, wall 2.

    Raises
    ------
    GeometryError
        An empty, invalid or zero-area footprint, or ``top_z <= base_z``.

    Examples
    --------
    >>> v, shell, values = solid_from_footprint([(0, 0), (4, 0), (4, 3), (0, 3)], 0.0, 10.0)
    >>> v.shape, len(shell[0]), values
    ((8, 3), 6, [[0, 1, 2, 2, 2, 2]])
    >>> shell[0][2]          # the wall on the edge (0, 0) → (4, 0): its normal is −y, outward
    [[0, 1, 5, 4]]
    """
    poly = footprint if hasattr(footprint, "exterior") else Polygon(np.asarray(footprint, dtype=np.float64))
    if poly.is_empty or not poly.is_valid or poly.area <= 1e-6:
        raise GeometryError(f"footprint must be a valid polygon with area; got {poly.wkt[:120]}")
    if not top_z > base_z:
        raise GeometryError(f"top_z ({top_z}) must be above base_z ({base_z})")
    rings = [_ring_xy(poly.exterior, ccw=True)] + [_ring_xy(r, ccw=False) for r in poly.interiors]
    n = sum(len(r) for r in rings)
    xy = np.concatenate(rings)
    vertices = np.concatenate([np.column_stack([xy, np.full(n, base_z)]), np.column_stack([xy, np.full(n, top_z)])])
    starts = np.cumsum([0] + [len(r) for r in rings])
    idx = [np.arange(s, e) for s, e in zip(starts[:-1], starts[1:])]
    ground = [(i[::-1]).tolist() for i in idx]
    roof = [(i + n).tolist() for i in idx]
    walls = []
    for i in idx:
        j = np.roll(i, -1)
        quads = np.stack([i, j, j + n, i + n], axis=1)  # (edges, 4)
        walls.extend([[q] for q in quads.tolist()])
    shell = [ground, roof] + walls
    values = [[_GROUND, _ROOF] + [_WALL] * len(walls)]
    return vertices, [shell], values


# ----------------------------------------------------------------------------- quads → footprint


def _bottom_segment(quad: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(start xy, end xy, bottom z, top z) of a vertical façade quad.

    The bottom edge is taken in the ring's own direction, so that the right of
    ``start → end`` is the side the ring's right-hand normal points to (e.g. for
    ``[top a, top b, bottom b, bottom a]``: ``bottom b → bottom a``).
    """
    q = np.asarray(quad, dtype=np.float64)
    if q.ndim != 2 or q.shape[0] < 3 or q.shape[1] != 3:
        raise InputError(f"a façade quad must be (N>=3, 3) x, y, z points; got shape {q.shape}")
    zmin, zmax = float(q[:, 2].min()), float(q[:, 2].max())
    if not zmax > zmin:
        raise InputError("a façade quad must span a height (all its points have the same z)")
    low = np.flatnonzero(q[:, 2] <= zmin + 1e-6 + 0.01 * (zmax - zmin))
    if len(low) != 2:
        raise InputError(f"a façade quad needs exactly two bottom corners; got {len(low)}")
    i, j = low
    a, b = (q[i, :2], q[j, :2]) if j - i == 1 else (q[j, :2], q[i, :2])  # j − i > 1: the ring wraps
    if np.linalg.norm(b - a) < 1e-3:
        raise InputError("a façade quad has a zero-length bottom edge")
    return a, b, zmin, zmax


def _chains(segments: list[tuple[np.ndarray, np.ndarray]], tol_m: float) -> list[list[np.ndarray]]:
    """Group segments into chains of points (end of one = start of the next, within tol)."""
    left = list(range(len(segments)))
    chains = []
    while left:
        k = left.pop(0)
        pts = [segments[k][0], segments[k][1]]
        grown = True
        while grown:
            grown = False
            for m in list(left):
                a, b = segments[m]
                if np.linalg.norm(a - pts[-1]) <= tol_m:
                    pts.append(b)
                elif np.linalg.norm(b - pts[-1]) <= tol_m:
                    pts.append(a)
                elif np.linalg.norm(b - pts[0]) <= tol_m:
                    pts.insert(0, a)
                elif np.linalg.norm(a - pts[0]) <= tol_m:
                    pts.insert(0, b)
                else:
                    continue
                left.remove(m)
                grown = True
        chains.append(pts)
    return chains


def _single_segment_box(a, b, away_from: np.ndarray | None, depth_m: float) -> np.ndarray:
    d = (b - a) / np.linalg.norm(b - a)
    right = np.array([d[1], -d[0]])  # right of a → b: the quad's outward side (see module doc)
    behind = -right
    if away_from is not None:
        mid = 0.5 * (a + b)
        side = float(np.dot(away_from - mid, right))
        if abs(side) < 1e-6:
            raise InputError("the camera point lies on the line of a single façade quad: cannot tell its back")
        behind = -right if side > 0 else right
    return np.array([a, b, b + depth_m * behind, a + depth_m * behind])


def _footprint_pieces(quads, camera_xy, depth_m, tol_m) -> list[tuple[object, str]]:
    """One (polygon, how) per chain of quads (see the module docstring)."""
    if not depth_m > 0:
        raise InputError(f"depth_m must be positive; got {depth_m}")
    segs = [_bottom_segment(q)[:2] for q in quads]
    if not segs:
        raise InputError("no façade quads")
    cams = None if camera_xy is None else np.asarray(camera_xy, dtype=np.float64).reshape(-1, 2)
    pieces = []
    for pts in _chains(segs, tol_m):
        closed = len(pts) > 3 and np.linalg.norm(pts[0] - pts[-1]) <= tol_m
        if closed:
            ring, how = np.array(pts[:-1]), "closed chain"
        elif len(pts) == 2:
            a, b = pts
            away = None
            if cams is not None:
                away = cams[np.argmin(np.linalg.norm(cams - 0.5 * (a + b), axis=1))]
            ring, how = _single_segment_box(a, b, away, depth_m), f"one façade + {depth_m:g} m depth"
        elif len(pts) == 3:
            ring, how = np.array([pts[0], pts[1], pts[2], pts[0] + pts[2] - pts[1]]), "corner completed"
        else:
            ring, how = np.array(pts), "open chain closed"
        poly = Polygon(ring)
        if not poly.is_valid or poly.area <= 1e-6:
            raise GeometryError(f"the façade chain starting at {np.round(pts[0], 2).tolist()} does not close "
                                f"into a simple polygon (area {poly.area:.3g} m²)")
        pieces.append((poly, how))
    return pieces


def footprint_from_quads(quads: Sequence, *, camera_xy=None, depth_m: float = DEFAULT_DEPTH_M, tol_m: float = 0.05):
    """The footprint polygon of a building known by vertical façade quads.

    Parameters
    ----------
    quads : sequence of (4, 3) array_like
        Façade quads (x, y, z), e.g. ``[top a, top b, bottom b, bottom a]``.
    camera_xy : (2,) or (M, 2) array_like, optional
        Camera point(s) the façades were seen from: a single quad's block goes away from the
        nearest one.
    depth_m : float
        Depth behind a single quad.
    tol_m : float
        End points closer than this are the same corner.

    Returns
    -------
    shapely Polygon or MultiPolygon
        The union of the chains' footprints (see the module docstring), oriented
        counter-clockwise.

    Raises
    ------
    InputError
        No quads, malformed quads, a camera point on a single quad's line.
    GeometryError
        A chain whose closed outline crosses itself.

    Examples
    --------
    >>> q = [[0, 0, 9], [10, 0, 9], [10, 0, 0], [0, 0, 0]]
    >>> fp = footprint_from_quads([q], camera_xy=(5, -20), depth_m=8)
    >>> fp.bounds, fp.area
    ((0.0, 0.0, 10.0, 8.0), 80.0)
    """
    return _united([p for p, _ in _footprint_pieces(quads, camera_xy, depth_m, tol_m)])


def _united(pieces):
    """The union of footprint pieces, every exterior counter-clockwise."""
    fp = unary_union(pieces) if len(pieces) > 1 else pieces[0]
    if fp.geom_type == "Polygon":
        return orient(fp, sign=1.0)
    return MultiPolygon([orient(p, sign=1.0) for p in fp.geoms])


# ----------------------------------------------------------------------------- documents


def _reference_system(crs: str) -> str:
    s = str(crs)
    if s.upper().startswith("EPSG:"):
        return f"https://www.opengis.net/def/crs/EPSG/0/{s.split(':', 1)[1]}"
    if s.startswith("http"):
        return s
    raise InputError(f"crs must be 'EPSG:<code>' or an OGC CRS URL; got {crs!r}")


def blocks_document(blocks: Mapping[str, tuple], *, crs: str = "EPSG:7415", title: str | None = None) -> dict:
    """A CityJSON 2.0 document of LOD1 Solid buildings.

    Parameters
    ----------
    blocks : mapping building id → (footprint, base_z, top_z[, attributes])
        ``footprint`` a shapely Polygon/MultiPolygon (or (N, 2) points), heights in the
        CRS's vertical datum; ``attributes`` an optional dict copied into the object.
    crs : str
        ``"EPSG:<code>"`` (default RD New + NAP) or an OGC CRS URL.
    title : str, optional
        ``metadata.title``.

    Returns
    -------
    dict
        CityJSON 2.0 (quantised at 1 mm), one ``Building`` per entry with a ``Solid`` of LOD
        :data:`BLOCK_LOD`; for a MultiPolygon footprint the Building has no geometry of its
        own and one ``BuildingPart`` child (``<id>-<k>``) per piece (CityJSON allows no
        MultiSolid on a Building).
    """
    if not blocks:
        raise InputError("no blocks to write")
    all_v, objects, offset = [], {}, 0
    for bid, spec in blocks.items():
        footprint, base_z, top_z = spec[:3]
        attrs = dict(spec[3]) if len(spec) > 3 and spec[3] else {}
        polys = list(footprint.geoms) if getattr(footprint, "geom_type", "") == "MultiPolygon" else [footprint]
        attrs.setdefault("measuredHeight", round(float(top_z) - float(base_z), 3))
        geoms = []
        for p in polys:
            v, solid, val = solid_from_footprint(p, float(base_z), float(top_z))
            boundaries = [[[(np.asarray(r) + offset).tolist() for r in s] for s in sh] for sh in solid]
            geoms.append({"type": "Solid", "lod": BLOCK_LOD, "boundaries": boundaries,
                          "semantics": {"surfaces": _SURFACES, "values": val}})
            all_v.append(v)
            offset += len(v)
        if len(geoms) == 1:
            objects[str(bid)] = {"type": "Building", "attributes": attrs, "geometry": geoms}
        else:  # a Building may not hold a MultiSolid: one BuildingPart per piece
            parts = [f"{bid}-{k}" for k in range(len(geoms))]
            objects[str(bid)] = {"type": "Building", "attributes": attrs, "geometry": [], "children": parts}
            for pid, g in zip(parts, geoms):
                objects[pid] = {"type": "BuildingPart", "parents": [str(bid)], "geometry": [g]}
    V = np.concatenate(all_v)
    translate = np.floor(V.min(axis=0))
    q = np.round((V - translate) / SCALE_M).astype(np.int64)
    meta = {"referenceSystem": _reference_system(crs)}
    if title:
        meta["title"] = title
    return {"type": "CityJSON", "version": "2.0",
            "transform": {"scale": [SCALE_M] * 3, "translate": translate.tolist()},
            "metadata": meta, "CityObjects": objects, "vertices": q.tolist()}


def _outline_cameras(doc: Mapping) -> np.ndarray | None:
    cams = doc.get("cameras") if isinstance(doc, Mapping) else None
    if not cams:
        return None
    pts = [c["camera_rd"][:2] for c in cams.values() if isinstance(c, Mapping) and "camera_rd" in c]
    return np.asarray(pts, dtype=np.float64) if pts else None


def blocks_from_outlines(outlines: Mapping, *, crs: str = "EPSG:7415", ground_z: float = 0.0,
                         depth_m: float = DEFAULT_DEPTH_M, camera_rd=None,
                         buildings: Iterable[str] | None = None) -> dict:
    """LOD1 blocks (CityJSON 2.0) from named façade quads.

    Parameters
    ----------
    outlines : mapping
        Either ``{"facades": {building: {facade: quad}}, "cameras": {...}}`` (the layout of
        ``facade_outlines.json``) or ``{building: {facade: quad}}`` directly. A quad is four
        (x, y, z) points, x, y in ``crs``, z in metres **above the local ground**. Entries
        that are not non-empty mappings of quads (e.g. ``"uvmapping": {}``) are ignored.
    crs : str
        The quads' horizontal CRS (and the model's vertical datum).
    ground_z : float
        Height of the local ground in the vertical datum (NAP for EPSG:7415); a block runs
        from ``ground_z + min(quad z)`` to ``ground_z + max(quad z)``.
    depth_m : float
        Depth behind a building known by a single façade quad.
    camera_rd : (2,) / (3,) or (M, 2|3) array_like, optional
        Camera point(s) that saw the façades (x, y used). Default: every ``camera_rd`` of
        the document's ``"cameras"``; a single quad's block goes away from the nearest.
    buildings : iterable of str, optional
        Only these buildings.

    Returns
    -------
    dict
        A CityJSON 2.0 document (:func:`blocks_document`), one ``Building`` per outline
        building, with attributes ``facade_names`` and ``footprint_source``.
    """
    facades = outlines.get("facades", outlines) if isinstance(outlines, Mapping) else None
    if not isinstance(facades, Mapping):
        raise InputError("outlines must be a mapping of building → {façade: quad}")
    cams: np.ndarray | None
    if camera_rd is not None:
        cams = np.asarray(camera_rd, dtype=np.float64)
        cams = cams.reshape(-1, cams.shape[-1])[:, :2]
    else:
        cams = _outline_cameras(outlines)
    wanted = None if buildings is None else set(buildings)
    blocks = {}
    for bid, named in facades.items():
        if wanted is not None and bid not in wanted:
            continue
        if not isinstance(named, Mapping) or not named:
            continue
        names = sorted(named)
        quads = [np.asarray(named[n], dtype=np.float64) for n in names]
        try:
            pieces = _footprint_pieces(quads, cams, depth_m, 0.05)
        except (InputError, GeometryError) as exc:
            raise type(exc)(f"building {bid!r}: {exc}") from exc
        fp = _united([poly for poly, _ in pieces])
        z = np.concatenate([q[:, 2] for q in quads])
        src = "; ".join(how for _, how in pieces)
        blocks[bid] = (fp, ground_z + float(z.min()), ground_z + float(z.max()),
                       {"facade_names": names, "footprint_source": src, "ground_z": ground_z})
    if wanted is not None and wanted - set(blocks):
        raise InputError(f"buildings not in the outlines: {', '.join(sorted(wanted - set(blocks)))}")
    return blocks_document(blocks, crs=crs, title="LOD1 blocks from façade outlines (facadex)")
