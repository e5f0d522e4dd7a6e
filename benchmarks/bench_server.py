"""Benchmark of the web lab's server: the work per d-update, and 30 students on a real socket.

    python benchmarks/bench_server.py [--students 30] [--rate 20] [--seconds 20] [--quick]

1. Server-side work per d-update, in process: a session dragged along a small circle around the
   paper's Fig. 2 point, each step ``apply(set_lengths)`` + ``frame`` + JSON, i.e. solve + track +
   constraint curves + polynomial graph + view models + serialization. Printed per stage, wall
   and CPU medians (on a loaded machine CPU is the steadier figure), beside the 5 ms target.
2. Load: the app (``upslab serve``, as students get it) in its own process on a loopback port
   (3D view on); N websocket students in this process, each sending ``rate`` set_lengths per
   second for ``seconds``, every request a distinct (d1, d2). Latency of a request: from its
   send until the first frame for it or for a later request of that student (a frame for a later
   state supersedes it: the flood collapsed). Then each student sends one final state and must
   receive a frame for it within 2 s (else: a dropped final state). The server's CPU (from
   /proc) and its memory per session (resident-set growth over N connected students, and over
   200 idle sessions) are printed too.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import os
import re
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from websockets.asyncio.client import ClientConnection, connect  # noqa: E402

from app import views  # noqa: E402
from app.engine import local_engine  # noqa: E402
from app.protocol import SetLengths  # noqa: E402
from app.session import Sent, Session  # noqa: E402
from kinematics import preset, solve  # noqa: E402
from kinematics.curves import constraint_curves  # noqa: E402
from kinematics.graph import polynomial_graph  # noqa: E402
from kinematics.tracking import Tracker  # noqa: E402
from tests.harness import UPSLAB, free_port  # noqa: E402

TARGET_WORK_MS = 5.0
TARGET_P95_MS = 100.0
FINAL_WAIT = 2.0
HEAD = re.compile(r'"d":\[([^,\]]+),([^\]]+)\]')
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")
PAGE = os.sysconf("SC_PAGE_SIZE")


def drag(steps: int, radius: float = 0.004, phase: float = 0.0) -> list[tuple[float, float]]:
    """A slow circle around the Fig. 2 point: the small steps of a mouse drag."""
    angles = phase + np.linspace(0, 2 * np.pi, steps, endpoint=False)
    return [(round(0.314 + radius * math.cos(a), 9), round(0.242 + radius * math.sin(a), 9)) for a in angles]


def median_ms(values: list[float]) -> float:
    return 1e3 * statistics.median(values)


def percentile_ms(values: list[float], q: float) -> float:
    return 1e3 * float(np.percentile(values, q)) if values else float("nan")


# ---- 1. work per update ------------------------------------------------------------------------------


def work_per_update(steps: int) -> None:
    geometry = preset("paper-default")
    # Two drags that share no (d1, d2) value, each without repeats (an off-axis phase: a circle through
    # angle 0 repeats d1 at -a and a), so that no stage is served from the constraint curves' cache.
    path = drag(steps, phase=0.1)
    stages: dict[str, list[float]] = {"solve": [], "track": [], "curves": [], "polynomial": []}
    tracker = Tracker(geometry)
    tracker.update(0.314, 0.242)
    for d1, d2 in path:
        t0 = time.perf_counter()
        solution = solve(geometry, d1, d2)
        t1 = time.perf_counter()
        tracker.update(d1, d2)
        t2 = time.perf_counter()
        constraint_curves(geometry, d1, d2, solution, views.CURVE_SPACING)  # as a frame computes them
        t3 = time.perf_counter()
        polynomial_graph(geometry, d1, d2, samples=views.POLYNOMIAL_SAMPLES, solution=solution)
        t4 = time.perf_counter()
        for name, seconds in zip(stages, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
            stages[name].append(seconds)

    session = Session("bench", local_engine(), trail_length=200)
    sent = Sent()
    session.frame(sent)  # the first, full frame (singular locus included)
    wall, cpu, sizes = [], [], []
    for d in drag(steps, radius=0.0035, phase=0.2):
        w0, c0 = time.perf_counter(), time.thread_time()
        session.apply(SetLengths(d=d))
        reply = session.frame(sent)
        assert reply is not None
        text = reply.text
        wall.append(time.perf_counter() - w0)
        cpu.append(time.thread_time() - c0)
        sizes.append(len(text))
    kinematics = [sum(parts) for parts in zip(*stages.values(), strict=True)]
    rest = [max(w - k, 0.0) for w, k in zip(wall, kinematics, strict=True)]
    print(f"1. server-side work per d-update ({steps} steps of a drag on paper-default)")
    for name, values in stages.items():
        print(f"   {name:<28} median {median_ms(values):7.2f} ms")
    print(f"   {'views + JSON (by difference)':<28} median {median_ms(rest):7.2f} ms")
    ratio = median_ms(wall) / TARGET_WORK_MS
    print(f"   {'whole frame, wall':<28} median {median_ms(wall):7.2f} ms  "
          f"p95 {percentile_ms(wall, 95):7.2f} ms  target {TARGET_WORK_MS:.0f} ms  ratio {ratio:.2f}")
    print(f"   {'whole frame, CPU':<28} median {median_ms(cpu):7.2f} ms")
    print(f"   frame size median {statistics.median(sizes) / 1024:.1f} KiB"
          f" (the first frame, with the singular curves and trails, is larger)")


# ---- 2. load ----------------------------------------------------------------------------------------


@dataclass
class Student:
    index: int
    socket: ClientConnection | None = None
    pending: dict[tuple[float, float], float] = field(default_factory=dict)  # request -> send time
    order: list[tuple[float, float]] = field(default_factory=list)
    latencies: list[float] = field(default_factory=list)
    answered: int = 0  # requests that got a frame of their own
    frames: int = 0
    errors: int = 0
    final_ok: bool = False
    final: tuple[float, float] | None = None
    final_seen: asyncio.Event = field(default_factory=asyncio.Event)

    def on_message(self, text: str, now: float) -> None:
        if text.startswith('{"type":"error"'):
            self.errors += 1
            return
        if not text.startswith('{"type":"frame"'):
            return
        self.frames += 1
        match = HEAD.search(text, 0, 200)
        if match is None:
            return
        d = (float(match.group(1)), float(match.group(2)))
        if d not in self.pending:
            return
        self.answered += 1
        # This frame answers its own request and supersedes every earlier one still waiting.
        position = self.order.index(d)
        for earlier in self.order[: position + 1]:
            self.latencies.append(now - self.pending.pop(earlier))
        del self.order[: position + 1]
        if d == self.final:
            self.final_ok = True
            self.final_seen.set()


async def student_run(student: Student, url: str, rate: float, seconds: float, start: float) -> None:
    ws = await connect(url, max_size=None, compression=None)
    student.socket = ws
    await ws.send(json.dumps({"type": "hello", "version": 2}))
    await ws.recv()  # welcome
    await ws.recv()  # the first frame

    async def receive() -> None:
        async for text in ws:
            student.on_message(str(text), time.perf_counter())

    receiver = asyncio.create_task(receive())
    steps = int(rate * seconds)
    path = drag(steps, radius=0.003 + 0.00002 * student.index, phase=student.index)
    await asyncio.sleep(max(0.0, start - time.perf_counter()) + student.index / (rate * 30))
    period = 1 / rate
    next_send = time.perf_counter()
    for d in path:
        student.pending[d] = time.perf_counter()
        student.order.append(d)
        await ws.send(json.dumps({"type": "set_lengths", "d": list(d)}))
        next_send += period
        await asyncio.sleep(max(0.0, next_send - time.perf_counter()))
    final = (0.3 + 0.0001 * student.index, 0.23)
    student.final = final
    student.pending[final] = time.perf_counter()
    student.order.append(final)
    await ws.send(json.dumps({"type": "set_lengths", "d": list(final)}))
    with contextlib.suppress(TimeoutError):
        await asyncio.wait_for(student.final_seen.wait(), FINAL_WAIT)
    receiver.cancel()
    await ws.close()


def family(pid: int) -> list[int]:
    """The server and its worker processes."""
    children = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        children += [int(c) for c in (task / "children").read_text().split()]
    return [pid, *(p for c in children for p in family(c))]


def proc_cpu(pid: int) -> float:
    """CPU seconds of the server and its workers (utime + stime)."""
    total = 0.0
    for member in family(pid):
        with contextlib.suppress(OSError):
            fields = Path(f"/proc/{member}/stat").read_text().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / CLOCK_TICKS
    return total


def proc_rss(pid: int) -> int:
    """Resident memory of the server and its workers."""
    total = 0
    for member in family(pid):
        with contextlib.suppress(OSError):
            total += int(Path(f"/proc/{member}/statm").read_text().split()[1]) * PAGE
    return total


async def idle_sessions(url: str, count: int) -> None:
    for _ in range(count):
        async with connect(url, max_size=None) as ws:
            await ws.send(json.dumps({"type": "hello", "version": 2}))
            await ws.recv()
            await ws.recv()


async def wait_ready(url: str, deadline: float) -> None:
    while True:
        try:
            async with connect(url, open_timeout=1):
                return
        except OSError:
            if time.monotonic() > deadline:
                raise
            await asyncio.sleep(0.2)


def load(students: int, rate: float, seconds: float) -> None:
    port = free_port()
    url = f"ws://127.0.0.1:{port}/ws"
    server = subprocess.Popen(
        [str(UPSLAB), "serve", "--host", "127.0.0.1", "--port", str(port)],
        cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}, stdout=subprocess.DEVNULL)
    try:
        asyncio.run(wait_ready(url, time.monotonic() + 60))
        asyncio.run(idle_sessions(url, 3))  # warm: imports, caches, the first singular locus
        rss_before = proc_rss(server.pid)
        crowd = [Student(i) for i in range(students)]

        async def everyone() -> float:
            start = time.perf_counter() + 1.0
            cpu0, wall0 = proc_cpu(server.pid), time.perf_counter()
            rss_peak = 0

            async def sample_rss() -> None:
                nonlocal rss_peak
                while True:
                    rss_peak = max(rss_peak, proc_rss(server.pid))
                    await asyncio.sleep(0.5)

            sampler = asyncio.create_task(sample_rss())
            await asyncio.gather(*(student_run(s, url, rate, seconds, start) for s in crowd))
            sampler.cancel()
            cpu = (proc_cpu(server.pid) - cpu0) / (time.perf_counter() - wall0)
            print(f"   server + workers CPU {100 * cpu:.0f}% of one core over the run; "
                  f"resident memory {rss_before / 2**20:.0f} MiB before, {rss_peak / 2**20:.0f} MiB peak "
                  f"({(rss_peak - rss_before) / students / 2**20:.2f} MiB per active session)")
            return cpu

        print(f"2. load: {students} students x {rate:g} updates/s x {seconds:g} s, upslab serve on loopback")
        clients0, wall0 = time.process_time(), time.perf_counter()
        cpu = asyncio.run(everyone())
        clients = (time.process_time() - clients0) / (time.perf_counter() - wall0)
        print(f"   the {students} simulated students themselves: {100 * clients:.0f}% of one core; "
              f"machine load average now {os.getloadavg()[0]:.1f}")
        latencies = [x for s in crowd for x in s.latencies]
        requests = sum(len(s.latencies) + len(s.pending) for s in crowd)
        answered = sum(s.answered for s in crowd)
        frames = sum(s.frames for s in crowd)
        errors = sum(s.errors for s in crowd)
        dropped = sum(not s.final_ok for s in crowd)
        unanswered = sum(len(s.pending) for s in crowd)
        p95 = percentile_ms(latencies, 95)
        print(f"   latency request -> frame: median {percentile_ms(latencies, 50):.0f} ms, "
              f"p95 {p95:.0f} ms (target {TARGET_P95_MS:.0f} ms, ratio {p95 / TARGET_P95_MS:.2f}), "
              f"max {percentile_ms(latencies, 100):.0f} ms")
        print(f"   requests {requests}, frames {frames} ({frames / max(requests, 1):.0%}; "
              f"{answered} for their own request, the rest superseded), never answered {unanswered}")
        print(f"   errors {errors}, dropped final states {dropped} of {students}")
        print(f"   CPU per active session {100 * cpu / students:.1f}% of a core")
        rss = proc_rss(server.pid)
        asyncio.run(idle_sessions(url, 200))
        grown = proc_rss(server.pid) - rss
        print(f"   200 idle sessions: {grown / 2**20:.1f} MiB resident growth, "
              f"{grown / 200 / 1024:.0f} KiB each")
    finally:
        server.terminate()
        try:
            server.wait(10)
        except subprocess.TimeoutExpired:
            server.kill()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--students", type=int, default=30)
    parser.add_argument("--rate", type=float, default=20.0)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--quick", action="store_true", help="5 students for 3 s, 60 steps")
    args = parser.parse_args()
    if args.quick:
        args.students, args.seconds, args.steps = 5, 3.0, 60
    print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}")
    work_per_update(args.steps)
    load(args.students, args.rate, args.seconds)


if __name__ == "__main__":
    main()
