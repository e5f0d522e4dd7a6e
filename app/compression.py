"""Websocket compression (permessage-deflate) that costs the server little.

A frame is mostly base64 text (the packed curves), which LZ77 matching barely shortens: uvicorn's
default deflate (level 6, a 4 KiB window) makes a 12.8 KiB frame 0.70 of its size in ~0.30 ms,
Huffman coding alone (the 64-letter alphabet in 6 bits) makes it 0.77 in ~0.11 ms (a drag of 200
frames, same run). That 0.2 ms is ~7% of a frame's whole server cost, and browsers inflate both
alike. ``UPSLAB_WS_COMPRESSION`` chooses: ``huffman`` (default), ``deflate`` (uvicorn's own), ``off``.
"""

from __future__ import annotations

import zlib
from typing import Any

from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol
from websockets.extensions.permessage_deflate import ServerPerMessageDeflateFactory
from websockets.server import ServerProtocol

from app.settings import Compression

# zlib settings: Huffman coding only, zlib's default memory (the window sizes stay uvicorn's).
HUFFMAN_SETTINGS = {"memLevel": 8, "strategy": zlib.Z_HUFFMAN_ONLY}


class HuffmanDeflateProtocol(WebSocketsSansIOProtocol):
    """uvicorn's websocket protocol, compressing with Huffman coding only (see the module docstring)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        if self.config.ws_per_message_deflate:
            deflate = ServerPerMessageDeflateFactory(server_max_window_bits=12, client_max_window_bits=12,
                                                     compress_settings=HUFFMAN_SETTINGS)
            self.conn = ServerProtocol(extensions=[deflate], max_size=self.config.ws_max_size,
                                       logger=self.conn.logger)


def uvicorn_options(compression: Compression) -> dict[str, Any]:
    """The ``uvicorn.Config`` arguments for ``compression``."""
    if compression == "off":
        return {"ws": "websockets-sansio", "ws_per_message_deflate": False}
    if compression == "deflate":
        return {"ws": "websockets-sansio", "ws_per_message_deflate": True}
    return {"ws": HuffmanDeflateProtocol, "ws_per_message_deflate": True}
