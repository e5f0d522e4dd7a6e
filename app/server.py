"""``upslab serve``: run the lab with uvicorn on one port and tell people where to point a browser.

Logs are JSON lines on stderr, quiet by default (``warning``; ``UPSLAB_LOG_LEVEL=info`` for more),
uvicorn's own loggers included. SIGTERM (``docker stop``) shuts down gracefully: websockets are
closed, the 3D view server and the worker processes stop, and the process exits with status 0.
"""

from __future__ import annotations

import contextlib
import json
import logging
import signal
import socket
import sys
import threading
import time
from collections.abc import Iterator
from typing import Any

import uvicorn

from app.compression import uvicorn_options

# Open websockets get this long to close after SIGTERM before uvicorn drops them.
GRACEFUL_SHUTDOWN_SECONDS = 5


class JsonFormatter(logging.Formatter):
    """One JSON object per line: time, level, logger, message (+ instance, exception)."""

    def __init__(self, instance: str = "") -> None:
        super().__init__()
        self.instance = instance

    def format(self, record: logging.LogRecord) -> str:
        entry: dict[str, Any] = {
            "time": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created))
                    + f".{int(record.msecs):03d}Z",
            "level": record.levelname.lower(),
            "logger": record.name,
            "message": record.getMessage(),
        }
        if self.instance:
            entry["instance"] = self.instance
        if record.exc_info:
            entry["exception"] = self.formatException(record.exc_info)
        return json.dumps(entry, ensure_ascii=False, default=str)


class _Server(uvicorn.Server):
    """uvicorn's server, except that SIGTERM/SIGINT end with status 0 after the graceful shutdown
    (uvicorn re-raises the signal afterwards, so the process would die of it: status 143)."""

    @contextlib.contextmanager
    def capture_signals(self) -> Iterator[None]:
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        previous = {sig: signal.signal(sig, self.handle_exit) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)


def log_config(level: str, instance: str = "") -> dict[str, Any]:
    """A ``logging.config.dictConfig`` for the app and uvicorn: JSON lines on stderr at ``level``."""
    level = level.upper()
    handler = {"class": "logging.StreamHandler", "formatter": "json", "stream": "ext://sys.stderr"}
    quiet = {"handlers": ["json"], "level": level, "propagate": False}
    return {
        "version": 1,
        "disable_existing_loggers": False,
        "formatters": {"json": {"()": JsonFormatter, "instance": instance}},
        "handlers": {"json": handler},
        "root": {"handlers": ["json"], "level": level},
        "loggers": {"uvicorn": quiet, "uvicorn.error": {**quiet, "propagate": False},
                    "uvicorn.access": quiet},
    }


def lan_addresses() -> list[str]:
    """IPv4 addresses of this machine that students on the same network can reach."""
    found: set[str] = set()
    try:
        for info in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET):
            found.add(str(info[4][0]))
    except OSError:
        pass
    found.update(_interface_addresses())
    return sorted(a for a in found if not a.startswith("127."))


def _interface_addresses() -> list[str]:
    """IPv4 address of every network interface (Linux ioctl; nothing is sent anywhere)."""
    try:
        import fcntl
        import struct
    except ImportError:  # not Linux
        return []
    addresses = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as handle:
        for _, name in socket.if_nameindex():
            try:
                request = struct.pack("256s", name.encode()[:15])
                reply = fcntl.ioctl(handle.fileno(), 0x8915, request)  # SIOCGIFADDR
                addresses.append(socket.inet_ntoa(reply[20:24]))
            except OSError:
                continue
    return addresses


def urls(host: str, port: int) -> list[str]:
    if host in ("0.0.0.0", "::", ""):
        return [f"http://localhost:{port}/"] + [f"http://{a}:{port}/" for a in lan_addresses()]
    shown = f"[{host}]" if ":" in host else host
    return [f"http://{shown}:{port}/"]


def serve(host: str | None = None, port: int | None = None) -> None:
    """Run the lab; host and port default to UPSLAB_HOST / UPSLAB_PORT, else 127.0.0.1:8000."""
    import logging.config

    from app.main import create_app, instance_name
    from app.settings import Settings

    given = {k: v for k, v in (("host", host), ("port", port)) if v is not None}
    settings = Settings(**given)  # everything else (and host/port if not given) from UPSLAB_*
    host, port = settings.host, settings.port
    config = log_config(settings.log_level, instance_name(settings))
    logging.config.dictConfig(config)
    sys.setswitchinterval(settings.gil_switch_seconds)  # process-wide: here, not in create_app
    app = create_app(settings)
    print("upslab lab running; open " + " or ".join(urls(host, port)), flush=True)
    server = _Server(uvicorn.Config(
        app, host=host, port=port, log_config=config, log_level=settings.log_level.lower(),
        ws_max_size=64 * 1024, timeout_graceful_shutdown=GRACEFUL_SHUTDOWN_SECONDS,
        **uvicorn_options(settings.ws_compression),
        access_log=logging.getLogger("uvicorn.access").isEnabledFor(logging.INFO)))
    server.run()
    if not server.started:  # e.g. the port is taken: uvicorn logged why
        raise SystemExit(1)
