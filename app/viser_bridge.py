"""One loopback viser server, reachable through the FastAPI app's single public port.

Why a bridge: viser runs its own websocket server (own thread, own asyncio loop) and the lab may
expose one port only. So viser listens on 127.0.0.1 (a free port picked at start), the app serves
viser's built client itself under ``/viser/`` and relays each browser websocket to the loopback
server frame by frame (binary frames untouched).

Why ``/viser/?session=ID`` redirects to ``/viser/s/ID/``: the viser client derives its websocket
URL from the page location *without* the query string (``ws://host/viser/?session=ID`` becomes
``ws://host/viser``), so the session has to live in the path for the websocket to carry it.

Session <-> viser client: the relay opens the upstream websocket with a one-time token in its
URL; when viser registers the client (after the client's first camera message) the bridge finds
the token on that connection, pairs the ``ClientHandle`` with the student's session and gives it a
:class:`~app.scene.MechanismScene` on the client's own scene (other students never see it).

Offline: viser's client is one self-contained HTML file (scripts, styles, wasm, default HDRI
inlined); the only external URLs it could fetch are the share tunnel (the button is hidden and the
server-side request handler removed) and Google's Draco decoder (only for Draco GLBs, which
:mod:`app.scene` never sends). A Content-Security-Policy on the page also blocks any request to
another origin, so a future viser cannot silently reach the internet either.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import inspect
import io
import logging
import re
import secrets
import threading
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import parse_qs, quote, urlencode, urlsplit

import viser
import viser._messages as viser_messages
import websockets
from fastapi import APIRouter, HTTPException, Request, WebSocket
from fastapi.responses import RedirectResponse, Response
from starlette.websockets import WebSocketDisconnect, WebSocketDisconnected, WebSocketState
from websockets.asyncio.client import ClientConnection, connect
from websockets.typing import Subprotocol

from app.scene import MechanismScene

log = logging.getLogger(__name__)

ConnectCallback = Callable[[str, MechanismScene], Awaitable[None] | None]

SESSION_PATTERN = re.compile(r"[A-Za-z0-9_-]{1,128}")
CLIENT_HTML = Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"
# 'self' covers the same-origin ws:// URL; inline scripts/styles, wasm and data:/blob: are how the
# single-file client unpacks itself, and the HDR-JPEG decoder (emscripten embind) needs eval.
# The point of the policy is the origin list: anything on another origin is refused by the browser.
CONTENT_SECURITY_POLICY = "; ".join((
    "default-src 'self'",
    "script-src 'self' 'unsafe-inline' 'unsafe-eval' 'wasm-unsafe-eval' blob: data:",
    "style-src 'self' 'unsafe-inline'",
    "img-src 'self' data: blob:",
    "font-src 'self' data:",
    "connect-src 'self' data: blob:",
    "worker-src 'self' blob: data:",
    "media-src 'self' data: blob:",
    "object-src 'none'",
    "base-uri 'none'",
    "form-action 'none'",
    "frame-ancestors 'self'",
))
# The 3D view in a process of its own: Chromium (137+) gives a document with this policy an agent
# cluster, hence a renderer process, of its own, though the page that frames it has the same origin.
# viser's scripts, its WebGL frames and (software compositing) their readbacks then run beside the
# page's main thread, which draws the plots, instead of on it: in a trace of d1 updates on two
# cores the page's thread no longer waits 10-20 ms per update for 3D readbacks, and the pose is
# on screen ~26 ms after the input instead of with the plots (benchmarks/bench_browser.py). Same
# origin still: the session's cookie (a load balancer's route) and the Origin check hold. The page
# and this one talk by postMessage only. Browsers without the policy ignore it and keep the frame
# in the page's process.
DOCUMENT_ISOLATION_POLICY = "isolate-and-credentialless"
# viser's client has no switch for multisample antialiasing, which costs about half of every frame
# on a software renderer (SwiftShader, llvmpipe: no GPU, e.g. classroom VMs). The page asks for it
# off with ``?antialias=off`` (static/js/panels/viewer.js decides when); this script, run before
# viser's own, honours it. Every 3D frame is also read back by the compositor (software
# compositing), on a thread of the view's process, or of the page's where it shares one.
ANTIALIAS_SHIM = b"""<script>(() => {
  if (new URLSearchParams(location.search).get("antialias") !== "off") return;
  const getContext = HTMLCanvasElement.prototype.getContext;
  HTMLCanvasElement.prototype.getContext = function (type, attributes) {
    if (type === "webgl2" || type === "webgl") attributes = { ...(attributes || {}), antialias: false };
    return getContext.call(this, type, attributes);
  };
})();</script>"""
# viser renders every frame for a quarter of a second after each change (its "settle window", for
# asynchronous tails such as React commits). On a software renderer each of those frames costs the
# CPU 5-10 ms (drawn by SwiftShader, read back by the compositor), so one pose update cost some 15
# frames, all but one or two identical. With ``?frames=lean`` (static/js/panels/viewer.js decides
# when) this script lets through at once the frames a scene message needs: one for a batch of poses
# alone (viser applies positions and orientations in its frame loop, so the first frame shows them),
# two for anything else (the second draws what React commits after the first: scales, colours, new
# meshes); every frame while the student orbits the view; and spaces the others (the settle
# window's tail, the heartbeat) LEAN_GAP_MS apart. The page steers it by messages (the frame may
# be in another process): ``stream`` while a drag streams states (scene frames at most every
# STREAM_GAP_MS: the plots come first), ``settle`` for a final state (its scene frame at once).
FRAMES_SHIM = b"""<script>(() => {
  if (new URLSearchParams(location.search).get("frames") !== "lean") return;
  const LEAN_GAP_MS = 250, STREAM_GAP_MS = 250, STREAM_MS = 300, INTERACTION_MS = 400;
  const POSES = new Set(["SetPositionMessage", "SetOrientationMessage"]);
  const raf = window.requestAnimationFrame.bind(window);
  const caf = window.cancelAnimationFrame.bind(window);
  const now = () => performance.now();
  let owed = 2; // frames still owed to the scene messages (the first scene: two)
  let unseen = true; // a scene message no frame has drawn yet
  let interactiveUntil = 0, streamUntil = 0;
  let lastFrame = -Infinity, lastStamp = null, nextId = 1;
  const pending = new Map(); // our id -> {raf} (asked for) | {fire, timer} (waiting)
  // The WebGL contexts, to flush after each frame's callbacks: the compositor reads each 3D frame
  // back (software compositing) at its commit, and until then the GPU process has seen only part
  // of the frame's commands. Flushed at once, the software renderer draws the frame while the
  // main thread lays out and paints, and the readback waits less.
  const contexts = [];
  const getContext = HTMLCanvasElement.prototype.getContext;
  HTMLCanvasElement.prototype.getContext = function (type, attributes) {
    const context = getContext.call(this, type, attributes);
    const webgl = type === "webgl2" || type === "webgl";
    if (context && webgl && !contexts.includes(context)) contexts.push(context);
    return context;
  };
  const run = (id, callback) => (stamp) => {
    pending.delete(id);
    if (stamp !== lastStamp) {
      lastStamp = stamp;
      lastFrame = now();
      owed = Math.max(0, owed - 1);
      unseen = false;
    }
    try {
      callback(stamp);
    } finally {
      for (const context of contexts) context.flush();
    }
  };
  /** When the next 3D frame may be drawn. */
  const due = () => {
    const t = now();
    if (t < interactiveUntil) return t; // the student orbits the view
    if (owed) return t < streamUntil && unseen ? lastFrame + STREAM_GAP_MS : t;
    return lastFrame + LEAN_GAP_MS;
  };
  const plan = (entry) => {
    clearTimeout(entry.timer);
    const wait = due() - now();
    if (wait <= 0) entry.fire();
    else entry.timer = setTimeout(entry.fire, wait);
  };
  window.requestAnimationFrame = (callback) => {
    const id = nextId++;
    const fire = () => pending.set(id, { raf: raf(run(id, callback)), fire });
    const entry = { fire, timer: 0 };
    pending.set(id, entry);
    plan(entry);
    return id;
  };
  window.cancelAnimationFrame = (id) => {
    const entry = pending.get(id);
    if (!entry) return;
    pending.delete(id);
    clearTimeout(entry.timer);
    if (entry.raf) caf(entry.raf);
  };
  // The render loop asks for a frame once and waits: frames waiting are planned again.
  const replan = () => { for (const entry of pending.values()) if (!entry.raf) plan(entry); };
  const settle = () => { streamUntil = 0; replan(); };
  // The page steers by messages (the frame is isolated in its own process: DOCUMENT_ISOLATION_POLICY).
  window.addEventListener("message", (event) => {
    if (event.source !== window.parent) return;
    const command = event.data?.upslabFrames;
    if (command === "stream") streamUntil = now() + STREAM_MS;
    else if (command === "settle") settle();
  });
  const interact = () => { interactiveUntil = now() + INTERACTION_MS; replan(); };
  for (const type of ["pointerdown", "pointermove", "wheel", "keydown", "touchstart", "touchmove"]) {
    window.addEventListener(type, (event) => {
      if (type !== "pointermove" || event.buttons) interact();
    }, { capture: true, passive: true });
  }
  window.addEventListener("resize", interact); // a resized canvas is blank until drawn again
  // viser's websocket runs in a Worker: each message it hands over is new scene data.
  const Base = window.Worker;
  if (!Base) return;
  window.Worker = class extends Base {
    constructor(...args) {
      super(...args);
      this.addEventListener("message", (event) => {
        const batch = event.data?.type === "message_batch" ? event.data.messages : null;
        const posesOnly = Array.isArray(batch) && batch.every((message) => POSES.has(message?.type));
        owed = Math.max(owed, posesOnly ? 1 : 2);
        unseen = true;
        replan();
      });
    }
  };
})();</script>"""
# Close codes a websocket endpoint may send (1004-1006 and 1015 are reserved).
_SENDABLE_CLOSE = {*range(1000, 1004), *range(1007, 1015), *range(3000, 5000)}


@dataclass(frozen=True, slots=True)
class _Pending:
    session: str
    loop: asyncio.AbstractEventLoop


@dataclass(frozen=True, slots=True)
class _Client:
    session: str
    scene: MechanismScene


class ViserBridge:
    """The loopback viser server, its ``/viser`` routes and the session -> scene map.

    ``session_ok`` (optional) decides whether a session id may open a 3D view; ids must match
    ``SESSION_PATTERN`` in any case. ``check_origin`` refuses websockets opened by pages of
    another origin (the session id is then the only secret that matters).
    """

    def __init__(
        self,
        *,
        prefix: str = "/viser",
        session_ok: Callable[[str], bool] | None = None,
        check_origin: bool = True,
    ) -> None:
        self.prefix = "/" + prefix.strip("/")
        self._session_ok = session_ok
        self._check_origin = check_origin
        self._server: viser.ViserServer | None = None
        self._lock = threading.Lock()
        self._pending: dict[str, _Pending] = {}  # upstream token -> who opened it
        self._clients: dict[int, _Client] = {}  # viser client id -> session, in connect order
        self._callbacks: list[ConnectCallback] = []
        self._tasks: set[asyncio.Future[object]] = set()
        self._html = client_page(CLIENT_HTML.read_bytes())
        self._etag = '"' + hashlib.sha256(self._html).hexdigest()[:32] + '"'
        self.router = self._make_router()

    # ---- lifecycle ----------------------------------------------------------------------------

    def start(self) -> None:
        """Start viser on 127.0.0.1 at a free port (idempotent)."""
        if self._server is not None:
            return
        # viser prints a banner with its own (loopback) address even when not verbose: students
        # must only see the app's URL, so it goes nowhere.
        with contextlib.redirect_stdout(io.StringIO()):
            server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        server.gui.configure_theme(show_share_button=False)
        # Hiding the button is cosmetic: any client could still send the request that opens a
        # public tunnel to share.viser.studio. Without a handler the request is ignored.
        server._websock_server.unregister_handler(viser_messages.ShareUrlRequest)
        # Lighting that is cheap in software WebGL (no GPU: every 3D frame is drawn on the CPU, which
        # the plots share): no environment map (image-based lighting samples it per pixel; without
        # it a frame took 6 ms instead of 9.5 on SwiftShader) and no
        # shadows (the mechanism floats, no ground; viser's default light renders three shadow
        # cascades). A sky/ground hemisphere light and one key light from the camera's side keep
        # the solids shaded and readable (more contrast than the environment map gave).
        server.scene.configure_default_lights(enabled=False, cast_shadow=False)
        server.scene.configure_environment_map(None)
        server.scene.add_light_hemisphere("/lights/sky", sky_color=(255, 255, 255),
                                          ground_color=(110, 110, 120), intensity=1.8,
                                          position=(0.0, 0.0, 1.0))
        server.scene.add_light_directional("/lights/key", intensity=2.2, position=(0.6, -1.0, 1.4))
        server.gui.main_panel.minimize()  # nothing for students in it; they can still expand it
        server.initial_camera.position = (0.42, -0.52, 0.34)  # laboratory size: r ~ 0.3 m
        server.initial_camera.look_at = (0.0, 0.0, 0.14)
        server.on_client_connect(self._on_viser_connect)
        server.on_client_disconnect(self._on_viser_disconnect)
        self._server = server

    def stop(self) -> None:
        """Stop viser; open relays close, and every scene is closed."""
        server, self._server = self._server, None
        if server is not None:
            server.stop()
        with self._lock:
            leftovers = list(self._clients.values())
            self._clients.clear()
            self._pending.clear()
        for client in leftovers:
            client.scene.close()

    @property
    def port(self) -> int:
        """The loopback port viser listens on (for diagnostics; never expose it)."""
        if self._server is None:
            raise RuntimeError("ViserBridge.start() has not been called")
        return self._server.get_port()

    # ---- the app's side -----------------------------------------------------------------------

    def scene_for(self, session_id: str) -> MechanismScene | None:
        """The scene of the session's most recently connected viser client, or None."""
        scenes = self.scenes_for(session_id)
        return scenes[-1] if scenes else None

    def scenes_for(self, session_id: str) -> tuple[MechanismScene, ...]:
        """All live scenes of a session (a student may have the view open in two tabs)."""
        with self._lock:
            return tuple(c.scene for c in self._clients.values() if c.session == session_id)

    def on_connect(self, callback: ConnectCallback) -> ConnectCallback:
        """Call ``callback(session_id, scene)`` when a student's viser client is ready.

        It runs on the app's event loop (the loop that served that websocket), not on viser's
        thread, so it may touch app state freely; coroutine functions are scheduled as tasks.
        Usable as a decorator.
        """
        self._callbacks.append(callback)
        return callback

    # ---- viser's side (these run on viser's event loop thread) --------------------------------

    async def _on_viser_connect(self, client: viser.ClientHandle) -> None:
        token = self._upstream_token(client)
        with self._lock:
            pending = self._pending.pop(token, None) if token else None
            if pending is None:
                return  # not opened through the bridge: no session, no mechanism
            scene = MechanismScene(client.scene, client.atomic, client.flush)
            self._clients[client.client_id] = _Client(pending.session, scene)
            callbacks = tuple(self._callbacks)
        for callback in callbacks:
            with contextlib.suppress(RuntimeError):  # the app's loop is already closed
                pending.loop.call_soon_threadsafe(self._run_callback, callback, pending.session, scene)

    async def _on_viser_disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            gone = self._clients.pop(client.client_id, None)
        if gone is not None:
            gone.scene.close()

    def _upstream_token(self, client: viser.ClientHandle) -> str | None:
        # viser 1.1.1 has no public way to read a client's request; the version is pinned in
        # pyproject.toml and tests/app/test_viser_bridge.py fails loudly if this changes.
        server = self._server
        if server is None:
            return None  # stopping
        connection = server._websock_server._live_connections.get(client.client_id)
        if connection is None or connection.request is None:
            return None
        tokens = parse_qs(urlsplit(connection.request.path).query).get("upslab")
        return tokens[0] if tokens else None

    def _run_callback(self, callback: ConnectCallback, session: str, scene: MechanismScene) -> None:
        if scene.closed:
            return
        result = callback(session, scene)
        if inspect.isawaitable(result):
            task = asyncio.ensure_future(result)
            self._tasks.add(task)
            task.add_done_callback(self._task_done)

    def _task_done(self, task: asyncio.Future[object]) -> None:
        self._tasks.discard(task)
        if not task.cancelled() and task.exception() is not None:
            log.error("viser on_connect callback failed", exc_info=task.exception())

    # ---- HTTP and websocket routes ------------------------------------------------------------

    def _make_router(self) -> APIRouter:
        router = APIRouter()
        p = self.prefix

        @router.get(p + "/", include_in_schema=False)
        async def viser_index(request: Request) -> Response:
            session = request.query_params.get("session")
            if session is None:
                return self._client_page(request)
            self._require_session(session)
            rest = [(k, v) for k, v in request.query_params.multi_items() if k != "session"]
            root = request.scope.get("root_path", "")  # behind a path-prefixing proxy
            target = f"{root}{p}/s/{quote(session)}/" + (f"?{urlencode(rest)}" if rest else "")
            return RedirectResponse(target, status_code=307)

        @router.get(p + "/s/{session}/", include_in_schema=False)
        @router.get(p + "/s/{session}", include_in_schema=False)
        async def viser_session_page(session: str, request: Request) -> Response:
            self._require_session(session)
            return self._client_page(request)

        @router.websocket(p)
        @router.websocket(p + "/")
        async def viser_socket_query(websocket: WebSocket) -> None:
            await self._relay(websocket, websocket.query_params.get("session"))

        @router.websocket(p + "/s/{session}")
        async def viser_socket(websocket: WebSocket, session: str) -> None:
            await self._relay(websocket, session)

        return router

    def _session_allowed(self, session: str | None) -> bool:
        if session is None or not SESSION_PATTERN.fullmatch(session):
            return False
        return self._session_ok is None or self._session_ok(session)

    def _require_session(self, session: str) -> None:
        if not self._session_allowed(session):
            raise HTTPException(status_code=404, detail="unknown session")

    def _client_page(self, request: Request) -> Response:
        headers = {
            "ETag": self._etag,
            "Cache-Control": "no-cache",
            "Content-Security-Policy": CONTENT_SECURITY_POLICY,
            "Document-Isolation-Policy": DOCUMENT_ISOLATION_POLICY,
            "X-Content-Type-Options": "nosniff",
            "Referrer-Policy": "no-referrer",
        }
        if request.headers.get("if-none-match") == self._etag:
            return Response(status_code=304, headers=headers)
        return Response(self._html, media_type="text/html; charset=utf-8", headers=headers)

    async def _relay(self, websocket: WebSocket, session: str | None) -> None:
        """Relay one browser websocket to viser until either side closes, then close both."""
        server = self._server
        if server is None or not self._session_allowed(session) or not self._same_origin(websocket):
            await websocket.close(code=1008)
            return
        assert session is not None
        token = secrets.token_urlsafe(16)
        with self._lock:
            self._pending[token] = _Pending(session, asyncio.get_running_loop())
        try:
            offered = [Subprotocol(s) for s in websocket.scope.get("subprotocols", [])]
            try:
                upstream = await connect(
                    f"ws://127.0.0.1:{server.get_port()}/?upslab={token}",
                    subprotocols=offered or None,
                    max_size=None,  # trusted loopback peer; viser sends whole meshes
                    compression=None,  # as viser's own server: compression costs latency
                    proxy=None,  # never route loopback traffic through an HTTP(S)_PROXY
                    open_timeout=10,
                )
            except (OSError, TimeoutError, websockets.exceptions.InvalidHandshake):
                log.exception("cannot reach the loopback viser server")
                await websocket.close(code=1011)
                return
            async with upstream:
                await websocket.accept(subprotocol=upstream.subprotocol)
                await self._pump(websocket, upstream)
        finally:
            with self._lock:
                self._pending.pop(token, None)

    def _same_origin(self, websocket: WebSocket) -> bool:
        origin = websocket.headers.get("origin")
        if not self._check_origin or origin is None:
            return True  # non-browser clients send no Origin
        return urlsplit(origin).netloc == websocket.headers.get("host")

    async def _pump(self, websocket: WebSocket, upstream: ClientConnection) -> None:
        async def browser_to_viser() -> tuple[int, str]:
            while True:
                message = await websocket.receive()
                if message["type"] == "websocket.disconnect":
                    return message.get("code", 1000), message.get("reason") or ""
                try:
                    if message.get("bytes") is not None:
                        await upstream.send(message["bytes"])
                    elif message.get("text") is not None:
                        await upstream.send(message["text"])
                except websockets.exceptions.ConnectionClosed:
                    return 1000, ""

        async def viser_to_browser() -> None:
            try:
                async for frame in upstream:
                    if isinstance(frame, bytes):
                        await websocket.send_bytes(frame)
                    else:
                        await websocket.send_text(frame)
            except websockets.exceptions.ConnectionClosedError:
                pass  # viser went away abruptly: close the browser side below
            except (WebSocketDisconnect, WebSocketDisconnected):
                pass  # the browser went away while we were sending

        from_browser = asyncio.ensure_future(browser_to_viser())
        from_viser = asyncio.ensure_future(viser_to_browser())
        try:
            await asyncio.wait((from_browser, from_viser), return_when=asyncio.FIRST_COMPLETED)
        finally:
            for task in (from_browser, from_viser):
                task.cancel()
            await asyncio.gather(from_browser, from_viser, return_exceptions=True)
        if websocket.client_state == WebSocketState.DISCONNECTED:  # the browser left first
            code, reason = (from_browser.result() if not from_browser.cancelled()
                            and from_browser.exception() is None else (1000, ""))
            await upstream.close(_sendable(code), reason)
        elif websocket.application_state == WebSocketState.CONNECTED:  # viser closed first
            with contextlib.suppress(WebSocketDisconnect, WebSocketDisconnected):  # it left too
                await websocket.close(_sendable(upstream.close_code), upstream.close_reason or "")


def client_page(html: bytes) -> bytes:
    """viser's client page with :data:`ANTIALIAS_SHIM` and :data:`FRAMES_SHIM` first in its head."""
    head = html.find(b"<head>")
    if head < 0:
        raise RuntimeError(f"viser's client page has no <head>: {CLIENT_HTML}")
    at = head + len(b"<head>")
    return html[:at] + ANTIALIAS_SHIM + FRAMES_SHIM + html[at:]


def _sendable(code: int | None) -> int:
    return code if code in _SENDABLE_CLOSE else 1000
