"""``/docs`` works without the internet: Swagger UI from the package, under a CSP that
forbids inline scripts (service/routes/docs.py). The page and every file it names through
TestClient; then Debian's chromium (tests/test_dashboard.py's launcher) with every request
that leaves 127.0.0.1 aborted must still draw the operations."""

from __future__ import annotations

import re
from collections.abc import Iterator
from html.parser import HTMLParser
from urllib.parse import urljoin, urlsplit

import pytest
from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings
from tests.test_dashboard import CHROMIUM, CHROMIUM_ARGS, _browser_or_skip
from tests.test_ws_streams import LiveServer, live_server

BASE = "http://testserver"
TYPES = {".js": "text/javascript; charset=utf-8", ".css": "text/css; charset=utf-8"}


class _Refs(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.refs: list[str] = []
        self.inline_scripts = 0
        self._in_script = False

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if tag == "script":
            self._in_script = "src" not in a
        for name in ("src", "href"):
            if a.get(name):
                self.refs.append(str(a[name]))

    def handle_endtag(self, tag: str) -> None:
        self._in_script = False

    def handle_data(self, data: str) -> None:
        if self._in_script and data.strip():
            self.inline_scripts += 1


@pytest.fixture(scope="module")
def client() -> Iterator[TestClient]:
    with TestClient(create_app(Settings(log_level="warning"))) as c:
        yield c


def test_docs_page_names_no_other_host_and_every_file_is_served(client):
    r = client.get("/docs")
    assert r.status_code == 200 and r.headers["content-type"] == "text/html; charset=utf-8"
    csp = r.headers["content-security-policy"]
    assert "script-src 'self'" in csp and "unsafe-inline" not in csp and "default-src 'none'" in csp
    assert not re.search(r"(https?:)?//(?!testserver)[\w.-]+", r.text), "a URL to another host"
    refs = _Refs()
    refs.feed(r.text)
    assert refs.inline_scripts == 0  # the CSP would block it
    files = [u for u in refs.refs if not u.startswith("data:")]
    assert sorted(files) == ["docs/docs.js", "docs/swagger-ui-bundle.js", "docs/swagger-ui.css"]
    for ref in files:
        url = urljoin(BASE + "/docs", ref)
        assert urlsplit(url).netloc == "testserver"
        got = client.get(url)
        assert got.status_code == 200, url
        assert got.headers["content-type"] == TYPES[ref[ref.rindex("."):]]
        assert got.headers["content-security-policy"] == csp
        assert got.headers["x-content-type-options"] == "nosniff"
        assert len(got.content) > 1000 or ref.endswith("docs.js")


def test_fastapi_cdn_pages_are_gone_and_the_docs_are_not_operations(client):
    assert client.get("/redoc").status_code == 404
    assert client.get("/docs/oauth2-redirect").status_code == 404
    r = client.get("/docs/swagger-ui-bundle.js.map")
    assert r.status_code == 404 and r.headers["content-type"] == "application/problem+json"
    paths = client.get("/openapi.json").json()["paths"]
    assert not [p for p in paths if p.startswith("/docs")]
    start = client.get("/docs/docs.js").text
    assert 'url: "openapi.json"' in start and "validatorUrl: null" in start


# --- a real browser, offline -------------------------------------------------------------------


@pytest.fixture(scope="module")
def srv() -> Iterator[LiveServer]:
    with live_server(Settings(log_level="warning")) as s:
        yield s


def test_swagger_ui_draws_the_operations_with_only_loopback_reachable(srv):
    sync_playwright = _browser_or_skip()
    elsewhere: list[str] = []
    problems: list[str] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, timeout=30_000)
        try:
            context = browser.new_context()

            def route(r):  # the air gap: nothing but this service answers
                if urlsplit(r.request.url).netloc == f"{srv.host}:{srv.port}":
                    r.continue_()
                else:
                    elsewhere.append(r.request.url)
                    r.abort()

            context.route("**/*", route)
            page = context.new_page()
            page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
            page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}")
                    if m.type in ("error", "warning") else None)
            page.goto(f"{srv.http}/docs", wait_until="load", timeout=20_000)
            page.wait_for_selector(".opblock", timeout=20_000)
            summaries = page.locator(".opblock-summary-path").all_inner_texts()
            title = page.locator(".info .title").inner_text()
            # the key typed into the page goes with every "Try it out" request (servers with keys)
            page.fill("#api-key", "typed-key-0123456789abcdef")
            page.dispatch_event("#api-key", "change")
            sent = page.evaluate("() => window.ui.getConfigs().requestInterceptor({headers: {}}).headers")
        finally:
            browser.close()
    assert "imutwin" in title
    for path in ("/v1/simulations", "/v1/scenarios/validate", "/v1/presets/{name}", "/healthz"):
        assert any(path in s.replace("\u200b", "") for s in summaries), (path, summaries)
    assert sent == {"Authorization": "Bearer typed-key-0123456789abcdef"}
    assert elsewhere == []
    assert problems == []
