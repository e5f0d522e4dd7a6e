"""The real page in Chromium through nginx under /upslab/: it loads and draws, never leaves localhost,
and when its instance is killed it reconnects to the other one and shows the same state."""

from __future__ import annotations

from pathlib import Path
from urllib.parse import urlsplit

import httpx
import pytest

from tests.deploy.conftest import Cluster

pytestmark = [pytest.mark.deploy, pytest.mark.browser]

LOCAL = {"127.0.0.1", "localhost", "::1"}
PLOTS = ("p2", "p4", "p5", "p7", "p8")


def test_the_page_through_nginx_survives_the_loss_of_its_instance(browser: object, tmp_path: Path) -> None:
    cluster = Cluster(tmp_path)
    requests: list[str] = []
    page_errors: list[str] = []
    console_errors: list[str] = []

    def route(handle: object) -> None:
        url = handle.request.url
        requests.append(url)
        parts = urlsplit(url)
        if parts.scheme in ("http", "https", "ws", "wss") and parts.hostname not in LOCAL:
            handle.abort()
        else:
            handle.continue_()

    context = browser.new_context(viewport={"width": 1600, "height": 1000})
    try:
        context.route("**/*", route)
        page = context.new_page()
        page.on("pageerror", lambda error: page_errors.append(str(error)))
        page.on("console", lambda m: console_errors.append(m.text) if m.type == "error" else None)
        viser_frames: list[str] = []  # the 3D view's socket URL, once per scene message it received

        def websocket(ws: object) -> None:
            requests.append(ws.url)
            if "/viser/" in ws.url:
                ws.on("framereceived", lambda _payload: viser_frames.append(ws.url))

        page.on("websocket", websocket)
        page.goto(cluster.url)
        page.wait_for_function("() => window.upslab && upslab.welcome && upslab.framesReceived > 0",
                               timeout=30_000)
        page.wait_for_function("() => upslab.renderedSeq >= upslab.state.seq", timeout=15_000)
        for plot in PLOTS:
            assert page.locator(f"#{plot}-plot .main-svg").count() > 0, f"{plot} not drawn"
        assert page.evaluate("upslab.connection.url") == f"ws://127.0.0.1:{cluster.port}/upslab/ws"
        page.wait_for_function("() => document.querySelector('#viser-frame').getAttribute('src')")
        viewer = page.evaluate("document.querySelector('#viser-frame').src")
        assert viewer.startswith(cluster.url + "viser/s/"), viewer
        # The 3D view (a sandboxed iframe) reaches its session's instance and gets its scene.
        for _ in range(150):
            if viser_frames:
                break
            page.wait_for_timeout(100)
        assert viser_frames, "the 3D view got no scene through nginx"

        # A state of the student's own: another point and another solution.
        d = page.evaluate("upslab.welcome.presets[0].points[1].d")
        page.evaluate("(d) => upslab.connection.sendLatestNow({type: 'set_lengths', d})", d)
        page.wait_for_function("(d) => upslab.state.d && upslab.state.d[0] === d[0] "
                               "&& upslab.state.d[1] === d[1]",
                               arg=d, timeout=15_000)
        label = page.evaluate("upslab.state.solutions.at(-1).label")
        page.evaluate("(label) => upslab.connection.send({type: 'select', label})", label)
        page.wait_for_function("(label) => upslab.state.selected === label", arg=label, timeout=15_000)
        assert not console_errors and not page_errors, (console_errors, page_errors)

        cookie = "; ".join(f"{c['name']}={c['value']}" for c in context.cookies())
        assert "upslab_route=" in cookie

        def home() -> str:
            answer = httpx.get(cluster.url + "healthz", headers={"Cookie": cookie}, trust_env=False)
            return answer.json()["instance"]

        first = home()
        session = page.evaluate("upslab.session")
        cluster.instance(first).kill()

        page.wait_for_function("(old) => upslab.connection.restores >= 1 && upslab.session !== old "
                               "&& upslab.store.connection === 'connected'", arg=session, timeout=30_000)
        page.wait_for_function("() => upslab.renderedSeq >= upslab.state.seq", timeout=15_000)
        state = page.evaluate("({d: upslab.state.d, selected: upslab.state.selected})")
        assert state == {"d": d, "selected": label}, state
        assert home() != first
        # The new session's 3D view (viewer.js may add the software-WebGL settings as a query).
        page.wait_for_function("() => document.querySelector('#viser-frame').getAttribute('src')"
                               ".split('?')[0] === upslab.welcome.viser_url", timeout=15_000)
        for plot in PLOTS:
            assert page.locator(f"#{plot}-plot .main-svg").count() > 0
        assert not page_errors, page_errors
        foreign = [u for u in requests if urlsplit(u).scheme in ("http", "https", "ws", "wss")
                   and urlsplit(u).hostname not in LOCAL]
        assert not foreign, foreign
        assert any("/upslab/ws" in u for u in requests)
        assert any("/upslab/viser/s/" in u and u.startswith("ws") for u in requests)
    finally:
        context.close()
        cluster.stop()
