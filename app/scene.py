"""The 2UPS/U mechanism drawn in a viser scene, one scene per student.

Why it is split in two: :func:`build_spec` (what nodes exist and their shapes, a function of
the geometry only) and :func:`node_states` (every node's pose, scale and look, a pure function of
``(geometry, alpha, beta, assemblable)``) can be tested without a browser or a server, while
:class:`MechanismScene` only diffs those states against what it already sent. Moving the
mechanism therefore costs a handful of small pose messages; shapes are re-sent only when the
geometry changes, and then only for the nodes whose shape changed.

Frames follow the paper: the fixed frame XYZ at the origin (the passive universal joint), the
mobile frame R = Rz(beta) Ry(alpha) with its origin at r R e_z, B_i = r R e_z + R b_i.
"""

from __future__ import annotations

import functools
import math
import threading
from collections.abc import Callable, Mapping
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal

import numpy as np
import numpy.typing as npt
import trimesh
import viser

from kinematics.geometry import Geometry, Vector3

FloatArray = npt.NDArray[np.float64]
Quaternion = tuple[float, float, float, float]
Rgb = tuple[int, int, int]

ROOT = "/upslab"
MOBILE = f"{ROOT}/mobile"
#: (housing, rod) node names of leg 1 and leg 2; the housing starts at A_i, the rod ends at B_i.
LEG_NODES: tuple[tuple[str, str], tuple[str, str]] = (
    (f"{ROOT}/leg1/housing", f"{ROOT}/leg1/rod"),
    (f"{ROOT}/leg2/housing", f"{ROOT}/leg2/rod"),
)
STATUS_LABEL = f"{ROOT}/status"
NOT_ASSEMBLABLE_TEXT = "not assemblable: complex solution, real parts shown"

_IDENTITY: Quaternion = (1.0, 0.0, 0.0, 0.0)
_GHOST_OPACITY = 0.45
# Colours: the legs switch to red when the pose is not assemblable, so nothing else is red.
_FIXED = (150, 150, 158)
_MOBILE_BODY = (95, 135, 200)
_UJOINT = (235, 160, 40)
_SJOINT = (40, 90, 220)
_HOUSING = (70, 72, 80)
_ROD = (205, 208, 215)
_HOUSING_BAD = (215, 30, 30)
_ROD_BAD = (255, 120, 120)


@dataclass(frozen=True, slots=True)
class NodeSpec:
    """What a node is, independent of the pose: recreate the node exactly when this changes.

    ``shape`` is a hashable recipe (for meshes: the trimesh primitive and its sizes; for frames:
    axes length and radius; for labels: the text), so comparing specs never compares arrays.
    """

    kind: Literal["frame", "mesh", "label"]
    shape: tuple[object, ...]


@dataclass(frozen=True, slots=True)
class NodeState:
    """Everything about a node that may change from pose to pose (parent-relative)."""

    position: Vector3
    wxyz: Quaternion = _IDENTITY
    scale: Vector3 = (1.0, 1.0, 1.0)
    color: Rgb | None = None
    opacity: float | None = None
    visible: bool = True


@dataclass(frozen=True, slots=True)
class MechanismPose:
    """The mechanism's points in the fixed frame for one (alpha, beta)."""

    rotation: FloatArray
    mobile_origin: FloatArray
    a: tuple[FloatArray, FloatArray]
    b: tuple[FloatArray, FloatArray]


def rotation(alpha: float, beta: float) -> FloatArray:
    """R = Rz(beta) @ Ry(alpha), the orientation of the mobile frame UVW."""
    ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
    return np.array([[cb * ca, -sb, cb * sa], [sb * ca, cb, sb * sa], [-sa, 0.0, ca]])


def pose(geometry: Geometry, alpha: float, beta: float) -> MechanismPose:
    """A_i, B_i, the mobile origin r R e_z and R, all in the fixed frame XYZ."""
    alpha, beta = _real_angle("alpha", alpha), _real_angle("beta", beta)
    rot = rotation(alpha, beta)
    origin = geometry.r * rot[:, 2]
    a = (np.array(geometry.a1, dtype=float), np.array(geometry.a2, dtype=float))
    b = (origin + rot @ np.array(geometry.b1), origin + rot @ np.array(geometry.b2))
    return MechanismPose(rotation=rot, mobile_origin=origin, a=a, b=b)


@functools.lru_cache(maxsize=64)
def build_spec(geometry: Geometry) -> Mapping[str, NodeSpec]:
    """Every node of the mechanism, parents before children, with its shape recipe."""
    s = _sizes(geometry)
    spec: dict[str, NodeSpec] = {
        ROOT: NodeSpec("frame", (False, 0.0, 0.0)),
        f"{ROOT}/xyz": NodeSpec("frame", (True, s.axes, s.axes_r)),
        f"{ROOT}/fixed/plate": NodeSpec("mesh", ("box", *_fixed_plate(geometry, s)[0])),
    }
    for name, _, length in _fixed_posts(geometry, s):
        spec[f"{ROOT}/fixed/{name}"] = NodeSpec("mesh", ("cylinder", s.post_r, length))
    for name in ("ujoint0", "ujoint1", "ujoint2"):
        spec[f"{ROOT}/fixed/{name}"] = NodeSpec("mesh", ("cross", s.joint))
    spec[MOBILE] = NodeSpec("frame", (False, 0.0, 0.0))
    spec[f"{MOBILE}/column"] = NodeSpec("mesh", ("cylinder", s.column_r, geometry.r))
    spec[f"{MOBILE}/plate"] = NodeSpec("mesh", ("box", *_mobile_plate(geometry, s)[0]))
    for i, b in enumerate((geometry.b1, geometry.b2), start=1):
        spec[f"{MOBILE}/arm{i}"] = NodeSpec("mesh", ("cylinder", s.post_r, math.hypot(*b)))
        spec[f"{MOBILE}/sjoint{i}"] = NodeSpec("mesh", ("sphere", s.joint))
    spec[f"{MOBILE}/uvw"] = NodeSpec("frame", (True, s.axes_uvw, s.axes_r))
    for axis in "UVW":
        spec[f"{MOBILE}/uvw/{axis}"] = NodeSpec("label", (axis,))
    for axis in "XYZ":
        spec[f"{ROOT}/xyz/{axis}"] = NodeSpec("label", (axis,))
    for i, (housing, rod) in enumerate(LEG_NODES, start=1):
        spec[f"{ROOT}/leg{i}"] = NodeSpec("frame", (False, 0.0, 0.0))
        spec[housing] = NodeSpec("mesh", ("cylinder", s.housing_r, 1.0))
        spec[rod] = NodeSpec("mesh", ("cylinder", s.rod_r, 1.0))
    spec[STATUS_LABEL] = NodeSpec("label", (NOT_ASSEMBLABLE_TEXT,))
    return MappingProxyType(spec)


def node_states(
    geometry: Geometry, alpha: float, beta: float, assemblable: bool
) -> dict[str, NodeState]:
    """The pose and look of every node of :func:`build_spec` (pure; parent-relative).

    Legs are telescoping actuators: a housing from A_i towards B_i and a thinner rod from B_i
    back towards A_i, each a fixed fraction of the longest leg this geometry can reach, so their
    overlap (not their size) changes with the leg length. When the selected solution is complex
    (``assemblable=False``) the caller passes its real parts; the legs turn red and
    semi-transparent, housing and rod are shortened so a gap opens between them (the leg
    cannot actually close), the mobile body fades and a label says why.
    """
    s = _sizes(geometry)
    p = pose(geometry, alpha, beta)
    ghost = None if assemblable else _GHOST_OPACITY
    states: dict[str, NodeState] = {
        ROOT: NodeState((0.0, 0.0, 0.0)),
        f"{ROOT}/xyz": NodeState((0.0, 0.0, 0.0)),
    }
    _, plate_center = _fixed_plate(geometry, s)
    states[f"{ROOT}/fixed/plate"] = NodeState(plate_center, color=_FIXED)
    for name, base, _ in _fixed_posts(geometry, s):
        states[f"{ROOT}/fixed/{name}"] = NodeState(base, color=_FIXED)
    for name, at in (("ujoint0", (0.0, 0.0, 0.0)), ("ujoint1", geometry.a1),
                     ("ujoint2", geometry.a2)):
        states[f"{ROOT}/fixed/{name}"] = NodeState(at, color=_UJOINT)
    states[MOBILE] = NodeState((0.0, 0.0, 0.0), _rotation_wxyz(p.rotation))
    top = (0.0, 0.0, geometry.r)
    states[f"{MOBILE}/column"] = NodeState((0.0, 0.0, 0.0), color=_MOBILE_BODY, opacity=ghost)
    _, mobile_center = _mobile_plate(geometry, s)
    states[f"{MOBILE}/plate"] = NodeState(mobile_center, color=_MOBILE_BODY, opacity=ghost)
    for i, b in enumerate((geometry.b1, geometry.b2), start=1):
        states[f"{MOBILE}/arm{i}"] = NodeState(top, _align_z(np.array(b)), color=_MOBILE_BODY,
                                               opacity=ghost)
        joint = (b[0], b[1], b[2] + geometry.r)
        states[f"{MOBILE}/sjoint{i}"] = NodeState(joint, color=_SJOINT, opacity=ghost)
    states[f"{MOBILE}/uvw"] = NodeState(top)
    for k, axis in enumerate("UVW"):
        states[f"{MOBILE}/uvw/{axis}"] = NodeState(_tip(k, s.axes_uvw * 1.08))
    for k, axis in enumerate("XYZ"):
        states[f"{ROOT}/xyz/{axis}"] = NodeState(_tip(k, s.axes * 1.08))
    for i, (housing, rod) in enumerate(LEG_NODES):
        a, b = p.a[i], p.b[i]
        d = float(np.linalg.norm(b - a))
        u = (b - a) / d if d > 1e-12 else np.array([0.0, 0.0, 1.0])
        if assemblable:  # together housing and rod cover the longest leg this geometry reaches
            h_len, r_len = min(0.45 * s.leg_reach[i], d), min(0.6 * s.leg_reach[i], d)
            h_color, r_color = _HOUSING, _ROD
        else:
            h_len = r_len = 0.38 * d  # 24 % of the leg stays open: it does not close
            h_color, r_color = _HOUSING_BAD, _ROD_BAD
        states[f"{ROOT}/leg{i + 1}"] = NodeState((0.0, 0.0, 0.0))
        states[housing] = NodeState(_vec(a), _align_z(u), (1.0, 1.0, _length(h_len)), h_color, ghost)
        states[rod] = NodeState(_vec(b), _align_z(-u), (1.0, 1.0, _length(r_len)), r_color, ghost)
    above = p.mobile_origin + np.array([0.0, 0.0, 0.6 * s.scale])  # clear of the W axis
    states[STATUS_LABEL] = NodeState(_vec(above), visible=not assemblable)
    return states


class MechanismScene:
    """The mechanism in one viser scene (normally a ``ClientHandle.scene``: one student).

    Nodes are created on the first :meth:`show` and afterwards only their changed poses and
    looks are sent; a new geometry recreates just the nodes whose shape changed. Thread-safe:
    the app calls :meth:`show` from its event loop while viser may call :meth:`close` from its
    own thread when the browser leaves.
    """

    def __init__(
        self,
        scene_api: viser.SceneApi,
        atomic: Callable[[], AbstractContextManager[object]] | None = None,
        flush: Callable[[], None] | None = None,
    ) -> None:
        """``atomic`` (e.g. ``ClientHandle.atomic``) makes each update land in one frame;
        ``flush`` (e.g. ``ClientHandle.flush``) sends it at once.

        Why flush: viser sends in windows, and a message that comes after a quiet spell waits one
        window (1/60 s) before it goes out; an isolated change's pose then reached the page some
        20 ms after its frame, too late to be drawn in the frame that shows its plots.
        """
        self._api = scene_api
        self._atomic = atomic if atomic is not None else nullcontext
        self._flush = flush if flush is not None else _nothing
        self._lock = threading.Lock()
        self._geometry: Geometry | None = None
        self._handles: dict[str, viser.SceneNodeHandle] = {}
        self._specs: Mapping[str, NodeSpec] = {}
        self._sent: dict[str, NodeState] = {}
        self._closed = False

    @property
    def nodes(self) -> Mapping[str, viser.SceneNodeHandle]:
        """The live viser handles by node name (read-only view, for tests and tools)."""
        return MappingProxyType(self._handles)

    @property
    def closed(self) -> bool:
        return self._closed

    def show(self, geometry: Geometry, alpha: float, beta: float, assemblable: bool) -> None:
        """Draw the mechanism at (alpha, beta): real angles; ``assemblable=False`` for real
        parts of a complex solution. A no-op once :meth:`close` was called."""
        states = node_states(geometry, alpha, beta, assemblable)
        with self._lock:
            if self._closed:
                return
            with self._atomic():
                if geometry != self._geometry:
                    self._rebuild(geometry, states)
                for name, state in states.items():
                    self._apply(name, state)
            self._flush()

    def remove(self) -> None:
        """Remove every node; a later :meth:`show` draws the mechanism again."""
        with self._lock:
            self._remove_all()

    def close(self) -> None:
        """Remove every node and ignore further :meth:`show` calls (the client has left)."""
        with self._lock:
            self._closed = True
            self._remove_all()

    def _remove_all(self) -> None:
        root = self._handles.get(ROOT)
        if root is not None:
            root.remove()  # cascades through every descendant in this client's scope
        self._handles.clear()
        self._sent.clear()
        self._specs = {}
        self._geometry = None

    def _rebuild(self, geometry: Geometry, states: Mapping[str, NodeState]) -> None:
        specs = build_spec(geometry)
        stale = {n for n in self._specs if specs.get(n) != self._specs[n]}
        stale |= {n for n in self._specs if any(n.startswith(f"{t}/") for t in stale)}
        for name in sorted(stale):  # parents sort before their children
            if name.rsplit("/", 1)[0] not in stale:
                self._handles[name].remove()  # cascades to the (stale) children
        for name in stale:
            self._handles.pop(name, None)
            self._sent.pop(name, None)
        for name, spec in specs.items():
            if name not in self._handles:
                self._handles[name] = self._create(name, spec, states[name])
                self._sent[name] = states[name]
        self._specs = specs
        self._geometry = geometry

    def _create(self, name: str, spec: NodeSpec, state: NodeState) -> viser.SceneNodeHandle:
        api = self._api
        if spec.kind == "frame":
            show_axes, length, radius = spec.shape
            assert isinstance(length, float) and isinstance(radius, float)
            return api.add_frame(name, show_axes=bool(show_axes), axes_length=length,
                                 axes_radius=radius, position=state.position, wxyz=state.wxyz,
                                 visible=state.visible)
        if spec.kind == "label":
            return api.add_label(name, str(spec.shape[0]), position=state.position,
                                 visible=state.visible, anchor="bottom-center",
                                 font_screen_scale=0.8)
        mesh = _mesh(spec.shape)
        return api.add_mesh_simple(name, mesh.vertices, mesh.faces,
                                   color=state.color or _FIXED, opacity=state.opacity,
                                   scale=state.scale, position=state.position, wxyz=state.wxyz,
                                   visible=state.visible)

    def _apply(self, name: str, state: NodeState) -> None:
        sent = self._sent[name]
        if sent == state:
            return
        handle = self._handles[name]
        if state.position != sent.position:
            handle.position = state.position
        if state.wxyz != sent.wxyz:
            handle.wxyz = state.wxyz
        if state.visible != sent.visible:
            handle.visible = state.visible
        if isinstance(handle, viser.MeshHandle):
            if state.scale != sent.scale:
                handle.scale = state.scale
            if state.color != sent.color and state.color is not None:
                handle.color = state.color
            if state.opacity != sent.opacity:
                handle.opacity = state.opacity
        self._sent[name] = state


def _nothing() -> None:
    pass


# ---- sizes and shapes -------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _Sizes:
    scale: float
    axes: float
    axes_uvw: float
    axes_r: float
    joint: float
    post_r: float
    column_r: float
    housing_r: float
    rod_r: float
    plate_t: float
    margin: float
    leg_reach: tuple[float, float]


@functools.lru_cache(maxsize=64)
def _sizes(geometry: Geometry) -> _Sizes:
    # Everything is proportional to the mechanism's own size so any laboratory scale looks alike.
    s = geometry.scale
    top = np.array([0.0, 0.0, geometry.r])
    reach = tuple(float(np.linalg.norm(a) + np.linalg.norm(top + np.array(b)))
                  for a, b in ((geometry.a1, geometry.b1), (geometry.a2, geometry.b2)))
    return _Sizes(scale=s, axes=0.55 * s, axes_uvw=0.35 * s, axes_r=0.012 * s, joint=0.05 * s,
                  post_r=0.022 * s, column_r=0.035 * s, housing_r=0.04 * s, rod_r=0.022 * s,
                  plate_t=0.03 * s, margin=0.15 * s, leg_reach=(reach[0], reach[1]))


def _fixed_plate(geometry: Geometry, s: _Sizes) -> tuple[Vector3, Vector3]:
    """(extents, centre) of the base plate: under the origin joint and A_1, A_2."""
    pts = np.array([(0.0, 0.0, 0.0), geometry.a1, geometry.a2])
    lo, hi = pts.min(axis=0) - s.margin, pts.max(axis=0) + s.margin
    top = float(pts[:, 2].min()) - s.joint
    ext = (float(hi[0] - lo[0]), float(hi[1] - lo[1]), s.plate_t)
    return ext, (float(lo[0] + hi[0]) / 2, float(lo[1] + hi[1]) / 2, top - s.plate_t / 2)


def _fixed_posts(geometry: Geometry, s: _Sizes) -> list[tuple[str, Vector3, float]]:
    """(name, base, length) of the vertical posts from the base plate up to each fixed joint."""
    top = min(0.0, geometry.a1[2], geometry.a2[2]) - s.joint
    joints = (("post0", (0.0, 0.0, 0.0)), ("post1", geometry.a1), ("post2", geometry.a2))
    return [(name, (p[0], p[1], top), p[2] - top) for name, p in joints]


def _mobile_plate(geometry: Geometry, s: _Sizes) -> tuple[Vector3, Vector3]:
    """(extents, centre) of the mobile plate in UVW, at the mobile origin, under the B_i."""
    pts = np.array([(0.0, 0.0), geometry.b1[:2], geometry.b2[:2]])
    lo, hi = pts.min(axis=0) - 0.5 * s.margin, pts.max(axis=0) + 0.5 * s.margin
    ext = (float(hi[0] - lo[0]), float(hi[1] - lo[1]), 0.5 * s.plate_t)
    return ext, (float(lo[0] + hi[0]) / 2, float(lo[1] + hi[1]) / 2, geometry.r)


@functools.lru_cache(maxsize=256)
def _mesh(shape: tuple[object, ...]) -> trimesh.Trimesh:
    """The trimesh primitive for a shape recipe; cylinders run from z=0 to z=length."""
    kind, *size = shape
    dims = [float(v) for v in size if isinstance(v, int | float)]
    if kind == "box":
        return trimesh.creation.box(extents=dims)
    if kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=2, radius=dims[0])
    if kind == "cylinder":
        radius, length = dims
        mesh = trimesh.creation.cylinder(radius=radius, height=max(length, 1e-9), sections=24)
        mesh.apply_translation((0.0, 0.0, max(length, 1e-9) / 2))
        return mesh
    if kind == "cross":  # a universal joint: two crossed pins and a hub
        size_ = dims[0]
        pins = []
        for axis in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)):
            pin = trimesh.creation.cylinder(radius=0.3 * size_, height=2.4 * size_, sections=16)
            pin.apply_transform(trimesh.geometry.align_vectors((0.0, 0.0, 1.0), axis))
            pins.append(pin)
        pins.append(trimesh.creation.box(extents=(size_, size_, size_)))
        return trimesh.util.concatenate(pins)
    raise ValueError(f"unknown shape {shape!r}")


# ---- small vector helpers ---------------------------------------------------------------------


def _real_angle(name: str, value: float) -> float:
    if isinstance(value, complex) or not isinstance(value, int | float | np.floating):
        raise TypeError(f"{name} must be a real number (pass the real part), got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return number


def _length(value: float) -> float:
    """A housing's or rod's length (its mesh's z scale) to a nanometre, at least one: the float noise
    of a solved pose (~1e-13) is no change. A new scale costs the 3D view a React commit and a
    frame more than a new pose (app/viser_bridge.py's lean frames)."""
    return max(round(value, 9), 1e-9)


def _vec(v: FloatArray) -> Vector3:
    return (float(v[0]), float(v[1]), float(v[2]))


def _tip(axis: int, length: float) -> Vector3:
    tip = [0.0, 0.0, 0.0]
    tip[axis] = length
    return (tip[0], tip[1], tip[2])


def _align_z(u: FloatArray) -> Quaternion:
    """The unit quaternion turning e_z onto the direction u (shortest arc, exact for +-e_z)."""
    n = float(np.linalg.norm(u))
    if n < 1e-15:
        return _IDENTITY
    x, y, z = (float(c) / n for c in u)
    if z < -1.0 + 1e-12:
        return (0.0, 1.0, 0.0, 0.0)  # half turn about X
    w = 1.0 + z
    norm = math.sqrt(w * w + x * x + y * y)
    return (w / norm, -y / norm, x / norm, 0.0)


def _rotation_wxyz(m: FloatArray) -> Quaternion:
    """Unit quaternion of a rotation matrix (Shepperd's method, stable for every angle)."""
    t = float(m[0, 0] + m[1, 1] + m[2, 2])
    if t > 0.0:
        k = 2.0 * math.sqrt(1.0 + t)
        q = (0.25 * k, (m[2, 1] - m[1, 2]) / k, (m[0, 2] - m[2, 0]) / k, (m[1, 0] - m[0, 1]) / k)
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        k = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = ((m[2, 1] - m[1, 2]) / k, 0.25 * k, (m[0, 1] + m[1, 0]) / k, (m[0, 2] + m[2, 0]) / k)
    elif m[1, 1] >= m[2, 2]:
        k = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = ((m[0, 2] - m[2, 0]) / k, (m[0, 1] + m[1, 0]) / k, 0.25 * k, (m[1, 2] + m[2, 1]) / k)
    else:
        k = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = ((m[1, 0] - m[0, 1]) / k, (m[0, 2] + m[2, 0]) / k, (m[1, 2] + m[2, 1]) / k, 0.25 * k)
    w, x, y, z = (float(c) for c in q)
    if w < 0.0:  # one canonical sign, so equal rotations give equal tuples (fewer messages)
        w, x, y, z = -w, -x, -y, -z
    return (w, x, y, z)
