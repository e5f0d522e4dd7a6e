"""Fuzzing, bounded in time: the REST API from its OpenAPI schema (schemathesis), the websocket
protocol with random JSON (hypothesis). Never a server error; always a conforming answer."""

from __future__ import annotations

import json
import logging
import time
import warnings
from collections.abc import Iterator
from typing import Any

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from websockets.sync.client import ClientConnection, connect

from app.main import create_app
from app.settings import Settings
from kinematics import preset
from tests.app.test_ws import LiveServer

APP = create_app(Settings(viser=False, compute_processes=0, compute_budget_seconds=5))
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)
FUZZ = settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)


class Errors(logging.Handler):
    """Every ERROR record of the app while fuzzing (an internal error is logged, not only sent)."""

    def __init__(self) -> None:
        super().__init__(logging.ERROR)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


@pytest.fixture(scope="module")
def errors() -> Iterator[Errors]:
    handler = Errors()
    logging.getLogger("app").addHandler(handler)
    yield handler
    logging.getLogger("app").removeHandler(handler)


@schema.parametrize()
@FUZZ
def test_rest_from_the_openapi_schema(case: schemathesis.Case, errors: Errors) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        # The schema cannot say everything the API checks (a known preset name, geometry *or*
        # preset, a leg off the origins): schema-valid bodies may get a 422, which then must conform.
        # A body that is not UTF-8 JSON at all gets FastAPI's own 400, which the schema does not list
        # (reported: app/routes.py could document it); every other status must be documented.
        response = case.call_and_validate(excluded_checks=[schemathesis.checks.positive_data_acceptance,
                                                           schemathesis.checks.status_code_conformance])
    documented = {int(code) for code in case.operation.definition.raw["responses"]}
    if response.status_code == 405:  # schemathesis also tries methods the operation does not have
        assert case.method.upper() != case.operation.method.upper()
    elif response.status_code == 400:
        assert response.json()["detail"], response.text
    else:
        assert response.status_code in documented, (response.status_code, response.text)
    assert not errors.records, errors.records[0].getMessage()


# ---- the websocket protocol ------------------------------------------------------------------------

@pytest.fixture(scope="module")
def student() -> Iterator[ClientConnection]:
    server = LiveServer(create_app(Settings(viser=False, compute_processes=0)))
    ws = connect(server.ws, max_size=None, open_timeout=10)
    ws.send('{"type": "hello", "version": 2}')
    assert json.loads(ws.recv(10))["type"] == "welcome"
    assert json.loads(ws.recv(10))["type"] == "frame"
    yield ws
    ws.close()
    server.stop()


numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**20, 10**20),
                    st.floats(-0.5, 0.5), st.floats(0.01, 0.8))
scalars = st.one_of(st.none(), st.booleans(), numbers, st.text(max_size=20))
values = st.recursive(
    scalars, lambda inner: st.one_of(st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner,
                                                                                  max_size=4)),
    max_leaves=12)
vector = st.one_of(st.lists(numbers, min_size=3, max_size=3), values)
geometry = st.fixed_dictionaries({"r": numbers, "a1": vector, "a2": vector, "b1": vector, "b2": vector},
                                 optional={"extra": values})
messages = st.one_of(
    st.fixed_dictionaries({"type": st.just("set_lengths"), "d": st.one_of(st.lists(numbers, min_size=2,
                                                                                       max_size=2), values)}),
    st.fixed_dictionaries({"type": st.just("set_geometry"), "geometry": st.one_of(geometry, values)}),
    st.fixed_dictionaries({"type": st.just("select"), "label": st.one_of(st.integers(-2, 9), values)}),
    st.fixed_dictionaries({"type": st.just("load_preset"), "preset": st.one_of(
        st.sampled_from(["paper-default", "paper-aligned-0", "nope"]), values)},
        optional={"point": st.one_of(st.sampled_from(["fig2", "cusp", "isolated-singularity"]), values)}),
    st.fixed_dictionaries({"type": st.sampled_from(["clear_trails", "reset", "hello", "warp"])},
                          optional={"x": values}),
    st.dictionaries(st.text(max_size=8), values, max_size=5),
    values,
)
PROBE = iter(range(10**9))
DEADLINE = time.monotonic() + 10**9


def exchange(ws: ClientConnection, text: str | bytes) -> list[dict[str, Any]]:
    """Send ``text``, then a probe (a fresh d): every reply until the probe's frame."""
    k = next(PROBE)
    d = [0.3, round(0.2 + 1e-6 * (k % 100000), 7)]
    ws.send(text)
    ws.send(json.dumps({"type": "set_lengths", "d": d}))
    replies = []
    while True:
        reply = json.loads(ws.recv(20))
        replies.append(reply)
        if reply["type"] == "frame" and reply["d"] == d:
            return replies


@given(message=messages)
@settings(max_examples=250, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
def test_random_websocket_messages_get_a_frame_or_a_named_error(student: ClientConnection, errors: Errors,
                                                               message: Any) -> None:
    text = json.dumps(message, allow_nan=True)
    for reply in exchange(student, text):
        assert reply["type"] in ("frame", "error"), reply
        if reply["type"] == "error":
            assert reply["field"] and reply["message"] and "internal" not in reply["message"], (text, reply)
    assert not errors.records, errors.records[0].getMessage()


@given(raw=st.one_of(st.binary(max_size=64), st.text(max_size=64)))
@settings(max_examples=100, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
def test_random_frames_get_an_answer_and_the_socket_stays(student: ClientConnection, errors: Errors,
                                                          raw: bytes | str) -> None:
    for reply in exchange(student, raw):
        assert reply["type"] in ("frame", "error"), reply
    assert not errors.records, errors.records[0].getMessage()


def test_the_fuzzed_schema_covers_the_api() -> None:
    operations = {f"{op.method.upper()} {op.path}" for op in (r.ok() for r in schema.get_all_operations())}
    assert {"POST /api/solve", "POST /api/singular", "POST /api/curves", "POST /api/track"} <= operations
    assert preset("paper-default").r > 0
