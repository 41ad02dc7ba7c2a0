"""Fixtures of the fetcher tests: the local server, a sleep recorder, tiles and panoramas."""

from __future__ import annotations

import gzip
import hashlib
import json

import numpy as np
import pytest

from facadex.fetch.http import RetryPolicy
from tests.fetch.server import FakeServer, Reply

DELFT_SEQ = "cityjson/duckdb_3dbag_delft_v2/delft_subset.city.jsonl"
FAST = RetryPolicy(attempts=4, backoff_s=0.5, max_backoff_s=4.0, timeout_s=10.0)


@pytest.fixture
def server():
    s = FakeServer().start()
    yield s
    s.stop()


@pytest.fixture
def sleeps():
    """A sleeper that records the waits instead of waiting."""
    return []


def _shift(boundary, offset):
    if isinstance(boundary, int):
        return boundary + offset
    return [_shift(b, offset) for b in boundary]


def tiles_from_seq(path, parts: int, shift_m=(10.0, 20.0, 0.0)) -> list[dict]:
    """Split a 3DBAG CityJSONSeq into ``parts`` CityJSON tile documents.

    Tile k > 0 is re-encoded with its translate moved by ``k * shift_m`` (a multiple of the
    scale), so merging has to re-quantise it exactly.
    """
    lines = [json.loads(ln) for ln in open(path) if ln.strip()]
    header, features = lines[0], lines[1:]
    scale = np.asarray(header["transform"]["scale"], float)
    translate0 = np.asarray(header["transform"]["translate"], float)
    docs = []
    for k, chunk in enumerate(np.array_split(np.arange(len(features)), parts)):
        translate = translate0 + k * np.asarray(shift_m)
        objects, verts = {}, []
        for i in chunk:
            f = features[int(i)]
            world = np.asarray(f["vertices"], float) * scale + translate0
            q = np.rint((world - translate) / scale).astype(int)
            for oid, obj in f["CityObjects"].items():
                obj = dict(obj)
                if obj.get("geometry"):
                    obj["geometry"] = [dict(g, boundaries=_shift(g["boundaries"], len(verts))) for g in obj["geometry"]]
                objects[oid] = obj
            verts.extend(q.tolist())
        meta = {k2: v for k2, v in header["metadata"].items() if k2 != "geographicalExtent"}
        docs.append({"type": "CityJSON", "version": header["version"],
                     "transform": {"scale": scale.tolist(), "translate": translate.tolist()},
                     "metadata": meta, "CityObjects": objects, "vertices": verts})
    return docs


def doc_extent_xy(doc) -> tuple[float, float, float, float]:
    v = np.asarray(doc["vertices"], float) * doc["transform"]["scale"] + doc["transform"]["translate"]
    return float(v[:, 0].min()), float(v[:, 1].min()), float(v[:, 0].max()), float(v[:, 1].max())


class TileIndex:
    """A fake 3DBAG WFS tile index plus the tile downloads, on a :class:`FakeServer`."""

    def __init__(self, server: FakeServer, docs: dict[str, dict], *, wrong_sha: set[str] = frozenset(),
                 index_path: str = "/api/BAG3D/wfs"):
        self.server = server
        self.index_path = index_path
        self.tiles = {}
        for tid, doc in docs.items():
            body = gzip.compress(json.dumps(doc).encode(), mtime=0)
            path = f"/tiles/{tid}/{tid.replace('/', '-')}.city.json.gz"
            sha = hashlib.sha256(body).hexdigest()
            if tid in wrong_sha:
                sha = hashlib.sha256(b"another file").hexdigest()
            self.tiles[tid] = {"path": path, "body": body, "sha": sha, "extent": doc_extent_xy(doc)}
            server.routes[path] = Reply(200, body, {"Content-Type": "application/gzip"})
        server.routes[index_path] = self._answer

    @property
    def url(self) -> str:
        return self.server.url(self.index_path)

    def _feature(self, tid):
        t = self.tiles[tid]
        x0, y0, x1, y1 = t["extent"]
        ring = [[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]
        return {"type": "Feature", "id": f"Tiles.{tid}", "geometry": {"type": "Polygon", "coordinates": [ring]},
                "properties": {"tile_id": tid, "cj_download": self.server.url(t["path"]), "cj_sha256": t["sha"]}}

    def _answer(self, query, headers):
        chosen = []
        if "CQL_FILTER" in query:
            wanted = query["CQL_FILTER"].split("=", 1)[1].strip("'")
            chosen = [t for t in self.tiles if t == wanted]
        elif "bbox" in query:
            x0, y0, x1, y1 = (float(v) for v in query["bbox"].split(",")[:4])
            for tid, t in self.tiles.items():
                a0, b0, a1, b1 = t["extent"]
                if not (a1 < x0 or a0 > x1 or b1 < y0 or b0 > y1):
                    chosen.append(tid)
        feats = [self._feature(t) for t in chosen]
        return Reply.json({"type": "FeatureCollection", "features": feats, "numberMatched": len(feats),
                           "numberReturned": len(feats)})
