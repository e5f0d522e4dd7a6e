"""The websocket protocol against a real uvicorn on a loopback port, with the `websockets` client."""

from __future__ import annotations

import asyncio
import base64
import json
import socket
import threading
import time
from collections.abc import Iterator
from typing import Any

import httpx
import numpy as np
import pytest
import uvicorn
import websockets
from fastapi import FastAPI
from websockets.asyncio.client import ClientConnection, connect

from app import protocol, views
from app.engine import Engine, LocusCache, WorkerPool
from app.main import create_app
from app.settings import Settings
from kinematics import Geometry, preset
from kinematics.curves import constraint_curves
from kinematics.graph import polynomial_graph
from kinematics.singular import singular_locus
from kinematics.tracking import Tracker
from tests.harness import run_async

SLOW_R = 0.31  # a geometry whose singular locus takes SLOW_SECONDS (see ``slow_engine``)
SLOW_SECONDS = 1.5


class LiveServer:
    """The real app served by uvicorn on a free loopback port, in a thread."""

    def __init__(self, app: FastAPI, start_within: float = 20, **config: Any) -> None:
        """``config``: more ``uvicorn.Config`` options (``lifespan="off"`` for a bare router)."""
        self.app = app
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        options = {"log_level": "warning", "ws_max_size": 64 * 1024, **config}
        self.server = uvicorn.Server(uvicorn.Config(app, **options))
        self.thread = threading.Thread(target=lambda: asyncio.run(self.server.serve(sockets=[self.sock])),
                                       name="uvicorn-test", daemon=True)
        self.thread.start()
        deadline = time.monotonic() + start_within
        while not self.server.started:
            assert time.monotonic() < deadline, "uvicorn did not start"
            time.sleep(0.01)

    @property
    def ws_root(self) -> str:
        return f"ws://127.0.0.1:{self.port}"

    @property
    def ws(self) -> str:
        """The lab's websocket."""
        return f"{self.ws_root}/ws"

    @property
    def http(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=10)
        self.sock.close()


def slow_engine(pool: WorkerPool) -> Engine:
    """The real kinematics in worker processes, except that one geometry's locus is slow."""

    def locus(geometry: Geometry) -> Any:
        if geometry.r == SLOW_R:
            time.sleep(SLOW_SECONDS)
        return pool.locus(geometry)

    return Engine(LocusCache(locus, 8), Tracker, pool.point)


@pytest.fixture(scope="module")
def live() -> Iterator[LiveServer]:
    pool = WorkerPool(2)
    server = LiveServer(create_app(Settings(viser=True), engine=slow_engine(pool)))
    yield server
    server.stop()
    pool.close()


OPEN: list[ClientConnection] = []  # every client socket of the running scenario


def run(coroutine: Any) -> Any:
    """Run a scenario; close its sockets whatever happened (an unclosed one warns, and warnings fail)."""

    async def scenario() -> Any:
        try:
            return await asyncio.wait_for(coroutine, 60)
        finally:
            for socket_ in OPEN:
                await socket_.close()
            OPEN.clear()

    return run_async(scenario())


async def open_socket(url: str, **options: Any) -> ClientConnection:
    ws = await connect(url, **options)
    OPEN.append(ws)
    return ws


class Student:
    """One browser tab: a websocket, the welcome, and the frames received."""

    def __init__(self, socket: ClientConnection, welcome: dict[str, Any], frame: dict[str, Any]) -> None:
        self.socket = socket
        self.welcome = welcome
        self.first = frame
        self.session = welcome["session"]

    @classmethod
    async def join(cls, live: LiveServer, session: str | None = None) -> Student:
        ws = await open_socket(live.ws, max_size=None)
        await ws.send(json.dumps({"type": "hello", "version": 2, "session": session}))
        welcome = json.loads(await ws.recv())
        assert welcome["type"] == "welcome", welcome
        frame = json.loads(await ws.recv())
        assert frame["type"] == "frame", frame
        return cls(ws, welcome, frame)

    async def send(self, **message: Any) -> None:
        await self.socket.send(json.dumps(message))

    async def receive(self, timeout: float = 30) -> dict[str, Any]:
        return json.loads(await asyncio.wait_for(self.socket.recv(), timeout))

    async def frame_at(self, d: list[float], timeout: float = 30) -> tuple[dict[str, Any], int]:
        """Frames until one is at ``d``: (that frame, how many frames came)."""
        count = 0
        while True:
            message = await self.receive(timeout)
            assert message["type"] == "frame", message
            count += 1
            if message["d"] == d:
                return message, count

    async def close(self) -> None:
        await self.socket.close()


def test_hello_welcome_and_a_full_first_frame(live: LiveServer) -> None:
    async def scenario() -> None:
        student = await Student.join(live)
        welcome, frame = student.welcome, student.first
        assert welcome["version"] == protocol.VERSION == 2 and len(welcome["session"]) >= 32
        view = welcome["viser_url"].removeprefix("viser/s/").rstrip("/")
        assert welcome["viser_url"] == f"viser/s/{view}/" and view != welcome["session"]  # see test_security
        assert {p["name"] for p in welcome["presets"]} >= {"paper-default", "paper-aligned-0"}
        assert welcome["limits"]["d1"] == [0.0, 10.0] and "b2[2]" in welcome["limits"]
        for key in ("seq", "d", "geometry", "singular", "status", "solutions", "selected", "polynomial",
                    "curves", "pose", "trails"):
            assert key in frame, key
        assert frame["d"] == [0.314, 0.242]
        assert frame["status"]["text"] == "4 real, 4 complex solutions"
        assert [s["color"] for s in frame["solutions"]][:3] == ["red", "green", "blue"]
        assert frame["pose"]["assemblable"] is True
        # The student's 3D view exists only for a live session.
        async with httpx.AsyncClient(base_url=live.http) as http:
            assert (await http.get(f"/viser/s/{view}/")).status_code == 200
            assert (await http.get(f"/viser/s/{student.session}/")).status_code == 404  # not the secret
            assert (await http.get("/viser/s/not-a-session/")).status_code == 404
        await student.close()

    run(scenario())


def test_the_packed_views_are_the_engines_curves_and_samples(live: LiveServer) -> None:
    """p8, p7 and p2 travel packed (docs/protocol.md): decoded, they are kinematics' own numbers."""
    async def scenario() -> None:
        student = await Student.join(live)
        frame, geometry = student.first, preset("paper-default")
        curves = constraint_curves(geometry, 0.314, 0.242, spacing=views.CURVE_SPACING)
        wires = frame["curves"]
        for wire, lines in ((wires["curve1"], curves.curve1), (wires["curve2"], curves.curve2)):
            x, y = unpack(wire["x"]), unpack(wire["y"])
            expected = np.concatenate([np.vstack([line, [np.nan, np.nan]]) for line in lines])[:-1]
            assert x.shape == y.shape == (len(expected),)
            np.testing.assert_array_equal(np.isnan(x), np.isnan(expected[:, 0]))
            assert np.nanmax(np.abs(x - expected[:, 0])) <= wire["x"]["scale"] / 2 <= 1e-4 / 2
            assert np.nanmax(np.abs(y - expected[:, 1])) <= wire["y"]["scale"] / 2 <= 1e-4 / 2
        assert unpack(frame["curves"]["shared"]["x"]).size == 0
        graph = polynomial_graph(geometry, 0.314, 0.242, samples=views.POLYNOMIAL_SAMPLES)
        value = unpack(frame["polynomial"]["value"])
        assert np.abs(value - graph.value).max() <= frame["polynomial"]["value"]["scale"] / 2
        assert np.abs(unpack(frame["polynomial"]["alpha"]) - graph.alpha).max() < 1e-4
        locus = singular_locus(geometry)
        singular = np.stack([unpack(frame["singular"]["curves"][k]) for k in "xy"], axis=-1)
        expected = np.concatenate([np.vstack([line, [np.nan, np.nan]]) for line in locus.curves])[:-1]
        assert frame["singular"]["curves"]["x"]["dtype"] == "f4"  # float32: 1e-3 diamonds survive a zoom
        np.testing.assert_allclose(singular, expected, rtol=1e-7, atol=1e-7)
        await student.close()

    run(scenario())


def unpack(packed: dict[str, Any]) -> np.ndarray:
    """docs/protocol.md, Packed: base64 of int16 (times scale, -32768 a gap) or float32."""
    raw = base64.b64decode(packed["data"])
    if packed["dtype"] == "f4":
        return np.frombuffer(raw, dtype="<f4").astype(float)
    ints = np.frombuffer(raw, dtype="<i2")
    return np.where(ints == -32768, np.nan, ints * packed["scale"])


def test_set_lengths_updates_and_carries_only_what_changed(live: LiveServer) -> None:
    async def scenario() -> None:
        student = await Student.join(live)
        await student.send(type="set_lengths", d=[0.3, 0.25])
        frame, _ = await student.frame_at([0.3, 0.25])
        assert frame["seq"] == student.first["seq"] + 1
        assert "geometry" not in frame and "singular" not in frame and "trails" not in frame
        assert len(frame["solutions"]) == 8
        assert unpack(frame["curves"]["curve1"]["x"]).size > 100 and unpack(frame["polynomial"]["value"]).size
        complex_label = next(s["label"] for s in frame["solutions"] if not s["real"])
        await student.send(type="select", label=complex_label)
        chosen = await student.receive()
        assert chosen["selected"] == complex_label and "solutions" not in chosen
        assert chosen["pose"]["assemblable"] is False and chosen["pose"]["note"]
        await student.close()

    run(scenario())


def test_bad_input_is_an_error_and_the_session_survives(live: LiveServer) -> None:
    async def scenario() -> None:
        student = await Student.join(live)
        seq = student.first["seq"]
        bad: list[tuple[Any, str]] = [
            (json.dumps({"type": "set_lengths", "d": [0.3, -0.2]}), "d2"),
            (json.dumps({"type": "set_lengths", "d": ["a", 0.2]}), "d1"),
            ('{"type": "set_lengths", "d": [Infinity, 0.2]}', "d1"),
            (json.dumps({"type": "select", "label": 12}), "label"),
            (json.dumps({"type": "load_preset", "preset": "paper-nope"}), "preset"),
            (json.dumps({"type": "warp"}), "type"),
            ("{", "message"),
            (b"\x00\x01", "message"),
            (json.dumps({"type": "set_lengths", "d": [0.3, 0.2], "pad": "x" * 20000}), "message"),
            (json.dumps({"type": "hello", "version": 2}), "type"),
        ]
        for message, field in bad:
            await student.socket.send(message)
            error = await student.receive()
            assert error["type"] == "error" and error["field"] == field, (message, error)
            assert error["seq"] == seq and error["message"]
        await student.send(type="set_lengths", d=[0.3, 0.2])
        frame, _ = await student.frame_at([0.3, 0.2])
        assert frame["seq"] == seq + 1
        await student.close()

    run(scenario())


def test_a_geometry_change_sends_the_singular_curves_and_a_bad_one_is_refused(live: LiveServer) -> None:
    async def scenario() -> None:
        student = await Student.join(live)
        geometry = dict(student.first["geometry"], r=0.35)
        await student.send(type="set_geometry", geometry=geometry)
        frame = await student.receive()
        assert frame["geometry"]["r"] == 0.35 and frame["singular"]["curves"]
        await student.send(type="set_geometry", geometry=dict(geometry, r=-0.3))
        error = await student.receive()
        assert error["type"] == "error" and error["field"] == "r" and "(0, 10]" in error["message"]
        await student.send(type="load_preset", preset="paper-aligned-0", point="isolated-singularity")
        motion = await student.receive()
        assert motion["status"]["kind"] == "self-motion" and motion["curves"]["shared"]
        await student.close()

    run(scenario())


def test_two_students_are_independent(live: LiveServer) -> None:
    async def scenario() -> None:
        alice, bob = await Student.join(live), await Student.join(live)
        assert alice.session != bob.session
        await alice.send(type="set_lengths", d=[0.29, 0.21])
        await alice.frame_at([0.29, 0.21])
        await bob.send(type="select", label=2)
        frame = await bob.receive()
        assert frame["d"] == [0.314, 0.242] and frame["selected"] == 2
        with pytest.raises(TimeoutError):
            await alice.receive(timeout=0.3)  # nothing of Bob's reaches Alice
        await alice.close()
        await bob.close()

    run(scenario())


def test_reconnect_restores_the_state(live: LiveServer) -> None:
    async def scenario() -> None:
        student = await Student.join(live)
        await student.send(type="set_lengths", d=[0.305, 0.235])
        await student.frame_at([0.305, 0.235])
        await student.send(type="select", label=1)
        await student.receive()
        await student.close()
        back = await Student.join(live, session=student.session)
        assert back.session == student.session
        assert back.first["d"] == [0.305, 0.235] and back.first["selected"] == 1
        assert "geometry" in back.first and "singular" in back.first  # a full frame again
        assert all(len(points) == 2 for points in back.first["trails"]["alpha"])
        stranger = await Student.join(live, session="made-up-session-id")
        assert stranger.session not in (student.session, "made-up-session-id")
        assert stranger.first["d"] == [0.314, 0.242]
        await back.close()
        await stranger.close()

    run(scenario())


def test_a_flood_collapses_to_the_latest_state(live: LiveServer) -> None:
    async def scenario() -> None:
        student = await Student.join(live)
        requests = [[round(0.30 + 0.0001 * k, 6), round(0.23 + 0.00005 * k, 6)] for k in range(200)]
        for d in requests:
            await student.send(type="set_lengths", d=d)
        last, frames = await student.frame_at(requests[-1])
        assert frames <= 40, f"{frames} frames for 200 requests: not collapsed"
        alone = await Student.join(live)  # the same state computed from scratch
        await alone.send(type="set_lengths", d=requests[-1])
        reference, _ = await alone.frame_at(requests[-1])
        assert last["d"] == requests[-1]
        assert last["status"] == reference["status"]
        assert {s["label"] for s in last["solutions"]} == set(range(8))
        with pytest.raises(TimeoutError):
            await student.receive(timeout=0.5)  # and nothing stale arrives after it
        await student.close()
        await alone.close()

    run(scenario())


def test_a_slow_recompute_for_one_student_does_not_block_another(live: LiveServer) -> None:
    async def scenario() -> None:
        heavy, light = await Student.join(live), await Student.join(live)
        await heavy.send(type="set_geometry", geometry=dict(heavy.first["geometry"], r=SLOW_R))
        await asyncio.sleep(0.05)
        started = time.monotonic()
        await light.send(type="set_lengths", d=[0.31, 0.24])
        await light.frame_at([0.31, 0.24])
        assert time.monotonic() - started < SLOW_SECONDS / 2
        frame = await heavy.receive(timeout=10)
        assert frame["geometry"]["r"] == SLOW_R
        await heavy.close()
        await light.close()

    run(scenario())


def test_the_students_3d_view_follows_every_change(live: LiveServer) -> None:
    shown: list[tuple[Any, ...]] = []

    class Recorder:
        def show(self, *args: Any) -> None:
            shown.append(args)

    lab = live.app.state.lab
    original = lab.bridge.scenes_for

    async def scenario() -> None:
        student = await Student.join(live)
        view = student.welcome["viser_url"].removeprefix("viser/s/").rstrip("/")
        lab.bridge.scenes_for = lambda key: (Recorder(),) if key == view else ()
        await student.send(type="set_lengths", d=[0.3, 0.23])
        frame, _ = await student.frame_at([0.3, 0.23])
        pose = (frame["pose"]["alpha"], frame["pose"]["beta"], frame["pose"]["assemblable"])
        # So soon after the first frame, the 3D view is paced (app.lab.ScenePacer): it follows
        # within the interval, with the newest state.
        deadline = time.monotonic() + 2
        while not shown or shown[-1][1:] != pose:
            assert time.monotonic() < deadline, f"the 3D view never showed {pose}: {shown[-1:]}"
            await asyncio.sleep(0.02)
        geometry, alpha, beta, assemblable = shown[-1]
        assert geometry.to_dict() == student.first["geometry"]
        assert (alpha, beta, assemblable) == pose
        await student.close()

    try:
        run(scenario())
    finally:
        lab.bridge.scenes_for = original


def test_origin_allow_list(live: LiveServer) -> None:
    async def scenario() -> None:
        with pytest.raises(websockets.exceptions.InvalidStatus) as refused:
            await connect(live.ws, origin="http://evil.example")  # type: ignore[arg-type]
        assert refused.value.response.status_code == 403
        ws = await open_socket(live.ws, origin=f"http://127.0.0.1:{live.port}")
        await ws.send(json.dumps({"type": "hello", "version": 2}))
        assert json.loads(await ws.recv())["type"] == "welcome"
        await ws.close()

    run(scenario())


def test_the_first_message_must_be_hello(live: LiveServer) -> None:
    async def scenario() -> None:
        ws = await open_socket(live.ws)
        await ws.send(json.dumps({"type": "set_lengths", "d": [0.3, 0.2]}))
        error = json.loads(await ws.recv())
        assert error["type"] == "error" and "hello" in error["message"]
        with pytest.raises(websockets.exceptions.ConnectionClosed):
            await asyncio.wait_for(ws.recv(), 5)
        assert ws.close_code == 1008

    run(scenario())
