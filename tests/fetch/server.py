"""A scripted HTTP server on 127.0.0.1 (an ephemeral port) for the fetcher tests.

Each route (a path) answers with a :class:`Reply`, a list of replies served in turn (the
last one repeating), or a callable ``(query, headers) -> Reply``. Every request is logged
(path, query, headers) so tests can check what the client sent.
"""

from __future__ import annotations

import json
import threading
import urllib.parse
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


@dataclass
class Reply:
    status: int = 200
    body: bytes = b""
    headers: dict = field(default_factory=dict)
    #: Content-Length to announce; larger than the body gives a truncated answer.
    declared_length: int | None = None

    @classmethod
    def json(cls, doc, status: int = 200, **kw) -> Reply:
        return cls(status, json.dumps(doc).encode(), {"Content-Type": "application/json", **kw.pop("headers", {})}, **kw)


@dataclass
class Request:
    path: str
    query: dict
    headers: dict
    raw: str


class FakeServer:
    def __init__(self):
        self.routes: dict[str, object] = {}
        self.requests: list[Request] = []
        self._lock = threading.Lock()
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):  # keep pytest output clean
                pass

            def do_GET(self):
                parts = urllib.parse.urlsplit(self.path)
                query = dict(urllib.parse.parse_qsl(parts.query, keep_blank_values=True))
                headers = {k.lower(): v for k, v in self.headers.items()}
                with server._lock:
                    server.requests.append(Request(parts.path, query, headers, self.path))
                    reply = server._reply(parts.path, query, headers)
                self.send_response(reply.status)
                for k, v in reply.headers.items():
                    self.send_header(k, str(v))
                length = reply.declared_length if reply.declared_length is not None else len(reply.body)
                self.send_header("Content-Length", str(length))
                self.send_header("Connection", "close")
                self.end_headers()
                self.wfile.write(reply.body)
                self.wfile.flush()
                self.close_connection = True

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.port = self.httpd.server_address[1]
        self._thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    def _reply(self, path, query, headers) -> Reply:
        route = self.routes.get(path)
        if route is None:
            return Reply.json({"error": f"no route {path}"}, status=404)
        if isinstance(route, list):
            reply = route.pop(0) if len(route) > 1 else route[0]
        else:
            reply = route
        return reply(query, headers) if callable(reply) else reply

    def url(self, path: str) -> str:
        return f"http://127.0.0.1:{self.port}{path}"

    def hits(self, path: str) -> list[Request]:
        return [r for r in self.requests if r.path == path]

    def start(self):
        self._thread.start()
        return self

    def stop(self):
        self.httpd.shutdown()
        self.httpd.server_close()
