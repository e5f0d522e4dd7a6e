"""The kinematics behind the panels, as view models: in this process, or in worker processes.

Why worker processes: a frame is ~5 ms of numpy on small arrays, which holds the GIL, so threads
alone keep one core busy however many students there are. The stateless part of a frame (solve,
constraint curves, polynomial graph, their views) and the singular locus run in a
``ProcessPoolExecutor``; only the tracker (0.2 ms, stateful per student) and the wording stay with
the session. A student's heavy locus recompute occupies one worker; the others go on.

Workers are spawned (forking a process that runs threads is unsafe), so a script that builds the
app must guard its entry point (``if __name__ == "__main__":``), as ``upslab serve``, uvicorn and
pytest do; without workers (:class:`app.lab.Lab` falls back) everything runs in the server process.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import threading
import time
from collections.abc import Callable, Hashable
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any, TypeVar

from app import views
from kinematics import ForwardSolution, Geometry, GeometryError, preset, solve
from kinematics.curves import constraint_curves
from kinematics.graph import polynomial_graph
from kinematics.singular import singular_locus
from kinematics.tracking import Tracker

log = logging.getLogger(__name__)
T = TypeVar("T")


class ComputationTimeout(GeometryError):
    """A computation that exceeded the budget (``Settings.compute_budget_seconds``).

    A :class:`GeometryError` (field ``geometry``): the REST API answers 422 naming the geometry, a
    session refuses the state and keeps its last good one, like any geometry the engine refuses.
    """

    def __init__(self, seconds: float) -> None:
        ValueError.__init__(self, f"computation took longer than {seconds:g} s for this geometry")
        self.seconds = seconds
        self.field = "geometry"
        self.rule = f"must compute within {seconds:g} s"
        self.value = None

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.seconds,))


@dataclass(frozen=True, slots=True)
class PointViews:
    """Everything of one (geometry, d1, d2) that does not depend on the student's history.

    The bulky views travel as JSON text: a string crosses a process boundary at memcpy speed,
    4,000 small lists do not (unpickling them cost more than the frame's JSON).
    """

    solution: ForwardSolution
    curves: str  # CurvesView JSON (p8)
    polynomial: str  # PolynomialView JSON (p7)


def point_views(geometry: Geometry, d1: float, d2: float) -> PointViews:
    """solve + constraint curves (p8) + polynomial graph (p7), their views as JSON."""
    solution = solve(geometry, d1, d2)
    curves = views.curves_view(constraint_curves(geometry, d1, d2, solution, views.CURVE_SPACING))
    graph = polynomial_graph(geometry, d1, d2, samples=views.POLYNOMIAL_SAMPLES, solution=solution)
    polynomial = views.polynomial_view(graph)
    return PointViews(solution, curves.model_dump_json(), polynomial.model_dump_json())


def locus_view(geometry: Geometry) -> str:
    """The singular curves, cusps and isolated points (p2), as SingularView JSON."""
    return views.singular_view(singular_locus(geometry)).model_dump_json()


class LocusCache:
    """Singular loci (p2) by geometry, shared by all students; computed once per geometry.

    Thread-safe and single-flight: thirty students loading one preset wait for one computation.
    """

    def __init__(self, compute: Callable[[Geometry], str], size: int) -> None:
        self._compute = compute
        self._size = size
        self._lock = threading.Lock()
        self._entries: dict[Hashable, Future[str]] = {}

    def get(self, geometry: Geometry) -> str:
        with self._lock:
            future = self._entries.pop(geometry, None)
            owner = future is None
            if future is None:
                future = Future()
            self._entries[geometry] = future  # most recently used last
            while len(self._entries) > self._size:
                del self._entries[next(iter(self._entries))]
        if owner:
            try:
                future.set_result(self._compute(geometry))
            except BaseException as error:
                future.set_exception(error)
                if not isinstance(error, ComputationTimeout):  # a timeout is remembered: no retry storm
                    with self._lock:
                        if self._entries.get(geometry) is future:
                            del self._entries[geometry]
        return future.result()

    def __len__(self) -> int:
        return len(self._entries)


@dataclass(frozen=True, slots=True)
class Engine:
    """What a session calls: the locus cache, a tracker factory and the per-point views."""

    locus: LocusCache
    tracker: Callable[[Geometry], Tracker]
    point: Callable[[Geometry, float, float], PointViews]


def local_engine(locus_cache_size: int = 64) -> Engine:
    """Everything in the calling thread (tests, benchmarks, a single-core machine)."""
    return Engine(LocusCache(locus_view, locus_cache_size), Tracker, point_views)


def _warm() -> None:
    """A worker's start: exit with the server (even a killed one), then warm the caches."""
    threading.Thread(target=_exit_with_parent, args=(os.getppid(),), daemon=True,
                     name="upslab-parent-watch").start()
    point_views(preset("paper-default"), 0.314, 0.242)


def _exit_with_parent(parent: int, period: float = 1.0) -> None:
    """A worker whose server died (SIGKILL, a crash: no shutdown ran) would live on as an orphan
    holding memory and the server's stdout: leave as soon as the parent is gone."""
    while os.getppid() == parent:
        time.sleep(period)
    os._exit(0)


class WorkerPool:
    """``processes`` spawned workers (not forked: the app has threads), started on first use.

    Each call waits at most ``budget`` seconds (:class:`ComputationTimeout`). A worker past its
    budget may be stuck for good, so the pool is then replaced: its processes are killed, and
    the calls of other students that were in flight on it are retried once on the new pool.
    """

    def __init__(self, processes: int, budget: float | None = None) -> None:
        self.processes = processes
        self.budget = budget
        self._lock = threading.Lock()
        self._pool: ProcessPoolExecutor | None = None
        self.recycled = 0  # pools replaced after a timeout

    def _executor(self) -> ProcessPoolExecutor:
        with self._lock:
            if self._pool is None:
                spawn = multiprocessing.get_context("spawn")
                self._pool = ProcessPoolExecutor(self.processes, mp_context=spawn, initializer=_warm)
            return self._pool

    def _call(self, function: Callable[..., T], *args: Any) -> T:
        for attempt in (1, 2):
            pool = self._executor()
            try:
                future = pool.submit(function, *args)
            except BrokenProcessPool:
                self._recycle(pool)
                continue
            try:
                return future.result(timeout=self.budget)
            except FutureTimeout:
                future.cancel()
                log.warning("a computation exceeded its budget of %gs; replacing the worker processes",
                            self.budget)
                self._recycle(pool)
                raise ComputationTimeout(float(self.budget or 0)) from None
            except BrokenProcessPool:
                if attempt == 2:
                    raise
                self._recycle(pool)  # killed for another student's runaway computation: once more
        raise BrokenProcessPool("the worker processes keep failing")

    def _recycle(self, pool: ProcessPoolExecutor) -> None:
        """Kill ``pool``'s processes (a runaway computation cannot be cancelled otherwise)."""
        with self._lock:
            if self._pool is not pool:
                return  # another thread replaced it already
            self._pool = None
            self.recycled += 1
        for process in list((getattr(pool, "_processes", None) or {}).values()):
            process.kill()
        pool.shutdown(wait=False, cancel_futures=True)

    def point(self, geometry: Geometry, d1: float, d2: float) -> PointViews:
        return self._call(point_views, geometry, d1, d2)

    def locus(self, geometry: Geometry) -> str:
        return self._call(locus_view, geometry)

    def start(self) -> None:
        """Spawn the workers now (they import numpy and warm up: about a second)."""
        pool = self._executor()
        for future in [pool.submit(_warm) for _ in range(self.processes)]:
            future.result()

    def close(self) -> None:
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)


def pooled_engine(pool: WorkerPool, locus_cache_size: int = 64) -> Engine:
    return Engine(LocusCache(pool.locus, locus_cache_size), Tracker, pool.point)
