"""3DBAG tiles for a bounding box or a tile id, verified, cached and merged into one CityJSONSeq.

Source: the tile index 3DBAG publishes as the ``Tiles`` layer of its WFS
(``https://data.3dbag.nl/api/BAG3D/wfs``, GeoJSON out). Each index feature is a tile
polygon in EPSG:28992 with the properties ``tile_id`` (``"9/284/556"``), ``cj_download``
(the tile's CityJSON, gzipped) and ``cj_sha256`` (the SHA-256 of that download). The index
is asked with a WFS 2.0 ``bbox`` (EPSG:28992) or, for one tile, GeoServer's
``CQL_FILTER=tile_id='…'``.

What :func:`fetch_3dbag` writes in ``out_dir``:

* ``tiles/<tile id with / → ->.city.json.gz`` — each download as published, checked
  against ``cj_sha256``; a rerun reuses a cached tile whose digest still matches (or, where
  the index gives none, that parses) and downloads only the rest. Downloads are written
  to a temporary file and renamed when complete, so a tile on disk is never partial;
* ``3dbag.city.jsonl`` — one CityJSONSeq of every building of the tiles (for ``--bbox``,
  of the buildings whose extent meets the box), the file ``facadex reconstruct
  --city-model`` reads;
* ``fetch.json`` — the tiles (id, URL, digest, buildings kept) and the query.

Checks on each tile: it parses (CityJSON, or CityJSONSeq), its ``version`` is one
facadex reads and all tiles share it, and its ``metadata.referenceSystem`` is EPSG:7415
(RD New + NAP), the CRS 3DBAG publishes.
"""

from __future__ import annotations

import gzip
import hashlib
import json
import re
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from facadex.citymodel.reader import SUPPORTED_VERSIONS
from facadex.errors import CityModelError, CRSError, EmptyAreaError, FetchError
from facadex.fetch.bbox import BBox
from facadex.fetch.features import StreamTransform, document_features, feature_extent, stream_header
from facadex.fetch.http import HttpClient
from facadex.fileio import atomic_write_text
from facadex.geometry.crs import parse_reference_system

__all__ = [
    "DEFAULT_TILE_INDEX_URL",
    "DEFAULT_TILE_LAYER",
    "ThreeDBagResult",
    "TileEntry",
    "fetch_3dbag",
    "query_tile_index",
]

DEFAULT_TILE_INDEX_URL = "https://data.3dbag.nl/api/BAG3D/wfs"
DEFAULT_TILE_LAYER = "BAG3D:Tiles"
INDEX_CRS = "EPSG:28992"
MODEL_CRS = "EPSG:7415"
MODEL_FILE = "3dbag.city.jsonl"
MANIFEST_FILE = "fetch.json"
_TILE_ID = re.compile(r"^[0-9A-Za-z_.-]+(/[0-9A-Za-z_.-]+)*$")

#: ``progress(done, total, label)`` after each step of a fetch.
Progress = Callable[[int, int, str], None]


@dataclass(frozen=True)
class TileEntry:
    """One tile of the index."""

    tile_id: str
    url: str
    sha256: str | None = None


@dataclass(frozen=True)
class ThreeDBagResult:
    """What :func:`fetch_3dbag` wrote."""

    city_model: Path
    manifest: Path
    tiles: tuple[TileEntry, ...]
    buildings: int
    downloaded: tuple[str, ...]
    reused: tuple[str, ...]
    notes: tuple[str, ...] = field(default_factory=tuple)


def _check_tile_id(tile_id: str) -> str:
    tile_id = str(tile_id).strip()
    if not _TILE_ID.match(tile_id):
        raise FetchError(f"--tile {tile_id!r} is not a 3DBAG tile id such as 9/284/556")
    return tile_id


def query_tile_index(client: HttpClient, *, bbox: BBox | None = None, tile_id: str | None = None,
                     index_url: str = DEFAULT_TILE_INDEX_URL, layer: str = DEFAULT_TILE_LAYER) -> list[TileEntry]:
    """The tiles meeting ``bbox`` (any CRS; sent in EPSG:28992) or the tile ``tile_id``.

    Raises
    ------
    EmptyAreaError
        No tile with a download meets the box, or the id is unknown.
    FetchError
        The index answers with something that is not a GeoJSON FeatureCollection.
    """
    if (bbox is None) == (tile_id is None):
        raise FetchError("give either a bbox or a tile id (not both, not neither)")
    params = {"service": "WFS", "version": "2.0.0", "request": "GetFeature", "typeNames": layer,
              "outputFormat": "application/json", "srsName": INDEX_CRS, "count": 10000}
    if bbox is not None:
        rd = bbox.to_crs(INDEX_CRS)
        params["bbox"] = f"{rd.text(3)},{INDEX_CRS}"
    else:
        params["CQL_FILTER"] = f"tile_id='{_check_tile_id(tile_id)}'"
    doc = client.get_json(index_url, params)
    if not isinstance(doc, dict) or not isinstance(doc.get("features"), list):
        raise FetchError(f"the 3DBAG tile index at {index_url} did not answer with a GeoJSON FeatureCollection")
    tiles, seen = [], set()
    for feat in doc["features"]:
        props = (feat or {}).get("properties") or {}
        tid, url = props.get("tile_id"), props.get("cj_download")
        if not tid or not url or tid in seen:
            continue
        if tile_id is not None and tid != tile_id:
            continue  # a server that ignored the filter
        seen.add(tid)
        sha = props.get("cj_sha256")
        tiles.append(TileEntry(str(tid), str(url), str(sha).lower() if sha else None))
    if not tiles:
        where = f"tile {tile_id!r}" if tile_id is not None else f"bbox {bbox.to_crs(INDEX_CRS).text(1)} (EPSG:28992)"
        raise EmptyAreaError(
            f"the 3DBAG tile index has no CityJSON tile for {where}; 3DBAG covers the Netherlands only: "
            "check the coordinates (x = easting first), --crs, or the tile id"
        )
    return tiles


def _cache_name(tile: TileEntry) -> str:
    tail = tile.url.rsplit("?", 1)[0].rsplit("/", 1)[-1].lower()
    suffix = next((s for s in (".city.json.gz", ".city.jsonl.gz", ".json.gz", ".jsonl.gz", ".city.jsonl",
                               ".city.json", ".jsonl", ".json", ".gz") if tail.endswith(s)), ".city.json.gz")
    return tile.tile_id.replace("/", "-") + suffix


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _read_text(path: Path) -> str:
    data = path.read_bytes()
    if data[:2] == b"\x1f\x8b":
        try:
            data = gzip.decompress(data)
        except (OSError, EOFError, zlib.error) as exc:
            raise CityModelError(f"{path}: the gzip stream is damaged ({exc})") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise CityModelError(f"{path} is not UTF-8 text ({exc})") from None


def _tile_documents(path: Path) -> tuple[dict, list[dict]]:
    """(metadata document, CityJSON documents) of a tile: one document, or one per Seq feature."""
    text = _read_text(path)
    try:
        doc = json.loads(text)
    except json.JSONDecodeError:
        lines = [ln for ln in text.splitlines() if ln.strip()]
        try:
            header = json.loads(lines[0]) if lines else None
            features = [json.loads(ln) for ln in lines[1:]]
        except json.JSONDecodeError as exc:
            raise CityModelError(f"{path} is neither CityJSON nor CityJSONSeq ({exc.msg}, line {exc.lineno}); "
                                 "the download is damaged: delete it and rerun") from None
        if not isinstance(header, dict) or header.get("type") != "CityJSON":
            raise CityModelError(f"{path}: the first line is not a CityJSON header") from None
        docs = [{"type": "CityJSON", "CityObjects": f.get("CityObjects") or {}, "vertices": f.get("vertices") or [],
                 "transform": header.get("transform")} for f in features if isinstance(f, dict)]
        return header, docs
    if not isinstance(doc, dict) or doc.get("type") != "CityJSON":
        raise CityModelError(f"{path} is not a CityJSON document (type={doc.get('type') if isinstance(doc, dict) else None!r})")
    return doc, [doc]


def _check_tile(meta: dict, path: Path) -> str:
    version = ".".join(str(meta.get("version", "")).split(".")[:2])
    if version not in SUPPORTED_VERSIONS:
        raise CityModelError(f"{path}: CityJSON version {meta.get('version')!r} is not one facadex reads")
    try:
        crs = parse_reference_system((meta.get("metadata") or {}).get("referenceSystem"))
    except CRSError as exc:
        raise CRSError(f"{path}: {exc}") from None
    if crs != MODEL_CRS:
        raise CRSError(f"{path}: the tile's CRS is {crs or 'not given'}, not {MODEL_CRS} as 3DBAG publishes; "
                       "is the tile index pointing at another dataset?")
    return version


def _cached_ok(path: Path, tile: TileEntry) -> bool:
    if not path.is_file():
        return False
    if tile.sha256:
        return _sha256(path) == tile.sha256
    try:
        _tile_documents(path)
    except CityModelError:
        return False
    return True


def fetch_3dbag(out_dir, *, bbox: BBox | None = None, tile_id: str | None = None, client: HttpClient | None = None,
                index_url: str = DEFAULT_TILE_INDEX_URL, layer: str = DEFAULT_TILE_LAYER, clip: bool = True,
                progress: Progress | None = None) -> ThreeDBagResult:
    """Download the 3DBAG tiles of ``bbox`` or ``tile_id`` into ``out_dir`` (see the module text).

    Parameters
    ----------
    out_dir : path
        Created if missing; a previous fetch there is resumed.
    bbox, tile_id
        Exactly one of them.
    client : HttpClient, optional
        Default: a client with the default retry policy.
    index_url, layer
        The WFS endpoint and its tile layer.
    clip : bool
        With ``bbox``: keep only the buildings whose extent meets the box (default), else
        every building of the tiles.
    progress : callable, optional
        ``progress(done, total, label)`` after each tile.

    Raises
    ------
    EmptyAreaError
        No tile, or (clipped) no building, in the area.
    FetchError, CityModelError, CRSError
        A download that fails or does not verify, a tile in another CRS or version.
    """
    client = client or HttpClient()
    out = Path(out_dir)
    tiles = query_tile_index(client, bbox=bbox, tile_id=tile_id, index_url=index_url, layer=layer)
    cache = out / "tiles"
    downloaded, reused, paths = [], [], []
    for k, tile in enumerate(tiles):
        path = cache / _cache_name(tile)
        if _cached_ok(path, tile):
            reused.append(tile.tile_id)
        else:
            client.download(tile.url, path, sha256=tile.sha256)
            downloaded.append(tile.tile_id)
        paths.append(path)
        if progress is not None:
            progress(k + 1, len(tiles), tile.tile_id)
    clip_box = bbox.to_crs(INDEX_CRS) if (bbox is not None and clip) else None
    header, lines, kept, notes = _merge(paths, tiles, clip_box)
    if not lines:
        where = f"bbox {clip_box.text(1)} (EPSG:28992)" if clip_box else "them"
        raise EmptyAreaError(f"the {len(tiles)} 3DBAG tile(s) meeting {where} hold no building inside it; "
                             "widen the bbox or pass --whole-tiles")
    model = atomic_write_text(out / MODEL_FILE, "\n".join([json.dumps(header, separators=(",", ":"))] + lines) + "\n")
    manifest = {
        "source": "3DBAG tile index",
        "index_url": index_url,
        "layer": layer,
        "query": {"bbox": list(bbox.as_tuple()) if bbox else None, "bbox_crs": bbox.crs if bbox else None,
                  "tile": tile_id, "clip": bool(clip_box)},
        "tiles": [{"tile_id": t.tile_id, "url": t.url, "sha256": t.sha256, "file": f"tiles/{p.name}",
                   "buildings": kept[t.tile_id]} for t, p in zip(tiles, paths)],
        "city_model": MODEL_FILE,
        "notes": notes,
    }
    manifest_path = atomic_write_text(out / MANIFEST_FILE, json.dumps(manifest, indent=2) + "\n")
    return ThreeDBagResult(model, manifest_path, tuple(tiles), sum(kept.values()), tuple(downloaded), tuple(reused),
                           tuple(notes))


def _merge(paths: list[Path], tiles: list[TileEntry], clip_box: BBox | None):
    """The tiles' buildings as one CityJSONSeq: (header, feature lines, buildings per tile, notes)."""
    notes: list[str] = []
    metas = []
    for path in paths:
        meta, docs = _tile_documents(path)
        metas.append((meta, docs, _check_tile(meta, path)))
    versions = {v for _, _, v in metas}
    if len(versions) > 1:
        raise CityModelError(f"the tiles mix CityJSON versions {sorted(versions)}; fetch them separately")
    first = metas[0][0]
    tr = first.get("transform") or {"scale": [0.001] * 3, "translate": [0.0, 0.0, 0.0]}
    transform = StreamTransform(tuple(float(x) for x in tr["scale"]), tuple(float(x) for x in tr["translate"]))
    lines, seen = [], set()
    kept = {t.tile_id: 0 for t in tiles}
    for tile, path, (_meta, docs, _) in zip(tiles, paths, metas):
        for doc in docs:
            for feature in document_features(doc, transform, str(path)):
                if feature["id"] in seen:
                    notes.append(f"{feature['id']} is in more than one tile; kept the first")
                    continue
                ext = feature_extent(feature, transform)
                if clip_box is not None and (ext is None or not clip_box.intersects(*ext)):
                    continue
                seen.add(feature["id"])
                kept[tile.tile_id] += 1
                lines.append(json.dumps(feature, separators=(",", ":")))
    metadata = {k: v for k, v in (first.get("metadata") or {}).items() if k != "geographicalExtent"}
    metadata["referenceSystem"] = "https://www.opengis.net/def/crs/EPSG/0/7415"
    return stream_header(str(first.get("version")), transform, metadata), lines, kept, notes
