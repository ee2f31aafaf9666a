"""Optional API keys (service/auth.py) and per-client slots (service/limits.py SlotLimiter):
real requests through TestClient, WebSocket handshakes and per-client limits through a real
uvicorn on 127.0.0.1, the ``serve`` warning through the real CLI."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import threading
import time
from contextlib import ExitStack
from pathlib import Path

import httpx
import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError
from starlette.requests import HTTPConnection
from websockets.exceptions import InvalidStatus

from service.app import create_app
from service.auth import ApiKeys, client_id, exposure_warning, is_loopback_host, parse_key_file
from service.limits import SlotLimiter
from service.problems import ProblemError
from service.settings import Settings
from tests.test_ws_streams import LiveServer, _free_port, live_server, open_ws

ROOT = Path(__file__).resolve().parents[1]
KEY_A = "alpha-key-0123456789abcdef"
KEY_B = "bravo-key-0123456789abcdef"
KEY_FILE_KEY = "file-key-0123456789abcdef"
UNAUTHORIZED = "urn:imutwin:problem:unauthorized"


def sha(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()


# --- the pieces -------------------------------------------------------------------------------


def test_key_file_lines_names_and_comments():
    text = f"# team keys\n\nrig-3:{sha(KEY_A)}  # the HIL rig\n{sha(KEY_B).upper()}\n"
    assert parse_key_file(text) == [("rig-3", sha(KEY_A)), ("key-" + sha(KEY_B)[:8], sha(KEY_B))]


@pytest.mark.parametrize("line", ["deadbeef", f"{sha(KEY_A)}0", f":{sha(KEY_A)}", "rig: not-hex"])
def test_a_bad_key_file_line_is_named_by_number(line):
    with pytest.raises(ValueError, match="keys.txt line 2"):
        parse_key_file(f"# ok\n{line}\n", "keys.txt")


def test_identify_by_digest():
    keys = ApiKeys.from_settings(Settings(api_keys=[KEY_A, KEY_B]))
    assert keys is not None
    assert keys.identify(KEY_A) == "key-" + sha(KEY_A)[:8]
    assert keys.identify(KEY_B) == "key-" + sha(KEY_B)[:8]
    assert keys.identify(KEY_A[:-1]) is None and keys.identify("") is None
    assert ApiKeys.from_settings(Settings()) is None  # no keys: authentication off


def test_keys_from_the_environment_and_short_keys_refused_without_echo(monkeypatch):
    monkeypatch.setenv("IMUTWIN_API_KEYS", f"{KEY_A}, {KEY_B}")
    assert [k.get_secret_value() for k in Settings().api_keys] == [KEY_A, KEY_B]
    assert KEY_A not in repr(Settings())  # SecretStr: no key in a repr or a log line
    with pytest.raises(ValidationError) as info:
        Settings(api_keys=["short-secret"])
    assert "at least 16" in str(info.value)
    with pytest.raises(ValidationError):
        Settings(api_keys=["a key with spaces 0123456789"])  # cannot travel in a subprotocol


def test_an_empty_key_file_is_refused(tmp_path):
    f = tmp_path / "keys.txt"
    f.write_text("# nobody yet\n")
    with pytest.raises(ValueError, match="lists no key"):
        create_app(Settings(api_keys_file=f))


@pytest.mark.parametrize(("host", "loopback"), [("127.0.0.1", True), ("127.0.0.2", True), ("::1", True),
                                                 ("[::1]", True), ("localhost", True), ("0.0.0.0", False),
                                                 ("::", False), ("192.168.1.20", False), ("imu.lab", False)])
def test_loopback_hosts(host, loopback):
    assert is_loopback_host(host) is loopback
    warned = exposure_warning(Settings(host=host), None) is not None
    assert warned is not loopback
    keys = ApiKeys.from_settings(Settings(api_keys=[KEY_A]))
    assert exposure_warning(Settings(host=host), keys) is None


def test_client_identity_is_the_key_name_else_the_peer_address():
    base = {"type": "http", "headers": [], "client": ("10.0.0.7", 5123)}
    assert client_id(HTTPConnection(base)) == "addr:10.0.0.7"
    assert client_id(HTTPConnection({**base, "imutwin.client": "rig-3"})) == "key:rig-3"
    assert client_id(HTTPConnection({**base, "client": None})) == "addr:unknown"


def test_slot_limiter_counts_per_holder_and_in_all():
    lim = SlotLimiter(3, "streams", per_holder=2)
    lim.acquire("a")
    lim.acquire("a")
    with pytest.raises(ProblemError) as info:
        lim.acquire("a")
    assert info.value.status == 429 and info.value.kind == "too-many-streams"
    assert "per client" in info.value.detail and "IMUTWIN_MAX_STREAMS_PER_CLIENT" in info.value.detail
    assert info.value.headers == {"Retry-After": "1"}
    lim.acquire("b")
    with pytest.raises(ProblemError) as info:
        lim.acquire("c")  # c holds nothing, but all 3 are taken
    assert "3 streams are open; this server allows 3" in info.value.detail
    lim.release("a")
    lim.acquire("c")
    for h in ("a", "b", "c"):
        lim.release(h)
    assert lim.held == 0 and lim._by_holder == {}  # no entry left per client that came and went
    with pytest.raises(RuntimeError):
        lim.release("a")


def test_per_client_defaults_are_half_the_total():
    assert Settings().streams_per_client == 150 and Settings().devices_per_client == 4  # 300 // 2, 8 // 2
    assert Settings(max_streams=1).streams_per_client == 1  # at least 1
    assert Settings(max_streams=4, max_streams_per_client=9).streams_per_client == 4  # never above the total


# --- HTTP through the app ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def keyed(tmp_path_factory) -> TestClient:
    f = tmp_path_factory.mktemp("keys") / "keys.txt"
    f.write_text(f"# the file's key\nrig-3:{sha(KEY_FILE_KEY)}\n")
    app = create_app(Settings(api_keys=[KEY_A], api_keys_file=f, cors_origins=["http://app.example"],
                              log_level="warning"))
    with TestClient(app) as c:
        yield c


def _is_401(r, error: str | None) -> None:
    assert r.status_code == 401, r.text
    assert r.headers["content-type"] == "application/problem+json"
    assert r.json()["type"] == UNAUTHORIZED
    challenge = r.headers["www-authenticate"]
    assert challenge.startswith("Bearer ")
    assert (error is None) == ("error=" not in challenge)
    if error:
        assert f'error="{error}"' in challenge


@pytest.mark.parametrize("path", ["/v1/presets", "/v1/presets/mpu6050", "/metrics", "/nowhere"])
def test_protected_paths_need_a_key(keyed, path):
    _is_401(keyed.get(path), None)
    _is_401(keyed.get(path, headers={"Authorization": "Bearer " + KEY_A + "x"}), "invalid_token")
    _is_401(keyed.get(path, headers={"X-API-Key": "wrong-key-0123456789"}), "invalid_token")


def test_post_needs_a_key(keyed):
    doc = json.loads((ROOT / "examples" / "paper-three-planes.json").read_text())
    _is_401(keyed.post("/v1/scenarios/validate", json=doc), None)
    r = keyed.post("/v1/scenarios/validate", json=doc, headers={"X-API-Key": KEY_A})
    assert r.status_code == 200


@pytest.mark.parametrize("headers", [{"Authorization": f"Bearer {KEY_A}"},
                                     {"authorization": f"bearer {KEY_A}"}, {"X-API-Key": KEY_A},
                                     {"Authorization": f"Bearer {KEY_FILE_KEY}"}])
def test_a_valid_key_in_either_header(keyed, headers):
    assert keyed.get("/v1/presets", headers=headers).status_code == 200
    assert keyed.get("/metrics", headers=headers).status_code == 200


@pytest.mark.parametrize("path", ["/healthz", "/readyz", "/docs", "/docs/docs.js", "/openapi.json",
                                  "/dashboard", "/dashboard/dashboard.js"])
def test_open_paths(keyed, path):
    assert keyed.get(path).status_code == 200


def test_a_page_can_read_the_401_and_preflights_need_no_key(keyed):
    r = keyed.get("/v1/presets", headers={"Origin": "http://app.example"})
    assert r.status_code == 401 and r.headers["access-control-allow-origin"] == "http://app.example"
    assert "WWW-Authenticate" in r.headers["access-control-expose-headers"]
    pre = keyed.options("/v1/presets", headers={"Origin": "http://app.example",
                                                "Access-Control-Request-Method": "GET",
                                                "Access-Control-Request-Headers": "authorization"})
    assert pre.status_code == 200


def test_without_keys_nothing_asks_for_one():
    with TestClient(create_app(Settings(log_level="warning"))) as c:
        assert c.get("/v1/presets").status_code == 200
        assert c.get("/metrics").status_code == 200


def test_a_key_file_that_is_missing_stops_serve(tmp_path):
    env = {**os.environ, "IMUTWIN_API_KEYS_FILE": str(tmp_path / "absent.txt"), "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-m", "service.cli", "serve"], capture_output=True, text=True,
                       env=env, timeout=60, cwd=ROOT)
    assert r.returncode == 2 and "absent.txt" in r.stderr


def test_serve_on_every_interface_without_keys_warns():
    """The real CLI: the warning is printed before uvicorn starts; the server is killed then."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("IMUTWIN_")}
    env["PYTHONPATH"] = str(ROOT)
    port = str(_free_port())
    argv = [sys.executable, "-m", "service.cli", "serve", "--host", "0.0.0.0", "--port", port]
    proc = subprocess.Popen(argv, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    guard = threading.Timer(120, proc.kill)  # a server that printed nothing must not hang the test
    guard.start()
    try:
        assert proc.stderr is not None
        line = proc.stderr.readline()  # the first line on stderr
    finally:
        guard.cancel()
        proc.kill()
        proc.wait(timeout=30)
        if proc.stderr is not None:
            proc.stderr.close()
    assert "warning: serving on 0.0.0.0 without API keys" in line and "IMUTWIN_API_KEYS" in line


# --- WebSockets and per-client slots through a real uvicorn ------------------------------------


@pytest.fixture(scope="module")
def live() -> LiveServer:
    settings = Settings(api_keys=[KEY_A, KEY_B], max_streams=8, max_streams_per_client=2,
                        max_devices=8, max_devices_per_client=2, log_level="warning")
    with live_server(settings) as s:
        yield s


def gauge(live: LiveServer, name: str, value: float | None = None, within_s: float = 5.0) -> float:
    """A gauge from /metrics (which needs the key); with ``value``: wait up to ``within_s`` for it."""
    deadline = time.monotonic() + within_s
    while True:
        text = httpx.get(f"{live.http}/metrics", headers={"X-API-Key": KEY_A}, timeout=5.0).text
        v = float(next(ln for ln in text.splitlines() if ln.startswith(name + " ")).split()[1])
        if value is None or v == value or time.monotonic() > deadline:
            return v
        time.sleep(0.02)


def _refused(live: LiveServer, path: str, **kw) -> dict:
    with pytest.raises(InvalidStatus) as info, open_ws(live, path, **kw):
        pass
    resp = info.value.response
    body = json.loads(resp.body)
    body["_status"] = resp.status_code
    body["_retry_after"] = resp.headers.get("Retry-After")
    body["_challenge"] = resp.headers.get("WWW-Authenticate")
    return body


@pytest.mark.parametrize("path", ["/v1/streams", "/v1/devices/mpu6050"])
def test_a_socket_without_a_valid_key_is_refused_before_the_upgrade(live, path):
    body = _refused(live, path)
    assert body["_status"] == 401 and body["type"] == UNAUTHORIZED and body["_challenge"].startswith("Bearer")
    body = _refused(live, path + "?api_key=wrong-key-0123456789")
    assert body["_status"] == 401 and "invalid_token" in body["_challenge"]
    body = _refused(live, path, subprotocols=["imutwin.v1", "bearer.wrong-key-0123456789"])
    assert body["_status"] == 401


@pytest.mark.parametrize("how", ["subprotocol", "query", "header"])
def test_a_socket_with_a_key(live, how):
    kw: dict = {}
    path = "/v1/streams"
    if how == "subprotocol":  # what a browser can send: new WebSocket(url, ["imutwin.v1", "bearer." + key])
        kw["subprotocols"] = ["imutwin.v1", "bearer." + KEY_A]
    elif how == "query":
        path += "?api_key=" + KEY_A
    else:
        kw["additional_headers"] = {"Authorization": "Bearer " + KEY_A}
    with open_ws(live, path, **kw) as ws:
        # a browser aborts a handshake whose answer names none of the offered subprotocols
        assert ws.subprotocol == ("imutwin.v1" if how == "subprotocol" else None)
        ws.send(json.dumps({"type": "start", "scenario": {"version": 1, "duration_s": 0.05},
                            "options": {"pace": "max"}}))
        assert json.loads(ws.recv(timeout=10))["type"] == "start"


@pytest.mark.parametrize(("path", "kind"), [("/v1/streams", "streams"), ("/v1/devices/mpu6050", "devices")])
def test_one_client_cannot_take_every_slot(live, path, kind):
    """Per client 2 and 8 in all: A gets 2, then 429; B (another key) still gets its 2.
    Opening the socket holds the slot (it is taken at the handshake); each socket is closed
    before the 10 s start timeout."""
    metric = "imutwin_active_streams" if kind == "streams" else "imutwin_active_devices"
    assert gauge(live, metric, 0) == 0
    a = {"subprotocols": ["imutwin.v1", "bearer." + KEY_A]}
    b = {"additional_headers": {"X-API-Key": KEY_B}}
    t0 = time.monotonic()
    with ExitStack() as stack:
        for _ in range(2):
            stack.enter_context(open_ws(live, path, **a))
        body = _refused(live, path, **a)
        assert body["_status"] == 429 and body["type"] == f"urn:imutwin:problem:too-many-{kind}"
        assert "per client" in body["detail"] and body["_retry_after"] == "1"
        for _ in range(2):
            stack.enter_context(open_ws(live, path, **b))
        assert _refused(live, path, **b)["_status"] == 429
        assert gauge(live, metric) == 4
        assert time.monotonic() - t0 < 9, "the sockets must be counted before their start timeout"
    assert gauge(live, metric, 0) == 0
    with open_ws(live, path, **a):  # A's slots are free again
        pass


def test_the_dashboard_in_a_browser_sends_the_key_it_is_given(live):
    """Chromium against the keyed server: the page loads, says it needs a key, and once one is
    typed in, the presets load and a stream runs (a browser accepts the imutwin.v1 answer)."""
    from tests.test_dashboard import CHROMIUM, CHROMIUM_ARGS, _browser_or_skip

    sync_playwright = _browser_or_skip()
    errors: list[str] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, timeout=30_000)
        try:
            page = browser.new_page()
            page.set_default_timeout(10_000)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(f"{live.http}/dashboard")
            page.wait_for_function("() => document.getElementById('status-text').textContent"
                                   ".includes('API key')")
            page.fill("#api-key", KEY_B)
            page.dispatch_event("#api-key", "change")
            page.wait_for_function("() => Number(document.getElementById('preset').dataset.loaded) > 0")
            page.click("#stream-start")
            page.wait_for_function("() => Number(document.getElementById('stream-frames').textContent) >= 3")
            protocol = page.evaluate("() => window.imutwin.stream.ws.protocol")
            page.click("#stream-stop")
        finally:
            browser.close()
    assert protocol == "imutwin.v1"
    assert errors == []


def test_query_keys_are_redacted_in_uvicorn_log_lines(caplog):
    """uvicorn logs a handshake's path with its query string; a keyed app redacts the key."""
    import logging

    create_app(Settings(api_keys=[KEY_A], log_level="warning"))
    logger = logging.getLogger("uvicorn.error")
    with caplog.at_level(logging.INFO, logger="uvicorn.error"):
        logger.info('%s - "WebSocket %s" [accepted]', "127.0.0.1:5000",
                    f"/v1/streams?deflate=1&api_key={KEY_A}&x=1")
    text = caplog.text
    assert KEY_A not in text and "api_key=REDACTED&x=1" in text and "deflate=1" in text
