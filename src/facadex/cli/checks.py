"""Click callbacks that check option values before any work, as usage errors (exit 2).

Light on purpose (no pipeline or detector imports): every command may use them.
"""

from __future__ import annotations

from pathlib import Path

import click

from facadex.detect.registry import VALID_SPECS
from facadex.errors import InputError
from facadex.fileio import input_exists, is_url


def output_in_existing_folder(ctx, param, value):
    """Click callback: an output path whose folder exists (facadex creates the file or folder
    named, never the folders above it, so a mistyped path is not silently made)."""
    if value is None:
        return value
    parent = Path(value).absolute().parent
    if not parent.is_dir():
        what = "is not a folder" if parent.exists() else "does not exist"
        raise click.BadParameter(f"the folder {str(parent)!r} {what}; create it first or choose another path",
                                 ctx=ctx, param=param)
    return value


def existing_input_file(ctx, param, value):
    """Click callback: an input file that exists, as a local path or an fsspec URL
    (``s3://…``, ``file://…``; docs/batch.md), so a mistyped input fails before any work."""
    if value is None:
        return value
    if not is_url(value):
        path = Path(value)
        if not path.is_file():
            what = "is a folder, not a file" if path.is_dir() else "does not exist"
            raise click.BadParameter(f"{value!r} {what}", ctx=ctx, param=param)
        return value
    try:
        found = input_exists(value)
    except (InputError, OSError) as exc:
        raise click.BadParameter(str(exc), ctx=ctx, param=param) from exc
    if not found:
        raise click.BadParameter(f"nothing at {value!r}", ctx=ctx, param=param)
    return value


def _check_detector_spec(spec: str) -> str:
    s = spec.strip()
    if s in ("default", "classical", "oracle"):
        return s
    if s.startswith("onnx:"):
        path = Path(s[len("onnx:"):])
        if not s[len("onnx:"):]:
            raise click.BadParameter("'onnx:' needs the model's path, e.g. onnx:my_model.onnx")
        if not path.is_file():
            raise click.BadParameter(f"the ONNX model {str(path)!r} does not exist")
        return s
    raise click.BadParameter(f"unknown detector {spec!r}; valid: {', '.join(VALID_SPECS)}")


def detector_spec(ctx, param, value):
    """Click callback: a detector spec (or several, for a ``multiple`` option) of a known form,
    whose ONNX file exists; whether the model loads is checked by the library (exit 3)."""
    if value is None:
        return value
    if isinstance(value, tuple):
        return tuple(_check_detector_spec(v) for v in value)
    return _check_detector_spec(value)
