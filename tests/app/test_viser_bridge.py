"""The viser bridge behind a real uvicorn: client page, websocket relay, session mapping, offline."""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from urllib.parse import urlsplit

import httpx
import msgspec
import pytest
import viser
import websockets
import zstandard
from fastapi import FastAPI
from fastapi.responses import HTMLResponse
from viser import _messages as viser_messages
from websockets.asyncio.client import ClientConnection, connect

from app.scene import LEG_NODES, MechanismScene
from app.viser_bridge import CLIENT_HTML, ViserBridge, client_page
from kinematics.geometry import PRESETS
from tests.app.test_ws import LiveServer
from tests.harness import run_async

ARTIFACTS = Path(__file__).resolve().parents[2] / "artifacts"
SUBPROTOCOL = f"viser-v{viser.__version__}"
GEOMETRY = PRESETS["paper-default"]
EMBED_PAGE = """<!doctype html><title>p1</title><link rel="icon" href="data:,"><body style="margin:0">
<iframe src="/viser/?session=abc" style="width:900px;height:640px;border:0"></iframe></body>"""


def live_server(bridge: ViserBridge) -> LiveServer:
    """A FastAPI app with the bridge's router (and the page that embeds the view), served for real."""
    app = FastAPI()
    app.include_router(bridge.router)
    app.get("/embed")(lambda: HTMLResponse(EMBED_PAGE))  # how the lab page shows the view
    return LiveServer(app, start_within=10, lifespan="off")


@pytest.fixture(scope="module")
def bridge() -> Iterator[ViserBridge]:
    b = ViserBridge()
    b.start()
    yield b
    b.stop()


@pytest.fixture(scope="module")
def live(bridge: ViserBridge) -> Iterator[LiveServer]:
    server = live_server(bridge)
    yield server
    server.stop()


def decode(frame: bytes) -> list[dict[str, object]]:
    """viser's server->client wire format: 16-byte header, zstd msgpack, then raw buffers."""
    size = int.from_bytes(frame[:8], "little")
    compressed = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16 : 16 + compressed], max_output_size=size)
    return msgspec.msgpack.decode(inner)["messages"]


def encode(message: viser_messages.Message) -> bytes:
    """viser's client->server wire format: plain msgpack of the message dict."""
    return msgspec.msgpack.encode(message.as_serializable_dict())


CAMERA = viser_messages.ViewerCameraMessage(
    wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.8, -0.8, 0.6), fov=1.0, near=0.01, far=100.0,
    image_height=480, image_width=640, look_at=(0.0, 0.0, 0.1), up_direction=(0.0, 0.0, 1.0),
)


async def collect(ws: ClientConnection, seconds: float, until: Callable[[list], bool] | None = None) -> list:
    """(type, name) of every viser message received within ``seconds`` (or until ``until``)."""
    seen: list[tuple[object, object]] = []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and not (until and until(seen)):
        try:
            frame = await asyncio.wait_for(ws.recv(), timeout=max(0.01, deadline - time.monotonic()))
        except TimeoutError:
            break
        assert isinstance(frame, bytes)  # viser speaks binary frames only
        seen.extend((m["type"], m.get("name")) for m in decode(frame))
    return seen


async def wait_for(predicate: Callable[[], object], seconds: float = 10.0) -> None:
    deadline = time.monotonic() + seconds
    while not predicate():
        assert time.monotonic() < deadline, "condition not met in time"
        await asyncio.sleep(0.02)


def test_client_page_is_served_self_contained(live: LiveServer) -> None:
    with httpx.Client(base_url=live.http) as client:
        page = client.get("/viser/")
        assert page.status_code == 200
        assert page.headers["content-type"].startswith("text/html")
        assert page.content == client_page(CLIENT_HTML.read_bytes())
        assert "<title>Viser</title>" in page.text
        csp = page.headers["content-security-policy"]
        assert "default-src 'self'" in csp and "connect-src 'self'" in csp
        # Its own process in the browser, though the page that frames it has the same origin.
        assert page.headers["document-isolation-policy"] == "isolate-and-credentialless"
        # The only file of viser's client build is this page: every script, style, image and the
        # wasm decoder are inlined, so "its assets" are data: URIs inside it.
        assert [p.name for p in CLIENT_HTML.parent.iterdir()] == ["index.html"]
        assert 'src="http' not in page.text and 'href="http' not in page.text
        # Revalidation is cheap.
        again = client.get("/viser/", headers={"If-None-Match": page.headers["etag"]})
        assert again.status_code == 304

        # The session moves into the path, where the client's derived websocket URL keeps it.
        redirect = client.get("/viser/?session=abc&darkMode")
        assert redirect.status_code == 307
        assert redirect.headers["location"] == "/viser/s/abc/?darkMode="
        followed = client.get("/viser/?session=abc", follow_redirects=True)
        assert followed.url.path == "/viser/s/abc/"
        assert followed.content == page.content

        assert client.get("/viser/?session=no%20spaces").status_code == 404
        assert client.get("/viser/s/bad!id/").status_code == 404


def test_websocket_relay_maps_sessions_to_their_own_scenes(live: LiveServer, bridge: ViserBridge) -> None:
    calls: list[tuple[str, MechanismScene, str]] = []

    @bridge.on_connect
    def record(session: str, scene: MechanismScene) -> None:
        calls.append((session, scene, threading.current_thread().name))

    async def scenario() -> None:
        # The path form is what the browser uses; the query form is for explicit clients.
        async with (
            connect(f"{live.ws_root}/viser/s/abc", subprotocols=[SUBPROTOCOL]) as ws_a,
            connect(f"{live.ws_root}/viser?session=def", subprotocols=[SUBPROTOCOL]) as ws_b,
        ):
            assert ws_a.subprotocol == SUBPROTOCOL
            # viser replays its state at once, ending with the replay marker.
            first = await collect(ws_a, 5, lambda seen: ("ReplayDoneMessage", None) in seen)
            assert ("ReplayDoneMessage", None) in first
            assert bridge.scene_for("abc") is None  # viser registers a client at its first camera
            await ws_a.send(encode(CAMERA))
            await ws_b.send(encode(CAMERA))
            await wait_for(lambda: bridge.scene_for("abc") and bridge.scene_for("def"))
            await wait_for(lambda: len(calls) == 2)
            assert {c[0] for c in calls} == {"abc", "def"}
            assert all(c[2] == "uvicorn-test" for c in calls)  # callbacks run on the app's loop
            scene_a = bridge.scene_for("abc")
            assert scene_a is not None and scene_a is not bridge.scene_for("def")
            assert bridge.scene_for("nobody") is None

            scene_a.show(GEOMETRY, 0.2, -0.1, True)
            housing = LEG_NODES[0][0]
            got_a = await collect(ws_a, 5, lambda seen: ("MeshMessage", housing) in seen)
            assert ("MeshMessage", housing) in got_a
            got_b = await collect(ws_b, 0.5)
            assert not any(isinstance(n, str) and n.startswith("/upslab") for _, n in got_b)

            # A share request from a client must not open a tunnel to share.viser.studio.
            await ws_a.send(encode(viser_messages.ShareUrlRequest()))
            await asyncio.sleep(0.3)
            assert bridge._server is not None and bridge._server._share_tunnel is None

        # Closing the browser side closes viser's side and drops the scenes.
        await wait_for(lambda: bridge.scene_for("abc") is None and bridge.scene_for("def") is None)
        assert scene_a.closed
        scene_a.show(GEOMETRY, 0.3, 0.0, True)  # a late update is harmless

    try:
        run_async(scenario())
    finally:
        bridge._callbacks.remove(record)


def test_viser_closing_closes_the_browser_side(live: LiveServer, bridge: ViserBridge) -> None:
    async def scenario() -> None:
        async with connect(f"{live.ws_root}/viser/s/xyz", subprotocols=[SUBPROTOCOL]) as ws:
            await ws.send(encode(CAMERA))
            await wait_for(lambda: bridge.scene_for("xyz") is not None)
            assert bridge._server is not None
            bridge._server._websock_server.disconnect_all_clients()
            with pytest.raises(websockets.exceptions.ConnectionClosed):
                while True:
                    await asyncio.wait_for(ws.recv(), timeout=5)
            assert ws.close_code == 1000
        await wait_for(lambda: bridge.scene_for("xyz") is None)

    run_async(scenario())


@pytest.mark.parametrize(
    ("path", "headers"),
    [("/viser", {}), ("/viser/s/bad!", {}), ("/viser/s/ok", {"Origin": "http://evil.example"})],
)
def test_websocket_refuses_missing_bad_or_foreign_sessions(
    live: LiveServer, path: str, headers: dict[str, str]
) -> None:
    async def scenario() -> None:
        with pytest.raises(websockets.exceptions.InvalidStatus) as refused:
            async with connect(live.ws_root + path, subprotocols=[SUBPROTOCOL], additional_headers=headers):
                pass
        assert refused.value.response.status_code in {403, 404}

    run_async(scenario())


@pytest.mark.browser
def test_browser_loads_nothing_from_the_internet(live: LiveServer, bridge: ViserBridge,
                                                browser: object) -> None:
    # The session's one Chromium (tests/conftest.py): Playwright's sync API allows one driver.
    requested: list[str] = []
    problems: list[str] = []
    context = browser.new_context(viewport={"width": 900, "height": 640})  # type: ignore[attr-defined]
    try:
        page = context.new_page()
        page.on("request", lambda request: requested.append(request.url))
        page.on("websocket", lambda ws: requested.append(ws.url))
        page.on("console", lambda m: problems.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: problems.append(str(e)))
        page.goto(f"{live.http}/embed")
        page.frame_locator("iframe").locator("canvas").first.wait_for(state="visible", timeout=60_000)

        deadline = time.monotonic() + 30
        while (scene := bridge.scene_for("abc")) is None:
            assert time.monotonic() < deadline, "the browser's viser client never connected"
            page.wait_for_timeout(50)
        scene.show(GEOMETRY, 0.35, 0.6, True)
        page.wait_for_timeout(2500)  # let the meshes arrive and the environment map fade in
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "viser_bridge.png"))
        scene.show(GEOMETRY, 0.35, 0.6, False)
        page.wait_for_timeout(800)
        page.screenshot(path=str(ARTIFACTS / "viser_bridge_not_assemblable.png"))
    finally:
        context.close()

    assert any(urlsplit(u).path == "/viser/s/abc" and u.startswith("ws://") for u in requested)
    outside = [u for u in requested
               if urlsplit(u).scheme not in {"data", "blob"}
               and urlsplit(u).hostname not in {"127.0.0.1", "localhost"}]
    assert outside == []
    assert problems == []  # no CSP violation, no failed load, no script error
