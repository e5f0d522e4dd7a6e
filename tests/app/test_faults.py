"""Bad input, hostile geometries, the computation budget, floods and churn, against the real app.

REST through the in-process TestClient; the websocket through a real uvicorn on a loopback port
with the ``websockets`` client (``LiveServer``/``Student`` of test_ws). Every bad input gets an
answer naming the field and the rule (REST 422 ``detail``, websocket ``error``), and the session
goes on with its last good state.
"""

from __future__ import annotations

import asyncio
import gc
import json
import os
import statistics
import threading
import time
import warnings
from collections.abc import Iterator
from concurrent.futures.process import BrokenProcessPool
from typing import Any

import httpx
import pytest
import websockets

from app import engine as engine_module
from app.engine import (
    ComputationTimeout,
    Engine,
    LocusCache,
    WorkerPool,
    locus_view,
    point_views,
    pooled_engine,
)
from app.lab import Lab
from app.main import create_app
from app.session import Session
from app.settings import Settings
from kinematics import Geometry, preset
from kinematics.tracking import Tracker
from tests.app.test_viser_bridge import CAMERA, SUBPROTOCOL, encode
from tests.app.test_ws import LiveServer, Student, run
from tests.harness import run_async

with warnings.catch_warnings():  # starlette warns that its TestClient still runs on httpx
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

DEFAULT = preset("paper-default").to_dict()
START = [0.314, 0.242]


@pytest.fixture(scope="module")
def client() -> Iterator[TestClient]:
    with TestClient(create_app(Settings(viser=False, compute_processes=0))) as c:
        yield c


@pytest.fixture(scope="module")
def live() -> Iterator[LiveServer]:
    server = LiveServer(create_app(Settings(viser=False, compute_processes=0)))
    yield server
    server.stop()


# ---- every numeric field, every kind of bad value ---------------------------------------------------

# (JSON text of the value, a word the rule must contain). Raw text: NaN and Infinity are not JSON,
# but Python's and JavaScript's encoders may produce them.
LENGTH_BAD = [("NaN", "(0, 10]"), ("Infinity", "(0, 10]"), ("-Infinity", "(0, 10]"), ("1e308", "(0, 10]"),
              ("-0.3", "(0, 10]"), ("0", "(0, 10]"), ('"0.3"', "(0, 10]"), ("null", "(0, 10]"),
              ("true", "(0, 10]"), ("[0.3]", "(0, 10]"), ('{"v": 0.3}', "(0, 10]")]
COMPONENT_BAD = [("NaN", "[-10, 10]"), ("Infinity", "[-10, 10]"), ("-Infinity", "[-10, 10]"),
                 ("1e308", "[-10, 10]"), ("-11", "[-10, 10]"), ('"0.1"', "[-10, 10]"), ("null", "[-10, 10]"),
                 ("false", "[-10, 10]"), ("[]", "[-10, 10]")]
LABEL_BAD = [("NaN", "label"), ("-1", "label"), ("8", "label"), ("1e308", "label"), ("1.5", "label"),
             ('"2"', "label"), ("null", "label"), ("true", "label")]


def geometry_text(field: str, value: str) -> str:
    """The default geometry as JSON text with one number (``r`` or ``a1[2]``) replaced by ``value``."""
    parts = {k: json.dumps(v) for k, v in DEFAULT.items()}
    if field == "r":
        parts["r"] = value
    else:
        name, index = field[:2], int(field[3])
        numbers = [json.dumps(x) for x in DEFAULT[name]]
        numbers[index] = value
        parts[name] = "[" + ", ".join(numbers) + "]"
    return "{" + ", ".join(f'"{k}": {v}' for k, v in parts.items()) + "}"


def set_geometry(geometry: dict[str, Any]) -> str:
    return json.dumps({"type": "set_geometry", "geometry": geometry})


COMPONENTS = [f"{v}[{i}]" for v in ("a1", "a2", "b1", "b2") for i in range(3)]
# (where, the message's JSON text, the field named, a word of the rule)
WS_CASES: list[tuple[str, str, str, str]] = (
    [(f"d{i + 1}={v}", '{"type": "set_lengths", "d": [' + (f"{v}, 0.2" if i == 0 else f"0.3, {v}") + "]}",
      f"d{i + 1}", rule) for i in range(2) for v, rule in LENGTH_BAD]
    + [(f"r={v}", f'{{"type": "set_geometry", "geometry": {geometry_text("r", v)}}}', "r", rule)
       for v, rule in LENGTH_BAD]
    + [(f"{c}={v}", f'{{"type": "set_geometry", "geometry": {geometry_text(c, v)}}}', c, rule)
       for c in COMPONENTS for v, rule in COMPONENT_BAD[:4] + COMPONENT_BAD[5:7]]
    + [(f"label={v}", f'{{"type": "select", "label": {v}}}', "label", rule) for v, rule in LABEL_BAD]
    + [
        ("d missing", '{"type": "set_lengths"}', "d", "required"),
        ("d short", '{"type": "set_lengths", "d": [0.3]}', "d2", "[d1, d2]"),
        ("d long", '{"type": "set_lengths", "d": [0.3, 0.2, 0.1]}', "d", "[d1, d2]"),
        ("d object", '{"type": "set_lengths", "d": {"d1": 0.3}}', "d", "[d1, d2]"),
        ("d string", '{"type": "set_lengths", "d": "0.3,0.2"}', "d", "[d1, d2]"),
        ("extra field", '{"type": "set_lengths", "d": [0.3, 0.2], "speed": 1}', "speed", "not a field"),
        ("geometry extra", set_geometry({**DEFAULT, "c": 1}),
         "c", "not a field"),
        ("geometry missing r", set_geometry({k: v for k, v in DEFAULT.items() if k != "r"}), "r", "required"),
        ("geometry not an object", '{"type": "set_geometry", "geometry": [0.3]}', "geometry", "object"),
        ("a1 short", set_geometry({**DEFAULT, "a1": [0.1]}),
         "a1", "3 numbers"),
        ("a1 pinned", set_geometry({**DEFAULT, "a1": [0, 0, 0], "b1": [0, 0, 0]}), "a1", "every pose"),
        ("label missing", '{"type": "select"}', "label", "required"),
        ("preset unknown", '{"type": "load_preset", "preset": "paper-nope"}', "preset", "paper-default"),
        ("preset number", '{"type": "load_preset", "preset": 3}', "preset", "string"),
        ("point unknown", '{"type": "load_preset", "preset": "paper-default", "point": "x"}', "point",
         "fig2"),
        ("type missing", '{"d": [0.3, 0.2]}', "type", "set_lengths"),
        ("type unknown", '{"type": "teleport"}', "type", "set_lengths"),
        ("type number", '{"type": 7}', "type", "set_lengths"),
        ("not an object", "[1, 2]", "message", "object"),
        ("a string", '"hello"', "message", "object"),
        ("a number", "3", "message", "object"),
        ("empty", "", "message", "JSON"),
        ("truncated", '{"type": "set_lengths", "d": [0.3', "message", "JSON"),
        ("trailing garbage", '{"type": "reset"} x', "message", "JSON"),
        ("nested deep", '{"type": "set_lengths", "d": ' + "[" * 5000 + "]" * 5000 + "}", "message", "JSON"),
        ("nested object", '{"type": "set_lengths", "d": [0.3, 0.2], "x": ' + '{"a":' * 1500 + "1"
         + "}" * 1500 + "}", "message", "JSON"),
        ("oversized", json.dumps({"type": "set_lengths", "d": [0.3, 0.2], "pad": "x" * 17000}), "message",
         "at most"),
        ("oversized in bytes", json.dumps({"type": "reset", "pad": "é" * 9000}, ensure_ascii=False),
         "message", "at most"),
        ("second hello", '{"type": "hello", "version": 2}', "type", "hello"),
    ]
)


@pytest.mark.parametrize(("text", "field", "rule"), [c[1:] for c in WS_CASES], ids=[c[0] for c in WS_CASES])
def test_bad_ws_messages_name_the_field_and_the_session_goes_on(live: LiveServer, text: str, field: str,
                                                                  rule: str) -> None:
    async def scenario() -> None:
        student = await Student.join(live)
        await student.send(type="set_lengths", d=[0.31, 0.24])  # the last good state
        good, _ = await student.frame_at([0.31, 0.24])
        await student.socket.send(text)
        error = await student.receive()
        assert error["type"] == "error", error
        assert error["field"] == field and rule in error["message"], error
        assert error["seq"] == good["seq"]
        await student.send(type="select", label=3)  # a valid message: a frame, the good state intact
        frame = await student.receive()
        assert frame["type"] == "frame" and frame["selected"] == 3 and frame["d"] == [0.31, 0.24]
        assert frame["seq"] == good["seq"] + 1
        await student.close()

    run(scenario())


@pytest.mark.parametrize("frame", [b"\x00\x01", b"", json.dumps({"type": "reset"}).encode(), b"\xff" * 100],
                         ids=["bytes", "empty", "json-as-binary", "invalid-utf8"])
def test_a_binary_frame_is_an_error_and_the_session_goes_on(live: LiveServer, frame: bytes) -> None:
    async def scenario() -> None:
        student = await Student.join(live)
        await student.socket.send(frame)
        error = await student.receive()
        assert error["type"] == "error" and error["field"] == "message" and "binary" in error["message"]
        await student.send(type="set_lengths", d=[0.3, 0.22])
        await student.frame_at([0.3, 0.22])
        await student.close()

    run(scenario())


def test_a_frame_over_the_transport_cap_closes_only_that_socket_the_state_survives(live: LiveServer) -> None:
    """Beyond uvicorn's ws_max_size (64 KiB) the frame is not even read: close 1009 (too big). The
    session survives: the page reconnects with its id and gets its state back."""

    async def scenario() -> None:
        student = await Student.join(live)
        await student.send(type="set_lengths", d=[0.3, 0.21])
        await student.frame_at([0.3, 0.21])
        await student.socket.send("x" * (200 * 1024))
        with pytest.raises(websockets.exceptions.ConnectionClosed):
            while True:
                await asyncio.wait_for(student.socket.recv(), 5)
        assert student.socket.close_code == 1009
        back = await Student.join(live, session=student.session)
        assert back.first["d"] == [0.3, 0.21]
        await back.close()

    run(scenario())


def test_malformed_websocket_frames_close_that_socket_only(live: LiveServer) -> None:
    """A frame that breaks the websocket framing (a bad opcode) is a protocol error of the
    transport: that socket is closed (1002) and nobody else notices."""

    async def scenario() -> None:
        bystander = await Student.join(live)
        reader, writer = await asyncio.open_connection("127.0.0.1", live.port)
        writer.write(b"GET /ws HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                     b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n")
        head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), 5)
        assert b" 101 " in head
        writer.write(bytes([0x83, 0x80, 1, 2, 3, 4]))  # opcode 3 (reserved), masked, empty
        writer.write(bytes([0x81, 0x05, 0x68, 0x65, 0x6C, 0x6C, 0x6F]))  # unmasked from a client
        closed = await asyncio.wait_for(reader.read(), 5)  # the server closes the socket
        assert closed == b"" or closed[:1] == b"\x88"
        writer.close()
        await bystander.send(type="set_lengths", d=[0.3, 0.25])
        await bystander.frame_at([0.3, 0.25])
        await bystander.close()

    run(scenario())


# ---- REST: every numeric field ----------------------------------------------------------------------

def rest_cases() -> list[tuple[str, str, str, str, str]]:
    """(id, url, body text, field, rule word)."""
    cases = []
    for url in ("/api/solve", "/api/curves"):
        for i in range(2):
            for value, rule in LENGTH_BAD:
                d = [value, "0.2"] if i == 0 else ["0.3", value]
                body = '{"d": [' + ", ".join(d) + "]}"
                cases.append((f"{url}-d{i + 1}={value}", url, body, f"d{i + 1}", rule))
    for url, extra in (("/api/solve", '"d": [0.3, 0.2], '), ("/api/singular", "")):
        for value, rule in LENGTH_BAD[:7]:
            cases.append((f"{url}-r={value}", url, f'{{{extra}"geometry": {geometry_text("r", value)}}}', "r",
                          rule))
        for component in COMPONENTS:
            for value, rule in COMPONENT_BAD[:1] + COMPONENT_BAD[4:6]:
                cases.append((f"{url}-{component}={value}", url,
                              f'{{{extra}"geometry": {geometry_text(component, value)}}}', component, rule))
    for value, rule in LENGTH_BAD[:7]:
        cases.append((f"track-path={value}", "/api/track", f'{{"path": [[0.3, 0.2], [0.3, {value}]]}}',
                      "path[1].d2", rule))
    pinned = json.dumps({**DEFAULT, "a2": [0, 0, 0], "b2": [0, 0, 0]})
    cases += [
        ("track-point-short", "/api/track", '{"path": [[0.3]]}', "path[0].d2", "[d1, d2]"),
        ("track-self-motion", "/api/track",
         json.dumps({"path": [[0.3, 0.2]], "geometry": {**DEFAULT, "a1": [0, 0, 0], "a2": [0, 0, 0]}}),
         "path[0]", "self-motion"),
        ("track-not-list", "/api/track", '{"path": 0.3}', "path", ""),
        ("solve-extra", "/api/solve", '{"d": [0.3, 0.2], "mode": "fast"}', "mode", "not a field"),
        ("solve-pinned-leg", "/api/solve", f'{{"d": [0.3, 0.2], "geometry": {pinned}}}', "a2", "every pose"),
        ("singular-pinned-leg", "/api/singular", f'{{"geometry": {pinned}}}', "a2", "every pose"),
        ("solve-preset-number", "/api/solve", '{"d": [0.3, 0.2], "preset": 1}', "preset", "string"),
        ("solve-not-object", "/api/solve", "[0.3, 0.2]", "message", "object"),
        ("solve-invalid-json", "/api/solve", '{"d": [0.3, 0.2]', "message", "JSON"),
        ("solve-nan-literal", "/api/solve", '{"d": [nan, 0.2]}', "message", "JSON"),
    ]
    return cases


REST_CASES = rest_cases()


@pytest.mark.parametrize(("url", "body", "field", "rule"), [c[1:] for c in REST_CASES],
                         ids=[c[0] for c in REST_CASES])
def test_bad_rest_bodies_are_a_422_naming_the_field(client: TestClient, url: str, body: str, field: str,
                                                    rule: str) -> None:
    response = client.post(url, content=body, headers={"content-type": "application/json"})
    assert response.status_code == 422, response.text
    first = response.json()["detail"][0]
    assert first["field"] == field and rule in first["msg"], first


@pytest.mark.parametrize("url", ["/api/solve", "/api/singular", "/api/curves", "/api/track"])
def test_oversized_rest_bodies_are_refused_before_they_are_read(live: LiveServer, url: str) -> None:
    """Over 64 KiB (``UPSLAB_MAX_BODY_BYTES``): 413 naming the body and the limit, whether the size
    is declared (Content-Length) or the body streams in chunks; then the server answers as usual."""
    limit = Settings().max_body_bytes
    declared = '{"d": [0.3, 0.2], "path": [' + ",".join(["[0.3, 0.2]"] * 8000) + "]}"
    assert len(declared) > limit

    def chunks() -> Iterator[bytes]:
        yield b'{"d": [0.3, 0.2], "pad": "'
        for _ in range(200):
            yield b"x" * 1000
        yield b'"}'

    with httpx.Client(base_url=live.http) as http:
        for body in (declared, chunks()):
            response = http.post(url, content=body, headers={"content-type": "application/json"})
            assert response.status_code == 413, response.text
            (detail,) = response.json()["detail"]
            assert detail["field"] == "body" and f"at most {limit} bytes" in detail["msg"]
        assert http.post("/api/solve", json={"d": [0.3, 0.2]}).status_code == 200


@pytest.mark.parametrize("depth", [2000, 100_000])
def test_deeply_nested_rest_bodies_are_refused_without_a_server_error(client: TestClient, depth: int) -> None:
    body = '{"d": ' + "[" * depth + "]" * depth + "}"
    response = client.post("/api/solve", content=body, headers={"content-type": "application/json"})
    too_large = len(body) > Settings().max_body_bytes  # 100,000 levels: refused by size before parsing
    assert response.status_code == 413 if too_large else response.status_code in (400, 422), response.text
    assert response.json()["detail"]
    assert client.post("/api/solve", json={"d": [0.3, 0.2]}).status_code == 200


# ---- hostile geometries through the app ------------------------------------------------------------

HOSTILE = {
    "coincident joints": {**DEFAULT, "a2": DEFAULT["a1"], "b2": DEFAULT["b1"]},
    "b_i = 0": {**DEFAULT, "b1": [0, 0, 0], "b2": [0, 0, 0]},
    "r tiny": {**DEFAULT, "r": 1e-6},
    "r at the limit": {**DEFAULT, "r": 10},
    "a_i = 0": {**DEFAULT, "a1": [0, 0, 0], "a2": [0, 0, 0]},
    "a_i on the axis": {**DEFAULT, "a1": [0, 0, 0.1], "a2": [0, 0, -0.2]},
    "everything at the limit": {"r": 10, "a1": [10, 10, 10], "a2": [-10, 10, -10], "b1": [10, -10, 10],
                                "b2": [-10, -10, -10]},
    "subnormal": {"r": 1e-300, "a1": [1e-300, 0, 0], "a2": [0, 1e-300, 0], "b1": [5e-324, 0, 0],
                  "b2": [0, 5e-324, 0]},
}
PINNED = {"every joint at the origin": {"r": 0.3, "a1": [0, 0, 0], "a2": [0, 0, 0], "b1": [0, 0, 0],
                                        "b2": [0, 0, 0]}}


@pytest.mark.parametrize("name", [*HOSTILE, *PINNED])
def test_hostile_geometries_through_rest_answer_or_refuse_by_field(client: TestClient, name: str) -> None:
    geometry = {**HOSTILE, **PINNED}[name]
    for url, body in (("/api/solve", {"d": [0.3, 0.2]}), ("/api/singular", {}),
                      ("/api/curves", {"d": [0.3, 0.3]}),
                      ("/api/track", {"path": [[0.3, 0.2], [0.31, 0.21]]})):
        started = time.monotonic()
        response = client.post(url, json={**body, "geometry": geometry})
        assert time.monotonic() - started < 5, (url, name)
        if name in PINNED:
            assert response.status_code == 422 and response.json()["detail"][0]["field"] == "a1"
        elif response.status_code == 422:  # e.g. tracking cannot start at a self-motion point
            assert url == "/api/track" and response.json()["detail"][0]["field"] == "path[0]"
        else:
            assert response.status_code == 200, (url, response.text)
            json.loads(response.text)  # standard JSON (no NaN literal)


@pytest.mark.parametrize("name", HOSTILE)
def test_hostile_geometries_through_the_websocket(live: LiveServer, name: str) -> None:
    async def scenario() -> None:
        student = await Student.join(live)
        await student.send(type="set_geometry", geometry=HOSTILE[name])
        reply = await student.receive(timeout=10)
        if reply["type"] == "error":  # refused: named, and not an internal error
            assert reply["field"] in ("geometry", "d", "r") and "internal" not in reply["message"], reply
        else:
            assert reply["status"]["kind"] in ("regular", "singular", "cusp", "self-motion")
        r = HOSTILE[name]["r"]
        for d in [d for d in ([0.3, 0.2], [r, r], [0.3, 0.3]) if d != [0.3, 0.3] or r != 0.3]:
            await student.send(type="set_lengths", d=d)
            reply = await student.receive(timeout=10)
            assert reply["type"] in ("frame", "error") and "internal" not in reply.get("message", ""), reply
        await student.send(type="load_preset", preset="paper-default")  # and back to normal
        while (reply := await student.receive(timeout=10)).get("d") != START:
            pass
        assert reply["status"]["text"] == "4 real, 4 complex solutions"
        await student.close()

    run(scenario())


# ---- the computation budget ------------------------------------------------------------------------

SLOW_R = 0.33
HANG_SECONDS = 3.0


def hanging_engine() -> Engine:
    """The real kinematics in this process, except that one geometry hangs for HANG_SECONDS."""

    def point(geometry: Geometry, d1: float, d2: float) -> Any:
        if geometry.r == SLOW_R:
            time.sleep(HANG_SECONDS)
        return point_views(geometry, d1, d2)

    return Engine(LocusCache(locus_view, 8), Tracker, point)


def test_a_geometry_over_the_budget_is_refused_and_the_session_goes_on() -> None:
    settings = Settings(viser=False, compute_budget_seconds=0.5)
    server = LiveServer(create_app(settings, engine=hanging_engine()))

    async def scenario() -> None:
        student, other = await Student.join(server), await Student.join(server)
        await student.send(type="set_lengths", d=[0.3, 0.22])
        good, _ = await student.frame_at([0.3, 0.22])
        started = time.monotonic()
        await student.send(type="set_geometry", geometry={**DEFAULT, "r": SLOW_R})
        error = await student.receive(timeout=5)
        assert time.monotonic() - started < 2.0
        assert error == {"type": "error", "field": "geometry", "seq": good["seq"],
                         "message": "computation took longer than 0.5 s for this geometry"}
        await other.send(type="set_lengths", d=[0.3, 0.23])  # another student is not held up
        await other.frame_at([0.3, 0.23], timeout=2)
        await student.send(type="set_lengths", d=[0.3, 0.24])  # the last good geometry, the new d
        # In-process the hung computation cannot be stopped: until it ends, the session's next
        # computations queue behind it and may be refused the same way; then the good state goes on.
        while (frame := await student.receive(timeout=HANG_SECONDS + 5))["type"] == "error":
            assert frame["field"] == "geometry" and "longer than" in frame["message"], frame
        assert frame["d"] == [0.3, 0.24]
        assert frame["geometry"]["r"] == DEFAULT["r"] and frame["singular"]["curves"]
        await student.close()
        await other.close()

    try:
        run(scenario())
    finally:
        server.stop()


def test_rest_over_the_budget_is_a_422_naming_the_geometry(monkeypatch: pytest.MonkeyPatch) -> None:
    import app.routes

    real = app.routes.singular_locus

    def slow(geometry: Geometry) -> Any:
        if geometry.r == SLOW_R:
            time.sleep(1.5)
        return real(geometry)

    monkeypatch.setattr(app.routes, "singular_locus", slow)
    with TestClient(create_app(Settings(viser=False, compute_processes=0, compute_budget_seconds=0.3))) as c:
        started = time.monotonic()
        response = c.post("/api/singular", json={"geometry": {**DEFAULT, "r": SLOW_R}})
        assert time.monotonic() - started < 1.4
        assert response.status_code == 422
        assert response.json()["detail"][0] == {
            "loc": ["body", "geometry"], "field": "geometry", "type": "value_error",
            "msg": "computation took longer than 0.3 s for this geometry"}
        assert c.post("/api/singular", json={"preset": "paper-default"}).status_code == 200


def test_the_worker_pool_kills_a_runaway_computation_and_goes_on() -> None:
    pool = WorkerPool(1, budget=0.5)
    try:
        pool.start()
        assert pool._call(abs, -2) == 2
        started = time.monotonic()
        with pytest.raises(ComputationTimeout, match=r"longer than 0\.5 s"):
            pool._call(time.sleep, 30)
        assert time.monotonic() - started < 2 and pool.recycled == 1
        pool.start()  # the next call would spawn the new pool (a second or so: more than this budget)
        assert pool._call(abs, -3) == 3  # a fresh pool: the runaway process is gone
    finally:
        pool.close()


def _call_waiting(pool: WorkerPool, *call: object) -> tuple[threading.Thread, list[object]]:
    """``pool._call(*call)`` on a thread of its own, once it waits for a worker: (thread, outcome),
    the outcome list holding its result or the exception it raised."""
    outcome: list[object] = []

    def run() -> None:
        try:
            outcome.append(pool._call(*call))
        except BaseException as error:
            outcome.append(error)

    thread = threading.Thread(target=run)
    thread.start()
    deadline = time.monotonic() + 5
    while not pool._waiting:
        assert time.monotonic() < deadline, "the call did not wait for a worker"
        time.sleep(0.01)
    return thread, outcome


def test_a_refusal_in_a_worker_reaches_the_caller_with_its_field_and_rule() -> None:
    from kinematics import GeometryError
    from kinematics.solver import check_lengths

    pool = WorkerPool(1)
    try:
        with pytest.raises(GeometryError, match="finite length") as refused:
            pool._call(check_lengths, -1.0, 0.2)
        assert refused.value.field == "d1" and refused.value.value == -1.0
        assert pool._call(abs, -2) == 2 and pool.recycled == 0  # the worker goes on
    finally:
        pool.close()


def test_a_released_worker_goes_to_the_thread_that_waited_first() -> None:
    # Under load a thread that releases a worker and asks again at once must not take it back
    # from one that waited (it did: frames then waited seconds); and the waiting call is sent to
    # the worker by the releasing thread, so the worker does not wait for the waiter to wake up.
    pool = WorkerPool(1)
    try:
        pool.start()
        worker, sent = pool._checkout((abs, (0,)))
        assert sent is False
        waiter, results = _call_waiting(pool, abs, -3)
        pool._release(worker)
        assert not pool._idle and not pool._waiting  # handed over with its call, not left idle
        waiter.join(5)
        assert results == [3] and pool._call(abs, -4) == 4
        # A thread still waiting when the pool closes is told so.
        worker, _ = pool._checkout((abs, (0,)))
        late, failures = _call_waiting(pool, abs, -5)
        pool.close()
        late.join(5)
        assert len(failures) == 1 and isinstance(failures[0], BrokenProcessPool)
    finally:
        pool.close()


def test_a_worker_still_starting_is_handed_over_unsent() -> None:
    # The releasing thread (e.g. the one whose call ran over budget and replaced its worker) must
    # not wait a second for the new worker's start: the waiting thread does.
    pool = WorkerPool(1)
    try:
        pool._ensure_started()
        worker, sent = pool._checkout((abs, (0,)))
        assert sent is False and not worker.ready
        waiter, results = _call_waiting(pool, abs, -3)
        pool._release(worker)
        assert not worker.ready  # not waited for by the releasing thread
        waiter.join(10)
        assert results == [3] and worker.ready
    finally:
        pool.close()


def test_worker_processes_run_one_blas_thread_each() -> None:
    pool = WorkerPool(1)
    try:
        assert pool._call(os.getenv, "OPENBLAS_NUM_THREADS") == os.environ["OPENBLAS_NUM_THREADS"]
        assert int(os.environ["OPENBLAS_NUM_THREADS"]) >= 1  # "1" unless the administrator chose
        # Its OS threads: the main one and the parent watch, no BLAS thread pool beside them.
        assert len(pool._call(os.listdir, "/proc/self/task")) == 2
    finally:
        pool.close()


def test_points_in_process_send_only_new_geometries_to_the_workers(monkeypatch: pytest.MonkeyPatch) -> None:
    """Instances sharing a host: a (d1, d2) move of a geometry the student has is computed on the
    calling thread; a new geometry (its singular curves) still goes to a worker process."""
    pool = WorkerPool(1)
    calls: list[str] = []
    real_call = pool._call

    def counted(function: Any, *args: Any) -> Any:
        calls.append(function.__name__)
        return real_call(function, *args)

    monkeypatch.setattr(pool, "_call", counted)
    try:
        engine = pooled_engine(pool, 8, points_in_process=True)
        geometry = preset("paper-default")
        point, locus = engine.point_and_locus(geometry, 0.314, 0.242)
        assert calls == ["geometry_views"] and point.solution.real.sum() == 4
        moved = engine.point(geometry, 0.315, 0.243)
        assert calls == ["geometry_views"]  # no worker call for the move
        assert moved.curves == point_views(geometry, 0.315, 0.243).curves
        assert engine.locus.get(geometry) == locus
        # The default: every frame's kinematics in a worker.
        assert pooled_engine(pool, 8).point(geometry, 0.316, 0.244).solution.d1 == 0.316
        assert calls == ["geometry_views", "point_views"]
    finally:
        pool.close()


def test_the_setting_points_in_process_reaches_the_engine() -> None:
    local, pooled = (Lab(Settings(compute_processes=1, points_in_process=flag, viser=False))
                     for flag in (True, False))
    try:
        assert local.pool is not None and pooled.pool is not None
        assert local.engine.point is point_views
        assert pooled.engine.point == pooled.pool.point  # the default: the worker process
        assert local.engine.both == local.pool.both  # new geometries: the worker process either way
    finally:
        for lab in (local, pooled):
            if lab.pool is not None:
                lab.pool.close()


def test_compute_threads_default_to_one_more_than_the_processes(monkeypatch: pytest.MonkeyPatch) -> None:
    # More threads than that only contend for the GIL with the event loop (docs/deployment.md).
    assert Settings(compute_processes=2).compute_workers == 3
    assert Settings(compute_processes=0).compute_workers == 2
    assert Settings(compute_processes=2, compute_workers=8).compute_workers == 8  # an explicit choice wins
    monkeypatch.setenv("UPSLAB_COMPUTE_PROCESSES", "4")
    assert Settings().compute_workers == 5
    lab = Lab(Settings(viser=False, compute_processes=0))
    assert lab.executor._max_workers == 2


def test_a_timed_out_locus_is_remembered_not_retried() -> None:
    calls = []

    def compute(geometry: Geometry) -> str:
        calls.append(geometry)
        raise ComputationTimeout(0.5)

    cache = LocusCache(compute, 4)
    for _ in range(3):
        with pytest.raises(ComputationTimeout):
            cache.get(preset("paper-default"))
    assert len(calls) == 1
    assert engine_module.ComputationTimeout is ComputationTimeout


# ---- floods ----------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def pooled() -> Iterator[LiveServer]:
    server = LiveServer(create_app(Settings(viser=False, compute_processes=2)))
    yield server
    server.stop()


def test_a_flood_of_1000_messages_per_second_does_not_hurt_another_student(pooled: LiveServer) -> None:
    async def latency(student: Student, k: int) -> float:
        d = [0.3, round(0.2 + 0.0001 * k, 6)]
        started = time.monotonic()
        await student.send(type="set_lengths", d=d)
        await student.frame_at(d, timeout=10)
        return time.monotonic() - started

    async def scenario() -> None:
        observer, flooder = await Student.join(pooled), await Student.join(pooled)
        baseline = [await latency(observer, k) for k in range(20)]
        received = {"frame": 0, "error": 0}
        stop = asyncio.Event()

        async def drain() -> None:
            while True:
                received[json.loads(await flooder.socket.recv())["type"]] += 1

        async def flood() -> int:
            sent, started = 0, time.monotonic()
            while time.monotonic() - started < 3.0:
                for _ in range(10):  # 10 messages per 10 ms: 1,000 per second; every 10th one bad
                    sent += 1
                    if sent % 10 == 0:
                        await flooder.socket.send('{"type": "set_lengths", "d": [0.3, -1]}')
                    else:
                        d1 = round(0.28 + 1e-5 * (sent % 3000), 6)
                        await flooder.send(type="set_lengths", d=[d1, 0.23])
                await asyncio.sleep(0.01)
            stop.set()
            return sent

        reader = asyncio.create_task(drain())
        flooding = asyncio.create_task(flood())
        await asyncio.sleep(0.2)
        during = []
        while not stop.is_set():
            during.append(await latency(observer, 100 + len(during)))
            await asyncio.sleep(0.05)
        sent = await flooding
        await flooder.send(type="set_lengths", d=[0.29, 0.23])  # the flooder still works: latest wins
        await asyncio.sleep(1.0)
        reader.cancel()
        p95 = statistics.quantiles(during, n=20)[-1]
        base95 = statistics.quantiles(baseline, n=20)[-1]
        print(f"flood: {sent} sent in 3 s, {received} back; observer p95 {p95 * 1e3:.0f} ms "
              f"(alone {base95 * 1e3:.0f} ms), {len(during)} samples")
        assert sent >= 2000
        assert received["frame"] < sent / 5, "the flood was not coalesced"
        assert received["error"] >= sent // 10 - 1  # every bad message is answered
        assert p95 < max(0.25, 4 * base95), f"observer p95 {p95:.3f} s during the flood"
        await observer.close()
        await flooder.close()

    run(scenario())


# ---- churn -----------------------------------------------------------------------------------------

def rss_bytes() -> int:
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[1]) * 4096


def live_sessions(engine: Engine) -> int:
    """Session objects of this app still in memory (other tests' servers keep theirs)."""
    return sum(isinstance(o, Session) and o._engine is engine for o in gc.get_objects())


def test_churn_leaves_no_sessions_memory_or_threads_behind() -> None:
    server = LiveServer(create_app(Settings(viser=False, compute_processes=0, session_ttl_seconds=0.5)))
    lab = server.app.state.lab

    async def cycle(wait_frame: bool) -> None:
        ws = await websockets.connect(server.ws, max_size=None)
        await ws.send('{"type": "hello", "version": 2}')
        assert json.loads(await ws.recv())["type"] == "welcome"
        if wait_frame:
            await ws.recv()
        await ws.close()

    async def abandon() -> None:  # connect, then vanish without a close handshake
        ws = await websockets.connect(server.ws, max_size=None)
        await ws.send('{"type": "hello", "version": 2}')
        await ws.recv()
        await ws.recv()
        ws.transport.abort()

    async def wait_until(predicate: Any, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while not predicate():
            assert time.monotonic() < deadline, "not in time"
            await asyncio.sleep(0.05)

    async def scenario() -> tuple[int, int, int, int]:
        for k in range(0, 160, 16):  # warm up: every compute thread, caches, allocator pools
            await asyncio.gather(*(cycle((k + j) % 2 == 0) for j in range(16)))
        await wait_until(lambda: len(lab.registry) == 0, 10)
        gc.collect()
        threads, rss = threading.active_count(), rss_bytes()
        for k in range(0, 1000, 4):  # 1,000 connect/disconnect cycles, 4 at a time
            await asyncio.gather(*(cycle((k + j) % 4 == 0) for j in range(4)))
        for _ in range(0, 200, 10):  # 200 abandoned sessions
            await asyncio.gather(*(abandon() for _ in range(10)))
        peak = len(lab.registry)
        await wait_until(lambda: len(lab.registry) == 0, 15)  # expired (TTL 0.5 s)
        await asyncio.sleep(0.3)
        gc.collect()
        return threads, rss, peak, threading.active_count()

    try:
        threads, rss, peak, threads_after = run_async(asyncio.wait_for(scenario(), 120))
        gc.collect()
        grown = rss_bytes() - rss
        print(f"churn: peak {peak} sessions; threads {threads} -> {threads_after}; "
              f"RSS +{grown / 2**20:.1f} MiB")
        assert threads_after <= threads
        assert live_sessions(lab.engine) == 0
        assert grown < 40 * 2**20, f"RSS grew by {grown / 2**20:.1f} MiB"
    finally:
        server.stop()


def test_viser_scenes_go_with_their_clients() -> None:
    server = LiveServer(create_app(Settings(viser=True, compute_processes=0, session_ttl_seconds=0.5)))
    lab = server.app.state.lab
    bridge = lab.bridge

    async def scenario() -> None:
        for _ in range(10):
            student = await Student.join(server)
            view = student.welcome["viser_url"].removeprefix("viser/s/").rstrip("/")
            async with websockets.connect(f"ws://127.0.0.1:{server.port}/viser/s/{view}",
                                          subprotocols=[SUBPROTOCOL], max_size=None) as viewer:
                await viewer.send(encode(CAMERA))
                deadline = time.monotonic() + 10
                while bridge.scene_for(view) is None:
                    assert time.monotonic() < deadline
                    await asyncio.sleep(0.02)
            await student.close()
        deadline = time.monotonic() + 10
        while bridge._clients or len(lab.registry):
            assert time.monotonic() < deadline, (len(bridge._clients), len(lab.registry))
            await asyncio.sleep(0.05)

    try:
        run(scenario())
    finally:
        server.stop()
