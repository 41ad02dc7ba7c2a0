"""Serve one viewer page on the loopback interface, with the standard library only.

What is served, and nothing else (every other path is 404):

* the page's files (:class:`~facadex.viewer.site.ViewerPage`: ``/``, ``/index.html``,
  ``/viewer.js``, ``/viewer.css``, ``/vendor/three.js``, ``/vendor/LICENSE``, ``/scene.js``);
* the model file itself, at ``/model/<its file name>``;
* files inside the report folder, at ``/report/<path>``: the path is percent-decoded, then
  resolved (symbolic links followed) and must still lie inside the folder, so ``..``,
  ``%2e%2e`` and absolute paths are refused.

The server binds to ``127.0.0.1`` (:data:`HOST`): the page is for the person at the
machine, not for the network. Only GET and HEAD are answered.
"""

from __future__ import annotations

import mimetypes
import posixpath
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import unquote, urlsplit

from facadex.errors import OutputError
from facadex.viewer.site import REPORT_PREFIX, ViewerPage

__all__ = ["HOST", "ViewerServer", "make_server"]

HOST = "127.0.0.1"
_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
          ".css": "text/css; charset=utf-8", ".json": "application/json", ".jsonl": "application/json"}


class ViewerServer(ThreadingHTTPServer):
    """A threading HTTP server that holds one page, the model path and the report folder."""

    daemon_threads = True  # an open connection never keeps Ctrl-C from stopping the server

    def __init__(self, port: int, page: ViewerPage, model_path: Path, report_dir: Path | None):
        self.page = page
        self.model_path = Path(model_path).resolve()
        self.report_root = Path(report_dir).resolve() if report_dir is not None else None
        super().__init__((HOST, port), _Handler)

    @property
    def url(self) -> str:
        return f"http://{HOST}:{self.server_address[1]}/"

    def resolve(self, raw_path: str) -> tuple[bytes | None, Path | None, str]:
        """What a request path names: ``(bytes, None, type)``, ``(None, file, type)`` or ``(None, None, "")``."""
        path = unquote(urlsplit(raw_path).path, errors="strict")
        if "\x00" in path or "\\" in path:
            return None, None, ""
        if path in ("/", ""):
            path = "/index.html"
        name = path.lstrip("/")
        if name in self.page.files:
            return self.page.files[name], None, _content_type(name)
        if name == f"model/{self.model_path.name}":
            return None, self.model_path, _content_type(name)
        if self.report_root is not None and name.startswith(REPORT_PREFIX):
            rel = name[len(REPORT_PREFIX):]
            if not rel or rel.startswith("/") or ".." in rel.split("/") or posixpath.isabs(rel):
                return None, None, ""
            target = (self.report_root / rel).resolve()
            if target.is_relative_to(self.report_root) and target.is_file():
                return None, target, _content_type(target.name)
        return None, None, ""


def _content_type(name: str) -> str:
    ext = Path(name).suffix.lower()
    return _TYPES.get(ext) or mimetypes.guess_type(name)[0] or "application/octet-stream"


class _Handler(BaseHTTPRequestHandler):
    server: ViewerServer
    server_version = "facadex-viewer"
    sys_version = ""

    def _answer(self, with_body: bool) -> None:
        try:
            data, file, ctype = self.server.resolve(self.path)
        except UnicodeDecodeError:
            data, file, ctype = None, None, ""
        if data is None and file is not None:
            try:
                data = file.read_bytes()
            except OSError:
                data = None
        if data is None:
            self.send_error(HTTPStatus.NOT_FOUND, "not part of this viewer")
            return
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(data)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.end_headers()
        if with_body:
            self.wfile.write(data)

    def do_GET(self):
        self._answer(True)

    def do_HEAD(self):
        self._answer(False)

    def log_message(self, format, *args):
        pass


def make_server(page: ViewerPage, model_path, report_dir=None, *, port: int = 8765) -> ViewerServer:
    """A server for ``page`` on ``127.0.0.1:port`` (``port=0``: any free port), not yet serving.

    Raises
    ------
    OutputError
        The port is taken or cannot be bound.
    """
    try:
        return ViewerServer(port, page, Path(model_path), Path(report_dir) if report_dir is not None else None)
    except OSError as exc:
        raise OutputError(f"cannot listen on {HOST}:{port} ({exc.strerror or exc}); "
                          "choose another port with --port, or --port 0 for any free one") from exc
