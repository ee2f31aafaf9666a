"""Who may call: optional API keys, the page origins a browser may use, and the client
identity the per-client limits count by (docs/api.md "Limits and security").

**API keys** (off unless ``IMUTWIN_API_KEYS`` or ``IMUTWIN_API_KEYS_FILE`` is set). The
server keeps only SHA-256 digests and compares a presented key's digest with every known one
by :func:`hmac.compare_digest`. A client sends its key as

* ``Authorization: Bearer KEY`` or ``X-API-Key: KEY`` (HTTP, and WebSockets from clients that
  can set headers);
* for browser WebSockets, which cannot set headers: the subprotocol list
  ``["imutwin.v1", "bearer.KEY"]`` (the server answers ``imutwin.v1``; a browser aborts a
  handshake whose answer names none of its offers), or the query parameter ``?api_key=KEY``
  (query strings end up in proxies' logs and browser history - this server's own uvicorn
  log lines have the value replaced by ``REDACTED`` - while the subprotocol header is not
  logged by default, so prefer it).

A request without a valid key is a 401 ``unauthorized`` problem with ``WWW-Authenticate:
Bearer`` (RFC 6750 section 3; a wrong key adds ``error="invalid_token"``); a WebSocket is
refused before the upgrade with the same problem (service.ws.common.refuse). Open without a
key: ``/healthz`` and ``/readyz`` (orchestrators' probes), the dashboard page and its files
and the API documentation (``/docs``, ``/openapi.json``: the contract is public in the
repository; the dashboard's and Swagger UI's API calls send the key the user enters).
``/metrics`` needs the key (it tells who uses the service how much).

**Origins**: :func:`origin_allowed` is the one rule for HTTP (CORS, via
:func:`cors_options`) and WebSockets (service.ws.common.origin_problem).

**Client identity** (:func:`client_id`): ``key:NAME`` for an authenticated request, else
``addr:HOST`` (the peer address; behind a reverse proxy every client shares the proxy's).
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import logging
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any
from urllib.parse import parse_qs, urlsplit

from starlette.datastructures import Headers
from starlette.requests import HTTPConnection
from starlette.responses import JSONResponse
from starlette.types import ASGIApp, Receive, Scope, Send
from starlette.websockets import WebSocket

from service.problems import PROBLEM_JSON, ProblemError
from service.settings import Settings

SUBPROTOCOL = "imutwin.v1"  # what the server answers a browser that offers it
BEARER_PROTOCOL_PREFIX = "bearer."
QUERY_PARAMETER = "api_key"
SCOPE_KEY = "imutwin.client"  # the authenticated key's name, set in the ASGI scope by the middleware
# Open without a key: exact paths, and path prefixes (the dashboard's and the docs' files).
OPEN_PATHS = frozenset({"/healthz", "/readyz", "/", "/dashboard", "/docs", "/openapi.json"})
OPEN_PREFIXES = ("/dashboard/", "/docs/")
# '*' in IMUTWIN_CORS_ORIGINS: any real origin, scheme://host[:port] (so not 'null')
ANY_REAL_ORIGIN = r"[A-Za-z][A-Za-z0-9+.-]*://[^/\s]+"
_HEX_DIGEST = re.compile(r"[0-9a-f]{64}")
_QUERY_KEY = re.compile(r"(?<=[?&]" + QUERY_PARAMETER + r"=)[^&\s\"]+")
# uvicorn logs every handshake with its query string ("uvicorn.error": 'WebSocket /v1/streams?...')
# and every HTTP request line ("uvicorn.access")
LOGGERS_WITH_URLS = ("uvicorn.access", "uvicorn.error")


# ---------------------------------------------------------------------------------------------
# origins


def origin_allowed(origin: str, host: str, origins: Sequence[str]) -> bool:
    """May a page from ``origin`` call a service reached as ``host`` (the Host header)?

    Its own origin always; listed origins (exact match, as starlette's CORSMiddleware does);
    with ``*`` any real ``scheme://host[:port]`` origin. ``null`` (a file:// page, a sandboxed
    iframe, a redirect across origins) only when ``null`` itself is listed: any page can put
    itself in a sandboxed iframe, so ``*`` does not let it in.
    """
    if origin != "null" and host and urlsplit(origin).netloc.lower() == host.lower():
        return True
    if origin in origins:
        return True
    return "*" in origins and re.fullmatch(ANY_REAL_ORIGIN, origin) is not None


def cors_options(origins: Sequence[str]) -> dict[str, Any]:
    """starlette CORSMiddleware arguments that allow exactly what :func:`origin_allowed` does
    (cross-origin; the same origin needs no CORS). ``*`` becomes a regular expression so the
    middleware does not also answer ``null`` with ``Access-Control-Allow-Origin: *``."""
    return {"allow_origins": [o for o in origins if o != "*"],
            "allow_origin_regex": ANY_REAL_ORIGIN if "*" in origins else None}


# ---------------------------------------------------------------------------------------------
# keys


def key_digest(key: str) -> str:
    """The SHA-256 hex digest of a key, as ``IMUTWIN_API_KEYS_FILE`` lists it."""
    return hashlib.sha256(key.encode()).hexdigest()


def parse_key_file(text: str, source: str = "the key file") -> list[tuple[str, str]]:
    """``(name, hex digest)`` per line of a key file: ``DIGEST`` or ``NAME:DIGEST``; blank
    lines and ``#`` comments are skipped. A bad line is a ValueError naming its number."""
    out: list[tuple[str, str]] = []
    for no, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        name, sep, digest = line.rpartition(":")
        digest = digest.strip().lower()
        name = name.strip() if sep else "key-" + digest[:8]
        if not _HEX_DIGEST.fullmatch(digest):
            raise ValueError(f"{source} line {no}: expected a SHA-256 hex digest (64 hex digits), "
                             "optionally after NAME:")
        if not name:
            raise ValueError(f"{source} line {no}: empty name before ':'")
        out.append((name, digest))
    return out


@dataclass(frozen=True)
class ApiKeys:
    """The keys a server accepts, as ``(name, digest bytes)``; never the keys themselves."""

    entries: tuple[tuple[str, bytes], ...]

    @classmethod
    def from_settings(cls, settings: Settings) -> ApiKeys | None:
        """The configured keys, or None when authentication is off. Reads the key file (a
        ValueError or OSError names what is wrong with it)."""
        pairs = [("key-" + key_digest(k.get_secret_value())[:8], key_digest(k.get_secret_value()))
                 for k in settings.api_keys]
        if settings.api_keys_file is not None:
            path = settings.api_keys_file
            pairs += parse_key_file(path.read_text(encoding="utf-8"), f"IMUTWIN_API_KEYS_FILE {path}")
            if not pairs:
                raise ValueError(f"IMUTWIN_API_KEYS_FILE {path} lists no key (authentication would be off)")
        if not pairs:
            return None
        return cls(tuple((name, bytes.fromhex(d)) for name, d in pairs))

    def identify(self, key: str) -> str | None:
        """The name of ``key``, or None. Every entry is compared (no early exit)."""
        presented = hashlib.sha256(key.encode()).digest()
        found = None
        for name, digest in self.entries:
            if hmac.compare_digest(presented, digest) and found is None:
                found = name
        return found


def presented_key(scope: Scope) -> str | None:
    """The key a request carries: ``Authorization: Bearer``, ``X-API-Key``, and on a
    WebSocket also a ``bearer.KEY`` subprotocol or ``?api_key=``."""
    headers = Headers(scope=scope)
    auth = headers.get("authorization")
    if auth is not None:
        scheme, _, value = auth.strip().partition(" ")
        if scheme.lower() == "bearer" and value.strip():
            return value.strip()
    if headers.get("x-api-key"):
        return headers["x-api-key"].strip()
    if scope["type"] == "websocket":
        for proto in scope.get("subprotocols", ()):
            if proto.startswith(BEARER_PROTOCOL_PREFIX):
                return proto[len(BEARER_PROTOCOL_PREFIX):]
        values = parse_qs(scope.get("query_string", b"").decode("latin-1")).get(QUERY_PARAMETER)
        if values:
            return values[0]
    return None


def is_open(path: str) -> bool:
    """Paths served without a key (see the module docstring)."""
    return path in OPEN_PATHS or path.startswith(OPEN_PREFIXES)


def unauthorized(key: str | None) -> ProblemError:
    if key is None:
        return ProblemError(401, "unauthorized",
                            "this server needs an API key: send Authorization: Bearer KEY or X-API-Key: KEY "
                            "(WebSockets: the subprotocols imutwin.v1 and bearer.KEY, or ?api_key=KEY)",
                            headers={"WWW-Authenticate": 'Bearer realm="imutwin"'})
    return ProblemError(401, "unauthorized", "the API key is not valid",
                        headers={"WWW-Authenticate": 'Bearer realm="imutwin", error="invalid_token"'})


def _app_path(scope: Scope) -> str:
    path: str = scope["path"]
    root = scope.get("root_path", "")
    return path[len(root):] if root and path.startswith(root) else path


class ApiKeyMiddleware:
    """Pure ASGI: HTTP requests and WebSocket handshakes to a protected path need a valid key;
    an authenticated connection carries the key's name in ``scope["imutwin.client"]``."""

    def __init__(self, app: ASGIApp, keys: ApiKeys) -> None:
        self.app = app
        self.keys = keys

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket") or is_open(_app_path(scope)):
            await self.app(scope, receive, send)
            return
        key = presented_key(scope)
        name = None if key is None else self.keys.identify(key)
        if name is not None:
            await self.app({**scope, SCOPE_KEY: name}, receive, send)
            return
        problem = unauthorized(key)
        if scope["type"] == "websocket":
            from service.ws.common import refuse  # the WebSocket side imports this module

            websocket = WebSocket(scope, receive, send)
            await websocket.receive()  # websocket.connect
            await refuse(websocket, problem)
            return
        response = JSONResponse(problem.body(instance=scope["path"]), status_code=401,
                                media_type=PROBLEM_JSON, headers=problem.headers)
        await response(scope, receive, send)


class RedactQueryKeys(logging.Filter):
    """Replaces the value of ``api_key=`` in a log record's message and arguments with
    ``REDACTED``: uvicorn logs request paths with their query strings."""

    def filter(self, record: logging.LogRecord) -> bool:
        if isinstance(record.msg, str):
            record.msg = redact(record.msg)
        if isinstance(record.args, tuple):
            record.args = tuple(redact(a) if isinstance(a, str) else a for a in record.args)
        return True


def redact(text: str) -> str:
    return _QUERY_KEY.sub("REDACTED", text)


def redact_keys_in_logs() -> None:
    """Install :class:`RedactQueryKeys` on uvicorn's loggers (once per process)."""
    for name in LOGGERS_WITH_URLS:
        logger = logging.getLogger(name)
        if not any(isinstance(f, RedactQueryKeys) for f in logger.filters):
            logger.addFilter(RedactQueryKeys())


def subprotocol(websocket: WebSocket) -> str | None:
    """The subprotocol to accept with: ``imutwin.v1`` when the client offered it."""
    return SUBPROTOCOL if SUBPROTOCOL in websocket.scope.get("subprotocols", ()) else None


def client_id(conn: HTTPConnection) -> str:
    """Who the per-client limits count: ``key:NAME`` if authenticated, else ``addr:HOST``."""
    name = conn.scope.get(SCOPE_KEY)
    if name is not None:
        return f"key:{name}"
    client = conn.scope.get("client")
    return f"addr:{client[0]}" if client else "addr:unknown"


def is_loopback_host(host: str) -> bool:
    """Does binding ``host`` keep the service on this machine? (``0.0.0.0``, ``::`` and
    names other than ``localhost`` do not.)"""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def exposure_warning(settings: Settings, keys: ApiKeys | None) -> str | None:
    """The warning for a server reachable from the network without keys, or None."""
    if keys is not None or is_loopback_host(settings.host):
        return None
    return (f"imutwin: warning: serving on {settings.host} without API keys: anyone who can reach this "
            "port can run simulations and hold stream and device slots; set IMUTWIN_API_KEYS or "
            "IMUTWIN_API_KEYS_FILE (docs/api.md, Limits and security)")
