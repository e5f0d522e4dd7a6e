"""Browser tests: the real app (``app.main:create_app``) under uvicorn, driven by Debian's Chromium.

The server runs in a subprocess on a free loopback port, so its threads (viser, compute pool) and
warnings stay out of pytest's process. Every page records each request it makes (all frames,
websockets included) and every console error, so a test can assert the lab never leaves localhost
and logs nothing wrong. Screenshots go to ``artifacts/`` (git-ignored).
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlsplit

import pytest

from tests.harness import CHROMIUM, CHROMIUM_ARGS, free_port, wait_http

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "artifacts"
LOCAL_HOSTS = {"127.0.0.1", "localhost", "[::1]", "::1"}
LOCAL_SCHEMES = {"data", "blob", "about", "chrome-error"}


@pytest.fixture(scope="session")
def app_url() -> Iterator[str]:
    """The base URL of the real app, served by uvicorn on a free loopback port."""
    port = free_port()
    log = (ARTIFACTS / "browser-server.log")
    ARTIFACTS.mkdir(exist_ok=True)
    command = [sys.executable, "-m", "uvicorn", "app.main:create_app", "--factory",
               "--host", "127.0.0.1", "--port", str(port), "--log-level", "warning"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with log.open("wb") as out:
        process = subprocess.Popen(command, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT, env=env)
        try:
            base = f"http://127.0.0.1:{port}"
            wait_http(base + "/", process, logs=(log,))
            yield base
        finally:
            process.terminate()
            with contextlib.suppress(subprocess.TimeoutExpired):
                process.wait(timeout=10)
            if process.poll() is None:
                process.kill()
                process.wait(timeout=10)


@dataclass
class Recorder:
    """Everything a page did that a test may want to forbid."""

    requests: list[str] = field(default_factory=list)
    console_errors: list[str] = field(default_factory=list)
    page_errors: list[str] = field(default_factory=list)
    viser_frames: int = 0  # websocket messages the 3D view received (scene updates)

    def foreign_requests(self) -> list[str]:
        out = []
        for url in self.requests:
            parts = urlsplit(url)
            if parts.scheme in LOCAL_SCHEMES:
                continue
            if parts.hostname not in LOCAL_HOSTS and f"[{parts.hostname}]" not in LOCAL_HOSTS:
                out.append(url)
        return out

    def assert_clean(self) -> None:
        assert not self.page_errors, f"uncaught errors in the page: {self.page_errors}"
        assert not self.console_errors, f"console errors: {self.console_errors}"
        assert not self.foreign_requests(), f"requests leaving localhost: {self.foreign_requests()}"


class Lab:
    """One browser context (one student) with the page open and recorders attached."""

    def __init__(self, browser: object, base: str, viewport: dict[str, int] | None = None,
                 **context_options: object) -> None:
        self.base = base
        self.recorder = Recorder()
        self.context = browser.new_context(viewport=viewport or {"width": 1600, "height": 1000},
                                           **context_options)
        # Record every request of every frame; anything not on this machine is refused outright.
        self.context.route("**/*", self._route)
        self.page = self.context.new_page()
        self.page.on("console", self._console)
        self.page.on("pageerror", lambda error: self.recorder.page_errors.append(str(error)))
        self.page.on("websocket", self._websocket)

    def _websocket(self, ws: object) -> None:
        self.recorder.requests.append(ws.url)
        if "/viser" in ws.url:
            ws.on("framereceived", self._viser_frame)

    def _viser_frame(self, payload: object) -> None:
        self.recorder.viser_frames += 1

    def _route(self, route: object) -> None:
        url = route.request.url
        self.recorder.requests.append(url)
        parts = urlsplit(url)
        if parts.scheme not in LOCAL_SCHEMES and parts.hostname not in LOCAL_HOSTS:
            route.abort()
        else:
            route.continue_()

    def _console(self, message: object) -> None:
        if message.type == "error":
            self.recorder.console_errors.append(f"{message.text} @ {message.location.get('url', '')}")

    def open(self) -> object:
        self.page.goto(self.base + "/")
        self.wait_ready()
        return self.page

    def wait_ready(self) -> None:
        self.page.wait_for_function("() => window.upslab && upslab.welcome && upslab.framesReceived > 0",
                                    timeout=30_000)
        self.wait_rendered()

    def wait_rendered(self, timeout: float = 15_000) -> None:
        """Every panel has drawn the newest state received."""
        self.page.wait_for_function("() => upslab.state.seq >= 0 && upslab.renderedSeq >= upslab.state.seq",
                                    timeout=timeout)

    def state(self) -> dict:
        return self.page.evaluate("JSON.parse(JSON.stringify(upslab.state))")

    def screenshot(self, name: str) -> Path:
        ARTIFACTS.mkdir(exist_ok=True)
        path = ARTIFACTS / f"{name}.png"
        self.page.screenshot(path=str(path), full_page=True)
        return path

    def close(self) -> None:
        self.context.close()


@pytest.fixture
def lab(browser: object, app_url: str) -> Iterator[Lab]:
    handle = Lab(browser, app_url)
    try:
        yield handle
    finally:
        handle.close()


@pytest.fixture
def make_lab(browser: object, app_url: str) -> Iterator[object]:
    """Factory for extra students (contexts) in one test."""
    made: list[Lab] = []

    def make(**options: object) -> Lab:
        handle = Lab(browser, app_url, **options)
        made.append(handle)
        return handle

    yield make
    for handle in made:
        handle.close()


@pytest.fixture
def lab_in_process(browser: object, app_url: str) -> Iterator[Lab]:
    """A student whose browser keeps the 3D view in the page's process (as Firefox and Safari do,
    which ignore Document-Isolation-Policy): Chromium with that feature off."""
    other = browser.browser_type.launch(executable_path=CHROMIUM,
                                        args=[*CHROMIUM_ARGS, "--disable-features=DocumentIsolationPolicy"])
    handle = Lab(other, app_url)
    try:
        yield handle
    finally:
        handle.close()
        other.close()
