"""From a place to inputs: 3DBAG tiles and street-level panoramas, downloaded for a bbox.

* :mod:`facadex.fetch.http` — GET with retries, back-off, rate limits, atomic downloads;
* :mod:`facadex.fetch.bbox` — bounding boxes in a named CRS;
* :mod:`facadex.fetch.threedbag` — 3DBAG tiles via the published tile index → one CityJSONSeq;
* :mod:`facadex.fetch.features` — CityJSON tiles split into CityJSONFeatures on one grid;
* :mod:`facadex.fetch.panoramas` — images and the panorama table ``reconstruct`` reads;
* :mod:`facadex.fetch.amsterdam`, :mod:`facadex.fetch.mapillary` — the sources' listings.

See docs/fetch.md.
"""
