"""Deployment tests: real `upslab serve` processes behind Debian's nginx, all on loopback.

:class:`Cluster` starts two instances (``upslab serve --port A`` and ``--port B``, named ``A`` and
``B`` by ``UPSLAB_INSTANCE_ID``) and an nginx whose configuration is ``deploy/nginx.conf`` with
the ports substituted and every temporary path in the test's own folder. A missing nginx is a
failure, not a skip: the deployment is part of what this project ships.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from websockets.sync.client import ClientConnection, connect

from tests.harness import UPSLAB, free_port, nginx_config, wait_http

ROOT = Path(__file__).resolve().parents[2]
NGINX_CONF = ROOT / "deploy" / "nginx.conf"
PREFIX = "/upslab"


def nginx_binary() -> str:
    found = shutil.which("nginx") or next((p for p in ("/usr/sbin/nginx", "/usr/local/sbin/nginx")
                                           if os.access(p, os.X_OK)), None)
    if found is None:
        pytest.fail("nginx is missing: the scale-out test needs Debian's nginx "
                    "(scripts/setup.sh --browser, or: apt-get install -y nginx)", pytrace=False)
    return found


class Instance:
    def __init__(self, name: str, port: int, log: Path) -> None:
        self.name, self.port, self.log = name, port, log
        # As deploy/compose.yaml sizes two instances sharing a host.
        env = {**os.environ, "UPSLAB_INSTANCE_ID": name, "UPSLAB_COMPUTE_PROCESSES": "1",
               "UPSLAB_POINTS_IN_PROCESS": "true", "UPSLAB_LOG_LEVEL": "warning", "PYTHONUNBUFFERED": "1"}
        env.pop("UPSLAB_PORT", None)
        with log.open("wb") as out:
            command = [str(UPSLAB), "serve", "--host", "127.0.0.1", "--port", str(port)]
            self.process = subprocess.Popen(command,
                                            cwd=log.parent, env=env, stdout=out, stderr=subprocess.STDOUT)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGKILL)
            self.process.wait(timeout=10)

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.kill()


class Cluster:
    """Two app instances and nginx in front of them, on free loopback ports."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        nginx = nginx_binary()
        self.instances = [Instance(name, free_port(), tmp / f"instance-{name}.log") for name in ("A", "B")]
        self.port = free_port()
        conf = tmp / "nginx.conf"
        ports = [i.port for i in self.instances]
        conf.write_text(nginx_config(NGINX_CONF.read_text(), ports, self.port, tmp,
                                     access_log=tmp / "access.log", workers=2))
        (tmp / "logs").mkdir(exist_ok=True)  # nginx -p looks for logs/ before reading -g
        globals_ = f"daemon off; pid {tmp / 'nginx.pid'}; error_log {tmp / 'error.log'};"
        self.nginx_log = tmp / "nginx.out"
        with self.nginx_log.open("wb") as out:
            command = [nginx, "-p", str(tmp), "-c", str(conf), "-e", str(tmp / "error.log"), "-g", globals_]
            self.nginx = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT)
        try:
            for instance in self.instances:
                wait_http(instance.url + "/healthz", instance.process, logs=(instance.log,))
            wait_http(self.url + "/healthz", self.nginx, logs=(self.nginx_log, tmp / "error.log"))
        except BaseException:
            self.stop()
            raise

    @property
    def url(self) -> str:
        """The lab's public URL (the sub-path, with its trailing slash)."""
        return f"http://127.0.0.1:{self.port}{PREFIX}/"

    @property
    def ws_url(self) -> str:
        return f"ws://127.0.0.1:{self.port}{PREFIX}/ws"

    def instance(self, name: str) -> Instance:
        return next(i for i in self.instances if i.name == name)

    def stop(self) -> None:
        if self.nginx.poll() is None:
            self.nginx.send_signal(signal.SIGQUIT)  # graceful: lets workers finish
            try:
                self.nginx.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.nginx.kill()
                self.nginx.wait(timeout=10)
        for instance in self.instances:
            instance.stop()


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    handle = Cluster(tmp_path_factory.mktemp("cluster"))
    try:
        yield handle
    finally:
        handle.stop()


# ---- a student without a browser: a cookie, HTTP and the lab's websocket ---------------------------


class Student:
    """One student's cookie jar; `route` (a route cookie) fixes the instance nginx picks."""

    def __init__(self, cluster: Cluster, route: str | None = None) -> None:
        self.cluster = cluster
        cookies = {"upslab_route": route} if route else None
        self.http = httpx.Client(base_url=cluster.url, cookies=cookies, timeout=10, trust_env=False)
        self.ws: ClientConnection | None = None
        self.session: str | None = None
        self.welcome: dict[str, Any] = {}

    @property
    def cookie(self) -> str:
        """The Cookie header a browser sends: the cookie with the longest path first."""
        jar = sorted(self.http.cookies.jar, key=lambda cookie: -len(cookie.path))
        return "; ".join(f"{cookie.name}={cookie.value}" for cookie in jar)

    @property
    def route(self) -> str | None:
        """The route cookie nginx sent last (Path=/upslab/), if any."""
        sent = [c.value for c in self.http.cookies.jar if c.name == "upslab_route" and c.path == "/upslab/"]
        return sent[-1] if sent else None

    def get(self, path: str = "") -> httpx.Response:
        return self.http.get(path)

    def where(self) -> str:
        """The instance /healthz answers from for this student."""
        response = self.get("healthz")
        assert response.status_code == 200, response.text
        assert response.json()["instance"] == response.headers["x-upslab-instance"]
        return response.headers["x-upslab-instance"]

    def open(self, session: str | None = None, path: str = "ws") -> str:
        """Open the lab's websocket through nginx (hello + welcome); the instance it landed on."""
        url = self.cluster.ws_url.rsplit("/", 1)[0] + "/" + path
        self.ws = connect(url, additional_headers={"Cookie": self.cookie}, proxy=None, open_timeout=5)
        asked = session if session is not None else self.session
        self.send({"type": "hello", "version": 2, "session": asked})
        self.welcome = self.receive("welcome")
        self.session = self.welcome["session"]
        return self.ws.response.headers["x-upslab-instance"]

    def send(self, message: dict[str, Any]) -> None:
        assert self.ws is not None
        self.ws.send(json.dumps(message))

    def receive(self, kind: str = "frame", timeout: float = 20) -> dict[str, Any]:
        assert self.ws is not None
        deadline = time.monotonic() + timeout
        while True:
            message = json.loads(self.ws.recv(timeout=max(0.01, deadline - time.monotonic())))
            if message["type"] == kind:
                return message
            assert message["type"] != "error", message

    def frame_at(self, d: list[float], timeout: float = 20) -> dict[str, Any]:
        """Frames until one shows legs ``d``."""
        deadline = time.monotonic() + timeout
        while True:
            frame = self.receive("frame", max(0.01, deadline - time.monotonic()))
            if all(abs(a - b) < 1e-9 for a, b in zip(frame["d"], d, strict=True)):
                return frame

    def close(self) -> None:
        if self.ws is not None:
            with contextlib.suppress(Exception):
                self.ws.close()
        self.http.close()


def route_for(cluster: Cluster, name: str) -> str:
    """The route cookie value that sends a student to instance ``name`` (deploy/nginx.conf's maps)."""
    for route in ("1", "2"):
        with httpx.Client(base_url=cluster.url, cookies={"upslab_route": route}, trust_env=False) as http:
            if http.get("healthz").headers.get("x-upslab-instance") == name:
                return route
    raise AssertionError(f"no route cookie lands on instance {name}")
