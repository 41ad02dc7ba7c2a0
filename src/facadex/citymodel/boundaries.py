"""CityJSON boundaries: their nesting per geometry type, walking, flattening, re-indexing, welding.

A CityJSON geometry's ``boundaries`` are nested lists of vertex indices. How deep they nest
depends on the geometry type (CityJSON 2.0, §3.3)::

    type                              boundaries            surfaces within (levels above one)
    MultiPoint, GeometryInstance      [i, ...]              -
    MultiLineString                   [[i, ...], ...]       -
    MultiSurface, CompositeSurface    [surface, ...]        1
    Solid                             [shell, ...]          2
    MultiSolid, CompositeSolid        [solid, ...]          3

with ``surface = [ring, ...]`` (outer ring first) and ``ring = [i, ...]``. ``semantics.values``
nest as deep as the surfaces do (one value per surface). A *path* names one surface:
``(s,)`` in a MultiSurface, ``(shell, s)`` in a Solid, ``(solid, shell, s)`` in a MultiSolid.

Every module that reads or writes boundaries (the reader, the façade extraction, the LOD3
writer, the validator, the metrics, the merge) takes these from here, and so does every
module that welds vertices: a vertex is welded to another when both fall in the same cell of
a grid (:func:`weld_ids` at once, :class:`GridVertices` one by one).

Examples
--------
>>> SURFACE_DEPTH["Solid"]
2
>>> [p for p, _, _ in iter_surfaces([[[[0, 1, 2]], [[2, 1, 3]]]], 2)]
[(0, 0), (0, 1)]
>>> shift_indices([[[0, 1, 2]], [[2, 1, 3]]], 10)
[[[10, 11, 12]], [[12, 11, 13]]]
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = [
    "INDEX_DEPTH",
    "SURFACE_DEPTH",
    "FlatBoundaries",
    "GridVertices",
    "flatten",
    "iter_surfaces",
    "shift_indices",
    "surface_at",
    "unflatten",
    "value_skeleton",
    "weld_ids",
]

#: Levels of lists around a vertex index in ``boundaries``, per geometry type.
INDEX_DEPTH: dict[str, int] = {
    "MultiPoint": 1,
    "GeometryInstance": 1,
    "MultiLineString": 2,
    "MultiSurface": 3,
    "CompositeSurface": 3,
    "Solid": 4,
    "MultiSolid": 5,
    "CompositeSolid": 5,
}
#: Levels of lists around one surface (= the nesting of ``semantics.values``), per surface type.
SURFACE_DEPTH: dict[str, int] = {t: d - 2 for t, d in INDEX_DEPTH.items() if d >= 3}


def iter_surfaces(boundaries: Sequence, depth: int, values: Any = None) -> Iterator[tuple[tuple[int, ...], Any, Any]]:
    """Each surface of ``boundaries`` with its path (and its semantic value when ``values`` is given).

    Parameters
    ----------
    boundaries : nested list
    depth : int
        :data:`SURFACE_DEPTH` of the geometry type.
    values : nested list, optional
        ``semantics.values``; a value missing (or a level that is not a list) gives None.

    Yields
    ------
    path, surface, value
        ``value`` is None where ``values`` gives none.
    """

    def walk(node, vals, d, path):
        if d == 0:
            yield path, node, vals
            return
        for k, child in enumerate(node):
            cv = vals[k] if isinstance(vals, list) and k < len(vals) else None
            yield from walk(child, cv, d - 1, (*path, k))

    yield from walk(boundaries, values, depth, ())


def surface_at(boundaries: Sequence, path: Sequence[int]) -> Any:
    """The node at ``path`` (a surface for a full path, a shell or solid for a shorter one).

    >>> surface_at([[[[0, 1, 2]], [[2, 1, 3]]]], (0, 1))
    [[2, 1, 3]]
    """
    node: Any = boundaries
    for i in path:
        node = node[i]
    return node


def value_skeleton(boundaries: Sequence, depth: int) -> list:
    """``semantics.values`` shaped like ``boundaries``, every value None.

    >>> value_skeleton([[[[0, 1, 2]], [[2, 1, 3]]]], 2)
    [[None, None]]
    """
    if depth == 1:
        return [None] * len(boundaries)
    return [value_skeleton(b, depth - 1) for b in boundaries]


def _is_index(x: Any) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, bool)


def shift_indices(boundary: Any, offset: int) -> Any:
    """Add ``offset`` to every vertex index of a nested boundary list (any type, one
    comprehension per innermost list)."""
    if not isinstance(boundary, list) or not boundary:
        return boundary
    if _is_index(boundary[0]):
        return [i + offset for i in boundary]
    return [shift_indices(b, offset) for b in boundary]


@dataclass(frozen=True)
class FlatBoundaries:
    """A nested boundary list as flat arrays (see :func:`flatten`).

    Attributes
    ----------
    indices : (P,) int64
        Every vertex index, innermost list after innermost list.
    counts : tuple of (n,) int64
        ``counts[0]`` holds one number, the length of the top list; ``counts[k]`` the
        length of every list at level ``k`` (so ``counts[-1]`` are the ring lengths of a
        surface geometry and ``counts[-1].sum() == len(indices)``).
    """

    indices: np.ndarray
    counts: tuple[np.ndarray, ...]

    @property
    def ring_lengths(self) -> np.ndarray:
        return self.counts[-1]

    @property
    def ring_starts(self) -> np.ndarray:
        lens = self.counts[-1]
        return np.cumsum(lens) - lens


def flatten(boundaries: Sequence, index_depth: int) -> FlatBoundaries:
    """Flat arrays of a nested boundary list with ``index_depth`` levels (:data:`INDEX_DEPTH`).

    >>> f = flatten([[[0, 1, 2]], [[2, 1, 3, 4], [5, 6, 7]]], 3)
    >>> f.indices.tolist(), [c.tolist() for c in f.counts]
    ([0, 1, 2, 2, 1, 3, 4, 5, 6, 7], [[2], [1, 2], [3, 4, 3]])
    >>> unflatten(f) == [[[0, 1, 2]], [[2, 1, 3, 4], [5, 6, 7]]]
    True
    """
    level: list = [boundaries]
    counts = []
    for _ in range(index_depth):
        counts.append(np.fromiter((len(n) for n in level), dtype=np.int64, count=len(level)))
        level = [c for n in level for c in n]
    return FlatBoundaries(np.asarray(level, dtype=np.int64).reshape(-1), tuple(counts))


def unflatten(flat: FlatBoundaries, indices: np.ndarray | None = None) -> list:
    """The nested lists of ``flat`` (with ``indices`` instead of ``flat.indices`` if given)."""
    idx = flat.indices if indices is None else np.asarray(indices)
    if len(idx) != len(flat.indices):
        raise ValueError(f"unflatten needs {len(flat.indices)} indices; got {len(idx)}")
    nodes: list = idx.tolist()
    for c in reversed(flat.counts):
        ends = np.cumsum(c)
        starts = ends - c
        nodes = [nodes[a:b] for a, b in zip(starts.tolist(), ends.tolist())]
    return nodes[0]


def _grid_keys(points: np.ndarray, cell_m: float, origin: np.ndarray) -> np.ndarray:
    return np.rint((np.asarray(points, dtype=np.float64).reshape(-1, 3) - origin) / cell_m).astype(np.int64)


def weld_ids(vertices: np.ndarray, cell_m: float, anchor: np.ndarray | None = None) -> np.ndarray:
    """An id per vertex, the same for vertices in the same cell of a grid ``cell_m`` wide.

    The grid is anchored at ``anchor``, by default the vertices' minimum corner (so that
    large world coordinates keep their precision); ids are 0..n-1 in the order of the cells.

    >>> weld_ids(np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0.0001]]), 0.001).tolist()
    [0, 1, 0]
    """
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    if len(v) == 0:
        return np.zeros(0, np.int64)
    key = _grid_keys(v, cell_m, v.min(axis=0) if anchor is None else np.asarray(anchor, np.float64))
    _, inverse = np.unique(key, axis=0, return_inverse=True)
    return inverse.reshape(-1).astype(np.int64)


class GridVertices:
    """A vertex list that welds on a grid: a point added in the cell of an earlier vertex is
    that vertex.

    The grid is the one a CityJSON ``transform`` writes the vertices on (cell = scale,
    anchored at translate), so that two vertices are one exactly when the file would hold
    one integer triple for both. The first vertices (the source's) keep their own ids even
    where two share a cell.

    >>> t = GridVertices(np.array([[0.0, 0, 0], [1, 0, 0]]), cell_m=0.001, origin=np.zeros(3))
    >>> t.index_many(np.array([[1.0002, 0, 0], [2, 0, 0], [2.0004, 0, 0]]))
    [1, 2, 2]
    >>> t.integer_coordinates().tolist()
    [[0, 0, 0], [1000, 0, 0], [2000, 0, 0]]
    """

    def __init__(self, points: np.ndarray, *, cell_m: float, origin: np.ndarray):
        self.cell_m = float(cell_m)
        self.origin = np.asarray(origin, dtype=np.float64).reshape(3)
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        keys = _grid_keys(pts, self.cell_m, self.origin)
        # growing buffers (capacity doubles): ``canonical`` reads them after every few
        # additions, and rebuilding one array from the pieces each time made writing a
        # district quadratic in its vertex count
        self._points = pts.copy()
        self._keys = np.array(keys, dtype=np.int64).reshape(-1, 3)
        self._count = len(pts)
        self._id: dict[tuple[int, int, int], int] = {}
        for i, (a, b, c) in enumerate(self._keys.tolist()):
            self._id.setdefault((a, b, c), i)
        # the weld of each first vertex; a vertex added later always opens a cell of its own
        # (:meth:`_index`), so it is its own weld
        self._first = np.fromiter((self._id[(a, b, c)] for a, b, c in self._keys.tolist()), dtype=np.int64,
                                  count=len(pts))

    def __len__(self) -> int:
        return self._count

    def canonical(self, ids: np.ndarray) -> np.ndarray:
        """The first vertex in the cell of each id (the one every weld goes to).

        >>> t = GridVertices(np.array([[0.0, 0, 0], [0.0002, 0, 0]]), cell_m=0.001, origin=np.zeros(3))
        >>> t.index_many(np.array([[5.0, 0, 0]]))
        [2]
        >>> t.canonical(np.array([1, 2, 0])).tolist()
        [0, 2, 0]
        """
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        if len(ids) and (ids.min() < 0 or ids.max() >= self._count):
            raise IndexError(f"vertex ids outside 0…{self._count - 1}")
        first = len(self._first)
        return np.where(ids < first, self._first[np.minimum(ids, max(first - 1, 0))] if first else ids, ids)

    def cells(self, points: np.ndarray) -> np.ndarray:
        """(n, 3) int64 grid cell of each point (what :meth:`index_keys` takes)."""
        return _grid_keys(points, self.cell_m, self.origin)

    def index_many(self, points: np.ndarray) -> list[int]:
        """The id of each point: the vertex in its cell, or a new vertex."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        return self._index(self.cells(pts).tolist(), pts)

    def index_keys(self, keys: np.ndarray) -> list[int]:
        """:meth:`index_many` of points given by their cells (:meth:`cells`); a new vertex
        is the cell's centre, which is what the file holds for it.

        >>> t = GridVertices(np.zeros((1, 3)), cell_m=0.001, origin=np.zeros(3))
        >>> t.index_keys(np.array([[0, 0, 0], [5, 0, 0], [5, 0, 0]]))
        [0, 1, 1]
        """
        keys = np.asarray(keys, dtype=np.int64).reshape(-1, 3)
        return self._index(keys.tolist(), keys * self.cell_m + self.origin)

    def _index(self, keys: list, pts: np.ndarray) -> list[int]:
        out = []
        fresh: list[int] = []
        for n, k in enumerate(keys):
            key = (k[0], k[1], k[2])
            i = self._id.get(key)
            if i is None:
                i = self._id[key] = self._count + len(fresh)
                fresh.append(n)
            out.append(i)
        if fresh:
            self._append(pts[fresh], np.asarray([keys[n] for n in fresh], dtype=np.int64))
        return out

    def _append(self, pts: np.ndarray, keys: np.ndarray) -> None:
        n, end = self._count, self._count + len(pts)
        if end > len(self._keys):
            cap = max(end, 2 * len(self._keys), 64)
            self._points = np.concatenate([self._points[:n], np.empty((cap - n, 3), np.float64)])
            self._keys = np.concatenate([self._keys[:n], np.empty((cap - n, 3), np.int64)])
        self._points[n:end] = pts
        self._keys[n:end] = keys
        self._count = end

    def points(self) -> np.ndarray:
        """(n, 3) every vertex as given (the first point of its cell)."""
        return self._points[: self._count]

    def integer_coordinates(self) -> np.ndarray:
        """(n, 3) int64 cell of every vertex: ``rint((point - origin) / cell_m)``."""
        return self._keys[: self._count]
