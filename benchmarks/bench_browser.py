"""Benchmark of the lab page in a real browser: input -> every panel on screen, beside the floor.

    python benchmarks/bench_browser.py [--updates 100] [--drag-seconds 3] [--slider-seconds 5]
                                       [--no-3d-check] [--dump FILE] [--chromium-flag FLAG] [--quick]

The real app (``upslab serve``: what students get) runs on a free loopback port (3D view on) and
Debian's Chromium (headless, software WebGL, the launch flags of tests/browser/conftest.py) opens
it through Playwright. The page is instrumented from outside (nothing in static/js is changed):
``Plotly.react``, ``upslab.store._render``, ``upslab.connection._receive`` / ``_write`` are
wrapped to timestamp each step with ``performance.timeOrigin + performance.now()``; the viser
iframe gets an init script that timestamps each message its websocket worker passes to the page
and posts the records to the lab page (the iframe runs in a process of its own; that clock is
one clock across the browser's processes). "On screen" is the first animation frame after the
drawing finished: for the plots, the rAF after ``store._render``'s panels (Plotly's promises)
settled; for the 3D view, the rAF in the iframe after the first frame viser drew after the scene
message (its render loop's animation frame callback; frames the page holds back do not count),
i.e. that frame was painted.

0. The server alone: set_lengths / set_geometry -> frame over a raw websocket (no browser).
1. d1 slider -> every panel updated: the plots a new (d1, d2) changes (p4, p5, p7, p8) redrawn,
   p2's magenta square moved (an element over the plot: p2's curves stay) and the 3D pose, one
   update at a time (``input`` event on #slider-d1, a new value each time): median and p95 over
   ``--updates``. Beside it, the renderer's floor in the same run: /static/bench/floor.html (its
   own browser context), a bare page with the same plotly.js, replays the exact (data, layout,
   config) the lab's panels passed to Plotly.react into plots of the same size; blocks of 10
   lab updates and their replay alternate, so both see the same load. Target: p95 <= floor p95
   + 20 ms. Diagnostic: the same updates with the 3D iframe ``display: none``.
2. Drag of the magenta square (real mouse events through CDP, sent at 60 Hz without waiting for
   the page) for ``--drag-seconds``, then stop (button held): last pointer event -> the final
   state on screen (target <= 150 ms): the first ``store._render`` of that d after which every
   panel has drawn it (``store.renderedSeq`` reached its seq), on screen; the page's frame rate
   and the rate of states on screen. The final geometry of part 3 is waited for the same way.
3. Drag of the a2 y slider the same way for ``--slider-seconds``: distinct singular-curve
   redraws of p2 per second (target >= 10/s), and the chain input -> message -> frame -> redraw
   that explains the figure. Diagnostic: parts 2 and 3 again with the 3D iframe hidden.

The run starts once the machine has been at least 85% idle for 2 s (at most 90 s of waiting):
right after another benchmark, it would measure that one's aftermath. The machine's load average
is printed with the figures (other jobs may share the cores); so is the CPU used by the server and
by the browser's processes during each part.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import itertools
import json
import math
import os
import random
import signal
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.harness import CHROMIUM, CHROMIUM_ARGS, UPSLAB, free_port, wait_http, wait_until_quiet  # noqa: E402

ARTIFACTS = ROOT / "artifacts"
VIEWPORT = {"width": 1600, "height": 1000}
PLOTS = ("p2", "p4", "p5", "p7", "p8")
# What a new (d1, d2) redraws: every plot but p2, whose curves stay (its magenta square moves).
D_PLOT_IDS = tuple(f"{p}-plot" for p in PLOTS if p != "p2")
FLOOR_MARGIN_MS = 20.0
TARGET_FINAL_MS = 150.0
TARGET_REDRAWS = 10.0
RATE_HZ = 60.0
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")

# ---- page-side instrumentation ---------------------------------------------------------------------

# Every frame, before its scripts: in the viser iframe, timestamp what its websocket worker
# delivers (viser runs the socket in a Worker) and the second animation frame after it.
INIT_JS = r"""
(() => {
  const now = () => performance.timeOrigin + performance.now();
  if (!location.pathname.startsWith('/viser/')) {
    // The lab page: a mirror of the 3D view's log. The viser iframe may run in a process of its
    // own (Document-Isolation-Policy), so its records come over postMessage, timestamped there
    // (timeOrigin + now is one clock across the browser's processes).
    if (window.parent !== window) return;
    const log = window.__viserlog = { messages: [] };
    const byId = new Map();
    window.addEventListener('message', (event) => {
      const m = event.data && event.data.__viserbench;
      if (!m) return;
      if (m.kind === 'message') {
        const rec = { t: m.t, drawn: null, screen: null };
        byId.set(m.id, rec);
        log.messages.push(rec);
      }
      else if (byId.has(m.id)) byId.get(m.id)[m.kind] = m.t;
      if (window.__benchNotify) window.__benchNotify();
    });
    return;
  }
  const raf = window.requestAnimationFrame.bind(window);
  let nextId = 0;
  window.__viserRafs = 0;  // read by idle_rafs in this frame
  const post = (kind, id, t) => window.parent.postMessage({ __viserbench: { kind, id, t } }, '*');
  // The scene messages not drawn yet: the first animation frame callback of viser's own that runs
  // after a message draws it (viser's render loop; the page may hold those frames back for a while),
  // the next animation frame then starts after that frame was painted.
  let undrawn = [];
  window.requestAnimationFrame = (callback) => {
    window.__viserRafs += 1;
    return raf((stamp) => {
      const drawn = undrawn;
      undrawn = [];
      try { return callback(stamp); } finally {
        for (const id of drawn) { post('drawn', id, now()); raf(() => post('screen', id, now())); }
      }
    });
  };
  const Base = window.Worker;
  if (!Base) return;
  window.Worker = class extends Base {
    constructor(...args) {
      super(...args);
      this.addEventListener('message', () => {
        const id = nextId++;
        post('message', id, now());
        undrawn.push(id);
      });
    }
  };
})();
"""

# The lab page, once it is up: wrap the steps of an update to timestamp them.
INSTRUMENT_JS = r"""
() => {
  if (window.__bench) return true;
  const now = () => performance.timeOrigin + performance.now();
  const B = window.__bench = {
    reacts: [], renders: [], arrivals: [], sent: [], pointer: [], inputs: [], fps: null,
    waiters: new Set(), capture: false, now,
  };
  B.notify = () => { for (const check of [...B.waiters]) check(); };
  window.__benchNotify = B.notify;
  B.viser = () => window.__viserlog || null;
  B.waitFor = (predicate, timeoutMs) => new Promise((resolve) => {
    let timer = null;
    const check = () => {
      let value = null;
      try { value = predicate(); } catch (error) { value = { error: String(error) }; }
      if (value) { B.waiters.delete(check); clearTimeout(timer); resolve(value); }
    };
    timer = setTimeout(() => { B.waiters.delete(check); resolve(null); }, timeoutMs);
    B.waiters.add(check);
    check();
  });

  // Plotly.react: when each plot was drawn; for p2, whether the singular-curve trace is new.
  const react = Plotly.react;
  let p2Curves = null;
  Plotly.react = function (gd, data, layout, config) {
    const rec = { id: gd.id, t0: now(), sync: null, t1: null, curves: null };
    if (gd.id === 'p2-plot' && data && data[0] && data[0] !== p2Curves) {
      p2Curves = data[0];
      const x = data[0].x || [];
      rec.curves = `${x.length}:${x[0]}:${x[x.length >> 1]}:${x[x.length - 1]}`;
    }
    if (B.capture) { rec.data = data; rec.layout = layout; rec.config = config; }
    B.reacts.push(rec);
    const result = react.apply(this, arguments);
    rec.sync = now();
    const settle = () => { rec.t1 = now(); B.notify(); };
    Promise.resolve(result).then(settle, () => { rec.failed = true; settle(); });
    return result;
  };

  const store = upslab.store;
  const connection = upslab.connection;
  const render = store._render.bind(store);
  store._render = async function () {
    const state = store.state;
    const rec = {
      t0: now(), seq: state.seq, d: state.d, a21: state.geometry ? state.geometry.a2[1] : null,
      keys: [...store._changed], done: null, screen: null, renderedSeq: null,
    };
    B.renders.push(rec);
    try {
      return await render();
    } finally {
      rec.done = now();
      rec.renderedSeq = store.renderedSeq;
      requestAnimationFrame(() => { rec.screen = now(); B.notify(); });
      B.notify();
    }
  };
  const receive = connection._receive.bind(connection);
  connection._receive = (text) => {
    const t = now();
    const before = store.framesReceived;
    receive(text);
    if (store.framesReceived === before) return;
    const f = store.lastFrame;
    B.arrivals.push({ t, parsed: now(), bytes: text.length, seq: f.seq, d: f.d, singular: Boolean(f.singular),
                      a21: f.geometry ? f.geometry.a2[1] : null });
  };
  const write = connection._write.bind(connection);
  connection._write = (message) => {
    B.sent.push({ t: now(), type: message.type, d: message.d || null,
                  a21: message.geometry ? message.geometry.a2[1] : null });
    return write(message);
  };
  for (const type of ['pointerdown', 'pointermove', 'pointerup']) {
    window.addEventListener(type, (e) => B.pointer.push(
      { type, t: performance.timeOrigin + e.timeStamp, seen: now(), x: e.clientX, y: e.clientY }),
      { capture: true, passive: true });
  }
  window.addEventListener('input', (e) => {
    if (e.target && e.target.id) B.inputs.push({ id: e.target.id, t: performance.timeOrigin + e.timeStamp,
                                                 seen: now(), value: Number(e.target.value) });
  }, { capture: true, passive: true });

  // The page's own frame rate over a window (a rAF loop only while measuring).
  B.startFps = () => {
    const fps = B.fps = { frames: [], running: true };
    const tick = () => { if (!fps.running) return; fps.frames.push(now()); requestAnimationFrame(tick); };
    requestAnimationFrame(tick);
  };
  B.stopFps = () => { if (B.fps) B.fps.running = false; return B.fps ? B.fps.frames : []; };

  // Part 1: one d1 update through the slider's input event; resolves when it is all on screen.
  B.updateD1 = async (value, timeoutMs, need3d = true) => {
    const slider = document.querySelector('#slider-d1');
    const viser = B.viser();
    const mark = { renders: B.renders.length, reacts: B.reacts.length,
                   viser: viser ? viser.messages.length : 0 };
    const tIn = now();
    slider.value = String(value);
    const target = Number(slider.value);
    slider.dispatchEvent(new Event('input', { bubbles: true }));
    const done = await B.waitFor(() => {
      const r = B.renders.slice(mark.renders).find((r) => r.d && r.d[0] === target);
      if (!r || r.screen === null) return null;
      const drawn = new Set(B.reacts.slice(mark.reacts).filter((x) => x.t1 !== null).map((x) => x.id));
      if (!D_PLOT_IDS.every((id) => drawn.has(id))) return null;
      const square = upslab.square;
      if (!square || square.d[0] !== target) return null;
      if (need3d && viser && !viser.messages.slice(mark.viser).some((m) => m.screen !== null)) return null;
      return true;
    }, timeoutMs);
    return { tIn, target, ok: Boolean(done) };
  };

  // Part 2: the final state of a drag (the last pointer event's d) on screen.
  B.waitFinal = async (timeoutMs) => {
    const last = B.pointer.filter((p) => p.type === 'pointermove').at(-1);
    if (!last) return { last: null, want: null, inside: false, ok: false };
    const want = upslab.toData('p2', last.x, last.y);
    const close = (d) => d && Math.abs(d[0] - want.x) < 1e-12 && Math.abs(d[1] - want.y) < 1e-12;
    // p2's square under the last pointer position: checked each animation frame, from now on.
    let square = null;
    const onSquare = () => {
      const at = upslab.square;
      if (at && Math.hypot(at.x - last.x, at.y - last.y) <= 1.5) square = now();
      else if (square === null) requestAnimationFrame(onSquare);
    };
    onSquare();
    const r = await B.waitFor(() => {
      const r = B.renders.find((r) => r.t0 >= last.seen && close(r.d) && r.screen !== null
        && r.renderedSeq >= r.seq);
      return r || null;
    }, timeoutMs);
    return { last, want: [want.x, want.y], inside: want.inside, ok: Boolean(r), square };
  };

  // Part 3: the final geometry of a slider drag on screen.
  B.waitGeometry = async (id, timeoutMs) => {
    const value = Number(document.querySelector('#' + id).value);
    const last = B.inputs.filter((i) => i.id === id).at(-1);
    const after = last ? last.seen : 0;
    const r = await B.waitFor(() => B.renders.find((r) => r.t0 >= after && r.a21 === value
      && r.screen !== null && r.keys.includes('singular') && r.renderedSeq >= r.seq) || null, timeoutMs);
    return { value, after, ok: Boolean(r) };
  };

  // The records (without captured objects) for the analysis in Python.
  B.records = () => ({
    reacts: B.reacts.map(({ id, t0, sync, t1, curves, failed }) => (
      { id, t0, sync, t1, curves, failed: Boolean(failed) })),
    renders: B.renders, arrivals: B.arrivals, sent: B.sent, pointer: B.pointer, inputs: B.inputs,
    viser: (B.viser() || { messages: [] }).messages,
  });
  B.clear = () => {
    for (const key of ['reacts', 'renders', 'arrivals', 'sent', 'pointer', 'inputs']) B[key] = [];
    const viser = B.viser();
    if (viser) viser.messages = [];
  };

  // The Plotly.react calls of updates [[tIn, target d1], ...], as a string table for the floor page;
  // the captured objects are released.
  B.exportCapture = (runs) => {
    const strings = [];
    const index = new Map();
    const intern = (value) => {
      // Typed arrays (packed frame fields decode to Float64Array with NaN gaps) as plain arrays
      // with null gaps: what Plotly draws from them, and what JSON can carry.
      const text = JSON.stringify(value, (key, v) => (key.startsWith('_') ? undefined
        : ArrayBuffer.isView(v) ? Array.from(v, (x) => (Number.isNaN(x) ? null : x)) : v));
      let i = index.get(text);
      if (i === undefined) { i = strings.length; strings.push(text); index.set(text, i); }
      return i;
    };
    const frames = [];
    for (const [tIn, target] of runs) {
      const r = B.renders.find((r) => r.t0 >= tIn && r.d && r.d[0] === target && r.done !== null);
      if (!r) continue;
      const frame = {};
      for (const rec of B.reacts) {
        if (!rec.data || rec.t0 < r.t0 || rec.t0 > r.done || !D_PLOT_IDS.includes(rec.id)) continue;
        frame[rec.id] = [rec.data.map(intern), intern(rec.layout), intern(rec.config || {})];
      }
      if (Object.keys(frame).length === D_PLOT_IDS.length) frames.push(frame);
    }
    for (const rec of B.reacts) { delete rec.data; delete rec.layout; delete rec.config; }
    return { strings, frames };
  };
  B.sizes = () => Object.fromEntries(D_PLOT_IDS.map((id) => {
    const gd = document.getElementById(id);
    return [id, [gd.offsetWidth, gd.offsetHeight]];
  }));
  return true;
}
""".replace("D_PLOT_IDS", json.dumps(list(D_PLOT_IDS)))


# ---- the server and the browser ----------------------------------------------------------------------


@contextlib.contextmanager
def server() -> Iterator[tuple[str, subprocess.Popen[bytes]]]:
    """The real app (``upslab serve``) on a free loopback port."""
    port = free_port()
    ARTIFACTS.mkdir(exist_ok=True)
    log = ARTIFACTS / "bench-browser-server.log"
    command = [str(UPSLAB), "serve", "--host", "127.0.0.1", "--port", str(port)]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with log.open("wb") as out:
        # Its own process group: the compute workers it spawns go down with it.
        process = subprocess.Popen(command, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT, env=env,
                                   start_new_session=True)
        try:
            base = f"http://127.0.0.1:{port}"
            wait_http(base + "/", process, logs=(ARTIFACTS / "bench-browser-server.log",), timeout=90)
            yield base, process
        finally:
            stop(process)


def stop(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is None:
        process.terminate()
        with contextlib.suppress(subprocess.TimeoutExpired):
            process.wait(timeout=15)
    if process.poll() is None:
        process.kill()
        process.wait(timeout=10)
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(process.pid, signal.SIGKILL)  # leftover workers of the group we created


# ---- CPU of the processes involved ------------------------------------------------------------------


def _processes() -> dict[int, tuple[int, str, int]]:
    """pid -> (ppid, cmdline, utime + stime in ticks), for every readable process."""
    out = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", "rb") as handle:
                stat = handle.read().decode(errors="replace")
            with open(f"/proc/{entry}/cmdline", "rb") as handle:
                cmdline = handle.read().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        fields = stat[stat.rfind(")") + 2:].split()
        out[int(entry)] = (int(fields[1]), cmdline, int(fields[11]) + int(fields[12]))
    return out


def cpu_ticks(server_pid: int) -> dict[str, int]:
    """CPU ticks so far of this benchmark's processes, by role."""
    table = _processes()
    children: dict[int, list[int]] = {}
    for pid, (ppid, _, _) in table.items():
        children.setdefault(ppid, []).append(pid)

    def tree(root: int) -> list[int]:
        found, todo = [], [root]
        while todo:
            pid = todo.pop()
            found.append(pid)
            todo.extend(children.get(pid, []))
        return found

    roles = {"server": 0, "workers": 0, "renderer": 0, "gpu": 0, "browser": 0}
    server_tree = set(tree(server_pid))
    for pid in server_tree:
        if pid in table:
            roles["server" if pid == server_pid else "workers"] += table[pid][2]
    for pid in tree(os.getpid()):
        if pid in server_tree or pid == os.getpid() or pid not in table:
            continue
        cmdline = table[pid][1]
        if "chromium" not in cmdline:
            continue
        role = ("renderer" if "--type=renderer" in cmdline else "gpu" if "--type=gpu-process" in cmdline
                else "browser")
        roles[role] += table[pid][2]
    return roles


@dataclass
class CpuWindow:
    server_pid: int
    start: dict[str, int] = field(default_factory=dict)
    t0: float = 0.0
    percent: dict[str, float] = field(default_factory=dict)

    def __enter__(self) -> CpuWindow:
        self.start, self.t0 = cpu_ticks(self.server_pid), time.monotonic()
        return self

    def __exit__(self, *exc: object) -> None:
        end, seconds = cpu_ticks(self.server_pid), max(time.monotonic() - self.t0, 1e-6)
        self.percent = {k: 100.0 * (end[k] - self.start.get(k, 0)) / CLOCK_TICKS / seconds for k in end}

    def line(self) -> str:
        p = self.percent
        return (f"server {p['server']:.0f}, workers {p['workers']:.0f}, renderer {p['renderer']:.0f}, "
                f"gpu {p['gpu']:.0f}, browser {p['browser']:.0f}")


# ---- helpers ------------------------------------------------------------------------------------------


def pct(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    ordered = sorted(values)
    k = (len(ordered) - 1) * q / 100.0
    lo, hi = math.floor(k), math.ceil(k)
    return ordered[lo] + (ordered[hi] - ordered[lo]) * (k - lo)


def med(values: list[float]) -> float:
    return statistics.median(values) if values else float("nan")


def load() -> str:
    return "/".join(f"{x:.2f}" for x in os.getloadavg())


def first(items: list[dict[str, Any]], predicate: Any) -> dict[str, Any] | None:
    return next((item for item in items if predicate(item)), None)


async def open_lab(context: Any, base: str, errors: list[str]) -> Any:
    page = await context.new_page()
    page.on("pageerror", lambda error: errors.append(f"page error: {error}"))
    page.on("console", lambda m: errors.append(f"console: {m.text}") if m.type == "error" else None)
    await page.goto(base + "/")
    await page.wait_for_function("() => window.upslab && upslab.welcome && upslab.framesReceived > 0",
                                 timeout=60_000)
    await page.wait_for_function("() => upslab.state.seq >= 0 && upslab.renderedSeq >= upslab.state.seq",
                                 timeout=30_000)
    await page.wait_for_function("() => upslab.viser.loaded", timeout=60_000)
    await page.frame_locator("#viser-frame").locator("canvas").first.wait_for(timeout=60_000)
    await page.evaluate(INSTRUMENT_JS)
    # The 3D scene is built (its first scene messages arrived) and the page is idle.
    await page.wait_for_function("() => { const v = __bench.viser(); return v && v.messages.length > 0; }",
                                 timeout=60_000)
    await page.wait_for_timeout(1500)
    await page.evaluate("__bench.clear()")
    return page


async def viser_rafs(page: Any) -> int:
    """The animation frames the 3D view's own code asked for so far (counted in its frame)."""
    viewer = next(f for f in page.frames if "/viser/" in f.url)
    return int(await viewer.evaluate("window.__viserRafs || 0"))


async def idle_rafs(page: Any, seconds: float = 2.0) -> float:
    """Animation frames per second the 3D view's own code requests while nothing changes."""
    before = await viser_rafs(page)
    await asyncio.sleep(seconds)
    return (await viser_rafs(page) - before) / seconds


# ---- 0. the server alone ----------------------------------------------------------------------------


async def server_alone(base: str, count: int) -> dict[str, list[float]]:
    """set_lengths -> frame and set_geometry (a2 y) -> frame over a raw websocket, one at a time:
    the server's part alone (no browser, no 3D view for this session)."""
    from websockets.asyncio.client import connect

    out: dict[str, list[float]] = {"d": [], "geometry": []}
    async with connect(base.replace("http", "ws") + "/ws", max_size=None, proxy=None) as ws:

        async def until(predicate: Any) -> dict[str, Any]:
            while True:
                message = json.loads(await asyncio.wait_for(ws.recv(), 30))
                if message["type"] == "error":
                    raise RuntimeError(f"the server refused a benchmark message: {message}")
                if message["type"] == "frame" and predicate(message):
                    return message

        await ws.send(json.dumps({"type": "hello", "version": 2, "session": None}))
        first_frame = await until(lambda m: True)
        (d1, d2), geometry = first_frame["d"], first_frame["geometry"]
        for value in d1_values(count + 3, d1):
            t0 = time.perf_counter()
            await ws.send(json.dumps({"type": "set_lengths", "d": [value, d2]}))
            await until(lambda m, v=value: m["d"][0] == v)
            out["d"].append(1e3 * (time.perf_counter() - t0))
            await asyncio.sleep(0.03)
        y = geometry["a2"][1]
        for k in range(count // 2 + 3):
            value = round(y + 0.001 * (k + 1) * (-1) ** k, 3)
            g = {**geometry, "a2": [geometry["a2"][0], value, geometry["a2"][2]]}
            t0 = time.perf_counter()
            await ws.send(json.dumps({"type": "set_geometry", "geometry": g}))
            await until(lambda m, v=value: m.get("geometry") is not None and m["geometry"]["a2"][1] == v)
            out["geometry"].append(1e3 * (time.perf_counter() - t0))
            await asyncio.sleep(0.03)
    return {k: v[3:] for k, v in out.items()}


# ---- 1. one update at a time, and the floor ---------------------------------------------------------


def d1_values(count: int, start: float) -> list[float]:
    """A zigzag of +-20 slider steps (1e-4 m) around the start: every update a new value."""
    values, k, step = [], 0, 1
    for _ in range(count):
        k += step
        if abs(k) >= 20:
            step = -step
        values.append(round(start + 2e-4 * k, 4))
    return values


async def pause(gap_ms: float) -> None:
    """The gap between isolated updates, with a random phase against the display's frames."""
    await asyncio.sleep((gap_ms + random.uniform(0, 1000 / RATE_HZ)) / 1000)


async def lab_updates(page: Any, values: list[float], gap_ms: float,
                      need_3d: bool = True) -> list[dict[str, Any]]:
    runs = []
    for value in values:
        runs.append(await page.evaluate("([v, t, n]) => __bench.updateD1(v, t, n)", [value, 10_000, need_3d]))
        await pause(gap_ms)
    return runs


async def floor_replay(floor_page: Any, page: Any, runs: list[dict[str, Any]],
                       gap_ms: float) -> list[dict[str, Any]]:
    """Replay the Plotly.react calls of these lab updates on the floor page, paced the same way."""
    capture = await page.evaluate("(r) => __bench.exportCapture(r)", [[r["tIn"], r["target"]] for r in runs])
    count = await floor_page.evaluate("(c) => floor.load(c)", capture)
    timings = []
    for i in range(count):
        timings.append(await floor_page.evaluate("(i) => floor.draw(i)", i))
        await pause(gap_ms)
    return timings


async def part1(page: Any, floor_page: Any | None, updates: int, warmup: int, gap_ms: float,
                need_3d: bool = True, block: int = 10) -> dict[str, Any]:
    """Isolated d1 updates on the lab page; with a floor page, each block of ``block`` updates is
    replayed there right after (so both see the same load on a shared machine)."""
    start = await page.evaluate("upslab.state.d[0]")
    values = d1_values(warmup + updates, start)
    await page.evaluate("(c) => { __bench.clear(); __bench.capture = c; }", floor_page is not None)
    warm = await lab_updates(page, values[:warmup], gap_ms, need_3d)
    if floor_page is not None:
        await floor_replay(floor_page, page, warm, gap_ms)  # the floor's first draws build its plots
    await page.evaluate("__bench.clear()")
    runs: list[dict[str, Any]] = []
    timings: list[dict[str, Any]] = []
    for i in range(warmup, len(values), block):
        chunk = await lab_updates(page, values[i:i + block], gap_ms, need_3d)
        runs += chunk
        if floor_page is not None:
            timings += await floor_replay(floor_page, page, chunk, gap_ms)
    await page.evaluate("__bench.capture = false")
    rec = await page.evaluate("__bench.records()")
    out: dict[str, list[float]] = {k: [] for k in (
        "e2e", "plots", "viser", "input_sent", "sent_arrive", "arrive_render", "render", "render_screen",
        "viser_msg_vs_frame", "viser_msg_screen", "parse")}
    per_plot: dict[str, list[float]] = {p: [] for p in D_PLOT_IDS}
    failed = 0
    tins = [r["tIn"] for r in runs] + [math.inf]
    for i, run_ in enumerate(runs):
        t_in, target, t_next = run_["tIn"], run_["target"], tins[i + 1]
        sent = next((s for s in rec["sent"]
                     if s["t"] >= t_in and s["type"] == "set_lengths" and s["d"][0] == target), None)
        arrival = next((a for a in rec["arrivals"] if a["t"] >= t_in and a["d"][0] == target), None)
        render = next((r for r in rec["renders"] if r["t0"] >= t_in and r["d"] and r["d"][0] == target), None)
        msgs = [m for m in rec["viser"] if t_in <= m["t"] < t_next and m["screen"] is not None]
        if not (run_["ok"] and sent and arrival and render and render["screen"] and (msgs or not need_3d)):
            failed += 1
            continue
        reacts = [x for x in rec["reacts"] if render["t0"] <= x["t0"] <= render["done"] and x["t1"]]
        if not set(D_PLOT_IDS) <= {x["id"] for x in reacts}:
            failed += 1
            continue
        for x in reacts:
            if x["id"] in per_plot:
                per_plot[x["id"]].append(x["sync"] - x["t0"])
        out["plots"].append(render["screen"] - t_in)
        out["input_sent"].append(sent["t"] - t_in)
        out["sent_arrive"].append(arrival["t"] - sent["t"])
        out["parse"].append(arrival["parsed"] - arrival["t"])
        out["arrive_render"].append(render["t0"] - arrival["parsed"])
        out["render"].append(render["done"] - render["t0"])
        out["render_screen"].append(render["screen"] - render["done"])
        if msgs:
            viser_screen = msgs[-1]["screen"]
            out["viser"].append(viser_screen - t_in)
            out["viser_msg_vs_frame"].append(msgs[-1]["t"] - arrival["t"])
            out["viser_msg_screen"].append(viser_screen - msgs[-1]["t"])
            out["e2e"].append(max(render["screen"], viser_screen) - t_in)
        else:
            out["e2e"].append(render["screen"] - t_in)
    floor_m: dict[str, list[float]] = {"screen": [], "wait": [], "draw": [], "paint": []}
    floor_plot: dict[str, list[float]] = {p: [] for p in D_PLOT_IDS}
    for t in timings:
        floor_m["screen"].append(t["screen"] - t["ready"])
        floor_m["wait"].append(t["start"] - t["ready"])
        floor_m["draw"].append(t["drawn"] - t["start"])
        floor_m["paint"].append(t["screen"] - t["drawn"])
        for plot, ms in t["plotMs"].items():
            floor_plot[plot].append(ms)
    return {"m": out, "per_plot": per_plot, "failed": failed, "n": len(runs),
            "floor": {"m": floor_m, "per_plot": floor_plot, "n": len(timings)},
            "bytes": med([a["bytes"] for a in rec["arrivals"]]), "records": rec}


async def open_floor(context: Any, base: str, sizes: dict[str, list[int]],
                     errors: list[str]) -> tuple[Any, str]:
    page = await context.new_page()
    page.on("pageerror", lambda error: errors.append(f"floor page error: {error}"))
    await page.goto(base + "/static/bench/floor.html")
    await page.wait_for_function("() => window.floor && window.floor.version", timeout=30_000)
    await page.evaluate("(s) => floor.setup(s)", sizes)
    return page, await page.evaluate("floor.version")


# ---- 2. drag the magenta square ---------------------------------------------------------------------


async def paced(seconds: float, positions: Any, page: Any) -> tuple[int, float]:
    """Real mouse moves at RATE_HZ on an absolute schedule, each sent without waiting for the
    previous one to be handled (a hand does not wait for the page); moves sent and seconds."""
    steps = round(seconds * RATE_HZ)
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    moves = []
    for k in range(1, steps + 1):
        delay = t0 + k / RATE_HZ - loop.time()
        if delay > 0:
            await asyncio.sleep(delay)
        moves.append(asyncio.ensure_future(page.mouse.move(*positions(k, steps))))
    took = loop.time() - t0
    await asyncio.wait_for(asyncio.gather(*moves), 60)
    return steps, took


async def part2(page: Any, seconds: float) -> dict[str, Any]:
    d = await page.evaluate("upslab.state.d")
    sx, sy = await page.evaluate("([a, b]) => upslab.toClient('p2', a, b)", d)
    radius = 40.0
    cx, cy = sx - radius, sy  # a circle through the square; 1.6 turns: the end is not the start

    def position(k: int, steps: int) -> tuple[float, float]:
        angle = 2 * math.pi * 1.6 * k / steps
        return cx + radius * math.cos(angle), cy + radius * math.sin(angle)

    await page.mouse.move(sx, sy)
    await page.mouse.down()
    await page.evaluate("__bench.clear(); __bench.startFps()")
    rafs0 = await viser_rafs(page)
    moves, took = await paced(seconds, position, page)
    end = position(round(seconds * RATE_HZ), round(seconds * RATE_HZ))
    rafs1 = await viser_rafs(page)
    final = await page.evaluate("(t) => __bench.waitFinal(t)", 10_000)
    fps = await page.evaluate("__bench.stopFps()")
    rec = await page.evaluate("__bench.records()")
    await page.mouse.up()
    await page.wait_for_timeout(300)
    moves_seen = [p for p in rec["pointer"] if p["type"] == "pointermove"]
    if not final["ok"] or not moves_seen:
        return {"ok": False, "final": float("nan"), "records": rec}
    t_first, t_last = moves_seen[0]["t"], final["last"]["t"]
    span = max((t_last - t_first) / 1000, 1e-6)
    state_renders = [r for r in rec["renders"] if t_first <= r["t0"] <= t_last and "solutions" in r["keys"]]
    final_render = first(rec["renders"], lambda r: r["t0"] >= final["last"]["seen"] and r["d"]
                         and abs(r["d"][0] - final["want"][0]) < 1e-12
                         and abs(r["d"][1] - final["want"][1]) < 1e-12 and r["screen"]
                         and r["renderedSeq"] >= r["seq"])
    frames = [t for t in fps if t_first <= t <= t_last]
    intervals = [b - a for a, b in itertools.pairwise(frames)]
    arrivals = [a for a in rec["arrivals"] if t_first <= a["t"] <= t_last]
    at_end = abs(final["last"]["x"] - end[0]) <= 1 and abs(final["last"]["y"] - end[1]) <= 1
    return {
        "ok": final_render is not None and final["inside"] and at_end,
        "final": (final_render["screen"] - t_last) if final_render else float("nan"),
        "final_seen": final["last"]["seen"] - t_last,
        "square": (final["square"] - t_last) if final["square"] else float("nan"),
        "fps": len(frames) / span, "frame_p95": pct(intervals, 95),
        "states": len(state_renders) / span, "arrivals": len(arrivals) / span,
        "pointer": len(moves_seen) / span, "sent_rate": moves / took,
        "sent": len([s for s in rec["sent"] if t_first <= s["t"] <= t_last]) / span,
        "viser_rafs": (rafs1 - rafs0) / took, "records": rec,
    }


# ---- 3. drag a design slider ------------------------------------------------------------------------


async def part3(page: Any, seconds: float, slider_id: str = "slider-a21") -> dict[str, Any]:
    box = await page.locator(f"#{slider_id}").bounding_box()
    lo, hi, value = await page.evaluate(
        "(id) => { const s = document.getElementById(id);"
        " return [Number(s.min), Number(s.max), Number(s.value)]; }",
        slider_id)
    thumb = 16.0  # Chromium's default range thumb: its centre travels width - thumb
    x0 = box["x"] + thumb / 2 + (value - lo) / (hi - lo) * (box["width"] - thumb)
    y0 = box["y"] + box["height"] / 2
    amplitude = min(20.0, box["width"] / 4)
    period = 110  # moves per swing; 300 moves end off-centre

    def position(k: int, steps: int) -> tuple[float, float]:
        return x0 + amplitude * math.sin(2 * math.pi * k / period), y0

    await page.mouse.move(x0, y0)
    await page.mouse.down()
    await page.evaluate("__bench.clear()")
    moves, took = await paced(seconds, position, page)
    final = await page.evaluate("([id, t]) => __bench.waitGeometry(id, t)", [slider_id, 20_000])
    rec = await page.evaluate("__bench.records()")
    await page.mouse.up()
    await page.wait_for_timeout(500)
    inputs = [i for i in rec["inputs"] if i["id"] == slider_id]
    if len(inputs) < 2:
        return {"ok": False, "redraws": 0.0, "records": rec}
    t_first, t_last = inputs[0]["t"], inputs[-1]["t"]
    span = max((t_last - t_first) / 1000, 1e-6)
    redraws = [x for x in rec["reacts"]
               if x["id"] == "p2-plot" and x["curves"] and t_first <= x["t0"] <= t_last]
    # Distinct: the curves differ from the ones on screen before (not only a new trace object).
    distinct, shown = 0, None
    for x in (x for x in rec["reacts"] if x["id"] == "p2-plot" and x["curves"]):
        if x["curves"] != shown and t_first <= x["t0"] <= t_last:
            distinct += 1
        shown = x["curves"]
    renders = [r for r in rec["renders"] if "singular" in r["keys"]]
    lags = []
    for x in redraws:
        r = next((r for r in renders if r["t0"] <= x["t0"] <= r["done"]), None)
        if r is None or r["screen"] is None:
            continue
        source = [i for i in inputs if i["value"] == r["a21"] and i["seen"] <= r["t0"]]
        if source:
            lags.append(r["screen"] - source[-1]["t"])
    final_render = first(renders, lambda r: r["a21"] == final["value"] and r["screen"]
                         and r["t0"] >= final["after"] and r["renderedSeq"] >= r["seq"])
    sent = [s for s in rec["sent"] if s["type"] == "set_geometry" and t_first <= s["t"] <= t_last]
    arrivals = [a for a in rec["arrivals"] if a["singular"] and t_first <= a["t"] <= t_last]
    draws = [r["done"] - r["t0"] for r in renders if t_first <= r["t0"] <= t_last]
    sent_to_frame = []
    for a in arrivals:
        s = next((s for s in reversed(sent) if s["a21"] == a["a21"] and s["t"] <= a["t"]), None)
        if s is not None:
            sent_to_frame.append(a["t"] - s["t"])
    return {
        "ok": final["ok"] and final_render is not None,
        "redraws": distinct / span, "redraws_all": len(redraws) / span,
        "inputs": len(inputs) / span, "sent": len(sent) / span, "arrivals": len(arrivals) / span,
        "moves": moves / took, "lag_med": med(lags), "lag_p95": pct(lags, 95),
        "final": (final_render["screen"] - t_last) if final_render else float("nan"),
        "frame_interval": med([b["t"] - a["t"] for a, b in itertools.pairwise(arrivals)]),
        "sent_to_frame": med(sent_to_frame),
        "draw": med(draws), "span_values": (min(i["value"] for i in inputs), max(i["value"] for i in inputs)),
        "bytes": med([a["bytes"] for a in rec["arrivals"] if a["singular"]]), "records": rec,
    }


# ---- the run ------------------------------------------------------------------------------------------


def verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


async def run(args: argparse.Namespace) -> list[str]:
    from playwright.async_api import async_playwright

    if not Path(CHROMIUM).exists():
        raise SystemExit(f"{CHROMIUM} is missing (apt-get install chromium)")
    errors: list[str] = []
    quiet = wait_until_quiet()
    loads = {"start": load()}
    with server() as (base, process):
        async with async_playwright() as playwright:
            browser = await playwright.chromium.launch(executable_path=CHROMIUM,
                                                       args=[*CHROMIUM_ARGS, *args.chromium_flag])
            try:
                context = await browser.new_context(viewport=VIEWPORT)
                context.set_default_timeout(60_000)
                await context.add_init_script(INIT_JS)
                r: dict[str, Any] = {"version": browser.version, "no3d": None}
                r["server"] = await server_alone(base, 30)
                cpus: dict[str, CpuWindow] = {}

                page = await open_lab(context, base, errors)
                # Its own context (and renderer process): a second page of the lab's context gets its
                # animation frames throttled to ~2/s after a few seconds in headless Chromium.
                floor_context = await browser.new_context(viewport=VIEWPORT)
                floor_page, r["plotly"] = await open_floor(floor_context, base,
                                                           await page.evaluate("__bench.sizes()"), errors)
                r["idle_rafs"] = await idle_rafs(page)
                with CpuWindow(process.pid) as cpus["1 lab+floor"]:
                    r["p1"] = await part1(page, floor_page, args.updates, args.warmup, args.gap_ms)
                loads["1"] = load()
                await floor_context.close()
                if not args.no_3d_check:
                    # Diagnostic: the same kind of updates with the 3D view's iframe out of the layout.
                    await page.evaluate("document.querySelector('#viser-frame').style.display = 'none'")
                    await page.wait_for_timeout(1000)
                    with CpuWindow(process.pid) as cpus["1 no 3D"]:
                        r["no3d"] = await part1(page, None, max(20, args.updates // 2), args.warmup,
                                                args.gap_ms, need_3d=False)
                await page.close()

                page = await open_lab(context, base, errors)
                with CpuWindow(process.pid) as cpus["2"]:
                    r["p2"] = await part2(page, args.drag_seconds)
                loads["2"] = load()
                await page.wait_for_timeout(1000)
                with CpuWindow(process.pid) as cpus["3"]:
                    r["p3"] = await part3(page, args.slider_seconds)
                loads["3"] = load()
                if not args.no_3d_check:
                    # Diagnostic: both drags again with the 3D view's iframe out of the layout.
                    await page.evaluate("document.querySelector('#viser-frame').style.display = 'none'")
                    await page.wait_for_timeout(1500)
                    r["p2_no3d"] = await part2(page, args.drag_seconds)
                    await page.wait_for_timeout(1000)
                    r["p3_no3d"] = await part3(page, args.slider_seconds)
                await page.close()
                await context.close()
            finally:
                await browser.close()
    r["loads"], r["cpu"], r["errors"], r["quiet"] = loads, cpus, errors, quiet
    if args.dump:
        Path(args.dump).write_text(json.dumps({k: v for k, v in r.items() if k != "cpu"}, default=str))
    return table(r)


def table(r: dict[str, Any]) -> list[str]:
    p1, p2, p3, no3d = r["p1"], r["p2"], r["p3"], r.get("no3d")
    m, f = p1["m"], p1["floor"]["m"]
    e2e95, floor95 = pct(m["e2e"], 95), pct(f["screen"], 95)
    limit = floor95 + FLOOR_MARGIN_MS
    ok1 = p1["failed"] == 0 and e2e95 <= limit
    ok2 = bool(p2["ok"]) and p2["final"] <= TARGET_FINAL_MS
    ok3 = bool(p3["ok"]) and p3["redraws"] >= TARGET_REDRAWS
    w = 54

    def per(d: dict[str, list[float]]) -> str:
        return " ".join(f"{k[:2]} {med(v):.0f}" for k, v in d.items())

    def row(name: str, a: float, b: float | None, target: str = "", result: str = "") -> str:
        second = "" if b is None else format(b, "7.1f")
        return f"{name:{w}} {a:7.1f} {second:>7}   {target:<13} {result}".rstrip()

    lines = [
        f"upslab in the browser: Chromium {r['version']}, plotly.js {r['plotly']}, {os.cpu_count()} cores, "
        f"viewport {VIEWPORT['width']}x{VIEWPORT['height']}, 3D view on (SwiftShader WebGL)",
        f"{'':{w}} {'median':>7} {'p95':>7}   {'target':<13} result",
        row("1 d1 input -> plots, p2's square, 3D on screen, ms", med(m["e2e"]), e2e95,
            f"p95 <= {limit:.0f}", verdict(ok1)),
        row("  floor: same Plotly.react calls on a bare page, ms", med(f["screen"]), floor95, "(floor + 20)"),
        row("  lab: the plots and the square on screen, ms", med(m["plots"]), pct(m["plots"], 95)),
        row("  lab: the 3D pose on screen, ms", med(m["viser"]), pct(m["viser"], 95)),
    ]
    if no3d:
        n = no3d["m"]
        lines.append(row("  lab, 3D iframe display:none: the plots, ms", med(n["plots"]),
                         pct(n["plots"], 95)))
    lines += [
        f"  steps (median ms): input->sent {med(m['input_sent']):.1f}, "
        f"sent->frame {med(m['sent_arrive']):.1f}"
        + (f" ({med(no3d['m']['sent_arrive']):.1f} without 3D iframe" if no3d else " (")
        + f", server alone {med(r['server']['d']):.1f}), ->rAF {med(m['arrive_render']):.1f}, "
        f"draw {med(m['render']):.1f}, ->next frame {med(m['render_screen']):.1f}",
        f"  floor steps (median ms): ->rAF {med(f['wait']):.1f}, draw {med(f['draw']):.1f}, ->next frame "
        f"{med(f['paint']):.1f};  draw p95: lab {pct(m['render'], 95):.0f}, floor {pct(f['draw'], 95):.0f}",
        f"  Plotly.react per plot (median ms): lab {per(p1['per_plot'])}; "
        f"floor {per(p1['floor']['per_plot'])}",
        f"  3D: scene message {med(m['viser_msg_vs_frame']):+.0f} ms vs the frame, message->2nd rAF "
        f"{med(m['viser_msg_screen']):.0f} ms, 3D rAFs idle {r['idle_rafs']:.0f}/s; "
        f"{len(m['e2e'])}/{p1['n']} updates complete; frame {p1['bytes'] / 1024:.0f} KiB",
        row("2 drag p2 at 60 Hz, stop: last move -> final on screen, ms", p2["final"], None, "<= 150",
            verdict(ok2)),
    ]
    if "fps" in p2:
        lines += [
            f"  during the drag: page {p2['fps']:.1f} fps (frame gap p95 {p2['frame_p95']:.0f} ms), "
            f"states on screen {p2['states']:.1f}/s, frames in {p2['arrivals']:.1f}/s, "
            f"3D rAFs {p2['viser_rafs']:.0f}/s",
            f"  moves sent {p2['sent_rate']:.0f}/s, pointermoves seen {p2['pointer']:.1f}/s, set_lengths "
            f"{p2['sent']:.1f}/s; last move seen +{p2['final_seen']:.0f} ms, "
            f"square under it +{p2['square']:.0f} ms",
        ]
    lines.append(row("3 drag a2 y at 60 Hz: distinct p2 singular redraws/s", p3["redraws"], None, ">= 10",
                     verdict(ok3)))
    if "inputs" in p3:
        lines += [
            f"  per s: moves {p3['moves']:.0f}, input events {p3['inputs']:.1f}, "
            f"set_geometry {p3['sent']:.1f}, frames with curves {p3['arrivals']:.1f}, "
            f"p2 redraws {p3['redraws_all']:.1f}",
            f"  input -> curves on screen {p3['lag_med']:.0f} (p95 {p3['lag_p95']:.0f}) ms, "
            f"last input -> final {p3['final']:.0f} ms; sent->frame {p3['sent_to_frame']:.0f} ms "
            f"(server alone {med(r['server']['geometry']):.0f}), draw {p3['draw']:.0f} ms, "
            f"{p3['bytes'] / 1024:.0f} KiB",
        ]
    q2, q3 = r.get("p2_no3d"), r.get("p3_no3d")
    if q2 and q3 and "fps" in q2 and "inputs" in q3:
        lines.append(f"  3D iframe display:none: 2 final {q2['final']:.0f} ms, {q2['fps']:.1f} fps, "
                     f"states {q2['states']:.1f}/s; 3 redraws {q3['redraws']:.1f}/s, "
                     f"sent->frame {q3['sent_to_frame']:.0f} ms")
    lines.append("CPU % (100 = one core; workers = the server's compute processes):")
    for name, cpu in r["cpu"].items():
        lines.append(f"  {name:>11}: {cpu.line()}")
    loads = r["loads"]
    waited, idle = r["quiet"]
    lines.append(f"load average 1/5/15 min: start {loads['start']}; after 1 {loads['1']}; "
                 f"after 2 {loads['2']}; after 3 {loads['3']}; the run started after {waited:.0f} s of "
                 f"waiting for a quiet machine ({100 * idle:.0f}% idle)")
    if r["errors"]:
        lines.append(f"page errors / console errors: {len(r['errors'])}, first: {r['errors'][0][:100]}")
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--updates", type=int, default=100)
    parser.add_argument("--warmup", type=int, default=8)
    parser.add_argument("--gap-ms", type=float, default=80.0, help="pause between isolated updates")
    parser.add_argument("--drag-seconds", type=float, default=3.0)
    parser.add_argument("--slider-seconds", type=float, default=5.0)
    parser.add_argument("--no-3d-check", action="store_true",
                        help="skip the diagnostic runs of parts 1-3 with the 3D iframe hidden")
    parser.add_argument("--dump", metavar="FILE", help="write every timestamp record as JSON")
    parser.add_argument("--timeout", type=float, default=900.0, help="give up after this many seconds")
    parser.add_argument("--chromium-flag", action="append", default=[], metavar="FLAG",
                        help="one more Chromium flag, e.g. --chromium-flag=--disable-features="
                             "DocumentIsolationPolicy (the 3D view in the page's process, as in "
                             "browsers without the policy)")
    parser.add_argument("--quick", action="store_true", help="30 updates, short drags (a smoke test)")
    args = parser.parse_args()
    if args.quick:
        args.updates, args.warmup, args.drag_seconds, args.slider_seconds = 30, 4, 1.5, 2.0

    def interrupted(signum: int, frame: object) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    signal.signal(signal.SIGTERM, interrupted)
    lines = asyncio.run(asyncio.wait_for(run(args), args.timeout))
    print("\n".join(lines), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
