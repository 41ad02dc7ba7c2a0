import errno
import io
import os

import pytest

from facadex import fileio
from facadex.errors import OutputError
from facadex.fileio import atomic_text_writer, atomic_write_text, atomic_writer, fetched_once, read_input_bytes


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


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_written_files_follow_the_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        p = atomic_write_text(tmp_path / f"out-{umask:o}.json", "{}")
        plain = tmp_path / f"plain-{umask:o}.json"
        plain.write_text("{}")
    finally:
        os.umask(old)
    assert p.stat().st_mode & 0o777 == 0o666 & ~umask == plain.stat().st_mode & 0o777


def test_replacing_a_file_keeps_no_temporary_and_reads_back(tmp_path):
    p = tmp_path / "x.bin"
    for i in range(5):
        atomic_write_text(p, str(i) * (i + 1))
    assert p.read_text() == "44444"
    assert [q.name for q in tmp_path.iterdir()] == ["x.bin"]


def test_a_file_written_piece_by_piece_appears_whole_or_not_at_all(tmp_path):
    target = tmp_path / "out.txt"
    atomic_write_text(target, "old")
    with pytest.raises(RuntimeError):
        with atomic_text_writer(target) as fh:
            fh.write("half of the new")
            raise RuntimeError("the writer failed midway")
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]
    with atomic_text_writer(target) as fh:
        for piece in ("a\n", "b\r\n", "ü"):
            fh.write(piece)
    assert target.read_bytes() == "a\nb\r\nü".encode()  # as written: no newline translation
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]


def test_an_input_error_inside_the_block_passes_through_as_it_is(tmp_path):
    target = atomic_write_text(tmp_path / "out.txt", "old")
    with pytest.raises(FileNotFoundError) as info:
        with atomic_text_writer(target) as fh:
            fh.write("new")
            open(tmp_path / "missing-input.json")  # the caller reads an input inside the block
    assert not isinstance(info.value, OutputError) and info.value.filename == str(tmp_path / "missing-input.json")
    assert target.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]


def test_nested_writers_name_only_the_file_that_failed(tmp_path, monkeypatch):
    real_fsync = os.fsync
    inner_fd = []

    def fsync(fd):
        if fd in inner_fd:
            raise OSError(errno.EIO, "Input/output error")
        return real_fsync(fd)

    monkeypatch.setattr(fileio.os, "fsync", fsync)
    with pytest.raises(OutputError) as info:
        with atomic_text_writer(tmp_path / "a.csv") as a, atomic_text_writer(tmp_path / "b.geojson") as b:
            inner_fd.append(b.fileno())
            a.write("x")
            b.write("y")
    assert str(info.value) == f"cannot write {tmp_path / 'b.geojson'}: Input/output error"
    assert list(tmp_path.iterdir()) == []  # neither file nor any temporary


class _FullDisk(io.FileIO):
    def write(self, data):
        raise OSError(errno.ENOSPC, "No space left on device")


@pytest.mark.parametrize("mode, size", [("wb", 100_000), ("wb", 10), ("w", 100_000), ("w", 10)])
def test_the_writers_own_write_failure_is_an_output_error(tmp_path, monkeypatch, mode, size):
    # 100 000 bytes pass the buffer and fail in write(); 10 bytes fail when the block ends (flush)
    monkeypatch.setattr(fileio.io, "FileIO", _FullDisk)
    with pytest.raises(OutputError, match=r"^cannot write .*out\.bin: No space left on device$"):
        with atomic_writer(tmp_path / "out.bin", mode, encoding="utf-8") as fh:
            fh.write(b"x" * size if mode == "wb" else "x" * size)
    assert list(tmp_path.iterdir()) == []


def test_a_failed_rename_is_an_output_error_and_leaves_no_temporary(tmp_path):
    (tmp_path / "out.txt").mkdir()  # a folder in the way: os.replace cannot put the file there
    (tmp_path / "out.txt" / "keep").write_text("k")
    with pytest.raises(OutputError, match="cannot write .*out.txt"):
        atomic_write_text(tmp_path / "out.txt", "new")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"] and (tmp_path / "out.txt" / "keep").exists()


def test_an_unknown_mode_or_encoding_is_refused_before_any_file(tmp_path):
    with pytest.raises(ValueError, match="mode must be"):
        with atomic_writer(tmp_path / "out.txt", "a"):
            pass
    with pytest.raises(LookupError):
        with atomic_writer(tmp_path / "out.txt", "w", encoding="no-such-codec"):
            pass
    assert list(tmp_path.iterdir()) == []


class _Streamed:
    """A file object as fsspec gives for streamed HTTP: read only, no seek."""

    def __init__(self, data):
        self.data = data

    def read(self, n=-1):
        out, self.data = (self.data, b"") if n is None or n < 0 else (self.data[:n], self.data[n:])
        return out

    def seek(self, *a):
        raise ValueError("Cannot seek streaming HTTP file")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_a_url_input_is_fetched_once_for_its_fingerprint_and_its_parse(monkeypatch, tmp_path):
    from facadex.pipeline.store import input_fingerprint

    content = b"image_id,lat\n1,52.0\n"
    fetches = []

    def fake_open(path):
        fetches.append(path)
        return _Streamed(content)

    monkeypatch.setattr(fileio, "open_input", fake_open)
    url = "https://example.org/svi/table.csv"
    with fetched_once():
        fp = input_fingerprint(url)  # no seek: a streamed file cannot
        assert read_input_bytes(url) == content
    assert fetches == [url]
    (tmp_path / "table.csv").write_bytes(content)
    assert fp == input_fingerprint(tmp_path / "table.csv")  # name, size and SHA-256 of a local copy
    read_input_bytes(url)  # outside the block: fetched again, nothing held
    assert fetches == [url, url]
