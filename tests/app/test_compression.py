"""Websocket compression: Huffman coding only by default, negotiated like any permessage-deflate."""

from __future__ import annotations

import asyncio
import json
import zlib

import pytest
import uvicorn
from uvicorn.server import ServerState
from websockets.asyncio.client import connect

from app.compression import HUFFMAN_SETTINGS, HuffmanDeflateProtocol, uvicorn_options
from app.main import create_app
from app.settings import Settings
from tests.app.test_ws import LiveServer
from tests.harness import run_async


def _frames(url: str, compression: str | None) -> tuple[str | None, list[dict]]:
    async def talk() -> tuple[str | None, list[dict]]:
        async with connect(url, compression=compression, max_size=None) as ws:
            await ws.send(json.dumps({"type": "hello", "version": 2}))
            received = [json.loads(await ws.recv()), json.loads(await ws.recv())]
            await ws.send(json.dumps({"type": "set_lengths", "d": [0.3, 0.23]}))
            received.append(json.loads(await ws.recv()))
            return ws.response.headers.get("sec-websocket-extensions"), received
    return run_async(talk())


@pytest.mark.parametrize("mode", ["huffman", "deflate", "off"])
def test_each_compression_mode_serves_the_same_frames(mode: str) -> None:
    server = LiveServer(create_app(Settings(viser=False, compute_processes=0)), **uvicorn_options(mode))
    try:
        extensions, (welcome, first, frame) = _frames(server.ws, "deflate")
    finally:
        server.stop()
    assert (extensions is not None and extensions.startswith("permessage-deflate")) == (mode != "off")
    assert (welcome["type"], first["type"], frame["type"]) == ("welcome", "frame", "frame")
    assert frame["d"] == [0.3, 0.23] and frame["curves"]["curve1"]["x"]["data"]


def test_the_default_protocol_offers_huffman_only_deflate() -> None:
    assert Settings().ws_compression == "huffman"
    config = uvicorn.Config(create_app(Settings(viser=False, compute_processes=0)),
                            **uvicorn_options("huffman"))
    config.load()
    loop = asyncio.new_event_loop()
    try:
        protocol = HuffmanDeflateProtocol(config, ServerState(), {}, _loop=loop)
    finally:
        loop.close()
    (factory,) = protocol.conn.available_extensions
    assert factory.compress_settings == HUFFMAN_SETTINGS
    assert HUFFMAN_SETTINGS["strategy"] == zlib.Z_HUFFMAN_ONLY


def test_huffman_coding_still_shortens_a_frame() -> None:
    # base64 letters carry 6 bits in 8: Huffman coding alone gives most of deflate's gain on a frame
    server = LiveServer(create_app(Settings(viser=False, compute_processes=0)))
    try:
        _, (_, _, frame) = _frames(server.ws, None)
    finally:
        server.stop()
    text = json.dumps(frame, separators=(",", ":")).encode()
    encoder = zlib.compressobj(zlib.Z_DEFAULT_COMPRESSION, zlib.DEFLATED, -12, **HUFFMAN_SETTINGS)
    compressed = encoder.compress(text) + encoder.flush(zlib.Z_SYNC_FLUSH)
    assert len(text) > 8000 and len(compressed) < 0.85 * len(text)
