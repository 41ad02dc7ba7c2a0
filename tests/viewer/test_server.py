import http.client
import os
import re
import signal
import socket
import subprocess
import sys
import time
from urllib.parse import urlsplit

import pytest
from click.testing import CliRunner

from facadex.citymodel.lod3 import write_lod3
from facadex.cli.main import cli
from facadex.errors import OutputError
from facadex.synthetic.street import make_street
from facadex.viewer.server import HOST, make_server
from facadex.viewer.site import make_page


def _get(url_or_port, path: str, method: str = "GET"):
    port = url_or_port if isinstance(url_or_port, int) else urlsplit(url_or_port).port
    conn = http.client.HTTPConnection(HOST, port, timeout=10)
    conn.putrequest(method, path, skip_host=False, skip_accept_encoding=True)  # the path goes out exactly as given
    conn.endheaders()
    resp = conn.getresponse()
    body = resp.read()
    conn.close()
    return resp.status, resp.getheader("Content-Type"), body


def test_serves_the_page_model_and_report(served, lod3_model, report_dir):
    status, ctype, body = _get(served.url, "/")
    assert status == 200 and ctype.startswith("text/html") and b'src="scene.js"' in body
    for path, kind in [("/viewer.js", "text/javascript"), ("/vendor/three.js", "text/javascript"),
                       ("/scene.js", "text/javascript"), ("/viewer.css", "text/css"), ("/vendor/LICENSE", None)]:
        status, ctype, body = _get(served.url, path)
        assert status == 200 and body, path
        if kind:
            assert ctype.startswith(kind), path
    status, _, body = _get(served.url, f"/model/{lod3_model.name}")
    assert status == 200 and body == lod3_model.read_bytes()
    pictures = sorted(p.relative_to(report_dir).as_posix() for p in (report_dir / "img").iterdir())
    status, ctype, body = _get(served.url, "/report/" + pictures[0])
    assert status == 200 and ctype == "image/png" and body == (report_dir / pictures[0]).read_bytes()
    status, _, body = _get(served.url, "/scene.js", method="HEAD")
    assert status == 200 and body == b""


def test_binds_to_loopback_only(served):
    host, port = served.server.server_address[:2]
    assert host == "127.0.0.1" and port > 0


@pytest.mark.parametrize("path", [
    "/report/../../../../etc/passwd",
    "/report/%2e%2e/%2e%2e/%2e%2e/etc/passwd",
    "/report/%2E%2E%2F%2E%2E%2Fetc%2Fpasswd",
    "/report/..%2f..%2f..%2fetc%2fpasswd",
    "/report//etc/passwd",
    "/report/%2Fetc%2Fpasswd",
    "/../../etc/passwd",
    "/%2e%2e/%2e%2e/etc/passwd",
    "/etc/passwd",
    "//etc/passwd",
    "/model/../../etc/passwd",
    "/vendor/../../pyproject.toml",
    "/report/img/..\\..\\x",
    "/report/%00",
    "/report/",
    "/report/img",
    "/__init__.py",
    "/static/viewer.js",
])
def test_nothing_outside_the_model_report_and_assets(served, path):
    status, _, body = _get(served.url, path)
    assert status == 404, path
    assert b"root:" not in body


def test_report_symlink_out_of_the_folder_is_refused(lod3_model, report_dir, tmp_path):
    outside = tmp_path / "secret.txt"
    outside.write_text("secret")
    link = report_dir / "img" / "link.txt"
    link.symlink_to(outside)
    try:
        srv = make_server(make_page(lod3_model, report_dir), lod3_model, report_dir, port=0)
        assert srv.resolve("/report/img/link.txt") == (None, None, "")
        srv.server_close()
    finally:
        link.unlink()


def test_only_get_and_head(served):
    status, _, _ = _get(served.url, "/", method="POST")
    assert status == 501


def test_taken_port_is_a_clear_error(served, lod3_model):
    with pytest.raises(OutputError, match=r"cannot listen on 127\.0\.0\.1:\d+ .*--port 0"):
        make_server(make_page(lod3_model), lod3_model, port=served.server.server_address[1])


def _port_free(port: int) -> bool:
    """Nothing listens on the port, and a new server may bind it (as http.server does, with
    SO_REUSEADDR: the closed connections' TIME_WAIT does not hold it)."""
    with socket.socket() as s:
        if s.connect_ex((HOST, port)) == 0:
            return False
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((HOST, port))
        except OSError:
            return False
    return True


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_stops_cleanly_and_frees_the_port(lod3_model, report_dir, sig):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "facadex.cli", "view", str(lod3_model), "--report", str(report_dir),
                             "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stdout.readline()
        m = re.search(r"http://127\.0\.0\.1:(\d+)/", line)
        assert m, line + proc.stderr.read()
        port = int(m.group(1))
        assert "2 buildings" in line
        assert _get(port, "/")[0] == 200
        proc.send_signal(sig)
        rc = proc.wait(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert rc == 0
    assert "stopped" in proc.stderr.read()
    deadline = time.monotonic() + 5
    while not _port_free(port) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _port_free(port)


def test_cli_messages(lod3_model, report_dir, tmp_path):
    runner = CliRunner()
    res = runner.invoke(cli, ["view", str(tmp_path / "missing.city.json")])
    assert res.exit_code == 2 and "no such file" in res.output
    bad = tmp_path / "not.city.json"
    bad.write_text('{"type": "FeatureCollection"}')
    res = runner.invoke(cli, ["view", str(bad), "--export", str(tmp_path / "o")])
    assert res.exit_code == 3 and "is not a CityJSON document" in res.output
    other = write_lod3(make_street(11, 1, kind="modern").model, [], [], tmp_path / "other.city.json")
    res = runner.invoke(cli, ["view", str(other), "--report", str(report_dir), "--export", str(tmp_path / "o")])
    assert res.exit_code == 3 and "does not match other.city.json: none of its 2 buildings" in res.output
    res = runner.invoke(cli, ["view", str(lod3_model), "--report", str(report_dir), "--export", str(tmp_path / "ok")])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "ok" / "index.html").is_file() and "viewer written" in res.output
