"""The viewer's own files: the page, its script and style, and three.js (shipped, pinned).

three.js ships as ES modules (``three.module.min.js`` and ``OrbitControls.js``, copied
unchanged from the npm package ``three@THREE_VERSION``, MIT, ``vendor/three/LICENSE``). A
page opened from disk (``file://``) may not load modules (Chromium refuses module scripts
from a ``null`` origin), so :func:`classic_three_script` turns the two modules into one
classic script that defines ``window.THREE`` and ``window.THREE_ADDONS.OrbitControls``: the
module's one trailing ``export{…}`` clause becomes an object, the controls' one
``import {…} from 'three'`` a destructuring of ``THREE``. Served and exported pages use
the same script, so what the browser tests check is what a user opens.
"""

from __future__ import annotations

import re
from functools import lru_cache
from importlib import resources

from facadex.errors import FacadexError

__all__ = ["PAGE_FILES", "THREE_VERSION", "classic_three_script", "page_file", "three_licence"]

THREE_VERSION = "0.170.0"
# the page's own files, as served and exported (name → package resource under static/)
PAGE_FILES: tuple[str, ...] = ("index.html", "viewer.js", "viewer.css")
_VENDOR = ("vendor", "three")
_EXPORT_CLAUSE = re.compile(r"export\s*\{([^}]*)\}\s*;?\s*$")
_IMPORT_THREE = re.compile(r"^import\s*\{([^}]*)\}\s*from\s*['\"]three['\"];?", re.MULTILINE)
_EXPORT_CONTROLS = re.compile(r"^export\s*\{\s*OrbitControls\s*\};?", re.MULTILINE)


class AssetError(FacadexError, RuntimeError):
    """A file of the viewer that is missing or not in the expected form (a broken install)."""


def _static(*parts: str):
    return resources.files("facadex.viewer").joinpath("static", *parts)


def page_file(name: str) -> bytes:
    """One of :data:`PAGE_FILES`, as bytes."""
    if name not in PAGE_FILES:
        raise AssetError(f"{name!r} is not a file of the viewer page")
    try:
        return _static(name).read_bytes()
    except OSError as exc:
        raise AssetError(f"the viewer's {name} is missing from the installed package ({exc}); reinstall facadex") from exc


def three_licence() -> bytes:
    """three.js's MIT licence, shipped beside its files."""
    return _static(*_VENDOR, "LICENSE").read_bytes()


def _exports_as_object(clause: str) -> str:
    """``a as B, c`` → ``{B:a,c:c}`` (the members of an ``export{…}`` clause)."""
    pairs = []
    for entry in clause.split(","):
        entry = entry.strip()
        if not entry:
            continue
        local, _, exported = entry.partition(" as ")
        pairs.append(f"{(exported or local).strip()}:{local.strip()}")
    return "{" + ",".join(pairs) + "}"


@lru_cache(maxsize=1)
def classic_three_script() -> str:
    """three.js and its OrbitControls as one classic (non-module) script.

    Raises
    ------
    AssetError
        The shipped files are not in the form expected of three ``THREE_VERSION``.
    """
    try:
        core = _static(*_VENDOR, "three.module.min.js").read_text(encoding="utf-8")
        controls = _static(*_VENDOR, "OrbitControls.js").read_text(encoding="utf-8")
    except OSError as exc:
        raise AssetError(f"three.js is missing from the installed package ({exc}); reinstall facadex") from exc
    m = _EXPORT_CLAUSE.search(core)
    if m is None or re.search(r"^\s*import[\s{]", core, re.MULTILINE):
        raise AssetError("three.module.min.js does not end in one export clause (not three " + THREE_VERSION + ")")
    core_js = core[: m.start()] + f"\nwindow.THREE=Object.freeze({_exports_as_object(m.group(1))});"
    mi, me = _IMPORT_THREE.search(controls), _EXPORT_CONTROLS.search(controls)
    if mi is None or me is None:
        raise AssetError("OrbitControls.js does not import from 'three' and export OrbitControls as expected")
    names = ",".join(n.strip() for n in mi.group(1).split(",") if n.strip())
    controls_js = (f"const {{{names}}}=window.THREE;\n" + controls[mi.end(): me.start()]
                   + "\nwindow.THREE_ADDONS={OrbitControls:OrbitControls};")
    return (f"/* three.js {THREE_VERSION} (MIT, see LICENSE) and its OrbitControls, as a classic script */\n"
            f"(function(){{'use strict';\n{core_js}\n}})();\n(function(){{'use strict';\n{controls_js}\n}})();\n")
