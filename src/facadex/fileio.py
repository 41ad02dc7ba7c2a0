"""Atomic file writes: an output file is either complete or absent, never half-written.

A file is written to a temporary sibling (``.NAME.<random>.tmp``) and renamed over the
target. The temporary file is created with mode ``0o666`` and the process umask applies,
so outputs get the same permissions as a file made with ``open(path, "w")`` (not the
``0o600`` of :func:`tempfile.mkstemp`).
"""

from __future__ import annotations

import os
import secrets
from pathlib import Path

from facadex.errors import OutputError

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


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder + rename.

    Creates missing parent folders (commands refuse a missing output folder themselves,
    before any work). The file gets the permissions the umask allows (``0o666 & ~umask``).
    Raises :class:`OutputError` naming the path when the folder cannot be written.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = _create_temp(path.parent, path.name)
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from exc
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from exc
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> Path:
    """Text form of :func:`atomic_write_bytes`."""
    return atomic_write_bytes(path, text.encode(encoding))
