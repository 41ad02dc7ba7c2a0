"""Read CityJSON 1.1/2.0 files and CityJSONSeq streams into a :class:`CityModel`.

What is read
------------
* **CityJSON** (``.json``, ``.city.json``): one document; ``transform`` is undone so that
  :attr:`CityModel.vertices` holds world coordinates (float64).
* **CityJSONSeq** (``.jsonl``, ``.city.jsonl``): the first line is a ``CityJSON`` header
  (``transform``, ``metadata``, empty ``CityObjects``), each further line a
  ``CityJSONFeature`` with its own ``vertices``, quantised with the header's transform.
  The features are merged: their vertices are appended to one global array and their
  boundary indices are offset accordingly; :attr:`CityModel.feature_roots` keeps each
  feature's object ids in file order.
* **A lone CityJSONFeature** (one JSON document of type ``CityJSONFeature`` and no
  header, as 3DBAG's CityBuf test data has): without a header there is no transform, so
  its vertices are taken as world coordinates. When the objects' ``geographicalExtent``
  says otherwise (the vertices were quantised), loading fails and asks for the header.

The CRS comes from ``metadata.referenceSystem`` (:func:`facadex.geometry.crs.parse_reference_system`).
The local origin (:attr:`CityModel.origin`) is the centre of the vertices' bounding box
rounded to 100 m in x and y, and 0 in z (heights stay in the model's vertical datum).

Every city object is checked for the shape later stages rely on (types, nesting depth of
``boundaries`` for its geometry type, vertex indices in range, ``semantics`` surfaces and
values, ``parents``/``children`` lists of ids): a file that breaks one of these is refused
with a :class:`~facadex.errors.CityModelError` naming the file, the object and what is
wrong, never a bare ``KeyError`` or ``IndexError`` later. A file that is not text (a JPEG,
a gzip archive) is named as what it is.

Appearance (textures, materials) of CityJSONSeq features is not merged; geometry
templates are kept in the document but buildings that use them are refused
(:class:`~facadex.errors.UnsupportedGeometryError`), since walls cannot be read from them.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from facadex.citymodel.boundaries import INDEX_DEPTH, SURFACE_DEPTH, shift_indices
from facadex.citymodel.lod import (
    BUILDING_SUBTYPES,
    available_lods,
    building_geometries,
    building_ids,
    building_parts,
    choose_lod,
    is_building_type,
    normalise_lod,
)
from facadex.citymodel.model import DEFAULT_LOD_PREFERENCE, CityModel
from facadex.errors import CityModelError, CRSError, UnsupportedGeometryError
from facadex.fileio import input_name, is_url, read_input_bytes
from facadex.geometry.crs import parse_reference_system

__all__ = [
    "DEFAULT_LOD_PREFERENCE",
    "SUPPORTED_VERSIONS",
    "load_city_model",
    "load_city_model_from_dict",
    "load_city_model_from_features",
    "building_ids",
    "building_geometries",
    "building_parts",
    "available_lods",
    "choose_lod",
    "normalise_lod",
    "read_model_text",
]

SUPPORTED_VERSIONS: tuple[str, ...] = ("1.0", "1.1", "2.0")
_ORIGIN_STEP_M = 100.0


def _check_lod_preference(lod_preference) -> tuple[str, ...]:
    if isinstance(lod_preference, (str, bytes)) or not isinstance(lod_preference, Sequence):
        raise CityModelError(
            f"lod_preference must be a sequence of LOD values such as ('2.2', '1.3'); got {lod_preference!r}"
        )
    return tuple(normalise_lod(v) for v in lod_preference)


def _version(doc: dict, where: str) -> str:
    raw = doc.get("version")
    if raw is None:
        raise CityModelError(f"{where}: the CityJSON document has no 'version'; expected one of {', '.join(SUPPORTED_VERSIONS)}")
    text = str(raw).strip()
    major_minor = ".".join(text.split(".")[:2])
    if major_minor not in SUPPORTED_VERSIONS:
        raise CityModelError(
            f"{where}: CityJSON version {text!r} is not supported (supported: "
            f"{', '.join(SUPPORTED_VERSIONS)}); upgrade the file with 'cjio FILE upgrade save OUT'"
        )
    return major_minor


#: Largest world coordinate accepted (model CRS units): projected CRSs stay within ~4e7 m
#: (and geocentric within ~6.4e6 m); beyond, a vertex is corrupt, and the welding grids'
#: integer cells would overflow.
MAX_COORDINATE = 1e9


def _vertices(raw, transform: dict | None, where: str) -> np.ndarray:
    if raw is None:
        raw = []
    if not isinstance(raw, list):
        raise CityModelError(f"{where}: 'vertices' must be a list of [x, y, z]; got {type(raw).__name__}")
    try:
        v = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise CityModelError(f"{where}: 'vertices' is not a list of [x, y, z] numbers ({exc})") from None
    if v.size == 0:
        return np.zeros((0, 3))
    if v.ndim != 2 or v.shape[1] != 3:
        raise CityModelError(f"{where}: 'vertices' must be a list of [x, y, z]; got an array of shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise CityModelError(f"{where}: 'vertices' holds NaN or infinite coordinates")
    if transform is not None:
        scale, translate = _transform(transform, where)
        v = v * scale + translate
    if np.any(np.abs(v) > MAX_COORDINATE):
        raise CityModelError(f"{where}: 'vertices' has coordinates beyond {MAX_COORDINATE:.0e} (largest "
                             f"{float(np.max(np.abs(v))):.3g}): no map projection reaches them; the file is corrupt "
                             f"or its 'transform' is wrong")
    return v


def _transform(transform, where: str) -> tuple[np.ndarray, np.ndarray]:
    """``scale`` and ``translate`` of a CityJSON ``transform``, checked."""
    problem = None
    try:
        scale = np.asarray(transform["scale"], dtype=np.float64).reshape(3)
        translate = np.asarray(transform["translate"], dtype=np.float64).reshape(3)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        problem = str(exc) or type(exc).__name__
    else:
        if not (np.all(np.isfinite(scale)) and np.all(np.isfinite(translate))):
            problem = "NaN or infinite values"
        elif np.any(scale == 0):
            problem = f"a zero scale {scale.tolist()}"
    if problem is not None:
        raise CityModelError(f"{where}: 'transform' needs 'scale' (non-zero) and 'translate' of 3 finite numbers "
                             f"({problem})")
    return scale, translate


#: Levels of lists above the rings (lists of vertex indices) of each geometry type.
_RING_LEVELS = {t: d - 1 for t, d in INDEX_DEPTH.items() if t != "GeometryInstance"}
#: Levels of lists in ``semantics.values`` (one value per surface; per point or line for those).
_VALUE_LEVELS = {"MultiPoint": 1, "MultiLineString": 1, **SURFACE_DEPTH}


def _flatten_rings(boundaries, levels: int, what: str) -> list:
    """Every vertex index of ``boundaries`` nested ``levels`` lists above its rings."""
    nodes = [boundaries]
    for level in range(levels + 1):
        if any(type(n) is not list for n in nodes):
            raise CityModelError(f"{what}: 'boundaries' must be vertex indices nested {levels + 1} lists deep")
        if level < levels:
            nodes = [child for n in nodes for child in n]
    flat: list = []
    for ring in nodes:
        flat.extend(ring)
    return flat


def _check_indices(flat: list, n_vertices: int, what: str) -> None:
    if not flat:
        return
    if set(map(type, flat)) - {int}:  # bools and floats too: JSON has no other integer
        odd = next(i for i in flat if type(i) is not int)
        raise CityModelError(f"{what}: 'boundaries' holds {odd!r} where a vertex index (an integer) belongs")
    lo, hi = min(flat), max(flat)
    if lo < 0 or hi >= n_vertices:
        raise CityModelError(f"{what}: 'boundaries' refers to vertex {lo if lo < 0 else hi}, but there are "
                             f"{n_vertices} vertices; the file is corrupt or was cut")


def _check_semantics(sem, levels: int, what: str) -> None:
    if sem is None:
        return
    if not isinstance(sem, dict):
        raise CityModelError(f"{what}: 'semantics' must be an object with 'surfaces' and 'values'")
    surfaces = sem.get("surfaces", [])
    if not isinstance(surfaces, list) or not all(isinstance(x, dict) and isinstance(x.get("type"), str)
                                                 for x in surfaces):
        raise CityModelError(f"{what}: 'semantics.surfaces' must be a list of objects with a 'type'")
    nodes: list = [sem.get("values")]
    for _ in range(levels):
        nodes = [n for n in nodes if n is not None]
        if any(type(n) is not list for n in nodes):
            raise CityModelError(f"{what}: 'semantics.values' is not nested as the boundaries are")
        nodes = [child for n in nodes for child in n]
    for value in nodes:
        if value is not None and (type(value) is not int or not 0 <= value < len(surfaces)):
            raise CityModelError(f"{what}: 'semantics.values' holds {value!r}, not an index of its "
                                 f"{len(surfaces)} semantic surface(s) or null")


def _check_geometry(geom, n_vertices: int, what: str) -> None:
    if not isinstance(geom, dict) or not isinstance(geom.get("type"), str):
        raise CityModelError(f"{what}: a geometry must be an object with a 'type'")
    gtype = geom["type"]
    if gtype == "GeometryInstance":
        ref = geom.get("boundaries")
        if type(ref) is not list or len(ref) != 1:
            raise CityModelError(f"{what}: a GeometryInstance's 'boundaries' must be [one vertex index]")
        _check_indices(ref, n_vertices, what)
        return
    levels = _RING_LEVELS.get(gtype)
    if levels is None:
        raise CityModelError(f"{what}: unknown geometry type {gtype!r} (known: "
                             f"{', '.join(sorted(_RING_LEVELS))}, GeometryInstance)")
    lod = geom.get("lod")
    if lod is not None and (isinstance(lod, bool) or not isinstance(lod, (str, int, float))):
        raise CityModelError(f"{what}: 'lod' must be a string such as \"2.2\"; got {lod!r}")
    _check_indices(_flatten_rings(geom.get("boundaries", []), levels, what), n_vertices, what)
    _check_semantics(geom.get("semantics"), _VALUE_LEVELS[gtype], what)


def _check_objects(objects: dict, n_vertices: int, where: str) -> None:
    """The shape every later stage relies on; templates refused on buildings and their parts."""
    for oid, obj in objects.items():
        if not isinstance(obj, dict) or not isinstance(obj.get("type"), str):
            raise CityModelError(f"{where}: city object {oid!r} has no 'type' (a string)")
        otype = obj["type"]
        for key in ("parents", "children"):
            ids = obj.get(key)
            if ids is not None and (type(ids) is not list or not all(isinstance(i, str) for i in ids)):
                raise CityModelError(f"{where}: city object {oid!r}: {key!r} must be a list of object ids")
        if obj.get("attributes") is not None and not isinstance(obj["attributes"], dict):
            raise CityModelError(f"{where}: city object {oid!r}: 'attributes' must be an object")
        geometries = obj.get("geometry")
        if geometries is None:
            continue
        if type(geometries) is not list:
            raise CityModelError(f"{where}: city object {oid!r}: 'geometry' must be a list")
        building = is_building_type(otype) or otype.lstrip("+") in BUILDING_SUBTYPES
        for gi, geom in enumerate(geometries):
            _check_geometry(geom, n_vertices, f"{where}: city object {oid!r}, geometry {gi}")
            if building and geom["type"] == "GeometryInstance":
                raise UnsupportedGeometryError(
                    f"{where}: city object {oid!r} ({otype}) uses a GeometryInstance (geometry "
                    "template); facadex needs explicit surfaces: expand the templates first "
                    "(e.g. 'cjio FILE vertices_clean save OUT' after resolving templates) or drop the object"
                )


def _origin(vertices: np.ndarray, fallback=None) -> np.ndarray:
    if len(vertices) == 0:
        base = np.zeros(3) if fallback is None else np.asarray(fallback, dtype=np.float64).reshape(3)
        centre = base
    else:
        centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    origin = np.round(centre / _ORIGIN_STEP_M) * _ORIGIN_STEP_M
    origin[2] = 0.0
    return origin


def _crs(doc: dict, where: str) -> str | None:
    metadata = doc.get("metadata") or {}
    if not isinstance(metadata, dict):
        raise CityModelError(f"{where}: 'metadata' must be an object")
    try:
        return parse_reference_system(metadata.get("referenceSystem"))
    except CRSError as exc:
        raise CRSError(f"{where}: {exc}") from None


def _require_cityjson(doc, where: str) -> dict:
    if not isinstance(doc, dict) or doc.get("type") != "CityJSON":
        got = doc.get("type") if isinstance(doc, dict) else type(doc).__name__
        raise CityModelError(
            f"{where} is not a CityJSON document (type={got!r}); facadex reads CityJSON 1.1/2.0 "
            "(.city.json) and CityJSONSeq (.city.jsonl); convert CityGML with citygml-tools first"
        )
    if not isinstance(doc.get("CityObjects"), dict):
        raise CityModelError(f"{where}: 'CityObjects' must be an object mapping ids to city objects")
    return doc


def load_city_model_from_dict(
    doc: dict,
    *,
    lod_preference: Sequence = DEFAULT_LOD_PREFERENCE,
    source_path: Path | None = None,
) -> CityModel:
    """Build a :class:`CityModel` from a parsed CityJSON document.

    Parameters
    ----------
    doc : dict
        A ``CityJSON`` document (1.0, 1.1 or 2.0). It is not modified; the model's
        document is a shallow copy without ``vertices`` and ``transform``.
    lod_preference : sequence of str
        Checked for form here; the choice itself happens in :func:`building_geometries`.
    source_path : Path, optional

    Raises
    ------
    CityModelError, UnsupportedGeometryError, CRSError
    """
    _check_lod_preference(lod_preference)
    where = str(source_path) if source_path else "CityJSON document"
    doc = _require_cityjson(doc, where)
    version = _version(doc, where)
    vertices = _vertices(doc.get("vertices"), doc.get("transform"), where)
    _check_objects(doc["CityObjects"], len(vertices), where)
    document = {k: v for k, v in doc.items() if k not in ("vertices", "transform")}
    fallback = _transform(doc["transform"], where)[1] if doc.get("transform") is not None else None
    return CityModel(
        document=document,
        vertices=vertices,
        origin=_origin(vertices, fallback),
        crs=_crs(doc, where),
        version=version,
        source_format="cityjson",
        feature_roots=[list(doc["CityObjects"])],
        source_path=source_path,
    )


def load_city_model_from_features(
    header: dict,
    features: Sequence[dict],
    *,
    lod_preference: Sequence = DEFAULT_LOD_PREFERENCE,
    source_path: Path | None = None,
) -> CityModel:
    """Build a :class:`CityModel` from a CityJSONSeq header and its features.

    Each feature's ``vertices`` are quantised with the header's ``transform``; they are
    appended to one global array and the feature's boundary indices are offset by the
    number of vertices before it.
    """
    _check_lod_preference(lod_preference)
    where = str(source_path) if source_path else "CityJSONSeq"
    header = _require_cityjson(header, f"{where} (header, line 1)")
    version = _version(header, where)
    transform = header.get("transform")
    objects: dict = dict(header["CityObjects"])
    roots: list[list[str]] = []
    blocks = [_vertices(header.get("vertices"), transform, where)]
    count = len(blocks[0])
    _check_objects(objects, count, f"{where} (header, line 1)")
    for line_no, feature in enumerate(features, start=2):
        fwhere = f"{where} line {line_no}"
        if not isinstance(feature, dict) or feature.get("type") != "CityJSONFeature":
            got = feature.get("type") if isinstance(feature, dict) else type(feature).__name__
            raise CityModelError(f"{fwhere}: expected a CityJSONFeature, got type={got!r}")
        fobjects = feature.get("CityObjects")
        if not isinstance(fobjects, dict):
            raise CityModelError(f"{fwhere}: the feature has no 'CityObjects'")
        fverts = _vertices(feature.get("vertices"), transform, fwhere)
        _check_objects(fobjects, len(fverts), fwhere)
        ids = []
        for oid, obj in fobjects.items():
            if oid in objects:
                raise CityModelError(f"{fwhere}: city object id {oid!r} appears twice in the stream")
            if count and obj.get("geometry"):
                obj = dict(obj)
                obj["geometry"] = [dict(g, boundaries=shift_indices(g.get("boundaries", []), count)) for g in obj["geometry"]]
            objects[oid] = obj
            ids.append(oid)
        roots.append(ids)
        blocks.append(fverts)
        count += len(fverts)
    vertices = np.concatenate(blocks, axis=0) if count else np.zeros((0, 3))
    document = {k: v for k, v in header.items() if k not in ("vertices", "transform", "CityObjects")}
    document["CityObjects"] = objects
    return CityModel(
        document=document,
        vertices=vertices,
        origin=_origin(vertices, _transform(transform, where)[1] if transform is not None else None),
        crs=_crs(header, where),
        version=version,
        source_format="cityjsonseq",
        feature_roots=roots,
        source_path=source_path,
    )


def _is_extent(value) -> bool:
    return (type(value) is list and len(value) == 6
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x) for x in value))


def _lone_feature(feature: dict, lod_preference, path: Path) -> CityModel:
    where = f"{path} (a CityJSONFeature without header)"
    objects = feature.get("CityObjects")
    if not isinstance(objects, dict):
        raise CityModelError(f"{where}: the feature has no 'CityObjects'")
    vertices = _vertices(feature.get("vertices"), None, where)
    _check_objects(objects, len(vertices), where)
    extents = np.array(
        [o["geographicalExtent"] for o in objects.values() if _is_extent(o.get("geographicalExtent"))],
        dtype=np.float64,
    ).reshape(-1, 6)
    if len(vertices) and len(extents):
        lo, hi = extents[:, :3].min(axis=0), extents[:, 3:].max(axis=0)
        margin = 1.0 + 0.01 * (hi - lo)
        if np.any(vertices.min(axis=0) < lo - margin) or np.any(vertices.max(axis=0) > hi + margin):
            raise CityModelError(
                f"{where}: its vertices do not fall in the objects' geographicalExtent, so they "
                "are quantised; put the CityJSONSeq header (with 'transform') on the first line"
            )
    header = {"type": "CityJSON", "version": "2.0", "CityObjects": {}, "vertices": []}
    model = load_city_model_from_features(header, [feature], lod_preference=lod_preference, source_path=path)
    return model


#: Leading bytes of files people give by mistake, and what to call them.
_NOT_TEXT = (
    (b"\xff\xd8\xff", "a JPEG image"),
    (b"\x89PNG\r\n\x1a\n", "a PNG image"),
    (b"GIF8", "a GIF image"),
    (b"II*\x00", "a TIFF image"),
    (b"MM\x00*", "a TIFF image"),
    (b"RIFF", "a RIFF file (a WebP image?)"),
    (b"%PDF", "a PDF document"),
    (b"PK\x03\x04", "a ZIP archive (unpack it first)"),
    (b"\x1f\x8b", "gzip-compressed (decompress it first: gunzip FILE)"),
    (b"\x28\xb5\x2f\xfd", "zstd-compressed (decompress it first)"),
)


def read_model_text(path) -> str:
    """The text of a city model file, or a :class:`CityModelError` that says what it is instead.

    Missing files, folders, binary files (a JPEG, a gzip archive: named as such) and text
    that is not UTF-8 are refused with a message naming the file. A UTF-8 BOM is dropped.
    ``path`` may be an fsspec URL (``s3://…``, :mod:`facadex.fileio`).
    """
    path = input_name(path)
    if not is_url(path):
        if not path.exists():
            raise CityModelError(f"city model file not found: {path}; check the path")
        if not path.is_file():
            raise CityModelError(f"{path} is not a file; give a .city.json or .city.jsonl file")
    try:
        data = read_input_bytes(path)
    except FileNotFoundError:
        raise CityModelError(f"city model file not found: {path}; check the path") from None
    except OSError as exc:
        raise CityModelError(f"cannot read {path}: {exc.strerror or exc}") from None
    for magic, what in _NOT_TEXT:
        if data.startswith(magic):
            raise CityModelError(f"{path} is not CityJSON: it is {what}, not text; give a CityJSON (.city.json) "
                                 "or CityJSONSeq (.city.jsonl) file")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise CityModelError(
            f"{path} is not CityJSON: it is not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
            "give a CityJSON (.city.json) or CityJSONSeq (.city.jsonl) file"
        ) from None


def _parse_json(text: str, where: str):
    """``json.loads``, with nesting too deep for the parser as a :class:`CityModelError`."""
    try:
        return json.loads(text)
    except RecursionError:
        raise CityModelError(f"{where}: its JSON is nested too deeply to be CityJSON") from None


def load_city_model(path, *, lod_preference: Sequence = DEFAULT_LOD_PREFERENCE) -> CityModel:
    """Read a CityJSON file or CityJSONSeq stream.

    Parameters
    ----------
    path : str or Path
        ``.json`` / ``.city.json`` (CityJSON 1.1, 2.0; 1.0 is read too) or ``.jsonl`` /
        ``.city.jsonl`` (CityJSONSeq). The content decides, not the suffix.
    lod_preference : sequence of str
        Checked for form; used later by :func:`building_geometries` and the façade
        extraction (default 2.2 > 1.3 > 1.2 > highest present).

    Returns
    -------
    CityModel
        One global float64 vertex array in world coordinates, every object in
        ``document["CityObjects"]``, ``crs`` as ``"EPSG:<code>"`` or None.

    Raises
    ------
    CityModelError
        Missing file, invalid JSON, a document that is not CityJSON, an unsupported
        version; the message says what to do.
    UnsupportedGeometryError
        A building (or part) that uses a GeometryInstance; the message names the object.
    CRSError
        A ``referenceSystem`` that cannot be read.
    """
    path = input_name(path)
    text = read_model_text(path)
    try:
        doc = _parse_json(text, str(path))
    except json.JSONDecodeError as whole_error:
        lines = [ln for ln in text.splitlines() if ln.strip()]
        try:
            first = _parse_json(lines[0], f"{path} line 1") if lines else None
        except (json.JSONDecodeError, CityModelError):
            first = None
        if not (isinstance(first, dict) and first.get("type") == "CityJSON"):
            raise CityModelError(
                f"{path} is not valid JSON ({whole_error.msg} at line {whole_error.lineno}, column "
                f"{whole_error.colno}) nor a CityJSONSeq stream whose first line is a CityJSON header; "
                "check that the file is complete (not truncated) and is CityJSON"
            ) from None
        features = []
        for no, line in enumerate(lines[1:], start=2):
            try:
                features.append(_parse_json(line, f"{path} line {no}"))
            except json.JSONDecodeError as exc:
                raise CityModelError(
                    f"{path} line {no} is not valid JSON ({exc.msg}); each line of a CityJSONSeq "
                    "file must be one complete CityJSONFeature"
                ) from None
        return load_city_model_from_features(first, features, lod_preference=lod_preference, source_path=path)
    if isinstance(doc, dict) and doc.get("type") == "CityJSONFeature":
        return _lone_feature(doc, lod_preference, path)
    return load_city_model_from_dict(doc, lod_preference=lod_preference, source_path=path)
