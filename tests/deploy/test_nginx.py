"""Scale-out for real: Debian's nginx (deploy/nginx.conf) in front of two `upslab serve` processes.

Both instances serve; a student (one cookie jar) stays on one instance for the page, /healthz, the
lab's websocket and the 3D view; different students spread over both; killing one instance
affects only its students, who reconnect through nginx to the other one and get their state back;
everything works under the sub-path /upslab/.
"""

from __future__ import annotations

import re
import secrets
import time
from collections import Counter
from pathlib import Path

import httpx
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from tests.deploy.conftest import Cluster, Student, route_for

pytestmark = pytest.mark.deploy


def test_both_instances_serve_directly_and_name_themselves(cluster: Cluster) -> None:
    for instance in cluster.instances:
        response = httpx.get(instance.url + "/healthz", trust_env=False)
        health = response.json()
        assert health == {"status": "ok", "instance": instance.name, "sessions": health["sessions"]}
        assert response.headers["x-upslab-instance"] == instance.name
        metrics = httpx.get(instance.url + "/metrics", trust_env=False)
        assert metrics.headers["content-type"].startswith("text/plain")
        assert f'upslab_instance_info{{instance="{instance.name}"}} 1' in metrics.text


def test_a_new_student_gets_a_route_cookie_and_stays_on_one_instance(cluster: Cluster) -> None:
    student = Student(cluster)  # no cookie yet: nginx makes one
    try:
        page = student.get("")
        assert page.status_code == 200 and 'data-testid="panel-p1"' in page.text
        assert "upslab_route" in student.http.cookies, page.headers
        home = page.headers["x-upslab-instance"]
        for path in ("", "healthz", "static/js/main.js", "static/js/socket.js", "static/css/upslab.css"):
            for _ in range(3):
                response = student.get(path)
                assert response.status_code == 200, path
                assert response.headers["x-upslab-instance"] == home, path
        assert student.open() == home
        frame = student.receive("frame")
        assert frame["seq"] >= 1 and len(frame["d"]) == 2
        # The 3D view: its page (the welcome's relative viser_url) and its websocket, same instance.
        viser_url = student.welcome["viser_url"]
        assert re.fullmatch(r"viser/s/[A-Za-z0-9_-]+/", viser_url), viser_url  # relative
        viewer = student.get(viser_url)
        assert viewer.status_code == 200 and viewer.headers["x-upslab-instance"] == home
        socket_url = cluster.ws_url.rsplit("/", 1)[0] + "/" + viser_url.rstrip("/")
        with connect(socket_url, additional_headers={"Cookie": student.cookie}, proxy=None,
                     open_timeout=5) as viser:
            assert viser.response.headers["x-upslab-instance"] == home
        # The other instance does not know this session: its 3D view refuses it.
        other = next(i for i in cluster.instances if i.name != home)
        assert httpx.get(f"{other.url}/{viser_url}", trust_env=False).status_code == 404
    finally:
        student.close()


def test_new_students_are_balanced_over_both_instances_and_stay(cluster: Cluster) -> None:
    """Placement is by fewest open connections (the students' websockets stay open): 24 students
    arriving one after the other split evenly, each kept on its instance by the route cookie its
    first answer gave; a cookie naming no instance counts as none."""
    students = [Student(cluster, route=secrets.token_hex(8) if k % 2 else None) for k in range(24)]
    try:
        landed = Counter()
        for student in students:
            home = student.get("").headers["x-upslab-instance"]  # the page first, as a browser does
            assert student.route == route_for(cluster, home)
            assert student.open() == home  # its websocket stays open, as in class
            assert student.where() == home and student.get("static/js/main.js").headers[
                "x-upslab-instance"] == home
            landed[home] += 1
        assert landed == {"A": 12, "B": 12}, landed
    finally:
        for student in students:
            student.close()


def test_the_page_works_under_the_sub_path(cluster: Cluster) -> None:
    bare = httpx.get(cluster.url.rstrip("/"), trust_env=False, follow_redirects=False)
    assert bare.status_code == 301 and bare.headers["location"].endswith("/upslab/")
    student = Student(cluster)
    try:
        page = student.get("")
        assert page.status_code == 200
        for panel in range(1, 9):
            assert f'data-testid="panel-p{panel}"' in page.text
        references = re.findall(r"""(?:src|href)="([^"]+)\"""", page.text)
        assert references, "the page references no files?"
        for reference in references:
            if reference.startswith("data:"):
                continue
            assert not reference.startswith("/"), f"absolute URL {reference}: breaks under a sub-path"
            response = student.get(reference)
            assert response.status_code == 200, reference
        script = student.get("static/js/main.js").text
        for target in re.findall(r"""^import .* from ["'](\.[^"']+)["'];""", script, flags=re.M):
            assert student.get("static/js/" + target.removeprefix("./")).status_code == 200, target
        assert 'socketUrl("/ws")' in script or 'socketUrl("ws")' in script
        socket_js = student.get("static/js/socket.js").text
        assert "new URL(" in socket_js and "location.href" in socket_js  # resolved against the page
        # The websocket under the sub-path: a full exchange.
        student.open()
        first = student.receive("frame")
        point = _other_point(student.welcome, first["d"])
        student.send({"type": "set_lengths", "d": point})
        assert student.frame_at(point)["d"] == point
        metrics = student.get("metrics")  # nginx allows loopback only
        assert metrics.status_code == 200 and "upslab_frames_sent_total" in metrics.text
    finally:
        student.close()


def test_killing_one_instance_moves_only_its_students_who_get_their_state_back(
        tmp_path: Path) -> None:
    cluster = Cluster(tmp_path)
    students: list[Student] = []
    try:
        routes = {name: [route_for(cluster, name)] * 3 for name in ("A", "B")}
        placed: dict[str, list[Student]] = {"A": [], "B": []}
        states: dict[int, dict] = {}
        for name, names in routes.items():
            for route in names:
                student = Student(cluster, route)
                students.append(student)
                assert student.open() == name
                first = student.receive("frame")
                point = _other_point(student.welcome, first["d"])
                student.send({"type": "set_lengths", "d": point})
                student.send({"type": "select", "label": 1})
                frame = student.frame_at(point)
                if frame["selected"] != 1:
                    frame = student.receive("frame")
                states[id(student)] = {"d": point, "selected": frame["selected"],
                                       "geometry": first["geometry"]}
                placed[name].append(student)

        started = time.monotonic()
        workers = _children(cluster.instance("A").process.pid)
        assert workers, "instance A has no compute worker processes"
        cluster.instance("A").kill()

        # B's students notice nothing: same socket, same session, frames keep coming.
        for student in placed["B"]:
            before = student.session
            point = _other_point(student.welcome, states[id(student)]["d"])
            student.send({"type": "set_lengths", "d": point})
            assert student.frame_at(point)["d"] == point
            assert student.where() == "B" and student.session == before

        # A's students lose their socket, reconnect through nginx (as socket.js does, with backoff),
        # land on B, which does not know them, and re-send their last state.
        for student in placed["A"]:
            with pytest.raises(ConnectionClosed):
                for _ in range(100):
                    student.ws.recv(timeout=10)
            lost = student.session
            landed = _reconnect(student, lost)
            assert landed == "B"
            assert student.session != lost  # a new session on B
            state = states[id(student)]
            student.send({"type": "set_geometry", "geometry": state["geometry"]})
            student.send({"type": "set_lengths", "d": state["d"]})
            student.send({"type": "select", "label": state["selected"]})
            frame = student.frame_at(state["d"])
            if frame["selected"] != state["selected"]:
                frame = student.receive("frame")
            assert frame["selected"] == state["selected"]
            assert student.where() == "B"
            assert student.get("").headers["x-upslab-instance"] == "B"
            assert student.get(student.welcome["viser_url"]).status_code == 200
        moved = time.monotonic() - started
        assert moved < 30, f"failover took {moved:.1f} s"
        # The killed server's compute workers do not live on as orphans (they watch their parent).
        deadline = time.monotonic() + 10
        while any(Path(f"/proc/{pid}").exists() for pid in workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        alive = [pid for pid in workers if Path(f"/proc/{pid}").exists()]
        assert not alive, f"worker processes {alive} outlived their killed server"
        assert httpx.get(cluster.instance("B").url + "/healthz", trust_env=False).json()["sessions"] >= 6
    finally:
        for student in students:
            student.close()
        cluster.stop()


def _reconnect(student: Student, session: str, timeout: float = 20) -> str:
    deadline, delay = time.monotonic() + timeout, 0.25
    while True:
        try:
            return student.open(session=session)
        except (OSError, ConnectionClosed, TimeoutError, AssertionError) as error:
            if time.monotonic() > deadline:
                raise AssertionError(f"no reconnect within {timeout} s: {error!r}") from error
            time.sleep(delay)
            delay = min(2.0, delay * 2)


def _other_point(welcome: dict, current: list[float]) -> list[float]:
    """A named point of the default preset (the geometry every new session starts with)."""
    for point in welcome["presets"][0]["points"]:
        if list(point["d"]) != list(current):
            return list(point["d"])
    return [current[0] * 1.01, current[1]]


def _children(pid: int) -> list[int]:
    """The processes ``pid`` started (the server's compute workers, the multiprocessing tracker)."""
    return [int(child) for task in Path(f"/proc/{pid}/task").iterdir()
            for child in (task / "children").read_text().split()]
