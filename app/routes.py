"""HTTP: the REST API (the CLI's JSON), the page, its static files, plotly.js, and /healthz.

REST bodies name a geometry by ``"geometry": {...}`` or ``"preset": NAME`` (default
``paper-default``). Bad input is a 422 whose ``detail`` lists ``{loc, field, msg, type}``; ``msg``
names the field and its allowed range. Every answer is computed on the lab's compute threads.
"""

from __future__ import annotations

import importlib.util
import json
import re
from collections.abc import Awaitable, Callable
from functools import cache
from html import escape
from pathlib import Path
from typing import Annotated, Any

import plotly
from fastapi import APIRouter, FastAPI, HTTPException, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import (
    FileResponse,
    HTMLResponse,
    JSONResponse,
    PlainTextResponse,
    RedirectResponse,
    Response,
)
from fastapi.staticfiles import StaticFiles
from plotly.offline import get_plotlyjs_version
from pydantic import BaseModel, ConfigDict, Field, field_validator
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app import metrics, protocol, serialize, views
from app.lab import Lab
from app.protocol import GeometryModel, Length
from kinematics import Geometry, GeometryError, preset, solve
from kinematics.curves import constraint_curves
from kinematics.geometry import PRESETS
from kinematics.singular import singular_locus
from kinematics.tracking import track

router = APIRouter()

PLOTLY_VERSION = get_plotlyjs_version()
PLOTLY_JS = Path(plotly.__file__).resolve().parent / "package_data" / "plotly.min.js"
PLOTLY_URL = f"/vendor/plotly-{PLOTLY_VERSION}.min.js"
MAX_PATH_POINTS = 2000
# The page: nothing from another origin. Inline styles because plotly.js sets style attributes.
PAGE_CSP = "; ".join((
    "default-src 'self'",
    "style-src 'self' 'unsafe-inline'",
    "img-src 'self' data: blob:",
    "object-src 'none'",
    "base-uri 'none'",
    "form-action 'none'",
    "frame-ancestors 'self'",
))
FOREVER = "public, max-age=31536000, immutable"

Point = tuple[Length, Length]


# ---- bodies ----------------------------------------------------------------------------------------


class Body(BaseModel):
    model_config = ConfigDict(extra="forbid")

    geometry: GeometryModel | None = None
    preset: str | None = None

    @field_validator("preset")
    @classmethod
    def _known(cls, name: str | None) -> str | None:
        if name is not None and name not in PRESETS:
            raise ValueError(f"preset must be one of {', '.join(PRESETS)}")
        return name

    def resolve(self) -> Geometry:
        if self.geometry is not None and self.preset is not None:
            raise _unprocessable("preset", "give either geometry or preset, not both")
        if self.geometry is not None:
            return views.geometry_of(self.geometry)
        return preset(self.preset or "paper-default")


class PointBody(Body):
    d: Point


class PathBody(Body):
    path: Annotated[list[Point], Field(min_length=1, max_length=MAX_PATH_POINTS)]


# ---- REST ------------------------------------------------------------------------------------------


def _lab(request: Request) -> Lab:
    return request.app.state.lab


@router.post("/api/solve", tags=["api"], summary="All eight forward solutions at (d1, d2)")
async def api_solve(body: PointBody, request: Request) -> dict[str, Any]:
    geometry = body.resolve()
    return await _lab(request).run(lambda: serialize.solution_json(solve(geometry, *body.d)))


@router.post("/api/singular", tags=["api"], summary="Singular curves, cusps and isolated points")
async def api_singular(body: Body, request: Request) -> dict[str, Any]:
    geometry = body.resolve()
    return await _lab(request).run(lambda: serialize.singular_json(singular_locus(geometry)))


@router.post("/api/curves", tags=["api"], summary="Constraint curves (1) and (2) in (alpha, beta)")
async def api_curves(body: PointBody, request: Request) -> dict[str, Any]:
    geometry = body.resolve()
    return await _lab(request).run(lambda: serialize.curves_json(constraint_curves(geometry, *body.d)))


@router.post("/api/track", tags=["api"], summary="Solutions with stable labels along a path")
async def api_track(body: PathBody, request: Request) -> dict[str, Any]:
    geometry = body.resolve()
    return await _lab(request).run(lambda: serialize.track_json(track(geometry, body.path)))


@router.get("/healthz", tags=["ops"])
async def healthz(request: Request) -> dict[str, Any]:
    """Liveness for Docker's HEALTHCHECK and the load balancer; ``instance`` names who answered."""
    return {"status": "ok", "instance": getattr(request.app.state, "instance", ""),
            "sessions": len(_lab(request).registry)}


@router.get("/metrics", tags=["ops"], response_class=PlainTextResponse)
async def metrics_text() -> Response:
    """Prometheus text format: sessions, websockets, updates, frames, errors, compute time."""
    return PlainTextResponse(metrics.render(), media_type=metrics.CONTENT_TYPE,
                             headers={"Cache-Control": "no-store"})


@router.get("/docs", include_in_schema=False)
async def api_docs(request: Request) -> HTMLResponse:
    """The API reference, rendered here from the OpenAPI schema: Swagger UI would load from a CDN."""
    schema = request.app.openapi()
    parts = [f"<!doctype html><meta charset=utf-8><title>{escape(schema['info']['title'])} API</title>",
             f"<h1>{escape(schema['info']['title'])} API</h1>",
             '<p>Machine-readable: <a href="openapi.json">openapi.json</a>. Bodies name a geometry by '
             "<code>geometry</code> or <code>preset</code>; bad input is a 422 naming the field.</p>"]
    for path, methods in schema["paths"].items():
        for method, operation in methods.items():
            parts.append(f"<h2><code>{method.upper()} {escape(path)}</code></h2>"
                         f"<p>{escape(operation.get('summary', ''))}</p>")
            body = operation.get("requestBody", {}).get("content", {}).get("application/json")
            if body is not None:
                name = body["schema"].get("$ref", "").rsplit("/", 1)[-1]
                shown = schema["components"]["schemas"].get(name, body["schema"])
                parts.append(f"<pre>{escape(json.dumps(shown, indent=2))}</pre>")
    return HTMLResponse("\n".join(parts), headers={"Cache-Control": "no-cache"})


# ---- the page --------------------------------------------------------------------------------------


@cache
def static_dir(configured: Path | None = None) -> Path:
    """The page's folder: as configured, else the installed ``static`` package, else the repo's.

    ``static`` is a namespace package (no ``__init__``), so each of its search locations is tried;
    ``importlib.resources.files`` refuses namespace paths that are not all directories.
    """
    if configured is not None:
        return configured.resolve()
    spec = importlib.util.find_spec("static")
    for location in (spec.submodule_search_locations or []) if spec is not None else []:
        folder = Path(location)
        if (folder / "index.html").is_file():
            return folder.resolve()
    return (Path(__file__).resolve().parents[1] / "static").resolve()


@router.get("/", include_in_schema=False)
async def page(request: Request) -> Response:
    index = static_dir(_lab(request).settings.static_dir) / "index.html"
    if not index.is_file():
        raise HTTPException(status_code=404, detail="the page is not installed (static/index.html)")
    return FileResponse(index, media_type="text/html; charset=utf-8", headers={"Cache-Control": "no-cache"})


@router.get(PLOTLY_URL, include_in_schema=False)
async def plotly_js() -> Response:
    return FileResponse(PLOTLY_JS, media_type="text/javascript; charset=utf-8",
                        headers={"Cache-Control": FOREVER})


@router.get("/vendor/plotly.min.js", include_in_schema=False)
async def plotly_latest(request: Request) -> Response:
    return RedirectResponse(forwarded_prefix(request) + PLOTLY_URL, status_code=307)


_PREFIX = re.compile(r"(/[A-Za-z0-9._~-]+)*")


def forwarded_prefix(request: Request) -> str:
    """The sub-path a reverse proxy serves the app under (``X-Forwarded-Prefix: /upslab``), or "".

    Only for absolute redirects: the page itself uses relative URLs. A malformed value is ignored.
    """
    prefix = request.headers.get("x-forwarded-prefix", "").rstrip("/")
    return prefix if _PREFIX.fullmatch(prefix) else ""


class _StaticFiles(StaticFiles):
    """The page's files; revalidated on each load (ETag), never outside the folder."""

    async def get_response(self, path: str, scope: Any) -> Response:
        response = await super().get_response(path, scope)
        response.headers.setdefault("Cache-Control", "no-cache")
        return response


def mount_static(app: FastAPI, lab: Lab) -> None:
    folder = static_dir(lab.settings.static_dir)
    app.mount("/static", _StaticFiles(directory=folder, check_dir=False), name="static")


# ---- errors and headers ----------------------------------------------------------------------------


def _unprocessable(field: str, message: str) -> HTTPException:
    return HTTPException(status_code=422, detail=[{"loc": ["body", field], "field": field, "msg": message,
                                                  "type": "value_error"}])


def add_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(RequestValidationError)
    async def invalid_request(request: Request, error: RequestValidationError) -> JSONResponse:
        detail = []
        for item in error.errors():
            loc = list(item.get("loc", ()))
            msg = str(item.get("msg", ""))
            if item.get("type") == "value_error":
                msg = msg.removeprefix("Value error, ")
                field = protocol.field_name(loc)
            else:
                worded = protocol.field_error(loc, str(item.get("type")), item.get("input"), msg)
                field, msg = worded.field, worded.message
            detail.append({"loc": loc, "field": field, "msg": msg, "type": item.get("type")})
        return JSONResponse({"detail": detail}, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, error: StarletteHTTPException) -> Response:
        if error.status_code == 413:  # a chunked body over the limit (BodyLimit)
            return body_too_large(app.state.lab.settings.max_body_bytes)
        return await http_exception_handler(request, error)

    @app.exception_handler(GeometryError)
    async def refused_geometry(request: Request, error: GeometryError) -> JSONResponse:
        detail = [{"loc": ["body", error.field], "field": error.field, "msg": str(error),
                   "type": "value_error"}]
        return JSONResponse({"detail": detail}, status_code=422)


def body_too_large(limit: int) -> JSONResponse:
    detail = [{"loc": ["body"], "field": "body", "msg": f"a request body must be at most {limit} bytes",
               "type": "too_large"}]
    return JSONResponse({"detail": detail}, status_code=413)


class BodyLimit:
    """REST bodies over ``limit`` bytes get 413 naming the rule: at once when Content-Length says
    so, else as soon as the chunks read add up to more (nothing bigger is ever held in memory)."""

    def __init__(self, app: ASGIApp, limit: int) -> None:
        self.app, self.limit = app, limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope.get("headers", ())).get(b"content-length", b"")
        if declared.isdigit() and int(declared) > self.limit:
            await body_too_large(self.limit)(scope, receive, send)
            return
        received = 0

        async def counted() -> Message:
            nonlocal received
            message = await receive()
            received += len(message.get("body", b""))
            if received > self.limit:  # handled (``http_error``) inside the app: the same 413
                raise HTTPException(status_code=413)
            return message

        await self.app(scope, counted, send)


async def security_headers(request: Request, call_next: Callable[[Request], Awaitable[Response]]) -> Response:
    response = await call_next(request)
    headers = response.headers
    headers.setdefault("X-Content-Type-Options", "nosniff")
    headers.setdefault("Referrer-Policy", "no-referrer")
    if not request.url.path.startswith("/viser"):  # the bridge sets the 3D view's own policy
        headers.setdefault("Content-Security-Policy", PAGE_CSP)
        headers.setdefault("X-Frame-Options", "SAMEORIGIN")
    return response
