"""The parsed city model shared by every stage.

:func:`facadex.citymodel.reader.load_city_model` builds it from CityJSON 1.1/2.0 or
CityJSONSeq. The document is normalised so that later stages see one shape:

* ``document["CityObjects"]`` holds every object of the file (all features of a
  CityJSONSeq merged); geometry ``boundaries`` index into :attr:`CityModel.vertices`
  (one global array, quantisation undone);
* ``document`` keeps every other top-level member (``metadata``, ``extensions``, ...)
  untouched, except ``vertices`` and ``transform``, which live in :attr:`vertices`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

DEFAULT_LOD_PREFERENCE: tuple[str, ...] = ("2.2", "1.3", "1.2")


@dataclass
class CityModel:
    """A city model in memory.

    Attributes
    ----------
    document : dict
        The CityJSON document, normalised as described in the module docstring.
    vertices : (N, 3) float64
        World coordinates in the model CRS (``transform`` applied).
    origin : (3,) float64
        Local-frame origin; ``local = world - origin``.
    crs : str or None
        ``"EPSG:<code>"`` read from ``metadata.referenceSystem``, None when absent.
    version : str
        CityJSON version of the source ("1.1", "2.0").
    source_format : {"cityjson", "cityjsonseq"}
    feature_roots : list of list of str
        For CityJSONSeq: the ids of each feature's objects, in file order (to write back
        per feature). For a plain file: one entry with every object id.
    source_path : Path or None
    weld_origin : (3,) float64 or None
        Corner of the grid vertices are welded on (:func:`welded_ids`); None: the
        vertices' minimum corner. A part of a model (:func:`facadex.citymodel.part.model_part`)
        keeps its whole's, so that its vertices weld as they do in the whole.
    """

    document: dict
    vertices: np.ndarray
    origin: np.ndarray
    crs: str | None
    version: str
    source_format: Literal["cityjson", "cityjsonseq"] = "cityjson"
    feature_roots: list[list[str]] = field(default_factory=list)
    source_path: Path | None = None
    weld_origin: np.ndarray | None = None

    @property
    def city_objects(self) -> dict:
        return self.document["CityObjects"]

    @functools.cached_property
    def vertices_local(self) -> np.ndarray:
        """(N, 3) :attr:`vertices` in the local frame, computed once (read-only: every
        stage shares it; replacing :attr:`vertices` is not supported)."""
        local = np.asarray(self.vertices, np.float64) - self.origin
        local.flags.writeable = False
        return local

    def __getstate__(self):  # the local vertices are recomputed where they are needed, not shipped
        return {k: v for k, v in self.__dict__.items() if k != "vertices_local"}

    def __setstate__(self, state):
        self.__dict__.update(state)

    def to_local(self, xyz) -> np.ndarray:
        return np.asarray(xyz, dtype=np.float64) - self.origin

    def to_world(self, xyz_local) -> np.ndarray:
        return np.asarray(xyz_local, dtype=np.float64) + self.origin
