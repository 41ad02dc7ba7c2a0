"""Coordinate reference systems: read the forms CityJSON files use for ``referenceSystem``.

CityJSON 1.0 wrote ``urn:ogc:def:crs:EPSG::7415``; 1.1 and 2.0 write
``https://www.opengis.net/def/crs/EPSG/0/7415``; tools in the wild also write ``http://``
URLs, URNs with a version (``urn:ogc:def:crs:EPSG:6.18:7415``) or without the double colon
(``urn:ogc:def:crs:EPSG:7415``), and plain ``EPSG:7415``. :func:`parse_reference_system`
turns every one of them into ``"EPSG:<code>"``.
"""

from __future__ import annotations

import re

from facadex.errors import CRSError

__all__ = ["parse_reference_system", "COMPOUND_HORIZONTAL_VERTICAL"]

# A few well-known horizontal + vertical pairs that have an official compound code. Other
# pairs resolve to the horizontal code (see parse_reference_system).
COMPOUND_HORIZONTAL_VERTICAL: dict[tuple[int, int], int] = {
    (28992, 5709): 7415,  # Amersfoort / RD New + NAP height
    (31370, 5710): 6190,  # Belge 1972 / Belgian Lambert 72 + Ostend height
}

_EPSG_TAIL = re.compile(
    r"""^(?:
        urn:ogc:def:crs:epsg:(?:[0-9.]*:)?(?P<urn>\d+)        # urn:ogc:def:crs:EPSG:[version]:code
      | https?://(?:www\.)?opengis\.net/def/crs/epsg/[0-9.]+/(?P<url>\d+)/?
      | epsg:{1,2}(?P<plain>\d+)
      | (?P<bare>\d+)
    )$""",
    re.IGNORECASE | re.VERBOSE,
)
_COMPOUND_PART = re.compile(r"crs:epsg:(?:[0-9.]*:)?(\d+)", re.IGNORECASE)


def _single(value: str) -> int | None:
    m = _EPSG_TAIL.match(value.strip())
    if m is None:
        return None
    return int(next(g for g in m.groups() if g is not None))


def parse_reference_system(value: str | None) -> str | None:
    """Return ``"EPSG:<code>"`` for a CityJSON ``referenceSystem`` value.

    Parameters
    ----------
    value : str or None
        Any of the forms in use: ``urn:ogc:def:crs:EPSG::7415``,
        ``urn:ogc:def:crs:EPSG:7415``, ``urn:ogc:def:crs:EPSG:6.18:7415``,
        ``http(s)://www.opengis.net/def/crs/EPSG/0/7415``, ``EPSG:7415`` (any case), a bare code ``7415``, or a
        compound URN ``urn:ogc:def:crs,crs:EPSG::28992,crs:EPSG::5709``.

    Returns
    -------
    str or None
        ``"EPSG:<code>"``; None when ``value`` is None or empty. A compound URN gives its
        official compound code where one is known (28992 + 5709 → ``EPSG:7415``), else the
        code of its first (horizontal) part: facadex works in the horizontal CRS and takes
        heights as they are in the file.

    Raises
    ------
    CRSError
        When the value is not one of these forms; the message quotes it.

    Examples
    --------
    >>> parse_reference_system("https://www.opengis.net/def/crs/EPSG/0/7415")
    'EPSG:7415'
    >>> parse_reference_system("urn:ogc:def:crs:EPSG::28992")
    'EPSG:28992'
    >>> parse_reference_system("urn:ogc:def:crs,crs:EPSG::28992,crs:EPSG::5709")
    'EPSG:7415'
    >>> parse_reference_system(None) is None
    True
    """
    if value is None:
        return None
    if not isinstance(value, str):
        raise CRSError(f"referenceSystem must be a string; got {value!r}")
    text = value.strip()
    if not text:
        return None
    if text.lower().startswith("urn:ogc:def:crs,"):
        codes = [int(c) for c in _COMPOUND_PART.findall(text)]
        if not codes:
            raise CRSError(f"cannot read an EPSG code from the compound CRS {value!r}")
        if len(codes) >= 2 and (codes[0], codes[1]) in COMPOUND_HORIZONTAL_VERTICAL:
            return f"EPSG:{COMPOUND_HORIZONTAL_VERTICAL[(codes[0], codes[1])]}"
        return f"EPSG:{codes[0]}"
    code = _single(text)
    if code is None or code <= 0:
        raise CRSError(
            f"cannot read the reference system {value!r}: expected an EPSG code such as "
            "'https://www.opengis.net/def/crs/EPSG/0/7415', 'urn:ogc:def:crs:EPSG::7415' "
            "or 'EPSG:7415'"
        )
    return f"EPSG:{code}"
