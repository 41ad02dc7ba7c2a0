"""Fuzzing the CityJSON and CityJSONSeq readers: any input is a model or one clear error.

Random bytes, truncated and garbled text, and documents with one value anywhere replaced
by a value of another type (or deleted) must give either a :class:`CityModel` whose
buildings the next stages read (façades, triangles) or a :class:`FacadexError` whose
message names the file, never a bare ``KeyError``/``TypeError``/``IndexError``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from PIL import Image

from facadex.citymodel.facades import extract_facades
from facadex.citymodel.mesh import building_triangles
from facadex.citymodel.reader import building_ids, load_city_model
from facadex.errors import CityModelError, FacadexError
from tests.citymodel.test_reader import _to_seq, bag_like_document
from tests.jsonfuzz import json_paths, with_value_at

FUZZ = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

#: Values of every JSON type, including the awkward ones (NaN, bools, huge and negative ints).
ANY_VALUE = st.one_of(
    st.none(), st.booleans(), st.integers(-3, 40), st.integers(2**63, 2**70), st.just(math.nan),
    st.just(math.inf), st.floats(-1e6, 1e6), st.text(max_size=4), st.lists(st.integers(-2, 20), max_size=4),
    st.just([[[]]]), st.just([[[0, 1]]]), st.just([[[[0, 1, 99999]]]]), st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
)


DOC = bag_like_document()
DOC_PATHS = [p for p in json_paths(DOC) if p]


def check_reads_or_fails_clearly(path: Path) -> None:
    """Load ``path`` and run what reconstruct runs next; only a FacadexError naming the file may come out."""
    try:
        model = load_city_model(path)
    except FacadexError as exc:
        assert str(path) in str(exc), str(exc)
        return
    try:
        ids = building_ids(model)
        extract_facades(model, ids)
        building_triangles(model, ids)
    except FacadexError:
        pass  # a model that reads but holds nothing usable: said clearly by the next stage


@pytest.fixture
def target(tmp_path):
    return tmp_path / "model.city.json"


@FUZZ
@given(data=st.binary(max_size=300))
@example(data=b"\xff\xd8\xff\xe0\x00\x10JFIF\x00")
@example(data=b"\x1f\x8b\x08\x00")
@example(data=b"[" * 5000)
@example(data=b"\xef\xbb\xbf{\"type\": \"CityJSON\"}")
def test_random_bytes(target, data):
    target.write_bytes(data)
    check_reads_or_fails_clearly(target)


def test_a_jpeg_says_it_is_a_jpeg(tmp_path):
    path = tmp_path / "photo.city.json"
    Image.fromarray(np.zeros((4, 8, 3), np.uint8)).save(path, format="JPEG")
    with pytest.raises(CityModelError) as info:
        load_city_model(path)
    assert str(info.value) == (f"{path} is not CityJSON: it is a JPEG image, not text; give a CityJSON (.city.json) "
                               "or CityJSONSeq (.city.jsonl) file")
    path.write_bytes(b'{"type": "CityJSON", "version": "2.0", \xff}')
    with pytest.raises(CityModelError, match=r"is not CityJSON: it is not UTF-8 text \(byte 0xff at offset 39\)"):
        load_city_model(path)


TEXT = json.dumps(DOC)


@FUZZ
@given(cut=st.integers(0, len(TEXT) - 1))
def test_truncated_document(target, cut):
    target.write_text(TEXT[:cut])
    with pytest.raises(FacadexError) as info:
        load_city_model(target)
    assert str(target) in str(info.value)


@FUZZ
@given(at=st.integers(0, len(TEXT) - 1), junk=st.text(min_size=1, max_size=3))
def test_garbled_document(target, at, junk):
    target.write_text(TEXT[:at] + junk + TEXT[at + 1:])
    check_reads_or_fails_clearly(target)


@FUZZ
@given(path=st.sampled_from(DOC_PATHS), value=ANY_VALUE, delete=st.booleans())
@example(path=("CityObjects", "NL.IMBAG.Pand.0-0", "geometry", 1, "boundaries", 0, 2, 0, 1), value=99999, delete=False)
@example(path=("CityObjects", "NL.IMBAG.Pand.0-0", "geometry", 1, "boundaries", 0, 2, 0, 1), value=-1, delete=False)
@example(path=("CityObjects", "NL.IMBAG.Pand.0-0", "geometry", 1, "semantics", "values", 0, 3), value=7, delete=False)
@example(path=("CityObjects", "NL.IMBAG.Pand.0-0", "geometry", 1, "semantics", "surfaces", 1), value=3, delete=False)
@example(path=("CityObjects", "NL.IMBAG.Pand.0-0", "parents"), value=[[0, 1]], delete=False)
@example(path=("transform", "scale", 0), value=0, delete=False)
@example(path=("transform", "translate"), value="x", delete=False)
@example(path=("metadata",), value=[1], delete=False)
@example(path=("vertices", 3, 1), value=math.nan, delete=False)
@example(path=("CityObjects", "NL.IMBAG.Pand.1-0", "geometry", 0, "type"), value="Polygon", delete=False)
def test_one_value_replaced_or_deleted(target, path, value, delete):
    target.write_text(json.dumps(with_value_at(DOC, path, value, delete)))
    check_reads_or_fails_clearly(target)


SEQ_LINES = _to_seq(DOC).splitlines()
SEQ_DOCS = [json.loads(line) for line in SEQ_LINES]
SEQ_PATHS = [(i, p) for i, d in enumerate(SEQ_DOCS) for p in json_paths(d) if p]


@FUZZ
@given(where=st.sampled_from(SEQ_PATHS), value=ANY_VALUE, delete=st.booleans())
@example(where=(1, ("vertices",)), value=[], delete=False)  # the feature's indices now point nowhere
@example(where=(2, ("type",)), value="CityJSON", delete=False)
@example(where=(0, ("transform",)), value=None, delete=True)
def test_cityjsonseq_one_value_replaced_or_deleted(tmp_path, where, value, delete):
    line, path = where
    docs = list(SEQ_DOCS)
    docs[line] = with_value_at(docs[line], path, value, delete)
    target = tmp_path / "model.city.jsonl"
    target.write_text("\n".join(json.dumps(d) for d in docs) + "\n")
    check_reads_or_fails_clearly(target)


@FUZZ
@given(line=st.integers(1, len(SEQ_LINES) - 1), cut=st.integers(1, 200))
def test_cityjsonseq_cut_line(tmp_path, line, cut):
    lines = list(SEQ_LINES)
    lines[line] = lines[line][: min(cut, len(lines[line]) - 1)]
    target = tmp_path / "model.city.jsonl"
    target.write_text("\n".join(lines) + "\n")
    with pytest.raises(FacadexError) as info:
        load_city_model(target)
    assert str(target) in str(info.value) and f"line {line + 1}" in str(info.value)
