"""The lab of one app instance: the session registry, the compute threads and worker processes,
and the viser bridge, started and stopped with the app (its lifespan)."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

from app.engine import ComputationTimeout, Engine, WorkerPool, local_engine, pooled_engine
from app.scene import MechanismScene
from app.session import Session, SessionRegistry
from app.settings import Settings
from app.viser_bridge import ViserBridge
from kinematics.geometry import Geometry

log = logging.getLogger(__name__)
T = TypeVar("T")

#: While a student drags, the 3D view gets a new pose at most this often (seconds between scene
#: updates; a new geometry rebuilds meshes, which costs the server and the page). How often the
#: page draws the 3D view during a drag is the page's choice: without a GPU each 3D frame costs
#: CPU time the plots lack (static/js/state.js, app/viser_bridge.py's lean frames).
SCENE_INTERVAL = 0.125


class Lab:
    """What one app instance runs: the session registry, the compute threads and workers, and the
    viser bridge.

    Frames and REST answers are computed on ``settings.compute_workers`` threads, never on the
    event loop; their kinematics run in ``settings.compute_processes`` worker processes (see
    :mod:`app.engine`), so a heavy recompute for one student does not stall the others.
    """

    def __init__(self, settings: Settings, engine: Engine | None = None) -> None:
        self.settings = settings
        processes = settings.compute_processes if engine is None else 0
        self.budget = settings.compute_budget_seconds
        self.pool = WorkerPool(processes, self.budget) if processes else None
        if engine is None:
            engine = (pooled_engine(self.pool, settings.locus_cache_size, settings.points_in_process)
                      if self.pool is not None else local_engine(settings.locus_cache_size))
        self.engine = engine
        self.registry = SessionRegistry(self.engine, ttl=settings.session_ttl_seconds,
                                        max_sessions=settings.max_sessions,
                                        trail_length=settings.trail_length)
        # The 3D view's URLs carry the session's view id, never its id (see SessionRegistry).
        self.bridge = ViserBridge(session_ok=self.registry.has_view) if settings.viser else None
        self.executor = self._new_executor()
        self.scenes = ScenePacer(self, SCENE_INTERVAL)
        self.drawer = SceneDrawer()
        self._expiry: asyncio.Task[None] | None = None

    def _new_executor(self) -> ThreadPoolExecutor:
        return ThreadPoolExecutor(self.settings.compute_workers, thread_name_prefix="upslab-compute")

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        if self.executor._shutdown:  # started again after stop (tests reuse apps)
            self.executor = self._new_executor()
        if self.pool is not None:
            try:
                await loop.run_in_executor(self.executor, self.pool.start)
            except (RuntimeError, OSError, BrokenProcessPool) as error:
                # e.g. a script without the ``if __name__ == "__main__"`` guard that spawn needs
                log.warning("worker processes unavailable (%s); computing in the server process", error)
                await loop.run_in_executor(None, self.pool.close)
                self.pool = None
                self.engine = self.registry.engine = local_engine(self.settings.locus_cache_size)
        if self.bridge is not None:
            self.drawer.start()
            self.bridge.start()
            self.bridge.on_connect(self._scene_connected)
        self._expiry = loop.create_task(self._expire_forever())

    async def stop(self) -> None:
        await self.scenes.stop()
        if self._expiry is not None:
            self._expiry.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._expiry
        if self.bridge is not None:
            self.bridge.stop()
        self.drawer.stop()
        self.executor.shutdown(wait=False, cancel_futures=True)
        if self.pool is not None:
            await asyncio.get_running_loop().run_in_executor(None, self.pool.close)

    async def run(self, function: Callable[..., T], *args: Any) -> T:
        """``function(*args)`` on a compute thread, within the budget (see :meth:`within_budget`)."""
        return await self.within_budget(self.start_computation(function, *args))

    def start_computation(self, function: Callable[..., T], *args: Any) -> asyncio.Future[T]:
        """``function(*args)`` on a compute thread, not waited for."""
        future = asyncio.get_running_loop().run_in_executor(self.executor, function, *args)
        future.add_done_callback(_retrieve)  # a late failure nobody awaits is not "never retrieved"
        return future

    async def within_budget(self, future: asyncio.Future[T]) -> T:
        """The result of ``future``, or :class:`ComputationTimeout` once it has taken longer than the
        budget (plus a margin: the worker pool's own per-call budget usually answers first).

        The computation itself goes on (a thread cannot be stopped): with worker processes the
        pool's timeout frees its thread; in-process it finishes in the background. ``future`` is
        left running, so a caller can wait for it before starting the next one.
        """
        try:
            return await asyncio.wait_for(asyncio.shield(future), self.budget + 0.5)
        except TimeoutError:
            raise ComputationTimeout(self.budget) from None

    def show(self, session: Session) -> None:
        """Have the session's pose drawn in each of its 3D views (see :class:`SceneDrawer`)."""
        if self.bridge is None:
            return
        pose = session.pose()
        if pose is None:
            return
        geometry, view = pose
        for scene in self.bridge.scenes_for(session.view_id):
            self.drawer.draw(scene, geometry, view.alpha, view.beta, view.assemblable)

    def _scene_connected(self, view_id: str, scene: MechanismScene) -> None:
        session = self.registry.by_view(view_id)
        pose = session.pose() if session is not None else None
        if pose is not None:
            geometry, view = pose
            self.drawer.draw(scene, geometry, view.alpha, view.beta, view.assemblable)

    async def _expire_forever(self) -> None:
        period = min(60.0, self.settings.session_ttl_seconds / 4)
        while True:
            await asyncio.sleep(period)
            gone = self.registry.expire()
            if gone:
                log.info("expired %d idle sessions", len(gone))


Pose = tuple[Geometry, float, float, bool]


class SceneDrawer:
    """Draws the 3D views on a thread of their own, newest pose first.

    :meth:`draw` returns at once, so a frame never waits for the scene messages of its pose (they
    take the longer way, through viser's server and the relay, and reach the page after the frame
    anyway). A view that falls behind skips the poses overtaken meanwhile; each view's poses are
    drawn in order.
    """

    def __init__(self) -> None:
        self._latest: dict[MechanismScene, Pose] = {}  # insertion order: first asked, first drawn
        self._wake = threading.Condition()
        self._thread: threading.Thread | None = None
        self._stopping = False

    def start(self) -> None:
        with self._wake:
            if self._thread is not None:
                return
            self._stopping = False
            self._thread = threading.Thread(target=self._run, name="upslab-scene", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        with self._wake:
            thread, self._thread = self._thread, None
            self._stopping = True
            self._latest.clear()
            self._wake.notify()
        if thread is not None:
            thread.join(timeout=5)

    def draw(self, scene: MechanismScene, geometry: Geometry, alpha: float, beta: float,
             assemblable: bool) -> None:
        """Draw this pose in ``scene`` soon (at once, in the caller, when the drawer is not running)."""
        with self._wake:
            if self._thread is not None:
                self._latest[scene] = (geometry, alpha, beta, assemblable)
                self._wake.notify()
                return
        scene.show(geometry, alpha, beta, assemblable)

    def _run(self) -> None:
        while True:
            with self._wake:
                while not self._latest and not self._stopping:
                    self._wake.wait()
                if self._stopping or self._thread is not threading.current_thread():
                    return  # stopped (and maybe started again: a newer thread draws)
                scene = next(iter(self._latest))
                pose = self._latest.pop(scene)
            try:
                scene.show(*pose)
            except Exception:  # the 3D view is a view: a failure there must not stop the others
                log.exception("3D view update failed")


class ScenePacer:
    """How often each session's 3D views are redrawn: with the frame for an isolated change, at
    most once per ``interval`` while changes stream in, and always ending with the latest state.

    An isolated change (:meth:`claim` is True) is drawn just before its frame is sent, so the 3D
    pose and the plots reach the page together. Further changes within ``interval`` go out without
    a scene update; when the interval is over, the session's newest good state is drawn (never
    one superseded meanwhile), and so on until the changes stop.
    """

    def __init__(self, lab: Lab, interval: float) -> None:
        self.lab = lab
        self.interval = interval
        self._again: dict[str, bool] = {}  # session id -> a change waits for the end of the interval
        self._tasks: set[asyncio.Task[None]] = set()

    def claim(self, session: Session) -> bool:
        """A change is about to be computed (call on the event loop): True if the caller draws it
        with its frame (:meth:`Lab.show`); False if the pacer draws it at the end of the interval."""
        bridge = self.lab.bridge
        if bridge is None or not bridge.scenes_for(session.view_id):
            return False  # no 3D view open: nothing to draw (one that opens is drawn on connect)
        if session.id in self._again:
            self._again[session.id] = True
            return False
        self._again[session.id] = False
        task = asyncio.get_running_loop().create_task(self._pace(session))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return True

    async def _pace(self, session: Session) -> None:
        try:
            while True:
                await asyncio.sleep(self.interval)
                if not self._again[session.id]:
                    return
                self._again[session.id] = False
                try:
                    await self.lab.run(self.lab.show, session)
                except Exception:  # the 3D view is a view: a failure there must not stop the pacing
                    log.exception("3D view update failed for session %s", session.id[:8])
        finally:
            del self._again[session.id]

    async def stop(self) -> None:
        for task in list(self._tasks):
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)


def _retrieve(future: asyncio.Future[Any]) -> None:
    if not future.cancelled():
        future.exception()
