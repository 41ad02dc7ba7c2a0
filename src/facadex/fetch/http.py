"""HTTP for the fetchers: retries, back-off, rate limits, complete-or-absent downloads.

Standard library only (:mod:`urllib.request`): the fetchers need GET, a few headers and
streamed downloads, which do not justify a client dependency.

What is retried (up to :attr:`RetryPolicy.attempts` tries in all):

* **429 Too Many Requests** — after ``Retry-After`` (seconds or an HTTP date) when the
  server sends one, else after the back-off;
* **5xx** (500, 502, 503, 504) and **connection errors** (refused, reset, timed out,
  closed mid-body) — after the back-off, ``backoff_s · 2^k`` for the k-th retry, capped at
  ``max_backoff_s``;
* **truncated bodies** — fewer bytes than ``Content-Length`` — and, for :meth:`HttpClient.get_json`,
  bodies that are not JSON (a body cut short without a length reads so);
* downloads whose SHA-256 differs from the one the source publishes.

Other 4xx answers are not retried: the source's ``describe_error`` hook may turn them into
a specific error (an expired token), else a :class:`~facadex.errors.FetchError` names the
status and the start of the body.

Secrets: tokens travel in headers, never in URLs, and headers never appear in messages;
:func:`redact_url` also drops ``access_token`` query parameters from any URL a message
quotes (a source's paging link might carry one).
"""

from __future__ import annotations

import hashlib
import http.client
import json
import os
import tempfile
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from email.utils import parsedate_to_datetime
from pathlib import Path
from typing import Any

from facadex import __version__
from facadex.errors import FacadexError, FetchError

__all__ = ["HttpClient", "RetryPolicy", "redact_url", "with_params"]

USER_AGENT = f"facadex/{__version__} (python-urllib)"
RETRY_STATUS = frozenset({429, 500, 502, 503, 504})
_SECRET_PARAMS = frozenset({"access_token", "token", "api_key", "apikey", "key"})
_CHUNK = 1 << 20

#: ``describe_error(status, body) -> FacadexError | None`` — a source's reading of a 4xx answer.
ErrorHook = Callable[[int, bytes], "FacadexError | None"]


@dataclass(frozen=True)
class RetryPolicy:
    """How often and how long to retry.

    Attributes
    ----------
    attempts : int
        Tries in all (the first one included).
    backoff_s : float
        Wait before the first retry; doubled for each further retry.
    max_backoff_s : float
        Cap of the exponential back-off.
    max_retry_after_s : float
        Longest ``Retry-After`` obeyed; a server asking for more fails the request with
        a message to try again later.
    timeout_s : float
        Socket timeout of one request.
    """

    attempts: int = 5
    backoff_s: float = 1.0
    max_backoff_s: float = 30.0
    max_retry_after_s: float = 300.0
    timeout_s: float = 60.0

    def backoff(self, retry: int) -> float:
        """Wait before retry number ``retry`` (0-based).

        >>> [RetryPolicy(backoff_s=1, max_backoff_s=5).backoff(k) for k in range(5)]
        [1.0, 2.0, 4.0, 5.0, 5.0]
        """
        return float(min(self.backoff_s * 2.0**retry, self.max_backoff_s))


def redact_url(url: str) -> str:
    """``url`` without secret query parameters (``access_token``, ``token``, ``key``, ...).

    >>> redact_url("https://graph.example/images?bbox=1,2,3,4&access_token=MLY|abc&limit=5")
    'https://graph.example/images?bbox=1,2,3,4&limit=5'
    """
    parts = urllib.parse.urlsplit(url)
    if not parts.query:
        return url
    kept = [(k, v) for k, v in urllib.parse.parse_qsl(parts.query, keep_blank_values=True)
            if k.lower() not in _SECRET_PARAMS]
    query = urllib.parse.urlencode(kept, safe=",:/'")
    return urllib.parse.urlunsplit(parts._replace(query=query))


def with_params(url: str, params: Mapping[str, Any] | None) -> str:
    """``url`` with ``params`` appended to its query (commas and colons left readable).

    >>> with_params("http://h/x?a=1", {"bbox": "1,2,3,4", "n": 5})
    'http://h/x?a=1&bbox=1,2,3,4&n=5'
    """
    if not params:
        return url
    query = urllib.parse.urlencode({k: v for k, v in params.items() if v is not None}, safe=",:/'")
    return f"{url}{'&' if '?' in url else '?'}{query}"


def _retry_after_s(value: str | None) -> float | None:
    """Seconds from a ``Retry-After`` header: a number of seconds or an HTTP date."""
    if value is None:
        return None
    value = value.strip()
    try:
        return max(float(value), 0.0)
    except ValueError:
        pass
    try:
        when = parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    return max(when.timestamp() - time.time(), 0.0)


class _Retry(Exception):
    """One failed try that may be retried; ``wait_s`` overrides the back-off."""

    def __init__(self, reason: str, wait_s: float | None = None):
        super().__init__(reason)
        self.reason = reason
        self.wait_s = wait_s


class HttpClient:
    """GET with retries (see the module text); state: headers, policy and the sleeper.

    Parameters
    ----------
    headers : mapping, optional
        Sent with every request (e.g. ``Authorization``); never quoted in messages.
    policy : RetryPolicy
    describe_error : callable, optional
        ``(status, body) -> FacadexError | None`` for answers that are not retried.
    sleep : callable
        ``sleep(seconds)``; tests pass a recorder so that nothing waits.
    notify : callable, optional
        ``notify(message)`` for each retry (the CLI prints it; the library never does).
    """

    def __init__(
        self,
        *,
        headers: Mapping[str, str] | None = None,
        policy: RetryPolicy = RetryPolicy(),
        describe_error: ErrorHook | None = None,
        sleep: Callable[[float], None] = time.sleep,
        notify: Callable[[str], None] | None = None,
    ) -> None:
        self._headers = {"User-Agent": USER_AGENT, **dict(headers or {})}
        self.policy = policy
        self._describe_error = describe_error
        self._sleep = sleep
        self._notify = notify

    # ----------------------------------------------------------------------------------
    # public

    def get_bytes(self, url: str, params: Mapping[str, Any] | None = None) -> bytes:
        """The whole body of a GET (retried as the module text says)."""
        full = with_params(url, params)
        return self._with_retries(full, self._read_all)

    def get_json(self, url: str, params: Mapping[str, Any] | None = None) -> Any:
        """A GET's body parsed as JSON; a body that does not parse is retried, then refused."""
        full = with_params(url, params)

        def parse(resp):
            body = self._read_all(resp)
            try:
                return json.loads(body.decode("utf-8-sig"))
            except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise _Retry(f"the answer is not valid JSON ({exc})") from None

        return self._with_retries(full, parse, accept="application/json")

    def download(self, url: str, dest, *, sha256: str | None = None) -> Path:
        """Stream ``url`` into ``dest``: complete (and matching ``sha256``) or absent.

        The body goes to a temporary file in ``dest``'s folder, renamed onto ``dest`` only
        when every byte announced by ``Content-Length`` arrived and the digest matches.

        Returns
        -------
        Path
            ``dest``.
        """
        dest = Path(dest)
        try:
            dest.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise FetchError(f"cannot create the folder {dest.parent}: {exc.strerror or exc}") from exc
        want = sha256.lower() if sha256 else None

        def stream(resp):
            fd, tmp = tempfile.mkstemp(prefix=f".{dest.name}.", suffix=".part", dir=dest.parent)
            try:
                digest = hashlib.sha256()
                with os.fdopen(fd, "wb") as fh:
                    got = self._copy(resp, fh, digest)
                if want is not None and digest.hexdigest() != want:
                    raise _Retry(f"SHA-256 {digest.hexdigest()[:12]}… of the {got} bytes received differs "
                                 f"from the published {want[:12]}…")
                os.replace(tmp, dest)
            except BaseException:
                try:
                    os.unlink(tmp)
                except OSError:
                    pass
                raise
            return dest

        return self._with_retries(url, stream)

    # ----------------------------------------------------------------------------------
    # internals

    def _with_retries(self, url: str, consume: Callable, accept: str | None = None):
        policy = self.policy
        headers = {**self._headers, "Accept": accept} if accept else self._headers
        shown = redact_url(url)
        last = "no attempt made"
        for attempt in range(max(int(policy.attempts), 1)):
            try:
                request = urllib.request.Request(url, headers=headers, method="GET")
                with urllib.request.urlopen(request, timeout=policy.timeout_s) as resp:
                    return consume(resp)
            except urllib.error.HTTPError as exc:
                retry = self._http_error(exc, shown)
            except _Retry as exc:
                retry = exc
            except (urllib.error.URLError, http.client.HTTPException, ConnectionError, TimeoutError) as exc:
                reason = getattr(exc, "reason", None) or exc.__class__.__name__
                retry = _Retry(f"connection failed ({reason})")
            last = retry.reason
            if attempt + 1 >= policy.attempts:
                break
            wait = retry.wait_s if retry.wait_s is not None else policy.backoff(attempt)
            if wait > policy.max_retry_after_s:
                raise FetchError(f"{shown}: the server asks to wait {wait:.0f} s ({retry.reason}); try again later")
            if self._notify is not None:
                self._notify(f"{retry.reason}; retry {attempt + 1}/{policy.attempts - 1} in {wait:.1f} s")
            self._sleep(wait)
        raise FetchError(f"{shown}: gave up after {policy.attempts} tries; last: {last}. "
                         "Check the connection or the source's status, and rerun (finished files are kept)")

    def _http_error(self, exc: urllib.error.HTTPError, shown: str) -> _Retry:
        status = int(exc.code)
        try:
            body = exc.read() or b""
        except (OSError, http.client.HTTPException):
            body = b""
        if status in RETRY_STATUS:
            wait = _retry_after_s(exc.headers.get("Retry-After")) if exc.headers else None
            return _Retry(f"HTTP {status}", wait_s=wait)
        if self._describe_error is not None:
            described = self._describe_error(status, body)
            if described is not None:
                raise described from None
        snippet = body[:200].decode("utf-8", errors="replace").strip()
        raise FetchError(f"{shown} answered HTTP {status}" + (f": {snippet}" if snippet else "")) from None

    @staticmethod
    def _expected_length(resp) -> int | None:
        value = resp.headers.get("Content-Length") if resp.headers else None
        try:
            return int(value) if value is not None else None
        except ValueError:
            return None

    def _read_all(self, resp) -> bytes:
        chunks: list[bytes] = []
        self._copy(resp, None, None, sink=chunks)
        return b"".join(chunks)

    def _copy(self, resp, fh, digest, sink: list | None = None) -> int:
        expected = self._expected_length(resp)
        got = 0
        try:
            while True:
                chunk = resp.read(_CHUNK)
                if not chunk:
                    break
                got += len(chunk)
                if digest is not None:
                    digest.update(chunk)
                if fh is not None:
                    fh.write(chunk)
                if sink is not None:
                    sink.append(chunk)
        except http.client.IncompleteRead as exc:
            raise _Retry(f"the body was cut short ({got + len(exc.partial)} of {expected} bytes)") from None
        if expected is not None and got != expected:
            raise _Retry(f"the body was cut short ({got} of {expected} bytes)")
        return got
