"""facadex: LOD3 building models with metric openings from street-level panoramas.

The package is laid out in layers, each importing only from those below it (see
docs/architecture.md, checked by ``lint-imports``): ``errors``, ``fileio`` / ``cache`` →
``geometry`` → ``citymodel`` → ``synthetic`` / ``panorama`` → ``datasets`` → ``detect`` →
``reconstruct`` → ``evaluate`` → ``pipeline`` → ``apps`` / ``training`` → ``cli``.
"""

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _version

try:
    __version__ = _version("facadex")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

from facadex.errors import FacadexError  # noqa: E402

__all__ = ["FacadexError", "__version__"]
