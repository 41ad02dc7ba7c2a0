"""The 3D viewer of a city model (``facadex view``): scene conversion, the page, a loopback server."""
