"""Security: the websocket's Origin allow-list, headers, static files, session ids and their binding,
and no evaluation of anything a client sends.

The binding (docs/protocol.md, "Sessions"): a session has two 192-bit ids from ``secrets``. Its
``session`` id is the secret that resumes it (read and change): it travels only in the websocket's
``hello``/``welcome`` bodies, never in a URL (so never in an access log or a proxy log). The 3D
view's URL carries a separate ``view`` id that can only watch the pose and resumes nothing.
"""

from __future__ import annotations

import asyncio
import json
import math
import re
import warnings
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
import websockets

from app.main import create_app
from app.session import SessionRegistry
from app.settings import Settings
from tests.app.test_ws import LiveServer, Student, open_socket, run
from tests.harness import run_async

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from fastapi.testclient import TestClient

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def live() -> Iterator[LiveServer]:
    server = LiveServer(create_app(Settings(viser=True, compute_processes=0)))
    yield server
    server.stop()


@pytest.fixture(scope="module")
def client() -> Iterator[TestClient]:
    with TestClient(create_app(Settings(viser=False, compute_processes=0))) as c:
        yield c


@pytest.mark.parametrize("origin", ["http://evil.example", "https://127.0.0.1.evil.example", "null",
                                    "file://", "http://127.0.0.1:1", "ws://127.0.0.1"])
def test_a_foreign_origin_is_refused(live: LiveServer, origin: str) -> None:
    async def scenario() -> None:
        with pytest.raises(websockets.exceptions.InvalidStatus) as refused:
            await websockets.connect(live.ws, origin=origin)  # type: ignore[arg-type]
        assert refused.value.response.status_code == 403

    run(scenario())


def test_the_allow_list_replaces_same_origin() -> None:
    server = LiveServer(create_app(Settings(viser=False, compute_processes=0,
                                            allowed_origins=["https://course.example.org"])))

    async def scenario() -> None:
        ws = await open_socket(server.ws, origin="https://course.example.org")
        await ws.send('{"type": "hello", "version": 2}')
        assert json.loads(await ws.recv())["type"] == "welcome"
        with pytest.raises(websockets.exceptions.InvalidStatus):
            await websockets.connect(server.ws, origin=f"http://127.0.0.1:{server.port}")  # type: ignore[arg-type]

    try:
        run(scenario())
    finally:
        server.stop()


def test_security_headers_on_every_kind_of_response(client: TestClient) -> None:
    for response in (client.get("/"), client.get("/static/js/main.js"), client.get("/nope"),
                     client.post("/api/solve", json={"d": [0.3, 0.2]}), client.post("/api/solve", json={})):
        assert response.headers["x-content-type-options"] == "nosniff", response.url
        policy = response.headers["content-security-policy"]
        assert "frame-ancestors 'self'" in policy and "default-src 'self'" in policy
        sources = " ".join(policy.split(";"))
        assert not re.search(r"https?:|wss?:|\*|//", sources), policy  # nothing from elsewhere


@pytest.mark.parametrize("path", [
    "/static/../pyproject.toml", "/static/%2e%2e/pyproject.toml", "/static/%2E%2E/%2E%2E/etc/passwd",
    "/static/..%2fapp%2fmain.py", "/static/..%5capp%5cmain.py", "/static//etc/passwd",
    "/static/%2fetc%2fpasswd",
    "/static/js/../../app/main.py", "/static/.%2e/app/main.py", "/static/%252e%252e/pyproject.toml",
    "/static/\\..\\pyproject.toml", "/static/" + "../" * 10 + "etc/passwd", "/static/js/main.js%00.txt",
])
def test_static_files_cannot_escape_their_folder(live: LiveServer, path: str) -> None:
    # A raw request (httpx would normalize the dots): exactly these bytes reach the server.
    async def scenario() -> tuple[bytes, bytes]:
        reader, writer = await asyncio.open_connection("127.0.0.1", live.port)
        writer.write(f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n".encode())
        data = await asyncio.wait_for(reader.read(), 10)
        writer.close()
        head, _, body = data.partition(b"\r\n\r\n")
        return head, body

    head, body = run_async(scenario())
    assert head.split()[1] in (b"400", b"404"), head
    assert b"[project]" not in body and b"root:" not in body and b"create_app" not in body


def test_session_ids_are_unguessable() -> None:
    registry = SessionRegistry(engine=None, max_sessions=10_000)  # type: ignore[arg-type]
    sessions = [registry.create() for _ in range(2000)]
    ids = [s.id for s in sessions if s is not None] + [s.view_id for s in sessions if s is not None]
    assert len(set(ids)) == len(ids) == 4000
    for sid in ids[:50]:
        assert re.fullmatch(r"[A-Za-z0-9_-]{32}", sid)  # token_urlsafe(24): 192 bits
    alphabet = {c for sid in ids for c in sid}
    assert len(alphabet) >= 60
    bits = len(ids[0]) * math.log2(64)
    assert bits >= 128
    source = (ROOT / "app" / "session.py").read_text()
    assert "secrets.token_urlsafe(24)" in source and "random." not in source


def test_another_students_session_cannot_be_read_or_changed(live: LiveServer) -> None:
    async def scenario() -> None:
        alice = await Student.join(live)
        await alice.send(type="set_lengths", d=[0.305, 0.235])
        await alice.frame_at([0.305, 0.235])
        view = alice.welcome["viser_url"].removeprefix("viser/s/").rstrip("/")
        assert view and view != alice.session and alice.session not in alice.welcome["viser_url"]
        # Mallory knows the 3D view's URL (it is in the page's iframe, maybe in a proxy log).
        for guess in (view, alice.session[:-1] + ("A" if alice.session[-1] != "A" else "B"),
                      alice.session.upper(), alice.session + " ", alice.session[:16]):
            mallory = await Student.join(live, session=guess)
            assert mallory.session != alice.session and mallory.first["d"] == [0.314, 0.242]
            await mallory.send(type="set_lengths", d=[0.2, 0.2])
            await mallory.frame_at([0.2, 0.2])
            await mallory.close()
        async with httpx.AsyncClient(base_url=live.http) as http:
            assert (await http.get(f"/viser/s/{alice.session}/")).status_code == 404
            assert (await http.get(f"/viser/s/{view}/")).status_code == 200  # the view: watch only
        # Alice's state was not touched, and only her secret brings it back.
        await alice.send(type="select", label=2)
        frame = await alice.receive()
        assert frame["d"] == [0.305, 0.235] and frame["selected"] == 2
        await alice.close()
        back = await Student.join(live, session=alice.session)
        assert back.session == alice.session and back.first["d"] == [0.305, 0.235]
        await back.close()

    run(scenario())


def test_the_session_secret_never_appears_in_a_url() -> None:
    """Every URL the server hands out (welcome's viser_url) and every route the page opens."""
    socket_js = (ROOT / "static" / "js" / "socket.js").read_text()
    assert "?session=" not in socket_js and "session=${" not in socket_js
    ws_source = (ROOT / "app" / "ws.py").read_text()
    assert 'viser_url=f"viser/s/{session.view_id}/"' in ws_source


DANGEROUS = re.compile(r"(?<![\w.])(eval|exec|compile|__import__)\(|sympify|pickle\.loads?\(|marshal\.loads|"
                       r"yaml\.load\(|literal_eval|parse_expr|shell=True|os\.system")


def test_nothing_a_client_sends_is_evaluated() -> None:
    """No eval/exec/sympify/pickle in the code that serves requests. (kinematics/derivation.py
    uses sympy offline to generate _generated.py; the server never imports it.)"""
    offenders = []
    for folder in ("app", "kinematics"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            if path.name == "derivation.py":
                continue
            for number, line in enumerate(path.read_text().splitlines(), 1):
                code = line.split("#", 1)[0]
                if DANGEROUS.search(code) and not code.strip().startswith(('"', "'")):
                    offenders.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()}")
    assert not offenders, offenders
    import subprocess
    import sys

    probe = ("import sys, app.main, app.ws, app.routes; from app.settings import Settings; "
             "app.main.create_app(Settings(viser=False, compute_processes=0)); "
             "print(sorted(m for m in sys.modules if m.split('.')[0] in ('sympy', 'pickle', 'kinematics') "
             "and m in ('sympy', 'kinematics.derivation')))")
    out = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", out.stdout
