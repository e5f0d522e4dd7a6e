"""Panel p8: the constraint curves e1 = 0 (red) and e2 = 0 (blue) in the real (alpha, beta) plane.

Each constraint is ``e = f(alpha)^T E g(beta)`` (``model.trig_forms``), so for a fixed alpha it reads
``A + B cos(beta) + C sin(beta) = 0`` with A, B, C affine in (cos alpha, sin alpha), and has the two
closed-form roots ``beta = phi +- omega``, ``phi = atan2(C, B)``, ``omega = atan2(sqrt(D), -A)``,
where ``D = B^2 + C^2 - A^2`` is a trigonometric polynomial of degree 2 in alpha. Its real zeros, the
unit-circle roots of the quartic ``z^2 D`` in ``z = exp(i alpha)`` (no trouble at alpha = pi), are
where the curve has a vertical tangent (simple zeros) or crosses itself / touches (double zeros).
Between two consecutive zeros with D > 0 the two roots form one closed loop, ``phi + omega`` forward
and ``phi - omega`` back, parametrised by ``alpha = lo + (hi - lo) (1 - cos theta) / 2`` so that the
square-root behaviour at the ends becomes smooth in theta; the samples are then redistributed to
equal arc length. Every sample is an exact point of the curve (up to rounding), crossing points
(nodes) and vertical tangents are samples, and the polylines are cut at the seams of the torus
[-pi, pi]^2 with the seam points projected back onto the curve in closed form.

The intersections are the distinct real solutions of ``solver.solve`` (one point per solution,
with its multiplicity), so that panel p8 always shows the same points as the other panels; at a
self-motion they are the isolated solutions and ``shared`` holds the common component.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from kinematics import model
from kinematics.geometry import Geometry
from kinematics.solver import ForwardSolution, Status, solve

Array = NDArray[np.float64]
Polylines = tuple[Array, ...]

PI = np.pi
TWO_PI = 2 * np.pi
# Target arc length (radians, in the (alpha, beta) plane) between consecutive samples.
SPACING = 0.01
_FIRST_PASS = 97
_FIRST_THETA = np.linspace(0, TWO_PI, _FIRST_PASS)
# Roots of z^2 D this close to the unit circle are real zeros of D (a double zero spreads ~1e-8).
_ON_CIRCLE = 1e-6
# Complex roots this close to the circle are near-crossings: sampled densely around.
_NEAR_CIRCLE = 0.1
# Real zeros closer than this are one (double) zero split by rounding.
_MERGE = 2e-6
# |e| below this (relative to the size of its terms) along curve (1) marks the shared component.
_SHARED_TOLERANCE = 1e-8


@dataclass(frozen=True)
class ConstraintCurves:
    """The curves of Eqs. (1) and (2) at (d1, d2), as polylines in [-pi, pi]^2.

    ``curve1``, ``curve2``: tuples of (M, 2) arrays of (alpha, beta) points, each inside the square
    (a piece that reaches a seam ends exactly on it and continues from the opposite side).
    ``intersections``: (K, 2), the distinct real solutions of ``solve``; ``multiplicity``: (K,).
    ``shared``: polylines common to both curves (a self-motion, ``status == "self-motion"``).
    An isolated point of a curve (a leg at an extreme length) is a two-point polyline of length 0.
    """

    geometry: Geometry
    d1: float
    d2: float
    status: Status
    curve1: Polylines
    curve2: Polylines
    intersections: Array
    multiplicity: NDArray[np.int_]
    shared: Polylines


def _leg_form(geometry: Geometry, d: float, leg: int) -> Array:
    form = model.trig_forms(geometry)[leg].copy()
    form[0, 0] -= d * d
    return form


def _basis(angle: Array) -> Array:
    out = np.empty((*np.shape(angle), 3))
    out[..., 0] = 1.0
    out[..., 1] = np.cos(angle)
    out[..., 2] = np.sin(angle)
    return out


def _closed_form(abc: Array) -> tuple[Array, Array, Array]:
    """(phi, omega, D) for A + B cos x + C sin x = 0: roots x = phi +- omega where D >= 0."""
    a, b, c = abc[..., 0], abc[..., 1], abc[..., 2]
    disc = b * b + c * c - a * a
    return np.arctan2(c, b), np.arctan2(np.sqrt(np.maximum(disc, 0.0)), -a), disc


def _nearest_root(abc: Array, guess: float) -> float:
    """The root of A + B cos x + C sin x nearest to ``guess`` (returned near ``guess``)."""
    a, b, c = (float(v) for v in abc)
    phi, omega = math.atan2(c, b), math.atan2(math.sqrt(max(b * b + c * c - a * a, 0.0)), -a)
    moves = [(root - guess + PI) % TWO_PI - PI for root in (phi + omega, phi - omega)]
    return guess + min(moves, key=abs)


def _circle_zeros(form: Array) -> tuple[Array, Array, Array]:
    """Real zeros of D(alpha) (merged, sorted), and near-real ones: (zeros, near, near widths)."""
    a, b, c = (_laurent_square(*column) for column in form.T.tolist())
    poly = [bk + ck - ak for ak, bk, ck in zip(a, b, c, strict=True)]
    scale = max(map(abs, poly))
    empty = np.array([])
    if scale == 0:
        return empty, empty, empty
    while len(poly) > 1 and abs(poly[-1]) <= 1e-14 * scale:
        poly = poly[1:-1]  # D is symmetric (c_-k = conj c_k): the degree drops at both ends
    if len(poly) < 2:
        return empty, empty, empty
    z = _roots(poly)
    log_modulus = np.abs(np.log(np.maximum(np.abs(z), 1e-300)))
    zeros = np.sort(np.angle(z[log_modulus < _ON_CIRCLE]))
    if zeros.size > 1:  # merge the two halves of a double zero (also across the seam)
        gaps = np.diff(zeros, append=zeros[0] + TWO_PI)
        keep = gaps > _MERGE
        zeros = zeros[:1] if not keep.any() else zeros[np.roll(keep, 1)]
    near = (log_modulus >= _ON_CIRCLE) & (log_modulus < _NEAR_CIRCLE)
    return zeros, np.angle(z[near]), log_modulus[near]


def _laurent_square(u0: float, u1: float, u2: float) -> list[complex]:
    """(u0 + u1 cos x + u2 sin x)^2 as ascending coefficients in z = exp(ix), times z^2."""
    p, q, r = complex(u1, u2) / 2, complex(u0), complex(u1, -u2) / 2
    return [p * p, 2 * p * q, q * q + 2 * p * r, 2 * q * r, r * r]


def _roots(ascending: list[complex]) -> NDArray[np.complex128]:
    """The roots of a polynomial (ascending coefficients, nonzero leading one): companion eigenvalues."""
    degree = len(ascending) - 1
    companion = np.zeros((degree, degree), dtype=complex)
    companion[1:, :-1] = np.eye(degree - 1)
    companion[:, -1] = np.array(ascending[:-1]) / -ascending[-1]
    return np.linalg.eigvals(companion)


def _branch_points(form: Array, alpha: Array, sign: Array | float) -> Array:
    """(alpha, phi + sign omega) for each alpha: the points of the curve above alpha."""
    phi, omega, _ = _closed_form(_basis(alpha) @ form)
    out = np.empty((alpha.size, 2))
    out[:, 0] = alpha
    out[:, 1] = phi + sign * omega
    return out


def _polish_node(form: Array, alpha: float) -> Array | None:
    """The crossing point (grad e = 0 on e = 0) at a double zero ``alpha`` of D, if there is one.

    The closed form only places it to ~1e-8 (a double root); Newton on grad e = 0 fixes that.
    """
    point = _branch_points(form, np.array([alpha]), np.array([1.0]))[0]
    size = np.abs(form).sum()
    for _ in range(8):
        a, b = point
        f = np.array([1.0, np.cos(a), np.sin(a)])
        g = np.array([1.0, np.cos(b), np.sin(b)])
        f1, g1 = np.array([0.0, -f[2], f[1]]), np.array([0.0, -g[2], g[1]])
        f2, g2 = np.array([0.0, -f[1], -f[2]]), np.array([0.0, -g[1], -g[2]])
        gradient = np.array([f1 @ form @ g, f @ form @ g1])
        hessian = np.array([[f2 @ form @ g, f1 @ form @ g1], [f1 @ form @ g1, f @ form @ g2]])
        if abs(np.linalg.det(hessian)) <= 1e-12 * size * size:
            return None
        step = np.linalg.solve(hessian, gradient)
        point = point - step
        if np.abs(step).max() < 1e-15:
            break
    f = np.array([1.0, np.cos(point[0]), np.sin(point[0])])
    g = np.array([1.0, np.cos(point[1]), np.sin(point[1])])
    moved = abs(np.mod(point[0] - alpha + PI, TWO_PI) - PI)
    if abs(f @ form @ g) > 1e-14 * size or moved > 1e-5:
        return None
    return point


def _sorted_unique(values: Array) -> Array:
    values = np.sort(values)
    return values[np.concatenate([[True], np.diff(values) > 0])]


class _Piece:
    """One closed loop (or one full-circle branch) of the curve, parametrised by theta in [0, 2 pi].

    ``ends``: exact beta for the loop's ends (alpha = lo at theta = 0, 2 pi; hi at theta = pi),
    where these are crossing points of the curve.
    """

    def __init__(self, form: Array, lo: float, hi: float, loop: bool, sign: float = 1.0,
                 hints: tuple[Array, Array] | None = None,
                 ends: tuple[float | None, float | None] = (None, None)) -> None:
        self.form, self.lo, self.hi, self.loop, self.sign = form, lo, hi, loop, sign
        self.hints, self.ends = hints, ends

    def points(self, theta: Array) -> Array:
        """The curve at ``theta`` (sorted, from 0 to 2 pi), beta unwrapped along it."""
        if self.loop:
            alpha = self.lo + (self.hi - self.lo) * (1 - np.cos(theta)) / 2
            sign: Array | float = np.where(theta <= PI, 1.0, -1.0)
        else:
            alpha = self.lo + theta * (self.hi - self.lo) / TWO_PI
            sign = self.sign
        out = _branch_points(self.form, alpha, sign)
        if self.loop:
            start, middle = self.ends
            if start is not None:
                out[theta == 0, 1] = start
                out[theta == TWO_PI, 1] = start
            if middle is not None:
                out[theta == PI, 1] = middle
        steps = np.diff(out[:, 1])
        out[1:, 1] = out[0, 1] + np.cumsum(steps - TWO_PI * np.round(steps / TWO_PI))  # unwrap
        return out

    def _theta_of(self, alpha: Array) -> Array:
        if not self.loop:
            return (alpha - self.lo) * TWO_PI / (self.hi - self.lo)
        first = np.arccos(np.clip(1 - 2 * (alpha - self.lo) / (self.hi - self.lo), -1, 1))
        return np.concatenate([first, TWO_PI - first])

    def sample(self, spacing: float) -> Array:
        theta = _FIRST_THETA  # 0, pi and 2 pi among them
        fixed = [0.0, PI, TWO_PI] if self.loop else [0.0, TWO_PI]
        if self.hints is not None and self.hints[0].size:
            centres, widths = self.hints
            offsets = np.array([-8, -4, -2, -1, -0.5, 0, 0.5, 1, 2, 4, 8])
            shifted = np.mod(centres - self.lo, TWO_PI) + self.lo
            dense = (shifted[:, None] + np.maximum(widths, 1e-6)[:, None] * offsets).ravel()
            dense = dense[(dense > self.lo) & (dense < self.hi)]
            theta = np.concatenate([theta, self._theta_of(dense)])
            fixed += list(self._theta_of(shifted[(shifted > self.lo) & (shifted < self.hi)]))
            theta = _sorted_unique(theta)
        first = self.points(theta)
        steps = np.hypot(*np.diff(first, axis=0).T)
        length = np.concatenate([[0.0], np.cumsum(steps)])
        count = int(np.clip(np.ceil(length[-1] / spacing), 16, 20000)) + 1
        resampled = np.interp(np.linspace(0, length[-1], count), length, theta)
        return self.points(_sorted_unique(np.concatenate([resampled, fixed])))


def _pieces(form: Array, spacing: float) -> tuple[list[_Piece], list[Array]]:
    """The loops/branches of one curve and its degenerate parts (isolated points, vertical lines)."""
    zeros, near, widths = _circle_zeros(form)
    hints = (near, widths)
    size = np.abs(form).sum()
    extras: list[Array] = []
    pieces: list[_Piece] = []
    if zeros.size == 0:
        abc = _basis(np.array([0.0])) @ form
        if _closed_form(abc)[2][0] > 0:
            pieces = [_Piece(form, -PI, PI, False, s, hints) for s in (1.0, -1.0)]
        return pieces, extras
    ends = np.append(zeros, zeros[0] + TWO_PI)
    starts, stops = ends[:-1], ends[1:]
    # A zero where A = B = C = 0 carries a whole vertical line: keep the loops' ends off it.
    vertical = np.abs(_basis(zeros) @ form).max(axis=-1) <= 1e-7 * size
    nudge = np.where(vertical, 1e-9, 0.0)
    exists = _closed_form(_basis((starts + stops) / 2) @ form)[2] > 0
    nodes: list[Array | None] = [None] * len(zeros)
    for i in range(len(zeros)):
        if exists[i] and exists[i - 1] and not vertical[i]:  # D touches 0 from above: a crossing
            nodes[i] = _polish_node(form, zeros[i])
    for i, (lo, hi, ok) in enumerate(zip(starts, stops, exists, strict=True)):
        j = (i + 1) % len(zeros)
        if not ok or hi - lo <= 2 * _MERGE:
            continue
        start, end = nodes[i], nodes[j]
        lo = lo + nudge[i] if start is None else start[0] + TWO_PI * np.round((lo - start[0]) / TWO_PI)
        hi = hi - nudge[j] if end is None else end[0] + TWO_PI * np.round((hi - end[0]) / TWO_PI)
        pieces.append(_Piece(form, lo, hi, True, hints=hints, ends=(
            None if start is None else float(start[1]), None if end is None else float(end[1]))))
    for i, zero in enumerate(zeros):
        if vertical[i]:  # the zero is double (1e-8 off): take it from the largest of A, B, C
            column = form[:, np.argmax(np.abs(form[1:]).sum(axis=0))]
            zero = _nearest_root(column, zero)
            beta = np.linspace(-PI, PI, int(np.ceil(TWO_PI / spacing)) + 1)
            extras.append(np.stack([np.full_like(beta, zero), beta], axis=-1))
        elif not exists[i] and not exists[i - 1]:  # D touches 0 from below: an isolated point
            point = _branch_points(form, np.array([zero]), np.array([1.0]))[0]
            extras.append(np.array([point, point]))
    return pieces, extras


def _seam_cells(points: Array) -> NDArray[np.int_]:
    return np.floor((points + PI) / TWO_PI).astype(int)


def _cut(points: Array, form: Array) -> list[Array]:
    """Cut an unwrapped polyline at the seams alpha, beta = (2k + 1) pi and fold it into the square."""
    cells = _seam_cells(points)
    crossing = np.flatnonzero((cells[1:] != cells[:-1]).any(axis=1))
    if not crossing.size:  # the whole polyline lies in one cell
        return [_fold(points, TWO_PI * cells[len(points) // 2])]
    after, seam_points = _seam_points(points, cells, crossing, form)
    joined = np.insert(points, after + 1, seam_points, axis=0)
    cut = np.insert(np.zeros(len(points), dtype=bool), after + 1, True)
    # Drop repeated points (a sample that was on a seam already), keeping the cut mark.
    repeat = np.zeros(len(joined), dtype=bool)
    repeat[1:] = np.abs(np.diff(joined, axis=0)).max(axis=1) < 1e-12
    keep = ~repeat | cut
    keep[np.flatnonzero(repeat & cut) - 1] = False
    joined, cut = joined[keep], cut[keep]
    bounds = [0, *np.flatnonzero(cut[1:-1]) + 1, len(joined) - 1]
    out = []
    for start, stop in itertools.pairwise(bounds):
        piece = joined[start:stop + 1]
        if len(piece) < 2 or np.abs(np.diff(piece, axis=0)).sum() < 1e-7:
            continue  # a sliver left over by a seam point that was projected onto the curve
        # The piece lies in one cell: find it from a point strictly inside (off the seams).
        mid = piece[len(piece) // 2] if len(piece) > 2 else piece.mean(axis=0)
        out.append(_fold(piece, TWO_PI * _seam_cells(mid[None, :])[0]))
    return out


def _seam_points(points: Array, cells: NDArray[np.int_], crossing: NDArray[np.intp], form: Array
                 ) -> tuple[NDArray[np.intp], Array]:
    """Where the polyline meets the seams between ``points[i]`` and ``points[i + 1]``, for each
    ``i`` in ``crossing``: (the ``i`` of each seam point, the (E, 2) seam points), in order along
    the polyline. The crossing is interpolated, then its other coordinate is put on the curve in
    closed form (the nearest root of A + B cos x + C sin x on that seam line).
    """
    low = np.minimum(cells[crossing], cells[crossing + 1])
    seams_per = np.abs(cells[crossing + 1] - cells[crossing]).ravel()  # per (crossing, axis)
    group = np.repeat(np.arange(seams_per.size), seams_per)
    within = np.arange(group.size) - np.repeat(np.cumsum(seams_per) - seams_per, seams_per)
    after, axis = crossing[group // 2], group % 2
    seam = (2 * (low.ravel()[group] + within) + 1) * PI
    a, b = points[after], points[after + 1]
    rows = np.arange(group.size)
    t = np.clip((seam - a[rows, axis]) / (b[rows, axis] - a[rows, axis]), 0, 1)
    order = np.lexsort((seam, axis, t, after))
    after, axis, seam, rows = after[order], axis[order], seam[order], rows[: order.size]
    seam_points = a[order] + t[order, None] * (b[order] - a[order])
    seam_points[rows, axis] = seam
    basis = _basis(seam)
    abc = np.where((axis == 0)[:, None], basis @ form, basis @ form.T)  # e at alpha = seam / beta = seam
    phi, omega, _ = _closed_form(abc)
    guess = seam_points[rows, 1 - axis]
    moves = np.mod(np.stack([phi + omega, phi - omega]) - guess + PI, TWO_PI) - PI
    seam_points[rows, 1 - axis] = guess + np.where(np.abs(moves[0]) <= np.abs(moves[1]), moves[0], moves[1])
    return after, seam_points


def _fold(piece: Array, shift: Array) -> Array:
    folded = piece - shift
    folded[np.abs(folded - PI) < 1e-9] = PI
    folded[np.abs(folded + PI) < 1e-9] = -PI
    return np.clip(folded, -PI, PI)


def constraint_curve_polylines(geometry: Geometry, d: float, leg: int, spacing: float = SPACING) -> Polylines:
    """The polylines of one constraint curve, e_leg = 0 with leg length d (leg 0 or 1), in [-pi, pi]^2,
    a sample per ``spacing`` of arc length (radians in the (alpha, beta) plane).

    Remembered (read-only arrays): curve (1) depends on d1 alone and curve (2) on d2 alone, so while a
    student drags one slider the other curve is not recomputed.
    """
    if leg not in (0, 1):
        raise ValueError(f"leg must be 0 or 1 (got {leg!r})")
    if not spacing > 0:
        raise ValueError(f"spacing must be > 0 (got {spacing!r})")
    return _polylines(geometry, float(d), leg, float(spacing))


@functools.lru_cache(maxsize=256)
def _polylines(geometry: Geometry, d: float, leg: int, spacing: float) -> Polylines:
    form = _leg_form(geometry, d, leg)
    pieces, extras = _pieces(form, spacing)
    out: list[Array] = []
    for piece in pieces:
        out.extend(_cut(piece.sample(spacing), form))
    for extra in extras:
        out.extend(_cut(extra, form) if np.ptp(extra) > 0 else [np.clip(extra, -PI, PI)])
    for line in out:
        line.flags.writeable = False
    return tuple(out)


def _relative_residual(geometry: Geometry, d: float, leg: int, points: Array) -> Array:
    form = _leg_form(geometry, d, leg)
    f, g = _basis(points[:, 0]), _basis(points[:, 1])
    value = np.einsum("ni,ij,nj->n", f, form, g)
    size = np.einsum("ni,ij,nj->n", np.abs(f), np.abs(form), np.abs(g))
    return np.abs(value) / size


def _shared(geometry: Geometry, d2: float, curve1: Polylines) -> Polylines:
    """The runs of curve (1) on which e2 vanishes too."""
    out: list[Array] = []
    for line in curve1:
        on = _relative_residual(geometry, d2, 1, line) <= _SHARED_TOLERANCE
        if not on.any():
            continue
        edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(np.int8), [0]])))
        for start, stop in zip(edges[::2], edges[1::2], strict=True):
            if stop - start >= 2:
                out.append(line[start:stop])
    return tuple(out)


def circular_mean(angles: Array) -> float:
    """The mean of nearby angles, across the seam too, wrapped into (-pi, pi]."""
    centre = angles[0]
    mean = centre + np.mean(np.mod(angles - centre + PI, TWO_PI) - PI)
    return float(PI - np.mod(PI - mean, TWO_PI))


def intersection_points(solution: ForwardSolution) -> tuple[Array, NDArray[np.int_]]:
    """The distinct real solutions of ``solution`` as (K, 2) (alpha, beta), and their multiplicities."""
    alpha, beta = solution.alpha.real.tolist(), solution.beta.real.tolist()
    real = solution.real.tolist()
    points, multiplicity = [], []
    for cluster in solution.clusters:
        if all(real[i] for i in cluster):
            points.append([_mean_angle([alpha[i] for i in cluster]), _mean_angle([beta[i] for i in cluster])])
            multiplicity.append(len(cluster))
    array = np.array(points, dtype=float).reshape(-1, 2)
    return array, np.array(multiplicity, dtype=int)


def _mean_angle(angles: list[float]) -> float:
    """``circular_mean`` of a few floats, without numpy's per-call cost."""
    centre = angles[0]
    mean = centre + sum((a - centre + PI) % TWO_PI - PI for a in angles) / len(angles)
    return PI - (PI - mean) % TWO_PI


def constraint_curves(geometry: Geometry, d1: float, d2: float, solution: ForwardSolution | None = None,
                      spacing: float = SPACING) -> ConstraintCurves:
    """Curves (1) and (2), their intersections (= the real solutions) and any shared component.

    ``solution`` (``solve(geometry, d1, d2)``) may be passed in when the caller has it already.
    ``spacing``: arc length between samples (a panel needs about a pixel's worth, not more).

    >>> from kinematics import preset
    >>> len(constraint_curves(preset("paper-default"), 0.314, 0.242).intersections)
    4
    """
    if solution is None:
        solution = solve(geometry, d1, d2)
    elif (solution.geometry, solution.d1, solution.d2) != (geometry, float(d1), float(d2)):
        raise ValueError("solution is not solve(geometry, d1, d2)")
    d1, d2 = solution.d1, solution.d2
    curve1 = constraint_curve_polylines(geometry, d1, 0, spacing)
    curve2 = constraint_curve_polylines(geometry, d2, 1, spacing)
    points, multiplicity = intersection_points(solution)
    shared: Polylines = ()
    if solution.status == "self-motion":
        shared = _shared(geometry, d2, curve1)
        if not shared and solution.self_motion is not None:
            shared = solution.self_motion.curves
    return ConstraintCurves(geometry, d1, d2, solution.status, curve1, curve2, points,
                            multiplicity, shared)
