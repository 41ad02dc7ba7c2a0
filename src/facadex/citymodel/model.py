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
    """

    document: dict
    vertices: np.ndarray
    origin: np.ndarray
    crs: str | None
    version: str
    source_format: Literal["cityjson", "cityjsonseq"] = "cityjson"
    feature_roots: list[list[str]] = field(default_factory=list)
    source_path: Path | None = None

    @property
    def city_objects(self) -> dict:
        return self.document["CityObjects"]

    @property
    def vertices_local(self) -> np.ndarray:
        return self.vertices - self.origin

    def to_local(self, xyz) -> np.ndarray:
        return np.asarray(xyz, dtype=np.float64) - self.origin

    def to_world(self, xyz_local) -> np.ndarray:
        return np.asarray(xyz_local, dtype=np.float64) + self.origin
