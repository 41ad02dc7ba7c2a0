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


AMS_RECORD = "amsterdam/TMX7316010203-000716_pano_0000_001622.json"


@pytest.fixture(scope="session")
def street(tmp_path_factory):
    """A small synthetic street: its model, truth, and panoramas rendered north-centred.

    The panoramas stand where the street's cameras stand, 2.5 m above the ground, rendered
    with true north at the centre column (as the City of Amsterdam publishes them).
    Returns a dict: ``scene``, ``model`` (CityJSON path), ``truth`` (path) and
    ``panos`` (list of dicts: ``image_id, jpeg, lon, lat``).
    """
    from facadex.citymodel.lod3 import write_lod3
    from facadex.geometry.geodesy import get_transformer, grid_bearing_of_true_north_deg, horizontal_crs
    from facadex.synthetic.render import render_panorama, save_panorama
    from facadex.synthetic.scene import write_truth
    from facadex.synthetic.street import make_street

    folder = tmp_path_factory.mktemp("street")
    scene = make_street(5, 3, kind="mixed")
    model = write_lod3(scene.model, [], [], folder / "street.city.json")
    truth = write_truth(scene, folder / "truth.city.json")
    to_wgs = get_transformer(horizontal_crs(scene.crs), "EPSG:4326")
    panos = []
    for i, spot in enumerate(scene.cameras):
        pos = np.array([spot.position[0], spot.position[1], scene.ground_z + 2.5])
        world = scene.model.origin + pos
        lon, lat = to_wgs.transform(world[0], world[1])
        gamma = float(grid_bearing_of_true_north_deg(lon, lat, scene.crs))
        image_id = f"TMX0000000000-00000{i % 10}_pano_0000_{i:06d}"
        r = render_panorama(scene, pos, gamma, 0.0, 0.0, 1536, seed=11 + i, image_id=image_id)
        jpg = save_panorama(r, folder / f"{image_id}.jpg")
        panos.append({"image_id": image_id, "jpeg": jpg.read_bytes(), "lon": float(lon), "lat": float(lat)})
    return {"scene": scene, "model": model, "truth": truth, "panos": panos}


class AmsterdamAPI:
    """A fake City of Amsterdam panorama list endpoint (HAL pages) and its images.

    Records follow the shared real API record (``AMS_RECORD``): its fields, with the id,
    position, timestamp and image links replaced.
    """

    def __init__(self, server: FakeServer, template: dict, panos: list[dict], *, page_size: int = 2,
                 path: str = "/panorama/panoramas/"):
        self.server, self.path, self.page_size = server, path, page_size
        self.records = []
        for k, p in enumerate(panos):
            rec = json.loads(json.dumps(template))
            rec["pano_id"] = p["image_id"]
            rec["geometry"]["coordinates"] = [p["lon"], p["lat"]] + ([p["h"]] if "h" in p else [])
            rec["timestamp"] = p.get("timestamp", f"2024-06-01T10:00:{k:02d}.000000Z")
            links = rec["_links"]
            for size in ("full", "medium", "small"):
                img = f"/panorama/{p['image_id']}/equirectangular/{size}.jpg"
                links[f"equirectangular_{size}"] = {"href": server.url(img)}
                server.routes[img] = Reply(200, p["jpeg"], {"Content-Type": "image/jpeg"})
            links["self"] = {"href": server.url(f"{path}{p['image_id']}/")}
            self.records.append(rec)
        server.routes[path] = self._answer

    @property
    def url(self) -> str:
        return self.server.url(self.path)

    def _answer(self, query, headers):
        x0, y0, x1, y1 = (float(v) for v in query["bbox"].split(","))
        inside = [r for r in self.records
                  if x0 <= r["geometry"]["coordinates"][0] <= x1 and y0 <= r["geometry"]["coordinates"][1] <= y1]
        page = int(query.get("page", 1))
        chunk = inside[(page - 1) * self.page_size: page * self.page_size]
        more = page * self.page_size < len(inside)
        nxt = {"href": self.server.url(f"{self.path}?bbox={query['bbox']}&srid=4326&page={page + 1}")} if more else None
        return Reply.json({"_links": {"self": {"href": self.url}, "next": nxt, "previous": {"href": None}},
                           "count": len(inside), "_embedded": {"panoramas": chunk}})


class MapillaryAPI:
    """A fake Mapillary Graph API ``/images`` endpoint (data + paging.next) and its image CDN.

    Answers 401 with Mapillary's OAuthException body (code 190) unless the request carries
    ``Authorization: OAuth <token>``.
    """

    def __init__(self, server: FakeServer, token: str, images: list[dict], *, page_size: int = 2):
        self.server, self.token, self.page_size = server, token, page_size
        self.images = images
        for im in images:
            if "jpeg" in im:
                server.routes[f"/cdn/{im['id']}.jpg"] = Reply(200, im["jpeg"], {"Content-Type": "image/jpeg"})
        server.routes["/images"] = self._answer

    @property
    def base_url(self) -> str:
        return self.server.url("")

    def record(self, im: dict) -> dict:
        rec = {"id": im["id"], "captured_at": im.get("captured_at", 1717236000000),
               "computed_compass_angle": im["heading"], "compass_angle": (im["heading"] + 7.0) % 360,
               "computed_geometry": {"type": "Point", "coordinates": [im["lon"], im["lat"]]},
               "geometry": {"type": "Point", "coordinates": [im["lon"] + 1e-4, im["lat"]]},
               "camera_type": im.get("camera_type", "spherical"), "sequence": "seqA",
               "thumb_2048_url": self.server.url(f"/cdn/{im['id']}.jpg?sig=abc"),
               "thumb_original_url": self.server.url(f"/cdn/{im['id']}.jpg?sig=orig")}
        rec.update({k: im[k] for k in ("camera_parameters", "width", "height") if k in im})
        return rec

    def _answer(self, query, headers):
        if headers.get("authorization") != f"OAuth {self.token}":
            return Reply.json({"error": {"message": "Error validating access token: Session has expired on "
                                         "Tuesday, 01-Jan-24 00:00:00 PST.", "type": "OAuthException",
                                         "code": 190, "error_subcode": 463, "fbtrace_id": "Ab12"}}, status=401)
        x0, y0, x1, y1 = (float(v) for v in query["bbox"].split(","))
        inside = [self.record(im) for im in self.images if x0 <= im["lon"] < x1 and y0 <= im["lat"] < y1]
        after = int(query.get("after", 0))
        chunk = inside[after: after + self.page_size]
        doc = {"data": chunk}
        if after + self.page_size < len(inside):
            doc["paging"] = {"cursors": {"after": str(after + self.page_size)},
                             "next": self.server.url(f"/images?bbox={query['bbox']}&fields={query['fields']}"
                                                     f"&limit={query['limit']}&after={after + self.page_size}")}
        return Reply.json(doc)
