"""One exception hierarchy for the whole library.

Library code raises these and never prints or exits; the CLI turns them into one clear
line and a non-zero exit. Each subclass also inherits the builtin it refines, so callers
may catch ``ValueError`` or ``OSError`` as usual.
"""


class FacadexError(Exception):
    """Root of every error facadex raises on purpose."""


class InputError(FacadexError, ValueError):
    """User input that cannot be read as given (a file's content, a table, an option)."""


class CityModelError(InputError):
    """A city model that cannot be read or does not hold what is needed."""


class UnsupportedGeometryError(CityModelError):
    """A geometry type facadex does not handle (e.g. GeometryInstance templates)."""


class MetadataError(InputError):
    """A panorama metadata table that is missing columns, ambiguous or inconsistent."""


class ImageError(FacadexError, OSError):
    """A panorama image that cannot be opened or decoded, or has the wrong shape."""


class CRSError(InputError):
    """A coordinate reference system that is missing, unknown or does not match."""


class GeometryError(FacadexError, ValueError):
    """A geometric computation with no valid answer (degenerate plane, parallel ray)."""


class DetectorError(FacadexError, RuntimeError):
    """A detector backend that cannot be loaded or run."""


class OutputError(FacadexError, OSError):
    """An output that cannot be written."""


class FetchError(FacadexError, OSError):
    """A remote source that cannot be reached, refuses a request or answers unusably."""


class AuthError(FetchError):
    """An access token that is missing, invalid or expired."""


class EmptyAreaError(FetchError):
    """A bounding box (or tile) where the source has no data."""
