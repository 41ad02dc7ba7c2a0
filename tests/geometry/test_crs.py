import pytest

from facadex.errors import CRSError, InputError
from facadex.geometry.crs import parse_reference_system


@pytest.mark.parametrize(
    "value, expected",
    [
        ("urn:ogc:def:crs:EPSG::7415", "EPSG:7415"),
        ("urn:ogc:def:crs:EPSG:7415", "EPSG:7415"),
        ("urn:ogc:def:crs:EPSG:6.18:7415", "EPSG:7415"),
        ("https://www.opengis.net/def/crs/EPSG/0/7415", "EPSG:7415"),
        ("http://www.opengis.net/def/crs/EPSG/0/7415", "EPSG:7415"),
        ("http://opengis.net/def/crs/EPSG/0/2056/", "EPSG:2056"),
        ("EPSG:7415", "EPSG:7415"),
        ("epsg:2056", "EPSG:2056"),
        ("  EPSG::28992 ", "EPSG:28992"),
        ("28992", "EPSG:28992"),
        ("URN:OGC:DEF:CRS:EPSG::2056", "EPSG:2056"),
    ],
)
def test_single_forms(value, expected):
    assert parse_reference_system(value) == expected


@pytest.mark.parametrize(
    "value, expected",
    [
        ("urn:ogc:def:crs,crs:EPSG::28992,crs:EPSG::5709", "EPSG:7415"),
        ("urn:ogc:def:crs,crs:EPSG:6.3:31370,crs:EPSG:6.3:5710", "EPSG:6190"),
        # no official compound code known: the horizontal part
        ("urn:ogc:def:crs,crs:EPSG::2056,crs:EPSG::5728", "EPSG:2056"),
    ],
)
def test_compound_urns(value, expected):
    assert parse_reference_system(value) == expected


@pytest.mark.parametrize("value", [None, "", "   "])
def test_absent_is_none(value):
    assert parse_reference_system(value) is None


@pytest.mark.parametrize(
    "value",
    ["RD New", "urn:ogc:def:crs:OGC:1.3:CRS84", "https://example.com/crs/7415", "EPSG:", "EPSG:0", "urn:ogc:def:crs,foo"],
)
def test_unreadable_raises_with_value(value):
    with pytest.raises(CRSError) as info:
        parse_reference_system(value)
    assert repr(value) in str(info.value)
    assert isinstance(info.value, InputError)


def test_non_string_raises():
    with pytest.raises(CRSError, match="7415"):
        parse_reference_system(7415)
