"""The kinematics behind the panels, as view models: in this process, or in worker processes.

Why worker processes: a frame is ~5 ms of numpy on small arrays, which holds the GIL, so threads
alone keep one core busy however many students there are. The stateless part of a frame (solve,
constraint curves, polynomial graph, their views) and the singular locus run in worker processes
(:class:`WorkerPool`); only the tracker (0.2 ms, stateful per student) and the wording stay with
the session. A student's heavy locus recompute occupies one worker; the others go on.

Workers are spawned (forking a process that runs threads is unsafe), so a script that builds the
app must guard its entry point (``if __name__ == "__main__":``), as ``upslab serve``, uvicorn and
pytest do; without workers (:class:`app.lab.Lab` falls back) everything runs in the server process.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Hashable
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing.connection import Connection
from multiprocessing.reduction import ForkingPickler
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


def geometry_views(geometry: Geometry, d1: float, d2: float) -> tuple[PointViews | GeometryError, str]:
    """``point_views`` and ``locus_view`` of a geometry new to a student, in one call: a geometry
    drag then costs one hand-off to a worker process per frame, not two. A (d1, d2) the engine
    refuses comes back as its error beside the locus: the locus is the geometry's, shared with the
    other students waiting for it, and the refusal only this student's."""
    try:
        point: PointViews | GeometryError = point_views(geometry, d1, d2)
    except GeometryError as error:
        point = error
    return point, locus_view(geometry)


class LocusCache:
    """Singular loci (p2) by geometry, shared by all students; computed once per geometry.

    Thread-safe and single-flight: thirty students loading one preset wait for one computation.
    """

    def __init__(self, compute: Callable[[Geometry], str], size: int) -> None:
        self._compute = compute
        self._size = size
        self._lock = threading.Lock()
        self._entries: dict[Hashable, Future[str]] = {}

    def get(self, geometry: Geometry, compute: Callable[[Geometry], str] | None = None) -> str:
        """The locus of ``geometry``: remembered, or computed now by ``compute`` (default: the
        cache's own function) while others asking for it wait."""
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
                future.set_result((compute or self._compute)(geometry))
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
    """What a session calls: the locus cache, a tracker factory and the per-point views (``both``:
    ``geometry_views``, or None to compute the point and the locus by two calls)."""

    locus: LocusCache
    tracker: Callable[[Geometry], Tracker]
    point: Callable[[Geometry, float, float], PointViews]
    both: Callable[[Geometry, float, float], tuple[PointViews | GeometryError, str]] | None = None

    def point_and_locus(self, geometry: Geometry, d1: float, d2: float) -> tuple[PointViews, str]:
        """The point views and the locus of a geometry new to the student: one computation of both
        when the locus is not remembered yet (each frame of a geometry drag), else the point alone."""
        both, computed = self.both, []
        if both is None:
            return self.point(geometry, d1, d2), self.locus.get(geometry)

        def compute(geometry: Geometry) -> str:
            point, locus = both(geometry, d1, d2)
            computed.append(point)
            return locus

        locus = self.locus.get(geometry, compute)
        point = computed[0] if computed else self.point(geometry, d1, d2)
        if isinstance(point, GeometryError):
            raise point
        return point, locus


def local_engine(locus_cache_size: int = 64) -> Engine:
    """Everything in the calling thread (tests, benchmarks, a single-core machine)."""
    return Engine(LocusCache(locus_view, locus_cache_size), Tracker, point_views, geometry_views)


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


_READY = "ready"
#: Read by the BLAS libraries when a worker starts (spawned workers inherit the environment).
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
#: How long a new worker may take to start (spawn, imports, warm caches) before it counts as broken.
START_SECONDS = 60.0


def _serve(connection: Connection) -> None:
    """A worker process: warm up, say so, then answer ``(function, args)`` calls with
    ``(True, result)`` or ``(False, exception)`` until the server closes the pipe."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the server's to handle: it closes the pipe
    _warm()
    connection.send(_READY)
    while True:
        try:
            function, args = connection.recv()
        except (EOFError, OSError):
            return
        try:
            reply: tuple[bool, Any] = (True, function(*args))
        except Exception as error:
            reply = (False, error)
        try:
            connection.send(reply)
        except Exception as error:  # a result or an exception that does not pickle
            connection.send((False, RuntimeError(f"{type(error).__name__}: {error}")))


Request = tuple[Callable[..., Any], tuple[Any, ...]]  # function, args


class _Worker:
    """One spawned worker process and the pipe to it; used by one thread at a time."""

    def __init__(self, context: Any) -> None:
        self.connection, child = context.Pipe()
        self.process = context.Process(target=_serve, args=(child,), name="upslab-worker", daemon=True)
        self.process.start()
        child.close()
        self.ready = False  # it said it has started (imports and warm-up done)

    def wait_ready(self) -> None:
        """Block until the worker has started (raises ``EOFError`` if it died on the way)."""
        if not self.ready:
            if not self.connection.poll(START_SECONDS):
                raise EOFError(f"the worker did not start within {START_SECONDS:g} s")
            self.connection.recv()
            self.ready = True

    def send(self, request: Request) -> None:
        """Start ``function(*args)`` (``EOFError``/``OSError`` if the process died)."""
        self.wait_ready()
        self.connection.send(request)

    def receive(self, budget: float | None) -> bytes:
        """The pickled ``(ok, result or exception)`` of the call sent (unpickled after the release);
        ``FutureTimeout`` past ``budget``, ``EOFError``/``OSError`` if the process died."""
        if not self.connection.poll(budget):
            raise FutureTimeout
        return self.connection.recv_bytes()

    def stop(self, kill: bool = False) -> None:
        if kill:
            self.process.kill()
        self.connection.close()  # an idle worker reads EOF and leaves
        self.process.join(2)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(1)


class _Handoff:
    """A thread's place in the queue for a worker, with its call (see ``WorkerPool._checkout``)."""

    def __init__(self, request: Request) -> None:
        self.request = request
        self.given = threading.Event()
        self.worker: _Worker | None = None  # None when the pool closed meanwhile
        self.sent: bool | BaseException = False  # sent by the releasing thread (or why not)


class WorkerPool:
    """``processes`` spawned workers (not forked: the app has threads), started on first use.

    A call checks out an idle worker, sends it the call down its pipe and reads the answer, all on
    the calling thread: no queue-feeder or result thread between the compute thread and the worker
    (``ProcessPoolExecutor`` has both, and their hand-offs cost the server process about as much
    CPU as the frame's own work in it). Each call may run for ``budget`` seconds
    (:class:`ComputationTimeout`); a worker past its budget may be stuck for good, so it is killed and
    replaced, and the other workers go on untouched.
    """

    def __init__(self, processes: int, budget: float | None = None) -> None:
        self.processes = processes
        self.budget = budget
        self._context = multiprocessing.get_context("spawn")
        self._lock = threading.Lock()
        self._idle: list[_Worker] = []
        self._waiting: deque[_Handoff] = deque()  # threads waiting for a worker, first come first
        self._workers: set[_Worker] = set()
        self._started = self._closed = False
        self.recycled = 0  # workers replaced after a timeout or a death

    def _ensure_started(self) -> None:
        with self._lock:
            if self._started or self._closed:
                return
            self._started = True
            # One BLAS thread per worker: the pool is the parallelism (an administrator's setting wins).
            for variable in BLAS_THREAD_VARIABLES:
                os.environ.setdefault(variable, "1")
            spawned = [self._spawn() for _ in range(self.processes)]
        for worker in spawned:
            self._release(worker)

    def _spawn(self) -> _Worker:  # with self._lock held; the caller releases it, after the lock
        worker = _Worker(self._context)
        self._workers.add(worker)
        return worker

    def _checkout(self, request: Request) -> tuple[_Worker, bool | BaseException]:
        """An idle worker, or the first one released after the threads already waiting got theirs;
        and whether ``request`` was sent to it already (or the error sending it raised).

        First come, first served: a thread that releases a worker and asks again at once must not
        take it back from a thread that has waited (a plain queue lets it: under load a frame then
        waited seconds for a worker that computed others' frames in milliseconds). And a worker
        never waits for a thread: the releasing thread sends it the next waiting call at once (the
        waiting thread may need milliseconds to get the GIL back).
        """
        with self._lock:
            if self._closed:
                raise BrokenProcessPool("the worker pool is closed")
            if self._idle and not self._waiting:
                return self._idle.pop(), False
            handoff = _Handoff(request)
            self._waiting.append(handoff)
        handoff.given.wait()
        if handoff.worker is None:
            raise BrokenProcessPool("the worker pool is closed")
        return handoff.worker, handoff.sent

    def _release(self, worker: _Worker) -> None:
        """Give ``worker`` the longest-waiting thread's call, or keep it idle.

        A worker still starting is handed over unsent: the waiting thread waits for its start
        (a second), not the releasing one."""
        with self._lock:
            handoff = self._waiting.popleft() if self._waiting else None
            if handoff is None:
                self._idle.append(worker)
                return
        if worker.ready:
            try:
                worker.send(handoff.request)
                handoff.sent = True
            except BaseException as error:  # the waiting thread deals with it, as with its own send
                handoff.sent = error
        handoff.worker = worker
        handoff.given.set()

    def _replace(self, worker: _Worker) -> None:
        """Kill ``worker`` (a runaway computation cannot be cancelled otherwise) and spawn another."""
        worker.stop(kill=True)
        with self._lock:
            self._workers.discard(worker)
            self.recycled += 1
            spawned = None if self._closed else self._spawn()
        if spawned is not None:
            self._release(spawned)

    def _call(self, function: Callable[..., T], *args: Any) -> T:
        self._ensure_started()
        request = (function, args)
        for attempt in (1, 2):
            worker, sent = self._checkout(request)
            try:
                if isinstance(sent, BaseException):
                    raise sent
                if not sent:
                    worker.send(request)
                answer = worker.receive(self.budget)
            except FutureTimeout:
                log.warning("a computation exceeded its budget of %gs; replacing its worker process",
                            self.budget)
                self._replace(worker)
                raise ComputationTimeout(float(self.budget or 0)) from None
            except (EOFError, OSError):  # the worker died (killed, crashed): once more on another
                self._replace(worker)
                if attempt == 2:
                    raise BrokenProcessPool("the worker processes keep failing") from None
                continue
            except BaseException:  # e.g. arguments that do not pickle: the worker is fine
                self._release(worker)
                raise
            self._release(worker)  # first: the worker takes the next call while this one unpickles
            ok, value = ForkingPickler.loads(answer)
            if ok:
                return value
            raise value
        raise AssertionError("unreachable")

    def point(self, geometry: Geometry, d1: float, d2: float) -> PointViews:
        return self._call(point_views, geometry, d1, d2)

    def locus(self, geometry: Geometry) -> str:
        return self._call(locus_view, geometry)

    def both(self, geometry: Geometry, d1: float, d2: float) -> tuple[PointViews | GeometryError, str]:
        return self._call(geometry_views, geometry, d1, d2)

    def start(self) -> None:
        """Spawn the workers now and wait until each has started (imports and warm-up: a second)."""
        self._ensure_started()
        # Every worker at once (a no-op call for those handed over busy: their answer is read).
        workers = [self._checkout((abs, (0,))) for _ in range(self.processes)]
        try:
            for worker, sent in workers:
                if isinstance(sent, BaseException):
                    raise sent
                if sent:
                    worker.receive(START_SECONDS)
                else:
                    worker.wait_ready()
        except (EOFError, OSError, FutureTimeout) as error:
            raise BrokenProcessPool(f"a worker process failed to start: {error}") from None
        finally:
            for worker, _ in workers:
                self._release(worker)

    def close(self) -> None:
        with self._lock:
            self._closed = True
            workers, self._workers = list(self._workers), set()
            waiting, self._waiting = list(self._waiting), deque()
        for handoff in waiting:  # threads waiting for a worker: the pool is closed
            handoff.given.set()
        for worker in workers:
            worker.stop()


def pooled_engine(pool: WorkerPool, locus_cache_size: int = 64, points_in_process: bool = False) -> Engine:
    """Kinematics in ``pool``; with ``points_in_process``, only what a new geometry needs (its
    singular locus, with the point) goes there, and the point views of a geometry the student
    already has are computed on the calling thread (``Settings.points_in_process``)."""
    point = point_views if points_in_process else pool.point
    return Engine(LocusCache(pool.locus, locus_cache_size), Tracker, point, pool.both)
