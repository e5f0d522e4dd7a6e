"""One student's laboratory (a browser tab) and the small explicit registry that holds them all.

A :class:`Session` keeps two states: the *target* (what the student last asked for; each message
overwrites it, so a flood of slider messages collapses to the latest: latest wins, never a
backlog) and the last *good* computed state. :meth:`Session.frame` runs off the event loop: it
computes the target if it is new, and words the difference from what the connection already has
(a :class:`Sent`) as one frame. A state the engine refuses is never adopted: the target falls
back to the good state and the student gets an error naming the field.
"""

from __future__ import annotations

import logging
import secrets
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from app import protocol, views
from app.engine import Engine
from app.protocol import (
    ClearTrails,
    ClientMessage,
    Error,
    Frame,
    LoadPreset,
    PoseView,
    ProtocolError,
    Reset,
    Select,
    SetGeometry,
    SetLengths,
    SolutionView,
    StatusView,
)
from kinematics import ForwardSolution, Geometry, GeometryError, preset
from kinematics.geometry import PRESETS
from kinematics.tracking import Tracker

log = logging.getLogger(__name__)

DEFAULT_PRESET = "paper-default"


@dataclass(frozen=True, slots=True)
class State:
    """What a student has chosen: everything a frame is a function of."""

    geometry: Geometry
    d: tuple[float, float]
    selected: int = 0
    trails_epoch: int = 0  # bumped by clear_trails


def initial_state(name: str = DEFAULT_PRESET, point: str | None = None, selected: int = 0,
                  trails_epoch: int = 0) -> State:
    d = views.preset_point(name, point)
    assert d is not None, f"preset {name} has no point {point}"
    return State(preset(name), d, selected, trails_epoch)


@dataclass(slots=True)
class Sent:
    """What one connection has been sent already (a new connection starts empty: a full frame)."""

    geometry: Geometry | None = None
    point: tuple[Geometry, tuple[float, float]] | None = None
    trails: int | None = None
    state: State | None = None


class Reply(NamedTuple):
    """A frame or an error, and its JSON text (the frame's bulky views spliced in)."""

    message: Frame | Error
    text: str


@dataclass(frozen=True, slots=True)
class Computed:
    """The good state and every view of it."""

    state: State
    solution: ForwardSolution
    solutions: views.Labelled
    singular: str  # JSON of the views: made where they were computed (a worker), spliced in
    status: StatusView
    solution_views: list[SolutionView]
    polynomial: str
    curves: str
    pose: PoseView
    trails: int  # Trails.version when computed


class Trails:
    """The last ``length`` solutions of each label (p4/p5 trails), kept to restore a reload."""

    def __init__(self, length: int) -> None:
        self.length = length
        self.version = 0
        self._alpha: list[np.ndarray] = []
        self._beta: list[np.ndarray] = []

    def clear(self) -> None:
        self._alpha.clear()
        self._beta.clear()
        self.version += 1

    def append(self, solutions: views.Labelled) -> None:
        if self.length == 0:
            return
        alpha = np.full(8, np.nan, dtype=complex)
        beta = np.full(8, np.nan, dtype=complex)
        labels = list(solutions.labels)
        alpha[labels], beta[labels] = solutions.alpha, solutions.beta
        self._alpha.append(alpha)
        self._beta.append(beta)
        del self._alpha[: -self.length], self._beta[: -self.length]

    def view(self) -> protocol.TrailsView:
        empty = np.empty((0, 8), dtype=complex)
        return views.trails_view(np.array(self._alpha) if self._alpha else empty,
                                 np.array(self._beta) if self._beta else empty)


class Session:
    """One student: target and good state, tracker, trails; see the module docstring."""

    def __init__(self, session_id: str, engine: Engine, trail_length: int, state: State | None = None,
                 clock: Callable[[], float] = time.monotonic, view_id: str | None = None) -> None:
        self.id = session_id  # the secret: only in hello/welcome bodies, never in a URL
        self.view_id = view_id or secrets.token_urlsafe(24)  # in the 3D view's URL: shows, never changes
        self.seq = 0
        self.connections = 0
        self._clock = clock
        self.last_seen = clock()
        self._engine = engine
        self._target = state or initial_state()
        self._good: Computed | None = None
        self._computing: State | None = None  # the target being computed now (see abandon)
        self._tracker: Tracker | None = None
        self._trails = Trails(trail_length)
        self._state_lock = threading.Lock()  # target and good
        self._compute_lock = threading.Lock()  # one computation at a time (tracker, trails)

    # ---- on the event loop: messages only change the target -----------------------------------

    @property
    def target(self) -> State:
        return self._target

    @property
    def good(self) -> State | None:
        good = self._good
        return good.state if good is not None else None

    def touch(self) -> None:
        self.last_seen = self._clock()

    def apply(self, message: ClientMessage) -> None:
        """Fold a message into the target (cheap; ``ProtocolError`` for a preset/point unknown)."""
        self.touch()
        with self._state_lock:
            self._target = self._next(self._target, message)

    def _next(self, target: State, message: ClientMessage) -> State:
        if isinstance(message, SetLengths):
            return replace(target, d=message.d)
        if isinstance(message, SetGeometry):
            try:
                geometry = views.geometry_of(message.geometry)
            except GeometryError as error:
                raise ProtocolError(error.field, str(error)) from None
            return replace(target, geometry=geometry)
        if isinstance(message, Select):
            return replace(target, selected=message.label)
        if isinstance(message, ClearTrails):
            return replace(target, trails_epoch=target.trails_epoch + 1)
        if isinstance(message, Reset):
            return initial_state(selected=0, trails_epoch=target.trails_epoch + 1)
        if isinstance(message, LoadPreset):
            if message.preset not in PRESETS:
                raise ProtocolError("preset", f"preset must be one of {', '.join(PRESETS)} "
                                              f"(got {message.preset!r})")
            if message.point is not None and views.preset_point(message.preset, message.point) is None:
                names = ", ".join(views.point_names(message.preset)) or "none"
                raise ProtocolError("point", f"point must be one of {names} for preset {message.preset} "
                                             f"(got {message.point!r})")
            return initial_state(message.preset, message.point, target.selected, target.trails_epoch)
        return target  # hello: nothing to change

    # ---- off the event loop ----------------------------------------------------------------------

    def frame(self, sent: Sent) -> Reply | None:
        """Bring the good state up to the target and word what ``sent`` lacks (updates ``sent``);
        None when the connection has this state already (a wake-up for a message already
        folded into the frame just sent)."""
        with self._compute_lock:
            target = self._target
            good = self._good
            if good is None or good.state != target:
                self._computing = target
                try:
                    good = self._compute(target, good)
                except Exception as error:  # the engine refused this state: keep the last good one
                    refusal = self._refuse(target, good, error)
                    return Reply(refusal, protocol.dump(refusal))
                finally:
                    self._computing = None
                with self._state_lock:
                    self._good = good
            if sent.state == good.state and sent.trails == good.trails:
                return None
            self.seq += 1
            return self._diff(good, sent)

    def abandon(self) -> None:
        """The computation under way took too long (its waiter gave up): go back to the last good
        state (keeping a d or label asked for meanwhile), so that the next message is not computed
        with the geometry that was too slow."""
        with self._state_lock:
            computing, good = self._computing, self._good
            if computing is None:
                return
            fallback = good.state if good is not None else initial_state()
            if self._target == computing:
                self._target = fallback
            elif self._target.geometry == computing.geometry != fallback.geometry:  # d moved meanwhile
                self._target = replace(self._target, geometry=fallback.geometry)

    def _compute(self, target: State, good: Computed | None) -> Computed:
        engine = self._engine
        geometry, (d1, d2) = target.geometry, target.d
        new_geometry = good is None or good.state.geometry != geometry
        if good is None or new_geometry or good.state.d != target.d:
            if new_geometry:
                point, singular = engine.point_and_locus(geometry, d1, d2)
            else:
                point, singular = engine.point(geometry, d1, d2), good.singular
            solution = point.solution
            if self._tracker is None or new_geometry:
                self._tracker = engine.tracker(geometry)
            solutions = self._track(solution)
            curves, polynomial = point.curves, point.polynomial
            status = views.status_view(solution, solutions)
            solution_list = views.solution_views(solutions)
            moved = True
        else:
            solution, solutions, singular = good.solution, good.solutions, good.singular
            curves, polynomial, status = good.curves, good.polynomial, good.status
            solution_list = good.solution_views
            moved = False
        if new_geometry or good is None or target.trails_epoch != good.state.trails_epoch:
            self._trails.clear()
        if moved or self._trails.version != (good.trails if good else -1):
            self._trails.append(solutions)
        pose = views.pose_view(solutions, target.selected, _self_motion_point(solution))
        return Computed(target, solution, solutions, singular, status, solution_list, polynomial, curves,
                        pose, self._trails.version)

    def _track(self, solution: ForwardSolution) -> views.Labelled:
        """The solutions under the tracker's labels; at a self-motion (a continuum, nothing to
        continue) the isolated solutions in ``solve``'s order, and the tracker starts afresh."""
        tracker = self._tracker
        if solution.status == "self-motion":
            tracker.reset()
            return views.labelled(solution)
        try:
            sample = tracker.update(solution.d1, solution.d2, solution)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError):
            log.warning("tracker lost the solutions at %r; labelling afresh", (solution.d1, solution.d2))
            tracker.reset()
            return views.labelled(solution)
        return views.tracked(sample, solution)

    def _refuse(self, target: State, good: Computed | None, error: Exception) -> Error:
        with self._state_lock:
            if self._target == target:
                self._target = good.state if good is not None else initial_state()
        if isinstance(error, GeometryError):
            return Error(field=error.field, message=str(error), seq=self.seq)
        log.exception("frame computation failed for session state %r", target)
        changed = "d" if good is not None and good.state.geometry == target.geometry else "geometry"
        return Error(field=changed, message=f"cannot compute this {changed}: {error}", seq=self.seq)

    def _diff(self, good: Computed, sent: Sent) -> Reply:
        state = good.state
        point = (state.geometry, state.d)
        new_geometry = sent.geometry != state.geometry
        new_point = sent.point != point
        new_trails = sent.trails != good.trails
        frame = Frame(
            seq=self.seq, d=state.d, selected=state.selected, pose=good.pose,
            geometry=views.geometry_model(state.geometry) if new_geometry else None,
            status=good.status if new_point else None,
            solutions=good.solution_views if new_point else None,
            trails=self._trails.view() if new_trails else None,
        )
        bulky = {"singular": good.singular} if new_geometry else {}
        if new_point:
            bulky |= {"polynomial": good.polynomial, "curves": good.curves}
        sent.geometry, sent.point, sent.trails, sent.state = state.geometry, point, good.trails, state
        return Reply(frame, protocol.dump(frame, bulky))

    def pose(self) -> tuple[Geometry, PoseView] | None:
        """The good state's geometry and pose (for the 3D view), if one was computed."""
        good = self._good
        return (good.state.geometry, good.pose) if good is not None else None


def _self_motion_point(solution: ForwardSolution) -> tuple[float, float] | None:
    motion = solution.self_motion
    if motion is None or not motion.curves:
        return None
    alpha, beta = motion.curves[0][len(motion.curves[0]) // 2]
    return float(alpha), float(beta)


# ---- the registry ----------------------------------------------------------------------------------


@dataclass
class SessionRegistry:
    """Every live session by id; the only process-wide mutable state of the app.

    Two ids per session, both ``secrets.token_urlsafe(24)`` (192 bits, unguessable):

    * ``id``, the secret that *is* the student: sent only in the websocket's ``hello`` and
      ``welcome`` bodies (never in a URL, so never in an access log, a proxy log or a Referer),
      kept in the tab's sessionStorage; ``hello`` with it resumes the state (read and change).
    * ``view_id``, in the 3D view's URL (``viser/s/<view_id>/``): it can only watch the pose,
      never read the rest of the state or change anything, and it resumes nothing.

    A session expires ``ttl`` seconds after its last message once no websocket holds it.
    """

    engine: Engine
    ttl: float = 1800.0
    max_sessions: int = 2000
    trail_length: int = 200
    clock: Callable[[], float] = time.monotonic
    _sessions: dict[str, Session] = field(default_factory=dict)
    _views: dict[str, Session] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def create(self) -> Session | None:
        """A new session with the default state; None when full of sessions in use."""
        self.expire()
        with self._lock:
            if len(self._sessions) >= self.max_sessions:
                idle = [s for s in self._sessions.values() if s.connections == 0]
                if not idle:
                    return None
                self._forget(min(idle, key=lambda s: s.last_seen))
            session_id = secrets.token_urlsafe(24)
            session = Session(session_id, self.engine, self.trail_length, clock=self.clock)
            self._sessions[session_id] = session
            self._views[session.view_id] = session
            return session

    def _forget(self, session: Session) -> None:
        del self._sessions[session.id]
        self._views.pop(session.view_id, None)

    def get(self, session_id: str | None) -> Session | None:
        if session_id is None:
            return None
        with self._lock:
            session = self._sessions.get(session_id)
        if session is not None and self._expired(session):
            self.expire()
            return None
        return session

    def __contains__(self, session_id: object) -> bool:
        return isinstance(session_id, str) and self.get(session_id) is not None

    def by_view(self, view_id: object) -> Session | None:
        """The live session whose 3D view id this is (the 3D view's URL carries no other id)."""
        if not isinstance(view_id, str):
            return None
        with self._lock:
            session = self._views.get(view_id)
        return session if session is not None and not self._expired(session) else None

    def has_view(self, view_id: object) -> bool:
        return self.by_view(view_id) is not None

    def __len__(self) -> int:
        return len(self._sessions)

    def expire(self) -> list[str]:
        """Forget idle sessions; the ids forgotten."""
        with self._lock:
            gone = [s for s in self._sessions.values() if self._expired(s)]
            for session in gone:
                self._forget(session)
        return [s.id for s in gone]

    def _expired(self, session: Session) -> bool:
        return session.connections == 0 and self.clock() - session.last_seen > self.ttl
