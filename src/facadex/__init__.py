"""facadex: LOD3 building models with metric openings from street-level panoramas.

The package is laid out by stage of the data flow (see docs/conventions.md):
``geometry`` → ``citymodel`` / ``panorama`` → ``reconstruct`` (views, rectification,
openings) → ``detect`` → ``evaluate`` → ``pipeline`` → ``cli``.
"""

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _version

try:
    __version__ = _version("facadex")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

from facadex.errors import FacadexError  # noqa: E402

__all__ = ["FacadexError", "__version__"]
