import os

import pytest

from facadex.errors import OutputError
from facadex.fileio import atomic_write_text


def test_atomic_write_creates_and_replaces(tmp_path):
    p = atomic_write_text(tmp_path / "a" / "b.txt", "one")
    assert p.read_text() == "one"
    atomic_write_text(p, "two")
    assert p.read_text() == "two"
    assert sorted(os.listdir(p.parent)) == ["b.txt"]  # no temporary left behind


def test_atomic_write_unwritable(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OutputError, match="cannot write"):
        atomic_write_text(blocker / "sub" / "out.txt", "y")
