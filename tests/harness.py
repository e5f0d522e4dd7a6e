"""The real processes the tests and the benchmarks start: ``upslab serve``, free loopback ports,
waiting for a server to answer, Debian's Chromium, and ``deploy/nginx.conf`` made runnable from a
temporary folder.

No pytest here: ``benchmarks/`` imports it too, so both measure and test the same set-up.
"""

from __future__ import annotations

import asyncio
import os
import re
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Coroutine, Sequence
from pathlib import Path
from typing import Any, TypeVar

import httpx

T = TypeVar("T")

# The lab as students get it (its websocket compression, its GIL switch interval): the console script
# of the interpreter running the tests or the benchmark.
UPSLAB = Path(sys.executable).with_name("upslab")
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--no-first-run",
    "--disable-sync",
    # WebGL (viser's 3D view) in software: without a GPU, recent Chromium needs this opt-in.
    "--enable-unsafe-swiftshader",
]


def run_async(coroutine: Coroutine[Any, Any, T]) -> T:
    """``asyncio.run(coroutine)`` on a thread of its own: a test can run it whatever ran before it
    in the session (Playwright's sync API leaves an event loop running on the main thread)."""
    outcome: dict[str, Any] = {}

    def target() -> None:
        try:
            outcome["result"] = asyncio.run(coroutine)
        except BaseException as error:  # re-raised in the caller, with its traceback
            outcome["error"] = error

    thread = threading.Thread(target=target, name="test-asyncio")
    thread.start()
    thread.join()
    if "error" in outcome:
        raise outcome["error"]
    return outcome["result"]


def _cpu_times() -> tuple[int, int]:
    """(idle, total) jiffies of the whole machine (/proc/stat; idle includes iowait)."""
    with open("/proc/stat") as stat:
        fields = [int(x) for x in stat.readline().split()[1:]]
    return fields[3] + fields[4], sum(fields[:8])


def wait_until_quiet(share: float = 0.85, seconds: float = 2.0, limit: float = 90.0) -> tuple[float, float]:
    """Wait (at most ``limit`` s) until the machine was at least ``share`` idle over ``seconds``:
    a run that follows another benchmark (the load test, say) would measure its aftermath, not
    the page. Returns (seconds waited, idle share of the last window)."""
    start = time.monotonic()
    while True:
        idle0, total0 = _cpu_times()
        time.sleep(seconds)
        idle1, total1 = _cpu_times()
        idle = (idle1 - idle0) / max(1, total1 - total0)
        if idle >= share or time.monotonic() - start >= limit:
            return time.monotonic() - start, idle


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as handle:
        handle.bind(("127.0.0.1", 0))
        return int(handle.getsockname()[1])


def tail(path: Path, lines: int = 30) -> str:
    """The last ``lines`` of a log ("" if there is none yet)."""
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return ""


def wait_http(url: str, process: subprocess.Popen[bytes], logs: Sequence[Path] = (),
              timeout: float = 60.0) -> None:
    """Until ``url`` answers 200; ``RuntimeError`` with the tails of ``logs`` if ``process`` exits
    first or ``timeout`` seconds pass."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"exited with status {process.returncode} before serving {url}"
                               + _tails(logs))
        try:
            if httpx.get(url, timeout=2, trust_env=False).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise RuntimeError(f"{url} did not answer within {timeout:.0f} s" + _tails(logs))


def _tails(logs: Sequence[Path]) -> str:
    return "".join(f"\n--- {log.name}:\n{tail(log)}" for log in logs)


def nginx_config(template: str, ports: list[int], listen: int, tmp: Path,
                 access_log: Path | None = None, workers: int | None = None) -> str:
    """``deploy/nginx.conf`` with our upstream ports, listening on loopback only, temp files under
    ``tmp``; ``access_log`` None: off; ``workers``: instead of ``auto``."""
    # Every instance address of the template (upstream servers and route maps), in order of appearance.
    template_ports = list(dict.fromkeys(re.findall(r"127\.0\.0\.1:(\d+)", template)))
    assert len(template_ports) == len(ports), "deploy/nginx.conf should name one address per instance"
    ours = dict(zip(template_ports, map(str, ports), strict=True))
    text = re.sub(r"127\.0\.0\.1:(\d+)", lambda m: f"127.0.0.1:{ours[m.group(1)]}", template)
    text, listens = re.subn(r"^(\s*)listen \d+;", rf"\g<1>listen 127.0.0.1:{listen};", text, flags=re.M)
    assert listens == 1, "deploy/nginx.conf should have one `listen PORT;`"
    temp = "".join(f"    {kind}_temp_path {tmp / kind};\n"
                   for kind in ("client_body", "proxy", "fastcgi", "uwsgi", "scgi"))
    text = text.replace("http {\n", f"http {{\n    access_log {access_log or 'off'};\n{temp}", 1)
    if workers is not None:
        text = text.replace("worker_processes auto;", f"worker_processes {workers};")
    if os.geteuid() == 0:  # workers would run as nobody and could not read the temp folder
        text = "user root;\n" + text
    return text
