"""The websocket endpoint ``/ws``: one per browser tab (docs/protocol.md).

Two tasks per connection. The *receiver* parses each message and folds it into the session's
target state at once (microseconds: a flood never queues). The *framer* waits for the target to
change, computes one frame on a compute thread (:meth:`Lab.run`) with the 3D view (as often as
:class:`~app.lab.ScenePacer` allows), sends it, and looks again: whatever arrived meanwhile is
already folded into the target, so it computes only the latest state. At most one computation per
connection is in flight, and no frame is computed twice.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from urllib.parse import urlsplit

from fastapi import APIRouter, WebSocket
from starlette.websockets import WebSocketDisconnect, WebSocketState

from app import protocol, views
from app.engine import ComputationTimeout
from app.lab import Lab
from app.protocol import Error, Frame, Hello, ProtocolError, ServerMessage, Welcome
from app.session import Reply, Sent, Session

log = logging.getLogger(__name__)
router = APIRouter()

HELLO_TIMEOUT = 10.0
CLOSE_POLICY = 1008  # origin refused, or no hello
CLOSE_FULL = 1013  # try again later: every session slot is in use


def origin_allowed(websocket: WebSocket, allowed: list[str]) -> bool:
    """Browsers always send Origin; the allow-list, or else the page's own origin, may connect."""
    origin = websocket.headers.get("origin")
    if origin is None:
        return True  # not a browser (tests, benchmarks): no page can be tricked into this
    if allowed:
        return origin.rstrip("/") in {o.rstrip("/") for o in allowed}
    parts = urlsplit(origin)
    return parts.scheme in ("http", "https") and parts.netloc == websocket.headers.get("host")


@router.websocket("/ws")
async def lab_socket(websocket: WebSocket) -> None:
    lab: Lab = websocket.app.state.lab
    if not origin_allowed(websocket, lab.settings.allowed_origins):
        await websocket.close(code=CLOSE_POLICY)
        return
    await websocket.accept()
    await Connection(websocket, lab).run()


class Connection:
    """One open websocket of one session."""

    def __init__(self, websocket: WebSocket, lab: Lab) -> None:
        self.websocket = websocket
        self.lab = lab
        self.sent = Sent()
        self.changed = asyncio.Event()
        self._send_lock = asyncio.Lock()

    async def run(self) -> None:
        session = await self._hello()
        if session is None:
            return
        session.connections += 1
        framer = asyncio.create_task(self._frames(session))
        try:
            await self._receive(session)
        finally:
            framer.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                try:
                    await framer
                except Exception:  # the socket went away while a frame was being sent
                    log.debug("frame not sent: connection closed", exc_info=True)
            session.connections -= 1
            session.touch()

    async def _hello(self) -> Session | None:
        try:
            text = await asyncio.wait_for(self._text(), HELLO_TIMEOUT)
            message = protocol.parse_client(text) if text is not None else None
        except (TimeoutError, ProtocolError, WebSocketDisconnect) as error:
            message = None
            if isinstance(error, ProtocolError):
                await self._send(Error(field=error.field, message=error.message, seq=0))
        if not isinstance(message, Hello):
            if self.websocket.client_state == WebSocketState.CONNECTED:
                await self._send(Error(field="type", message="the first message must be hello", seq=0))
                await self.websocket.close(code=CLOSE_POLICY)
            return None
        registry = self.lab.registry
        session = registry.get(message.session) or registry.create()
        if session is None:
            await self._send(Error(field="session", message="the lab is full; try again later", seq=0))
            await self.websocket.close(code=CLOSE_FULL)
            return None
        session.touch()
        bridge = self.lab.bridge
        await self._send(Welcome(
            session=session.id, presets=views.preset_views(), limits=protocol.limits(),
            sliders=protocol.SLIDERS, viser_url=f"viser/s/{session.view_id}/" if bridge is not None else ""))
        self.changed.set()  # the first frame: everything
        return session

    async def _receive(self, session: Session) -> None:
        limit = self.lab.settings.max_message_bytes
        while True:
            message = await self.websocket.receive()
            if message["type"] == "websocket.disconnect":
                return
            text = message.get("text")
            try:
                if text is None:
                    raise ProtocolError("message", "binary frames are not in the protocol: send JSON text")
                if len(text) > limit or len(text.encode()) > limit:
                    raise ProtocolError("message", f"a message must be at most {limit} bytes")
                parsed = protocol.parse_client(text)
                if isinstance(parsed, Hello):
                    raise ProtocolError("type", "hello is only the first message")
                session.apply(parsed)
            except ProtocolError as error:
                await self._send(Error(field=error.field, message=error.message, seq=session.seq))
                continue
            self.changed.set()

    async def _frames(self, session: Session) -> None:
        while True:
            await self.changed.wait()
            self.changed.clear()
            draw = self.lab.scenes.claim(session)  # the 3D view with this frame, or paced after it
            work = self.lab.start_computation(self._compute, session, self.sent, draw)
            try:
                reply = await self.lab.within_budget(work)
            except ComputationTimeout as error:  # over budget: refused like a bad geometry
                await self._over_budget(session, work, error)
                continue
            except Exception:  # a bug, not bad input (that is an error frame): keep the socket
                log.exception("frame failed for session %s", session.id[:8])
                error = Error(field="message", message="internal error; the last good state is kept",
                              seq=session.seq)
                reply = Reply(error, protocol.dump(error))
            if reply is None:
                continue  # this socket has the state already
            async with self._send_lock:
                await self.websocket.send_text(reply.text)

    async def _over_budget(self, session: Session, work: asyncio.Future[str | None],
                           error: ComputationTimeout) -> None:
        """Say so, fall back to the last good state, and wait for the late computation to end before
        the next one (one computation per connection, even a stuck one), then compute afresh."""
        session.abandon()
        async with self._send_lock:
            await self.websocket.send_text(protocol.dump(Error(field=error.field, message=str(error),
                                                               seq=session.seq)))
        self.sent = Sent()  # the late computation words its frame into the old one: start afresh
        with contextlib.suppress(Exception):
            await work
        self.changed.set()

    def _compute(self, session: Session, sent: Sent, draw: bool) -> Reply | None:
        """On a compute thread: the frame (or why not), and, if ``draw``, the student's 3D view
        redrawn first (its scene messages then reach the page just before the frame)."""
        reply = session.frame(sent)
        if draw and reply is not None and isinstance(reply.message, Frame):
            try:
                self.lab.show(session)
            except Exception:  # the 3D view is a view: a failure there must not cost the frame
                log.exception("3D view update failed for session %s", session.id[:8])
        return reply

    async def _text(self) -> str | None:
        message = await self.websocket.receive()
        if message["type"] == "websocket.disconnect":
            raise WebSocketDisconnect(message.get("code", 1000))
        return message.get("text")

    async def _send(self, message: ServerMessage) -> None:
        async with self._send_lock:
            await self.websocket.send_text(protocol.dump(message))
