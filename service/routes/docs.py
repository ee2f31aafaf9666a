"""The interactive API documentation (``GET /docs``): Swagger UI served from this package,
nothing from a CDN, so it works on an air-gapped rig.

Swagger UI's files come from the ``fastapi-offline`` package (it bundles a current Swagger UI
build: ``swagger-ui-bundle.js``, ``swagger-ui.css``); the page and its start-up script are
ours (``service/static/docs.html``, ``docs.js``), so the Content-Security-Policy forbids inline
scripts, as the dashboard's does (service.routes.dashboard). ``docs.js`` sends the API key
the user enters (kept in the tab's sessionStorage, shared with the dashboard) with every
"Try it out" request. FastAPI's own ``/docs`` and ``/redoc`` (CDN pages) are switched off in
the factory; none of these routes is in the OpenAPI document.
"""

from __future__ import annotations

from importlib.resources import files
from importlib.resources.abc import Traversable

from fastapi import APIRouter
from fastapi.responses import Response

from service.problems import ProblemError

router = APIRouter(include_in_schema=False)

JS = "text/javascript; charset=utf-8"
CSS = "text/css; charset=utf-8"
# Swagger UI sets element styles from script (allowed) and draws its icons as inline SVG
# (img-src data:); the page fetches /openapi.json and the operations' URLs on this origin.
CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
       "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'")
HEADERS = {"Content-Security-Policy": CSP, "X-Content-Type-Options": "nosniff", "Cache-Control": "no-cache"}


def _swagger_dir() -> Traversable:
    return files("fastapi_offline") / "static"


def _ours() -> Traversable:
    return files("service") / "static"


# name under /docs/ -> (where it lives, media type)
ASSETS: dict[str, tuple[str, str]] = {
    "swagger-ui-bundle.js": ("swagger", JS),
    "swagger-ui.css": ("swagger", CSS),
    "docs.js": ("ours", JS),
}


def _read(name: str) -> bytes:
    where, _ = ASSETS[name]
    base = _swagger_dir() if where == "swagger" else _ours()
    return (base / name).read_bytes()


@router.get("/docs")
def docs_page() -> Response:
    return Response((_ours() / "docs.html").read_bytes(), media_type="text/html; charset=utf-8",
                    headers=HEADERS)


@router.get("/docs/{name}")
def docs_asset(name: str) -> Response:
    if name not in ASSETS:
        raise ProblemError(404, "not-found", f"no docs file {name!r}; known: {', '.join(sorted(ASSETS))}")
    # the bundle is 1.5 MB and changes only with the package: let browsers revalidate it
    return Response(_read(name), media_type=ASSETS[name][1], headers=HEADERS)
