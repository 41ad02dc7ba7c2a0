"""The HTTP client against the local server: retries, Retry-After, back-off, truncation, atomicity."""

import hashlib

import pytest

from facadex.errors import FetchError
from facadex.fetch.http import HttpClient, RetryPolicy, redact_url
from tests.fetch.conftest import FAST
from tests.fetch.server import Reply


def _client(sleeps, **kw):
    return HttpClient(policy=FAST, sleep=sleeps.append, **kw)


def test_429_waits_as_retry_after_says(server, sleeps):
    server.routes["/x"] = [Reply.json({}, status=429, headers={"Retry-After": "3"}), Reply.json({"ok": 1})]
    assert _client(sleeps).get_json(server.url("/x")) == {"ok": 1}
    assert sleeps == [3.0]
    assert len(server.hits("/x")) == 2


def test_429_without_retry_after_and_5xx_back_off_exponentially(server, sleeps):
    server.routes["/x"] = [Reply(429), Reply(500), Reply(503), Reply.json([1, 2])]
    assert _client(sleeps).get_json(server.url("/x")) == [1, 2]
    assert sleeps == [0.5, 1.0, 2.0]


def test_persistent_500_gives_up_with_a_clear_message(server, sleeps):
    server.routes["/x"] = Reply(500, b"boom")
    with pytest.raises(FetchError, match=r"gave up after 4 tries; last: HTTP 500"):
        _client(sleeps).get_json(server.url("/x"))
    assert len(server.hits("/x")) == 4 and sleeps == [0.5, 1.0, 2.0]


def test_retry_after_longer_than_the_policy_allows_is_refused(server, sleeps):
    server.routes["/x"] = Reply(429, headers={"Retry-After": "86400"})
    client = HttpClient(policy=RetryPolicy(attempts=3, max_retry_after_s=60), sleep=sleeps.append)
    with pytest.raises(FetchError, match="asks to wait 86400 s"):
        client.get_json(server.url("/x"))
    assert sleeps == []


def test_truncated_then_bad_json_then_good(server, sleeps):
    good = b'{"a": [1, 2, 3]}'
    server.routes["/x"] = [Reply(200, good[:6], declared_length=len(good)), Reply(200, b'{"a": [1,'),
                           Reply(200, good)]
    notes = []
    assert _client(sleeps, notify=notes.append).get_json(server.url("/x")) == {"a": [1, 2, 3]}
    assert len(sleeps) == 2
    assert "cut short (6 of 16 bytes)" in notes[0] and "not valid JSON" in notes[1]


def test_4xx_is_not_retried_and_names_status_and_body(server, sleeps):
    server.routes["/x"] = Reply(404, b"no such thing")
    with pytest.raises(FetchError, match="answered HTTP 404: no such thing"):
        _client(sleeps).get_json(server.url("/x"))
    assert len(server.hits("/x")) == 1 and sleeps == []


def test_connection_refused_is_retried_then_reported(sleeps):
    with pytest.raises(FetchError, match="connection failed"):
        _client(sleeps).get_bytes("http://127.0.0.1:9/nothing")  # port 9 (discard): nothing listens
    assert sleeps == [0.5, 1.0, 2.0]


def test_download_is_complete_or_absent(server, sleeps, tmp_path):
    body = bytes(range(256)) * 1000
    sha = hashlib.sha256(body).hexdigest()
    server.routes["/f"] = [Reply(200, body[:1000], declared_length=len(body)), Reply(200, body)]
    dest = tmp_path / "d" / "f.bin"
    assert _client(sleeps).download(server.url("/f"), dest, sha256=sha) == dest
    assert dest.read_bytes() == body and len(sleeps) == 1
    assert sorted(p.name for p in dest.parent.iterdir()) == ["f.bin"]  # no temporary file left

    server.routes["/g"] = Reply(200, body[:-1] + b"x")  # complete but not the published file
    with pytest.raises(FetchError, match="SHA-256"):
        _client(sleeps).download(server.url("/g"), tmp_path / "d" / "g.bin", sha256=sha)
    assert sorted(p.name for p in dest.parent.iterdir()) == ["f.bin"]


def test_secrets_never_in_messages(server, sleeps):
    server.routes["/x"] = Reply(500)
    with pytest.raises(FetchError) as err:
        _client(sleeps).get_json(server.url("/x?bbox=1,2,3,4&access_token=MLY|secret"))
    assert "secret" not in str(err.value) and "bbox=1,2,3,4" in str(err.value)
    assert redact_url("http://h/p?token=abc") == "http://h/p"
