"""Files in and out: inputs from local paths or fsspec URLs, outputs written atomically.

**Inputs** (:func:`open_input`, :func:`read_input_bytes`): a local path, or a URL with a
protocol (``s3://``, ``gs://``, ``https://``, ``memory://``, ``file://`` …) read through
`fsspec <https://filesystem-spec.readthedocs.io>`_, an optional dependency
(``pip install 'facadex[fsspec]'``; the protocol's own package too, e.g. ``s3fs``), so
that the workers of a cluster read panoramas and models straight from object storage.
A URL stays a ``str`` (``pathlib.Path`` would fold its ``//``): :func:`is_url` tells the
two apart.

**Outputs**: an output file is either complete or absent, never half-written. A file is
written to a temporary sibling (``.NAME.<random>.tmp``) and renamed over the target. The
temporary file is created with mode ``0o666`` and the process umask applies, so outputs
get the same permissions as a file made with ``open(path, "w")`` (not the ``0o600`` of
:func:`tempfile.mkstemp`).
"""

from __future__ import annotations

import contextlib
import contextvars
import io
import os
import re
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import IO, BinaryIO

from facadex.errors import InputError, OutputError

_URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]+://")
#: fsspec protocols that name this machine's own files: a table cell with one of them is
#: held to the rule of a local path (:func:`facadex.panorama.metadata.read_panorama_table`)
LOCAL_PROTOCOLS = ("file", "local")


def is_url(path) -> bool:
    """Whether ``path`` is a URL with a protocol (read through fsspec), not a local path.

    >>> is_url("s3://bucket/pano.jpg"), is_url("memory://a.jpg"), is_url("/data/pano.jpg"), is_url("C:/x")
    (True, True, False, False)
    """
    return isinstance(path, str) and bool(_URL.match(path))


def url_folder(url: str) -> str:
    """The folder of a file URL, still a URL (its query and fragment dropped).

    >>> url_folder("s3://bucket/svi/t.csv"), url_folder("memory://t.csv"), url_folder("https://h/a/t.csv?sig=a/b")
    ('s3://bucket/svi', 'memory://', 'https://h/a')
    """
    protocol, rest = url.split("://", 1)
    rest = re.split(r"[?#]", rest, maxsplit=1)[0]
    return f"{protocol}://{rest.rsplit('/', 1)[0] if '/' in rest else ''}"


def local_url_path(url: str) -> str:
    """The local path fsspec opens for a ``file://`` or ``local://`` URL: no ``%xx``
    decoding, a host read as a folder under the working folder (``file://h/p`` is
    ``./h/p``), the protocol matched in any case.

    Raises
    ------
    InputError
        fsspec is not installed (such a URL cannot be read without it).
    """
    try:
        from fsspec.implementations.local import LocalFileSystem  # optional: only URLs need it
    except ImportError as exc:
        raise InputError(f"reading {url} needs fsspec: pip install 'facadex[fsspec]'") from exc
    protocol, rest = url.split("://", 1)
    return LocalFileSystem._strip_protocol(f"{protocol.lower()}://{rest}")


def input_name(path) -> str | Path:
    """``path`` as the readers keep it: a URL as it is, anything else as a :class:`Path`."""
    return path if is_url(path) else Path(path)


def open_input(path) -> BinaryIO:
    """A binary file object, seekable, for a local path or an fsspec URL (close it).

    Raises
    ------
    FileNotFoundError
        Nothing at ``path``.
    InputError
        A URL without fsspec installed, or with a protocol it does not know.
    OSError
        Anything else the file system reports.
    """
    if not is_url(path):
        return open(path, "rb")
    try:
        import fsspec  # optional: only URLs need it
    except ImportError as exc:
        raise InputError(f"reading {path} needs fsspec: pip install 'facadex[fsspec]'") from exc
    try:
        return fsspec.open(path, "rb").open()
    except (ImportError, ValueError) as exc:  # an unknown protocol, or its package missing
        raise InputError(f"cannot read {path}: {exc}") from exc


def read_input_bytes(path) -> bytes:
    """The whole content of a local path or an fsspec URL (see :func:`open_input`).

    Inside :func:`fetched_once`, a URL is fetched only the first time."""
    fetched = _FETCHED.get()
    if fetched is not None and is_url(path) and path in fetched:
        return fetched[path]
    with open_input(path) as fh:
        data = fh.read()
    if fetched is not None and is_url(path):
        fetched[path] = data
    return data


_FETCHED: contextvars.ContextVar[dict[str, bytes] | None] = contextvars.ContextVar("facadex_fetched", default=None)


@contextlib.contextmanager
def fetched_once() -> Iterator[None]:
    """Within the block, each URL read with :func:`read_input_bytes` is fetched once: a
    run that fingerprints its inputs and then parses them reads an object store (or an
    HTTP server, whose streamed files cannot seek) once per input, not twice. The bytes
    are held until the block ends; local files are read as usual.
    """
    token = _FETCHED.set({})
    try:
        yield
    finally:
        _FETCHED.reset(token)


def fetching_once() -> bool:
    """Whether the caller runs inside a :func:`fetched_once` block."""
    return _FETCHED.get() is not None


def input_exists(path) -> bool:
    """Whether a local path or an fsspec URL names an existing file."""
    if not is_url(path):
        return Path(path).is_file()
    try:
        with open_input(path):
            return True
    except (FileNotFoundError, IsADirectoryError):
        return False

_NEW_FILE_MODE = 0o666  # the umask takes away what the user does not grant
_TEMP_ATTEMPTS = 16


def _create_temp(folder: Path, name: str) -> tuple[int, Path]:
    """An exclusive new temporary file beside the target, and its descriptor."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0) | getattr(os, "O_CLOEXEC", 0)
    for _ in range(_TEMP_ATTEMPTS):
        tmp = folder / f".{name}.{secrets.token_hex(6)}.tmp"
        try:
            return os.open(tmp, flags, _NEW_FILE_MODE), tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temporary name for {name} in {folder}")


class _WritingTo:
    """A ``with`` block in which an ``OSError`` (a full disk, an I/O error, a folder that
    cannot be made) becomes an :class:`OutputError` naming ``target``; an
    ``OutputError`` raised inside passes as it is (it already names its file)."""

    __slots__ = ("target",)

    def __init__(self, target: Path):
        self.target = target

    def __enter__(self) -> None:
        return None

    def __exit__(self, kind, exc, tb) -> None:  # None: nothing is swallowed
        if isinstance(exc, OSError) and not isinstance(exc, OutputError):
            raise OutputError(f"cannot write {self.target}: {exc.strerror or exc}") from exc


class _OutputFile(io.BufferedWriter):
    """A buffered file whose own write failures (a full disk, an I/O error) are
    :class:`OutputError` naming the target, so that an ``OSError`` the caller meets
    inside an :func:`atomic_writer` block (reading an input) stays what it is."""

    def __init__(self, raw: io.FileIO, target: Path):
        super().__init__(raw)
        self._writing = _WritingTo(target)

    def write(self, data) -> int:
        with self._writing:
            return super().write(data)

    def flush(self) -> None:
        with self._writing:
            super().flush()


def _open_output(fd: int, mode: str, encoding: str | None, target: Path) -> IO:
    """The temporary file's descriptor as a binary or text file object (``mode`` ``"wb"``
    or ``"w"``); text as written: no newline translation, the same bytes everywhere."""
    buffered = _OutputFile(io.FileIO(fd, "wb", closefd=True), target)
    if mode == "wb":
        return buffered
    try:
        return io.TextIOWrapper(buffered, encoding=encoding, newline="")
    except BaseException:  # an unknown encoding: the descriptor is not left open
        buffered.close()
        raise


@contextlib.contextmanager
def atomic_writer(path: str | os.PathLike, mode: str = "wb", encoding: str | None = None) -> Iterator[IO]:
    """An open file whose content replaces ``path`` when the ``with`` block ends without
    an error (through a temporary file in the same folder + rename); on an error the
    temporary file goes and ``path`` is left as it was. For outputs written piece by
    piece (a district's LOD3 model), never held whole in memory.

    Creates missing parent folders (commands refuse a missing output folder themselves,
    before any work). The file gets the permissions the umask allows (``0o666 & ~umask``).
    Raises :class:`OutputError` naming the path when the folder or the file cannot be
    written (creating, writing, flushing, syncing or renaming it). Any other exception
    raised in the block (an input the caller cannot read, an inner writer's
    :class:`OutputError`) passes through as it is.
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_writer mode must be 'wb' or 'w', not {mode!r}")
    path = Path(path)
    with _WritingTo(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = _create_temp(path.parent, path.name)
    fh = None
    try:
        fh = _open_output(fd, mode, encoding, path)
        try:
            yield fh
        except BaseException:
            with contextlib.suppress(OSError):  # the block's own error is the one to report
                fh.close()
            raise
        with _WritingTo(path):
            fh.flush()
            os.fsync(fh.fileno())
            fh.close()
            os.replace(tmp, path)
    except BaseException:
        if fh is not None:
            with contextlib.suppress(OSError):
                fh.close()
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_text_writer(path: str | os.PathLike, encoding: str = "utf-8"):
    """Text form of :func:`atomic_writer` (a ``with`` block gives the open file)."""
    return atomic_writer(path, "w", encoding=encoding)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (:func:`atomic_writer`)."""
    with atomic_writer(path) as fh:
        fh.write(data)
    return Path(path)


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> Path:
    """Text form of :func:`atomic_write_bytes`."""
    return atomic_write_bytes(path, text.encode(encoding))
