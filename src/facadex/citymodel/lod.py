"""Buildings of a city model and the geometry chosen for each (the LOD choice).

The 3DBAG layout is the reference case: a top-level ``Building`` holds the attributes and
an LOD 0 footprint; its ``BuildingPart`` children hold the Solids at LOD 1.2, 1.3 and 2.2.
Other models put the geometry on the Building itself (cjio's ``multi_lod.json``) or on
parts only (Den Haag, Zürich). :func:`building_geometries` gathers a building's own
geometries and those of its parts (recursively) at one LOD.

LOD values are compared as normalised strings: ``2``, ``2.0`` and ``"2"`` are the same
LOD, ``1.2`` (a JSON number, as CityJSON 1.0 wrote it) equals ``"1.2"``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from facadex.citymodel.model import DEFAULT_LOD_PREFERENCE, CityModel
from facadex.errors import CityModelError, UnsupportedGeometryError

__all__ = [
    "SURFACE_GEOMETRY_TYPES",
    "BUILDING_SUBTYPES",
    "normalise_lod",
    "is_building_type",
    "building_ids",
    "building_parts",
    "descendants",
    "available_lods",
    "choose_lod",
    "building_geometries",
]

SURFACE_GEOMETRY_TYPES: frozenset[str] = frozenset(
    {"MultiSurface", "CompositeSurface", "Solid", "MultiSolid", "CompositeSolid"}
)
# Types whose name starts with "Building" but that are not buildings themselves.
BUILDING_SUBTYPES: frozenset[str] = frozenset(
    {
        "BuildingPart",
        "BuildingInstallation",
        "BuildingConstructiveElement",
        "BuildingFurniture",
        "BuildingRoom",
        "BuildingStorey",
        "BuildingUnit",
    }
)


def normalise_lod(value) -> str:
    """Return an LOD value as a canonical string.

    >>> normalise_lod(2), normalise_lod("2.0"), normalise_lod(1.2), normalise_lod("2.2")
    ('2', '2', '1.2', '2.2')
    """
    text = str(value).strip()
    try:
        number = float(text)
    except ValueError:
        return text
    if number.is_integer():
        return str(int(number))
    return repr(number)


def _lod_rank(lod: str) -> tuple[int, float, str]:
    try:
        return (1, float(lod), lod)
    except ValueError:
        return (0, 0.0, lod)


def is_building_type(object_type: str) -> bool:
    """True for ``Building`` and building-like types (extensions such as ``+BuildingZ``).

    >>> is_building_type("Building"), is_building_type("BuildingPart"), is_building_type("+BuildingX")
    (True, False, True)
    """
    name = object_type.lstrip("+")
    return name.startswith("Building") and name not in BUILDING_SUBTYPES


def building_ids(model: CityModel) -> list[str]:
    """Ids of the buildings of ``model``, in document order.

    A building is a top-level object (no ``parents``, or none of its parents present in
    the file) whose type is ``Building`` or building-like (see :func:`is_building_type`).
    A ``BuildingPart`` whose parents are all missing (a clipped excerpt) counts as a
    building too, so that its walls are not lost.
    """
    objects = model.city_objects
    out = []
    for oid, obj in objects.items():
        otype = obj.get("type", "")
        parents = [p for p in obj.get("parents", []) or [] if p in objects]
        if parents:
            continue
        if is_building_type(otype) or otype == "BuildingPart":
            out.append(oid)
    return out


def building_parts(model: CityModel, building_id: str) -> list[str]:
    """The building and its ``BuildingPart`` descendants, building first, depth first."""
    if building_id not in model.city_objects:
        raise CityModelError(f"no city object with id {building_id!r} in the model")
    return descendants(model, building_id, only_type="BuildingPart")


def descendants(model: CityModel, object_id: str, *, only_type: str | None = None) -> list[str]:
    """The object and its descendants through ``children`` (those of type ``only_type``
    where given, and theirs), object first, depth first; ids not in the model are skipped."""
    objects = model.city_objects
    out, stack, seen = [], [object_id], set()
    while stack:
        oid = stack.pop()
        if oid in seen or oid not in objects:
            continue
        seen.add(oid)
        out.append(oid)
        children = [c for c in objects[oid].get("children", []) or []
                    if only_type is None or objects.get(c, {}).get("type") == only_type]
        stack.extend(reversed(children))
    return out


def _surface_geometries(model: CityModel, building_id: str) -> list[tuple[str, int, str]]:
    objects = model.city_objects
    found = []
    for oid in building_parts(model, building_id):
        for gi, geom in enumerate(objects[oid].get("geometry", []) or []):
            gtype = geom.get("type")
            if gtype == "GeometryInstance":
                raise UnsupportedGeometryError(
                    f"city object {oid!r} uses a GeometryInstance (geometry template); facadex "
                    "needs explicit surfaces: expand the templates first (e.g. with cjio)"
                )
            if gtype in SURFACE_GEOMETRY_TYPES:
                found.append((oid, gi, normalise_lod(geom.get("lod", ""))))
    return found


def available_lods(model: CityModel, building_id: str) -> list[str]:
    """LODs of the surface geometries of a building and its parts, lowest first."""
    return sorted({lod for _, _, lod in _surface_geometries(model, building_id)}, key=_lod_rank)


def choose_lod(present: Iterable[str], lod=None, lod_preference: Sequence = DEFAULT_LOD_PREFERENCE) -> str | None:
    """Pick an LOD among ``present``.

    An explicit ``lod`` must be present (else :class:`CityModelError`). Otherwise the first
    entry of ``lod_preference`` that is present, else the highest LOD present; None when
    nothing is present.

    >>> choose_lod(["1.2", "1.3", "2.2"]), choose_lod(["1", "2"]), choose_lod([])
    ('2.2', '2', None)
    >>> choose_lod(["1.2", "2.2"], lod=1.2)
    '1.2'
    """
    present = sorted({normalise_lod(p) for p in present}, key=_lod_rank)
    if lod is not None:
        want = normalise_lod(lod)
        if want not in present:
            raise CityModelError(
                f"LOD {want} is not in the model for this building (present: "
                f"{', '.join(present) or 'none'}); choose one of those or leave the LOD unset"
            )
        return want
    for pref in lod_preference:
        if normalise_lod(pref) in present:
            return normalise_lod(pref)
    return present[-1] if present else None


def building_geometries(
    model: CityModel,
    building_id: str,
    lod=None,
    lod_preference: Sequence = DEFAULT_LOD_PREFERENCE,
) -> list[tuple[str, int]]:
    """The (object id, geometry index) pairs of one building at the chosen LOD.

    Parameters
    ----------
    model : CityModel
    building_id : str
        A top-level building (see :func:`building_ids`).
    lod : str or number, optional
        Explicit LOD; :class:`CityModelError` when the building has none at that LOD.
    lod_preference : sequence of str
        Used when ``lod`` is None; default 2.2 > 1.3 > 1.2, then the highest present.

    Returns
    -------
    list of (str, int)
        Surface geometries (Solid, CompositeSolid, MultiSolid, MultiSurface,
        CompositeSurface) of the building and of its BuildingParts at that LOD, building
        first, parts depth first; empty when the building has no surface geometry.

    Raises
    ------
    UnsupportedGeometryError
        When the building or one of its parts uses a GeometryInstance.
    """
    geoms = _surface_geometries(model, building_id)
    try:
        chosen = choose_lod((g[2] for g in geoms), lod, lod_preference)
    except CityModelError as exc:
        raise CityModelError(f"building {building_id!r}: {exc}") from None
    return [(oid, gi) for oid, gi, glod in geoms if glod == chosen]
