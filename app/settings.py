"""Every setting of the web lab, in one pydantic-settings class (environment prefix ``UPSLAB_``).

>>> Settings(port=9000).port
9000
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

# How websocket messages are compressed (app/compression.py).
Compression = Literal["huffman", "deflate", "off"]


class Settings(BaseSettings):
    """Read from the environment (``UPSLAB_PORT=9000``) or given explicitly (tests, the CLI)."""

    model_config = SettingsConfigDict(env_prefix="UPSLAB_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    # Origins (scheme://host[:port]) whose pages may open /ws; empty: the page's own origin only.
    allowed_origins: list[str] = []
    # A session without a websocket is forgotten this long after its last message.
    session_ttl_seconds: float = Field(30 * 60, gt=0)
    max_sessions: int = Field(2000, ge=1)
    # Worker processes for the kinematics (0: in the server process). numpy on small arrays holds
    # the GIL, so only processes use more than one core.
    compute_processes: int = Field(default_factory=lambda: min(os.cpu_count() or 1, 4), ge=0, le=64)
    # Threads that compute frames and REST answers: they wait for the worker processes and do the
    # per-student part (tracking, view models) under the GIL. One more than the processes keeps
    # every process busy; more threads only contend for the GIL with the event loop (30 students:
    # frame latency p95 78-98 ms with 2-4 threads, 112-145 ms with 8, same run).
    compute_workers: int = Field(default_factory=lambda data: max(data["compute_processes"] + 1, 2),
                                 ge=1, le=64)
    # Compute the point views of a (d1, d2) move (solve, curves, polynomial: about 1 ms) on the
    # compute threads, and send only new geometries (their singular curves) to the worker processes.
    # For instances sharing a host (one worker process each): handing every frame to a process costs
    # more than the point views themselves there (docs/deployment.md). A point over its budget is
    # then answered with the budget error but finishes in the background, as REST answers do.
    points_in_process: bool = False
    # How long a busy thread of the server process may hold the GIL while another waits for it
    # (``sys.setswitchinterval``; Python's default is 5 ms). A compute thread woken by its worker's
    # answer waits for the GIL before it hands that worker the next frame, so under load the workers
    # sat idle behind the event loop: 60 students, 0.5 ms against 5 ms in alternating runs, 6-8%
    # less CPU per frame and more frames per student (docs/deployment.md).
    gil_switch_seconds: float = Field(0.0005, gt=0, le=0.1)
    # Singular loci (the heavy part of a geometry change) remembered across students.
    locus_cache_size: int = Field(64, ge=1)
    # Trail samples remembered per session for p4/p5 (restored on reload).
    trail_length: int = Field(200, ge=0)
    # One computation (a REST answer, a frame's kinematics) may take this long; then the request gets
    # an error naming the geometry and the session keeps its last good state.
    compute_budget_seconds: float = Field(10.0, gt=0)
    # Websocket compression (app/compression.py): Huffman coding only, uvicorn's deflate, or none.
    ws_compression: Compression = "huffman"
    # Websocket text frames longer than this are refused with an error message.
    max_message_bytes: int = Field(16 * 1024, ge=256)
    # REST request bodies longer than this are refused (413) before they are read whole.
    max_body_bytes: int = Field(64 * 1024, ge=1024)
    # Run the loopback viser server behind /viser/ (off only for tests that do not need it).
    viser: bool = True
    # The page's folder; None: the installed ``static`` package (or the repository's static/).
    static_dir: Path | None = None
    # Deployment: the name this instance reports (X-Upslab-Instance, /healthz, /metrics); empty:
    # "<hostname>:<port>". Logs are JSON lines on stderr at this level (debug, info, warning, error).
    instance_id: str = Field("", max_length=64, pattern=r"^[A-Za-z0-9_.:-]*$")
    log_level: str = Field("warning", pattern=r"(?i)^(debug|info|warning|error|critical)$")
