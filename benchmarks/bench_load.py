"""Load test of the lab as deployed: one `upslab serve`, and nginx in front of two of them.

    python benchmarks/bench_load.py [--students 60] [--rate 20] [--duration 60] [--draggers 10]
                                    [--idle 200] [--quick] [--no-compression]

Two scenarios in one run, one table at the end:

A. one real ``upslab serve --port N`` (a subprocess with its default settings: compute processes,
   3D view on), students connecting to it directly;
B. Debian's nginx with ``deploy/nginx.conf`` (ports substituted, loopback only, temp files in a
   temporary folder, as tests/deploy/conftest.py does) in front of two ``upslab serve`` instances,
   each with the cores divided between them as worker processes (``shared_host_processes``) and,
   with one worker process each, ``UPSLAB_POINTS_IN_PROCESS`` (as docs/deployment.md sizes them);
   each student first GETs the page through nginx, which gives it its own route cookie, and opens
   the websocket through nginx with that cookie (sticky: the cookie names its instance).

In each scenario:

1. memory per idle session: ``--idle`` sessions (200) that only say hello (welcome + first frame)
   are held open at once; resident memory (RSS) of the app's process tree (server, compute worker
   processes) before and with them, divided by their number; then they disconnect. Done first, on
   the freshly warmed server, so that the freed memory of the load run cannot hide this growth.
2. load: ``--students`` websocket students (asyncio, the ``websockets`` client, permessage-deflate
   like a browser unless ``--no-compression``), each sending ``--rate`` updates per second for
   ``--duration`` seconds on a fixed schedule. ``students - draggers`` *movers* send set_lengths
   along a slowly widening Lissajous path around the Fig. 2 point (0.314, 0.242) (every d distinct);
   ``--draggers`` drag the design parameter a2[1] between -0.12 and -0.08 with set_geometry (the
   full geometry; every value distinct, so the singular curves are recomputed every time).
   Latency of an update: from its send until the first frame that reflects it or a later update
   of the same student (frames collapse, latest wins): ``d`` for movers, ``geometry.a2[1]`` for
   draggers. Errors: ``error`` messages, and disconnects the student did not ask for (or failed
   connects). Then each student sends one final update and waits up to 5 s for its frame.
   Server CPU: utime + stime from /proc of the app's process tree(s) (and nginx's, apart) over the
   load phase, in % of one core. RSS per session: (RSS with all students connected, before they
   send, and the peak during the run) minus RSS before they connect, divided by the number of
   students.

The run starts once the machine has been at least 85% idle for 2 s (at most 90 s of waiting), and
prints a machine-speed figure before and after (``reference_frames``). Everything runs on this
machine: the students compete with the servers for the same cores (their own CPU and how late
their sends fell behind schedule are printed, see the table's notes).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from http.cookiejar import CookieJar, DefaultCookiePolicy
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import ConnectionClosed

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.harness import UPSLAB, free_port, nginx_config, wait_http, wait_until_quiet  # noqa: E402

NGINX_CONF = ROOT / "deploy" / "nginx.conf"
PREFIX = "/upslab"

TARGET_P95_MS = 150.0
TARGET_IDLE_MIB = 2.0
FINAL_WAIT = 5.0
CENTRE = (0.314, 0.242)
A2Y_RANGE = (-0.12, -0.08)

HEAD_D = re.compile(rb'"d":\[([^,\]]+),([^\]]+)\]')
HEAD_A2 = re.compile(rb'"a2":\[[^,\]]+,([^,\]]+),')
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")
PAGE = os.sysconf("SC_PAGE_SIZE")
MiB = 2**20


# ---- processes: the tree of a pid, its CPU seconds and resident memory (from /proc) ------------------


def family(pid: int) -> list[int]:
    """``pid`` and all its descendants (the server's compute worker processes, nginx's workers)."""
    members, todo = [], [pid]
    while todo:
        member = todo.pop()
        members.append(member)
        with contextlib.suppress(OSError):
            for task in Path(f"/proc/{member}/task").iterdir():
                with contextlib.suppress(OSError):
                    todo += [int(c) for c in (task / "children").read_text().split()]
    return members


def tree_cpu(pids: list[int]) -> float:
    total = 0.0
    for member in (m for pid in pids for m in family(pid)):
        with contextlib.suppress(OSError, IndexError, ValueError):
            fields = Path(f"/proc/{member}/stat").read_text().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / CLOCK_TICKS
    return total


def own_cpu(pids: list[int]) -> float:
    """CPU seconds of the processes themselves (all their threads), not of their children."""
    total = 0.0
    for pid in pids:
        with contextlib.suppress(OSError, IndexError, ValueError):
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / CLOCK_TICKS
    return total


def machine_cpu() -> tuple[float, float]:
    """(busy, total) CPU seconds of the whole machine, all cores (/proc/stat)."""
    ticks = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:9]]
    idle = ticks[3] + ticks[4]
    return (sum(ticks) - idle) / CLOCK_TICKS, sum(ticks) / CLOCK_TICKS


def no_cookies() -> httpx.AsyncClient:
    """An HTTP client that keeps no cookies: each GET is a new student's first, nginx gives a new route."""
    return httpx.AsyncClient(
        trust_env=False, timeout=30, cookies=CookieJar(DefaultCookiePolicy(allowed_domains=[]))
    )


def tree_rss(pids: list[int]) -> int:
    total = 0
    for member in (m for pid in pids for m in family(pid)):
        with contextlib.suppress(OSError, IndexError, ValueError):
            total += int(Path(f"/proc/{member}/statm").read_text().split()[1]) * PAGE
    return total


def stop(process: subprocess.Popen[bytes], sig: int = signal.SIGTERM) -> None:
    if process.poll() is None:
        process.send_signal(sig)
        try:
            process.wait(15)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(10)


def start_instance(name: str, port: int, tmp: Path, compute_processes: int | None,
                   points_in_process: bool = False) -> subprocess.Popen[bytes]:
    env = {**os.environ, "UPSLAB_INSTANCE_ID": name, "UPSLAB_LOG_LEVEL": "warning", "PYTHONUNBUFFERED": "1"}
    env.pop("UPSLAB_PORT", None)
    if compute_processes is not None:
        env["UPSLAB_COMPUTE_PROCESSES"] = str(compute_processes)
    if points_in_process:
        env.setdefault("UPSLAB_POINTS_IN_PROCESS", "true")
    log = tmp / f"instance-{name}.log"
    with log.open("wb") as out:
        return subprocess.Popen(
            [str(UPSLAB), "serve", "--host", "127.0.0.1", "--port", str(port)],
            cwd=tmp,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
        )


@dataclass
class Deployment:
    """What the students connect to, and whose processes are measured."""

    name: str
    http_url: str  # a GET here first (through nginx: gives the route cookie); "" for none
    ws_url: str
    app_pids: list[int]
    proxy_pids: list[int] = field(default_factory=list)
    processes: list[subprocess.Popen[bytes]] = field(default_factory=list)
    describe: str = ""

    def close(self) -> None:
        # nginx first (graceful), then the instances (SIGTERM: graceful shutdown, status 0)
        for process in self.processes:
            stop(process, signal.SIGQUIT if process.args[0].endswith("nginx") else signal.SIGTERM)


def single(tmp: Path, compute_processes: int | None) -> Deployment:
    port = free_port()
    process = start_instance("A", port, tmp, compute_processes)
    deployment = Deployment(
        "A", "", f"ws://127.0.0.1:{port}/ws", [process.pid], processes=[process], describe="1 x upslab serve"
    )
    try:
        wait_http(f"http://127.0.0.1:{port}/healthz", process, logs=(tmp / "instance-A.log",), timeout=90)
    except BaseException:
        deployment.close()
        raise
    return deployment


def behind_nginx(tmp: Path, compute_processes: int) -> Deployment:
    nginx = shutil.which("nginx") or "/usr/sbin/nginx"
    if not os.access(nginx, os.X_OK):
        raise RuntimeError("nginx is missing (apt-get install -y nginx)")
    ports = [free_port(), free_port()]
    # One worker process each: moves in the instance's own process (docs/deployment.md).
    local = compute_processes == 1
    instances = [start_instance(name, port, tmp, compute_processes, local)
                 for name, port in zip("AB", ports, strict=True)]
    listen = free_port()
    conf = tmp / "nginx.conf"
    conf.write_text(nginx_config(NGINX_CONF.read_text(), ports, listen, tmp))
    (tmp / "logs").mkdir(exist_ok=True)
    globals_ = f"daemon off; pid {tmp / 'nginx.pid'}; error_log {tmp / 'error.log'};"
    with (tmp / "nginx.out").open("wb") as out:
        proxy = subprocess.Popen(
            [nginx, "-p", str(tmp), "-c", str(conf), "-e", str(tmp / "error.log"), "-g", globals_],
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    deployment = Deployment(
        "B",
        f"http://127.0.0.1:{listen}{PREFIX}/",
        f"ws://127.0.0.1:{listen}{PREFIX}/ws",
        [p.pid for p in instances],
        [proxy.pid],
        [proxy, *instances],
        describe=f"nginx + 2 x serve ({compute_processes} proc.{', pts local' if local else ''})",
    )
    try:
        for name, process, port in zip("AB", instances, ports, strict=True):
            log = tmp / f"instance-{name}.log"
            wait_http(f"http://127.0.0.1:{port}/healthz", process, logs=(log,), timeout=90)
        wait_http(f"{deployment.http_url}healthz", proxy, logs=(tmp / "nginx.out",), timeout=90)
    except BaseException:
        deployment.close()
        raise
    return deployment


# ---- students ----------------------------------------------------------------------------------------


@dataclass
class Student:
    index: int
    dragger: bool
    sent_at: list[float] = field(default_factory=list)  # per update (by sequence number): send time
    seq_of: dict[Any, int] = field(default_factory=dict)  # the update's key (d, or a2[1]) -> latest seq
    answered_upto: int = -1
    latencies: list[float] = field(default_factory=list)
    lag: list[float] = field(default_factory=list)  # how late each send was against its schedule
    frames: int = 0
    errors: int = 0
    disconnects: int = 0
    closing: bool = False
    instance: str = "?"
    final_seq: int = -1
    final_ok: bool = False
    final_seen: asyncio.Event = field(default_factory=asyncio.Event)
    geometry: dict[str, Any] | None = None

    def record(self, key: Any) -> None:
        self.seq_of[key] = len(self.sent_at)
        self.sent_at.append(time.perf_counter())

    def on_message(self, data: bytes, now: float) -> None:
        if data.startswith(b'{"type":"error"'):
            self.errors += 1
            return
        if not data.startswith(b'{"type":"frame"'):
            return
        self.frames += 1
        if self.dragger:
            match = HEAD_A2.search(data, 0, 2000)
            key: Any = float(match.group(1)) if match else None
        else:
            match = HEAD_D.search(data, 0, 200)
            key = (float(match.group(1)), float(match.group(2))) if match else None
        seq = self.seq_of.get(key)
        if seq is None or seq <= self.answered_upto:
            return  # a frame for a state already superseded by an answered one (or no such key)
        for earlier in range(self.answered_upto + 1, seq + 1):
            self.latencies.append(now - self.sent_at[earlier])
        self.answered_upto = seq
        if seq >= self.final_seq >= 0:
            self.final_ok = True
            self.final_seen.set()

    @property
    def unanswered(self) -> int:
        return len(self.sent_at) - 1 - self.answered_upto


def mover_path(index: int, steps: int, rate: float) -> list[tuple[float, float]]:
    """A smooth, slowly widening Lissajous curve around the Fig. 2 point; every point distinct."""
    t = np.arange(steps) / rate
    radius = 0.002 + 0.0001 * (index % 10) + 2e-6 * t
    w1, w2 = 2 * math.pi / (8 + index % 5), 2 * math.pi / (11 + index % 7)
    d1 = CENTRE[0] + radius * np.cos(w1 * t + index)
    d2 = CENTRE[1] + 0.8 * radius * np.sin(w2 * t + 2 * index)
    return [(round(float(a), 9), round(float(b), 9)) for a, b in zip(d1, d2, strict=True)]


def dragger_path(index: int, steps: int, rate: float) -> list[float]:
    """a2[1] swept smoothly between -0.12 and -0.08 (a period of 6-9 s); every value distinct."""
    t = np.arange(steps) / rate
    low, high = A2Y_RANGE
    mid, half = (low + high) / 2, (high - low) / 2 * 0.999
    y = mid + half * np.sin(2 * math.pi * t / (6 + index % 4) + index) + 1e-9 * np.arange(steps)
    return [round(float(v), 10) for v in y]


async def open_socket(
    deployment: Deployment, http: httpx.AsyncClient | None, compression: str | None
) -> tuple[ClientConnection, str]:
    headers = {}
    if deployment.http_url:
        assert http is not None
        page = await http.get(deployment.http_url)
        page.raise_for_status()
        route = next(
            (
                c.split(";", 1)[0].split("=", 1)[1]
                for c in page.headers.get_list("set-cookie")
                if c.startswith("upslab_route=")
            ),
            None,
        )
        if not route:
            raise RuntimeError(f"nginx gave no route cookie: {page.headers}")
        headers["Cookie"] = f"upslab_route={route}"
    ws = await connect(
        deployment.ws_url,
        additional_headers=headers,
        compression=compression,
        max_size=None,
        proxy=None,
        open_timeout=30,
        ping_interval=None,
        close_timeout=5,
    )
    instance = ws.response.headers.get("x-upslab-instance", "?")
    return ws, instance


async def hello(ws: ClientConnection) -> dict[str, Any]:
    await ws.send(json.dumps({"type": "hello", "version": 2}))
    welcome = json.loads(await ws.recv())
    if welcome.get("type") != "welcome":
        raise RuntimeError(f"no welcome: {welcome}")
    first = json.loads(await ws.recv())
    if first.get("type") != "frame":
        raise RuntimeError(f"no first frame: {str(first)[:200]}")
    return first


async def student_run(
    student: Student,
    deployment: Deployment,
    http: httpx.AsyncClient | None,
    compression: str | None,
    rate: float,
    duration: float,
    connected: asyncio.Barrier,
    start: list[float],
    count: int,
) -> None:
    ws = None
    try:
        ws, student.instance = await open_socket(deployment, http, compression)
        first = await hello(ws)
        student.geometry = first["geometry"]
    except Exception:
        student.disconnects += 1  # a failed connect counts as a disconnect
        await connected.wait()
        return
    receiver: asyncio.Task[None] | None = None

    async def receive() -> None:
        try:
            while True:
                data = await ws.recv(decode=False)
                student.on_message(data if isinstance(data, bytes) else data.encode(), time.perf_counter())
        except ConnectionClosed:
            if not student.closing:
                student.disconnects += 1

    try:
        receiver = asyncio.create_task(receive())
        await connected.wait()  # everyone has connected and got their first frame
        steps = int(rate * duration)
        period = 1 / rate
        geometry = student.geometry

        def message(step: int, value: Any) -> str:
            if student.dragger:
                geometry["a2"][1] = value
                return json.dumps({"type": "set_geometry", "geometry": geometry})
            return json.dumps({"type": "set_lengths", "d": list(value)})

        path: list[Any] = (
            dragger_path(student.index, steps, rate)
            if student.dragger
            else mover_path(student.index, steps, rate)
        )
        # spread the students' sends over one period
        next_send = start[0] + period * student.index / max(1, count)
        for step, value in enumerate(path):
            await asyncio.sleep(max(0.0, next_send - time.perf_counter()))
            if receiver.done():
                break
            student.lag.append(max(0.0, time.perf_counter() - next_send))
            text = message(step, value)
            student.record(value)
            await ws.send(text)
            next_send += period
        if not receiver.done():
            final: Any = (
                -0.1 + 1e-7 * (student.index + 1) if student.dragger else (0.3 + 0.0001 * student.index, 0.23)
            )
            text = message(steps, final)
            student.final_seq = len(student.sent_at)
            student.record(final)
            await ws.send(text)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(student.final_seen.wait(), FINAL_WAIT)
    except ConnectionClosed:
        if not student.closing:
            student.disconnects += 1
    finally:
        student.closing = True
        if receiver is not None:
            receiver.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await receiver
        with contextlib.suppress(Exception):
            await ws.close()


# ---- one scenario --------------------------------------------------------------------------------------


@dataclass
class Result:
    name: str
    describe: str
    students: list[Student] = field(default_factory=list)
    landed: dict[str, int] = field(default_factory=dict)
    app_cpu: float = float("nan")  # % of one core
    main_cpu: float = float("nan")  # of it: the server process(es) themselves (event loop, threads)
    machine_cpu: float = float("nan")  # the whole machine, % of one core
    proxy_cpu: float = float("nan")
    client_cpu: float = float("nan")
    rss_before: int = 0
    rss_connected: int = 0
    rss_peak: int = 0
    idle_count: int = 0
    idle_bytes: float = float("nan")
    idle_failed: int = 0
    load: tuple[float, float, float] = (0.0, 0.0, 0.0)
    seconds: float = 0.0


async def warm(deployment: Deployment, compression: str | None) -> None:
    """Imports, caches and the compute workers, with a few sessions doing one of each update."""
    async with no_cookies() as http:

        async def one(i: int) -> None:
            ws, _ = await open_socket(deployment, http if deployment.http_url else None, compression)
            try:
                first = await hello(ws)
                geometry = first["geometry"]
                geometry["a2"][1] = -0.1 + 0.001 * (i + 1)
                await ws.send(json.dumps({"type": "set_lengths", "d": [0.314, 0.243 + 0.0001 * i]}))
                await ws.send(json.dumps({"type": "set_geometry", "geometry": geometry}))
                wanted = f'"a2":[{geometry["a2"][0]},{geometry["a2"][1]},'.encode()
                async with asyncio.timeout(60):  # the two updates may collapse into one frame
                    while wanted not in (await ws.recv(decode=False))[:2000]:
                        pass
            finally:
                await ws.close()

        await asyncio.gather(*(one(i) for i in range(8)))


async def idle_sessions(deployment: Deployment, count: int, compression: str | None, result: Result) -> None:
    pids = deployment.app_pids
    await asyncio.sleep(1.0)
    before = tree_rss(pids)
    sockets: list[ClientConnection] = []
    gate = asyncio.Semaphore(20)
    async with no_cookies() as http:

        async def one() -> None:
            async with gate:
                try:
                    ws, _ = await open_socket(deployment, http if deployment.http_url else None, compression)
                    sockets.append(ws)
                    await hello(ws)
                except Exception:
                    result.idle_failed += 1

        await asyncio.gather(*(one() for _ in range(count)))
    await asyncio.sleep(1.0)
    with_them = tree_rss(pids)
    result.idle_count = count - result.idle_failed
    result.idle_bytes = (with_them - before) / max(1, result.idle_count)
    await asyncio.gather(*(ws.close() for ws in sockets), return_exceptions=True)


async def crowd_run(
    deployment: Deployment, args: argparse.Namespace, compression: str | None, result: Result
) -> None:
    crowd = [Student(i, dragger=i >= args.students - args.draggers) for i in range(args.students)]
    result.students = crowd
    await asyncio.sleep(1.0)
    result.rss_before = tree_rss(deployment.app_pids)
    start = [0.0]
    all_pids = deployment.app_pids
    proxy = deployment.proxy_pids
    marks: dict[str, float] = {}

    async def go() -> None:  # run once, when every student has connected
        await asyncio.sleep(0.5)
        result.rss_connected = tree_rss(all_pids)
        marks["cpu0"], marks["proxy0"] = tree_cpu(all_pids), tree_cpu(proxy) if proxy else 0.0
        marks["main0"], (marks["machine0"], marks["total0"]) = own_cpu(all_pids), machine_cpu()
        marks["client0"], marks["wall0"] = time.process_time(), time.perf_counter()
        start[0] = time.perf_counter() + 0.2

    barrier = asyncio.Barrier(len(crowd) + 1)
    peak = 0
    done = asyncio.Event()

    async def sampler() -> None:
        nonlocal peak
        while not done.is_set():
            peak = max(peak, tree_rss(all_pids))
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(done.wait(), 1.0)

    async def conductor() -> None:
        await asyncio.sleep(0)  # let the students start connecting
        # wait until all students are at the barrier (the conductor is its last party)
        while barrier.n_waiting < len(crowd):
            await asyncio.sleep(0.05)
        await go()
        sampling.append(asyncio.create_task(sampler()))
        await barrier.wait()
        await asyncio.sleep(max(0.0, start[0] - time.perf_counter()) + args.duration)
        # the load phase is over: CPU over it (the final updates and their wait are not included)
        wall = time.perf_counter() - marks["wall0"]
        result.app_cpu = 100 * (tree_cpu(all_pids) - marks["cpu0"]) / wall
        result.main_cpu = 100 * (own_cpu(all_pids) - marks["main0"]) / wall
        busy, total = machine_cpu()
        result.machine_cpu = (
            100 * (os.cpu_count() or 1) * (busy - marks["machine0"]) / (total - marks["total0"])
        )
        if proxy:
            result.proxy_cpu = 100 * (tree_cpu(proxy) - marks["proxy0"]) / wall
        result.client_cpu = 100 * (time.process_time() - marks["client0"]) / wall
        result.seconds = wall

    sampling: list[asyncio.Task[None]] = []
    async with no_cookies() as http:
        await asyncio.gather(
            conductor(),
            *(
                student_run(
                    s,
                    deployment,
                    http if deployment.http_url else None,
                    compression,
                    args.rate,
                    args.duration,
                    barrier,
                    start,
                    len(crowd),
                )
                for s in crowd
            ),
        )
    done.set()
    for task in sampling:
        await task
    result.rss_peak = max(peak, result.rss_connected)
    for s in crowd:
        result.landed[s.instance] = result.landed.get(s.instance, 0) + 1


def shared_host_processes(instances: int) -> int:
    """Worker processes per instance when ``instances`` share this machine, as docs/deployment.md
    sizes them: the cores divided among the instances (the app's default, every core in every
    instance, runs more busy processes than cores: 3.56-3.83 against 2.91-3.44 ms CPU per frame,
    two instances on two cores, alternating 30 s runs)."""
    return max(1, (os.cpu_count() or 1) // instances)


def scenario(name: str, args: argparse.Namespace) -> Result:
    compression = None if args.no_compression else "deflate"
    with tempfile.TemporaryDirectory(prefix=f"bench-load-{name}-") as folder:
        tmp = Path(folder)
        shared = shared_host_processes(2) if args.compute_processes is None else args.compute_processes
        deployment = single(tmp, args.compute_processes) if name == "A" else behind_nginx(tmp, shared)
        result = Result(name, deployment.describe)
        try:
            print(f"[{name}] {deployment.describe}: warming up", flush=True)
            asyncio.run(warm(deployment, compression))
            print(f"[{name}] {args.idle} idle sessions", flush=True)
            asyncio.run(idle_sessions(deployment, args.idle, compression, result))
            print(f"[{name}] {args.students} students x {args.rate:g}/s x {args.duration:g} s", flush=True)
            asyncio.run(crowd_run(deployment, args, compression, result))
            result.load = os.getloadavg()
            for process in deployment.processes:
                if process.poll() is not None:
                    print(f"[{name}] a server process exited during the run: {process.args}")
        finally:
            deployment.close()
    return result


# ---- the table ------------------------------------------------------------------------------------------


def pct(values: list[float], q: float) -> float:
    return 1e3 * float(np.percentile(values, q)) if values else float("nan")


def triple(values: list[float]) -> str:
    return "/".join(f"{pct(values, q):.0f}" for q in (50, 95, 99))


def report(results: list[Result], args: argparse.Namespace, load0: tuple[float, float, float],
           speed: list[tuple[float, float]]) -> None:
    def row(label: str, cells: list[str], target: str = "") -> None:
        print(f"{label:<38}" + "".join(f"{c:>32}" for c in cells) + f"  {target}")

    print()
    print(
        f"bench_load: {args.students} students"
        f" ({args.students - args.draggers} move d, {args.draggers} drag a2[1])"
        f" x {args.rate:g} updates/s x {args.duration:g} s; {os.cpu_count()} cores; "
        f"compression {'off' if args.no_compression else 'deflate'}"
    )
    row("", [f"{r.name}: {r.describe}" for r in results], "target")
    lat_all = [[x for s in r.students for x in s.latencies] for r in results]
    lat_drag = [[x for s in r.students if s.dragger for x in s.latencies] for r in results]
    lat_move = [[x for s in r.students if not s.dragger for x in s.latencies] for r in results]
    row("latency p50/p95/p99 all (ms)", [triple(v) for v in lat_all], f"p95 <= {TARGET_P95_MS:.0f}")
    row("  movers (ms)", [triple(v) for v in lat_move], f"p95 <= {TARGET_P95_MS:.0f}")
    row("  draggers (ms)", [triple(v) for v in lat_drag], f"p95 <= {TARGET_P95_MS:.0f}")
    row("  max (ms)", [f"{pct(v, 100):.0f}" for v in lat_all])
    row(
        "updates sent / frames received",
        [f"{sum(len(s.sent_at) for s in r.students)} / {sum(s.frames for s in r.students)}" for r in results],
    )
    row(
        "  frames/s movers, draggers (per stud.)",
        [
            f"{frames_per_student(r, dragger=False, count=args.students - args.draggers):.1f}, "
            f"{frames_per_student(r, dragger=True, count=args.draggers):.1f}"
            for r in results
        ],
    )
    row(
        "errors: error msgs / disconnects",
        [f"{sum(s.errors for s in r.students)} / {sum(s.disconnects for s in r.students)}" for r in results],
        "0 / 0",
    )
    row(
        "final state arrived (<= 5 s)",
        [f"{sum(s.final_ok for s in r.students)} of {len(r.students)}" for r in results],
        f"all {args.students}",
    )
    row("students per instance", [" ".join(f"{k}:{v}" for k, v in sorted(r.landed.items())) for r in results])
    row(
        "server CPU, app tree (% of 1 core)",
        [f"{r.app_cpu:.0f}" for r in results],
        f"of {100 * (os.cpu_count() or 1)}",
    )
    row("  of it server process(es) only", [f"{r.main_cpu:.0f}" for r in results], "<= 100 each (GIL)")
    row(
        "  nginx (% of 1 core)", [("-" if math.isnan(r.proxy_cpu) else f"{r.proxy_cpu:.0f}") for r in results]
    )
    row("  per active student (% of 1 core)", [f"{r.app_cpu / max(1, len(r.students)):.1f}" for r in results])
    row(
        "  per frame sent (ms of CPU)",
        [f"{r.app_cpu * r.seconds * 10 / max(1, sum(s.frames for s in r.students)):.2f}" for r in results],
    )
    row("students' client CPU (% of 1 core)", [f"{r.client_cpu:.0f}" for r in results])
    row(
        "machine busy / of it not ours (% 1 core)",
        [
            f"{r.machine_cpu:.0f} / {outside_cpu(r):.0f}"
            for r in results
        ],
        f"of {100 * (os.cpu_count() or 1)}",
    )
    row(
        "  send lag behind schedule p95 (ms)",
        [f"{pct([x for s in r.students for x in s.lag], 95):.0f}" for r in results],
    )
    row(
        "RSS before / connected / peak (MiB)",
        [f"{r.rss_before / MiB:.0f}/{r.rss_connected / MiB:.0f}/{r.rss_peak / MiB:.0f}" for r in results],
    )
    row(
        "RSS per active session conn./peak (MiB)",
        [
            f"{(r.rss_connected - r.rss_before) / max(1, len(r.students)) / MiB:.2f}/"
            f"{(r.rss_peak - r.rss_before) / max(1, len(r.students)) / MiB:.2f}"
            for r in results
        ],
    )
    row(
        f"RSS per idle session (MiB, {args.idle} open)",
        [
            f"{r.idle_bytes / MiB:.2f}" + (f" ({r.idle_failed} failed)" if r.idle_failed else "")
            for r in results
        ],
        f"<= {TARGET_IDLE_MIB:.0f}",
    )
    row("load average 1/5/15 min after", [" ".join(f"{x:.1f}" for x in r.load) for r in results])
    print(
        f"load average before the run: {' '.join(f'{x:.1f}' for x in load0)}; "
        f"now: {' '.join(f'{x:.1f}' for x in os.getloadavg())}"
    )
    (mover0, dragger0), (mover1, dragger1) = speed
    print(
        f"machine speed (one frame computed in this process, median CPU): mover {mover0:.2f} ms, "
        f"dragger {dragger0:.2f} ms before the run; {mover1:.2f} / {dragger1:.2f} ms after"
    )
    verdicts = []
    for r, values in zip(results, lat_all, strict=True):
        errors = sum(s.errors + s.disconnects for s in r.students)
        finals = sum(s.final_ok for s in r.students)
        ok = (
            pct(values, 95) <= TARGET_P95_MS,
            errors == 0 and finals == len(r.students),
            r.idle_bytes / MiB <= TARGET_IDLE_MIB,
        )
        verdicts.append(
            f"{r.name}: p95 {'ok' if ok[0] else 'MISSED'}, errors/finals "
            f"{'ok' if ok[1] else 'MISSED'}, idle memory {'ok' if ok[2] else 'MISSED'}"
        )
    print("; ".join(verdicts))


def reference_frames() -> tuple[float, float]:
    """This machine's speed now: the median CPU ms of a mover's and a dragger's frame computed in
    this process (``app.engine.local_engine``: solve, track, views, JSON, the singular locus for
    each new geometry). The same code takes up to ~1.5x longer when this shared machine is slow, and
    the load figures move with it: runs are comparable beside this figure."""
    import dataclasses
    import statistics

    from app.engine import local_engine
    from app.protocol import SetGeometry, SetLengths
    from app.session import Sent, Session
    from app.views import geometry_model
    from kinematics import preset

    session, sent = Session("reference", local_engine(), trail_length=200), Sent()
    session.frame(sent)
    base = preset("paper-default")

    def cpu_ms(message: Any) -> float:
        start = time.process_time()
        session.apply(message)
        session.frame(sent)
        return (time.process_time() - start) * 1e3

    movers = [cpu_ms(SetLengths(d=(0.314 + 0.004 * math.cos(k / 20), 0.242 + 0.004 * math.sin(k / 20))))
              for k in range(150)]
    draggers = [cpu_ms(SetGeometry(geometry=geometry_model(dataclasses.replace(
        base, a2=(base.a2[0], -0.12 + 0.04 * k / 30, base.a2[2]))))) for k in range(30)]
    return statistics.median(movers), statistics.median(draggers)


def frames_per_student(result: Result, dragger: bool, count: int) -> float:
    frames = sum(s.frames for s in result.students if s.dragger == dragger)
    return frames / max(1, result.seconds * max(1, count))


def outside_cpu(result: Result) -> float:
    """Machine CPU not spent by the app tree, nginx or the simulated students."""
    proxy = 0 if math.isnan(result.proxy_cpu) else result.proxy_cpu
    return max(0.0, result.machine_cpu - result.app_cpu - proxy - result.client_cpu)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--students", type=int, default=60)
    parser.add_argument("--rate", type=float, default=20.0, help="updates per second per student")
    parser.add_argument("--duration", type=float, default=60.0, help="seconds of updates")
    parser.add_argument("--draggers", type=int, default=10, help="students dragging a2[1] (set_geometry)")
    parser.add_argument("--idle", type=int, default=200, help="idle sessions for the memory figure")
    parser.add_argument(
        "--compute-processes",
        type=int,
        default=None,
        help="UPSLAB_COMPUTE_PROCESSES per instance (default: the app's own in A; in B the cores "
        "divided between the two instances, as docs/deployment.md sizes instances sharing a host)",
    )
    parser.add_argument("--no-compression", action="store_true", help="no permessage-deflate")
    parser.add_argument("--only", choices=("A", "B"), help="run one scenario only")
    parser.add_argument(
        "--quick", action="store_true", help="smoke run: 6 students (1 dragger), 4 s, 20 idle"
    )
    args = parser.parse_args()
    if args.quick:
        args.students, args.draggers, args.duration, args.idle = 6, 1, 4.0, 20
    args.draggers = max(0, min(args.draggers, args.students))
    waited, idle = wait_until_quiet()
    print(f"the run starts after {waited:.0f} s of waiting for a quiet machine ({100 * idle:.0f}% idle)")
    load0 = os.getloadavg()
    speed = [reference_frames()]
    results = [scenario(name, args) for name in ("A", "B") if args.only in (None, name)]
    speed.append(reference_frames())
    report(results, args, load0, speed)


if __name__ == "__main__":
    main()
