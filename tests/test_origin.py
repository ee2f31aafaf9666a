"""One origin rule for HTTP (CORS) and WebSockets: every IMUTWIN_CORS_ORIGINS setting times
every kind of Origin, through the real app (TestClient: CORS headers, preflights and
WebSocket handshakes), against one hand-written table.

The table is the documented rule (docs/api.md, docs/websocket.md): no Origin (not a browser)
and the service's own origin always; a listed origin; with ``*`` any real scheme://host
origin; ``null`` (file:// pages, sandboxed iframes) only when ``null`` itself is listed.
Before the fix ``*`` let ``null`` open WebSockets and CORS answered it with ``*``.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError
from starlette.testclient import WebSocketDenialResponse

from service.app import create_app
from service.auth import origin_allowed
from service.settings import Settings

SELF = "http://testserver"  # TestClient's base URL: the Host header is "testserver"
APP = "http://app.example:5173"
ORIGINS = {"none": None, "self": SELF, "listed": APP, "other": "http://evil.example",
           "look-alike": "http://testserver.evil.example", "extension": "chrome-extension://abcdef",
           "null": "null"}
# setting -> the Origin kinds allowed (everything else is refused)
TABLE: dict[str, tuple[list[str], set[str]]] = {
    "unset": ([], {"none", "self"}),
    "star": (["*"], {"none", "self", "listed", "other", "look-alike", "extension"}),
    "list": ([APP], {"none", "self", "listed"}),
    "null-only": (["null"], {"none", "self", "null"}),
    "star-and-null": (["*", "null"], set(ORIGINS)),
}
CASES = [(s, o) for s in TABLE for o in ORIGINS]


@pytest.fixture(scope="module")
def clients() -> Iterator[dict[str, TestClient]]:
    out = {}
    for name, (origins, _) in TABLE.items():
        c = TestClient(create_app(Settings(cors_origins=origins, log_level="warning")))
        c.__enter__()
        out[name] = c
    yield out
    for c in out.values():
        c.__exit__(None, None, None)


def _headers(origin: str | None) -> dict[str, str]:
    return {} if origin is None else {"Origin": origin}


def http_allows(client: TestClient, origin: str | None) -> bool:
    """Would a browser let a page from ``origin`` read the response (and pass a preflight)?"""
    r = client.get("/healthz", headers=_headers(origin))
    assert r.status_code == 200
    if origin is None or origin == SELF:
        return True  # not a cross-origin read: CORS does not apply
    acao = r.headers.get("access-control-allow-origin")
    simple = acao in (origin, "*")
    pre = client.options("/v1/scenarios/validate", headers={
        "Origin": origin, "Access-Control-Request-Method": "POST",
        "Access-Control-Request-Headers": "content-type, authorization"})
    preflight = pre.status_code == 200 and pre.headers.get("access-control-allow-origin") in (origin, "*")
    assert simple == preflight, (origin, r.headers, pre.headers)
    return simple


def ws_allows(client: TestClient, origin: str | None) -> bool:
    try:
        with client.websocket_connect("/v1/streams", headers=_headers(origin)):
            return True  # accepted; leaving closes it before any start message
    except WebSocketDenialResponse as exc:
        assert exc.status_code == 403, exc.status_code
        body = exc.json()
        assert body["type"] == "urn:imutwin:problem:origin-not-allowed"
        assert "IMUTWIN_CORS_ORIGINS" in body["detail"]
        return False


@pytest.mark.parametrize(("setting", "kind"), CASES, ids=[f"{s}-{o}" for s, o in CASES])
def test_http_and_websocket_follow_one_origin_rule(clients, setting, kind):
    origin = ORIGINS[kind]
    expected = kind in TABLE[setting][1]
    client = clients[setting]
    assert http_allows(client, origin) is expected
    assert ws_allows(client, origin) is expected
    if origin is not None:
        assert origin_allowed(origin, "testserver", TABLE[setting][0]) is expected


def test_star_refusal_of_null_says_how_to_allow_it(clients):
    with pytest.raises(WebSocketDenialResponse) as info, \
            clients["star"].websocket_connect("/v1/streams", headers={"Origin": "null"}):
        pass
    assert "list it by name" in info.value.json()["detail"]


def test_same_origin_compares_host_and_port_case_insensitively():
    assert origin_allowed("http://imu.lab:8000", "IMU.lab:8000", [])
    assert not origin_allowed("http://imu.lab:8001", "imu.lab:8000", [])
    assert not origin_allowed("null", "null", [])  # a Host header of 'null' is not an origin


@pytest.mark.parametrize("value", ["file://", "http://a.example/path", "*.example.com"])
def test_origin_settings_are_checked(value):
    with pytest.raises(ValidationError, match="CORS origin"):
        Settings(cors_origins=[value])


def test_null_may_be_listed_from_the_environment(monkeypatch):
    monkeypatch.setenv("IMUTWIN_CORS_ORIGINS", "null, http://a.example:81/")
    assert Settings().cors_origins == ["null", "http://a.example:81"]
