"""The app factory: one port serves the page, the REST API, the websocket and the 3D view.

>>> from app.settings import Settings
>>> create_app(Settings(viser=False, compute_processes=0)).title
'upslab'
"""

from __future__ import annotations

import contextlib
import socket
from collections.abc import AsyncIterator, Callable
from typing import Any

from fastapi import FastAPI
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app import metrics, routes, ws
from app.engine import Engine
from app.lab import Lab
from app.settings import Settings

INSTANCE_HEADER = "X-Upslab-Instance"


def instance_name(settings: Settings) -> str:
    """What this instance calls itself: ``settings.instance_id``, else ``<hostname>:<port>``."""
    return settings.instance_id or f"{socket.gethostname()}:{settings.port}"


def create_app(settings: Settings | None = None, engine: Engine | None = None) -> FastAPI:
    """The lab's app; ``engine`` replaces the kinematics behind the panels (tests only)."""
    settings = settings or Settings()
    lab = Lab(settings, engine)
    _instrument(lab)

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        await lab.start()
        try:
            yield
        finally:
            await lab.stop()

    # /docs is app.routes.api_docs: FastAPI's Swagger UI and ReDoc load their scripts from a CDN.
    app = FastAPI(title="upslab", version="0.1.0", lifespan=lifespan, docs_url=None, redoc_url=None,
                  description="Forward kinematics and singularities of 2UPS/U parallel mechanisms")
    app.state.lab = lab
    app.state.instance = instance_name(settings)
    metrics.set_instance(app.state.instance)
    app.add_middleware(routes.BodyLimit, limit=settings.max_body_bytes)  # inner: its 413 is an app error
    app.middleware("http")(routes.security_headers)
    app.add_middleware(InstanceMiddleware, instance=app.state.instance)  # outermost: sees every answer
    routes.add_error_handlers(app)
    app.include_router(routes.router)
    app.include_router(ws.router)
    routes.mount_static(app, lab)
    if lab.bridge is not None:
        app.include_router(lab.bridge.router)
    return app


def _instrument(lab: Lab) -> None:
    """Count sessions and time computations (see :mod:`app.metrics`) without touching the lab's code."""
    metrics.watch_sessions(lambda: len(lab.registry))
    create = lab.registry.create

    def create_counted() -> Any:
        session = create()
        if session is not None:
            metrics.session_created()
        return session

    lab.registry.create = create_counted  # type: ignore[method-assign]
    run = lab.run

    async def run_timed(function: Callable[..., Any], *args: Any) -> Any:
        return await run(metrics.timed(function), *args)

    lab.run = run_timed  # type: ignore[method-assign]


class InstanceMiddleware:
    """Names this instance on every answer (an ``X-Upslab-Instance`` header, on websocket handshakes
    too) and counts requests, websockets, client updates, frames and errors for ``/metrics``."""

    def __init__(self, app: ASGIApp, instance: str) -> None:
        self.app = app
        self.header = (INSTANCE_HEADER.lower().encode(), instance.encode())

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        kind = scope["type"]
        if kind == "http":
            await self.app(scope, receive, self._http_send(send))
        elif kind == "websocket":
            await self._websocket(scope, receive, send)
        else:
            await self.app(scope, receive, send)

    def _http_send(self, send: Send) -> Send:
        async def wrapped(message: Message) -> None:
            if message["type"] == "http.response.start":
                message["headers"] = [*message.get("headers", []), self.header]
                metrics.http_answered(int(message["status"]))
            await send(message)

        return wrapped

    async def _websocket(self, scope: Scope, receive: Receive, send: Send) -> None:
        lab_socket = scope.get("path", "") == "/ws"
        accepted = False

        async def counted_receive() -> Message:
            message = await receive()
            if lab_socket and message["type"] == "websocket.receive":
                metrics.update_received()
            return message

        async def counted_send(message: Message) -> None:
            nonlocal accepted
            kind = message["type"]
            if kind == "websocket.accept":
                message["headers"] = [*message.get("headers", []), self.header]
            elif kind == "websocket.send" and lab_socket:
                text = message.get("text") or ""
                if text.startswith('{"type":"frame"'):
                    metrics.frame_sent()
                elif text.startswith('{"type":"error"'):
                    metrics.error("ws")
            await send(message)
            if kind == "websocket.accept" and not accepted:
                accepted = True
                metrics.websocket_opened("ws" if lab_socket else "viser")

        try:
            await self.app(scope, counted_receive, counted_send)
        finally:
            if accepted:
                metrics.websocket_closed()
