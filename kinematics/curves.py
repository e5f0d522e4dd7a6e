"""Panel p8: the constraint curves e1 = 0 (red) and e2 = 0 (blue) in the real (alpha, beta) plane.

Each constraint is ``e = f(alpha)^T E g(beta)`` (``model.trig_forms``), so for a fixed alpha it reads
``A + B cos(beta) + C sin(beta) = 0`` with A, B, C affine in (cos alpha, sin alpha), and has the two
closed-form roots ``beta = phi +- omega``, ``phi = atan2(C, B)``, ``omega = atan2(sqrt(D), -A)``,
where ``D = B^2 + C^2 - A^2`` is a trigonometric polynomial of degree 2 in alpha. Its real zeros, the
unit-circle roots of the quartic ``z^2 D`` in ``z = exp(i alpha)`` (no trouble at alpha = pi; Ferrari's
closed form polished by Newton, checked against the quartic, else numpy's companion eigenvalues),
are where the curve has a vertical tangent (simple zeros) or crosses itself / touches (double zeros).

Between two consecutive zeros with D > 0 the two roots form one closed loop, ``phi + omega`` forward
and ``phi - omega`` back, parametrised by ``alpha = lo + (hi - lo) (1 - cos theta) / 2`` so that the
square-root behaviour at the ends becomes smooth in theta. Where D has no zero, the two roots are two
branches over the whole circle, parametrised the same way over theta in [0, pi]. Each half loop
(split further at a near-crossing) is a *segment*, sampled in two passes: a fixed grid measures its
arc length, then samples go at equal arc length (interpolated in theta); a step still longer than 1.5
spacings (a sharp turn the grid missed) has its segment sampled again on a grid refined by the
samples. Every sample is an exact point of the curve (up to rounding); crossing points (nodes) and
vertical tangents are samples.

The polylines are cut at the seams of the torus [-pi, pi]^2, the seam points projected back onto the
curve in closed form. The work is a fixed number of numpy calls per curve, on all its pieces at once
(a piece at a time, numpy's per-call cost on a few hundred points dominated), and where both curves
are needed (``constraint_curves``) on the pieces of both; the few scalars (the quartic, the nodes,
the seam points: at most two per seam line) are plain Python.

The intersections are the distinct real solutions of ``solver.solve`` (one point per solution,
with its multiplicity), so that panel p8 always shows the same points as the other panels; at a
self-motion they are the isolated solutions and ``shared`` holds the common component.
"""

from __future__ import annotations

import bisect
import cmath
import functools
import itertools
import math
import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from kinematics import model
from kinematics.geometry import Geometry
from kinematics.solver import ForwardSolution, Status, solve

Array = NDArray[np.float64]
Polylines = tuple[Array, ...]
_Form = list[list[float]]  # E as nested lists, rows (1, cos alpha, sin alpha), for scalar work
_Trig2 = tuple[float, float, float, float, float]  # d0 + d1 . (cos, sin) x + d2 . (cos, sin) 2x

PI = math.pi
TWO_PI = 2 * math.pi
# Target arc length (radians, in the (alpha, beta) plane) between consecutive samples.
SPACING = 0.01
# First pass on a segment: this grid of fractions of its theta range. On the two halves of a loop
# (theta in [0, pi] and [pi, 2 pi]) with (1 - cos theta) / 2 ready.
_FIRST_GRID = np.linspace(0.0, 1.0, 97)
_HALF_GRIDS = {(t0, t0 + PI): (t0 + PI * _FIRST_GRID, (1.0 - np.cos(t0 + PI * _FIRST_GRID)) / 2)
               for t0 in (0.0, PI)}
# A step longer than this many spacings has its segment sampled again (at most _REFINEMENTS times).
_LONGEST = 1.5
_REFINEMENTS = 4
_STEP = np.array([0, 1])  # a step: from a sample to the next
_DISCRIMINANT = np.array([-1.0, 1.0, 1.0])  # D = B^2 + C^2 - A^2 from the squares of (-A, B, C)
# At least this many steps per half loop (a tiny oval still looks like one), at most _MAX_STEPS.
_MIN_STEPS = 8
_MAX_STEPS = 10000
# Roots of z^2 D this close to the unit circle are real zeros of D (a double zero spreads ~1e-8).
_ON_CIRCLE = 1e-6
# Complex roots this close to the circle are near-crossings: sampled densely around.
_NEAR_CIRCLE = 0.1
# The first pass around a near-crossing: these multiples of its width either side.
_NEAR_OFFSETS = (-8.0, -4.0, -2.0, -1.0, -0.5, 0.5, 1.0, 2.0, 4.0, 8.0)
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


# --- Scalars in plain Python (numpy's per-call cost dominates on a few numbers) ----------------

def _abc(form: _Form, alpha: float) -> tuple[float, float, float]:
    """(A, B, C) at ``alpha``: e = A + B cos(beta) + C sin(beta)."""
    (a0, b0, c0), (a1, b1, c1), (a2, b2, c2) = form
    c, s = math.cos(alpha), math.sin(alpha)
    return a0 + a1 * c + a2 * s, b0 + b1 * c + b2 * s, c0 + c1 * c + c2 * s


def _abc_at_beta(form: _Form, beta: float) -> tuple[float, float, float]:
    """(A', B', C') at ``beta``: e = A' + B' cos(alpha) + C' sin(alpha)."""
    (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = form
    c, s = math.cos(beta), math.sin(beta)
    return a0 + a1 * c + a2 * s, b0 + b1 * c + b2 * s, c0 + c1 * c + c2 * s


def _bilinear(form: _Form, u: tuple[float, float, float], v: tuple[float, float, float]) -> float:
    return sum(u[i] * (form[i][0] * v[0] + form[i][1] * v[1] + form[i][2] * v[2]) for i in range(3))


def _roots_of(abc: tuple[float, float, float]) -> tuple[float, float]:
    """phi + omega, phi - omega: the roots of A + B cos x + C sin x (one double root where D <= 0)."""
    a, b, c = abc
    phi, omega = math.atan2(c, b), math.atan2(math.sqrt(max(b * b + c * c - a * a, 0.0)), -a)
    return phi + omega, phi - omega


def _nearest_root(abc: tuple[float, float, float], guess: float) -> float:
    """The root of A + B cos x + C sin x nearest to ``guess`` (returned near ``guess``)."""
    plus, minus = _roots_of(abc)
    plus, minus = (plus - guess + PI) % TWO_PI - PI, (minus - guess + PI) % TWO_PI - PI
    return guess + (plus if abs(plus) <= abs(minus) else minus)


def _is_vertical(form: _Form, size: float, alpha: float) -> bool:
    """Whether A = B = C = 0 at ``alpha`` (to 1e-7 of the size of E): e vanishes for every beta."""
    a, b, c = _abc(form, alpha)
    return abs(a) <= 1e-7 * size and abs(b) <= 1e-7 * size and abs(c) <= 1e-7 * size


def _wrap(angle: float) -> float:
    """``angle`` wrapped into (-pi, pi]."""
    return PI - (PI - angle) % TWO_PI


def _polish_node(form: _Form, size: float, alpha: float) -> tuple[float, float] | None:
    """The crossing point (grad e = 0 on e = 0) at a double zero ``alpha`` of D, if there is one.

    The closed form only places it to ~1e-8 (a double root); Newton on grad e = 0 fixes that.
    """
    a, b = alpha, _roots_of(_abc(form, alpha))[0]
    for _ in range(8):
        ca, sa, cb, sb = math.cos(a), math.sin(a), math.cos(b), math.sin(b)
        f, f1, f2 = (1.0, ca, sa), (0.0, -sa, ca), (0.0, -ca, -sa)
        g, g1, g2 = (1.0, cb, sb), (0.0, -sb, cb), (0.0, -cb, -sb)
        grad_a, grad_b = _bilinear(form, f1, g), _bilinear(form, f, g1)
        h_aa, h_ab, h_bb = _bilinear(form, f2, g), _bilinear(form, f1, g1), _bilinear(form, f, g2)
        det = h_aa * h_bb - h_ab * h_ab
        if abs(det) <= 1e-12 * size * size:
            return None
        step_a, step_b = (h_bb * grad_a - h_ab * grad_b) / det, (h_aa * grad_b - h_ab * grad_a) / det
        a, b = a - step_a, b - step_b
        if max(abs(step_a), abs(step_b)) < 1e-15:
            break
    value = _bilinear(form, (1.0, math.cos(a), math.sin(a)), (1.0, math.cos(b), math.sin(b)))
    if abs(value) > 1e-14 * size or abs(_wrap(a - alpha)) > 1e-5:
        return None
    return a, b


# --- The zeros of D: roots of a quartic in z = exp(i alpha) -------------------------------------

def _discriminant_form(form: _Form) -> _Trig2:
    """D = B^2 + C^2 - A^2 as (d0, d1 cos, d1 sin, d2 cos, d2 sin): the squares of the columns
    u0 + u1 cos x + u2 sin x of E, with cos^2 = (1 + cos 2x) / 2 and so on."""
    minus_a, b, c = (_squared(form[0][column], form[1][column], form[2][column]) for column in range(3))
    return (b[0] - minus_a[0] + c[0], b[1] - minus_a[1] + c[1], b[2] - minus_a[2] + c[2],
            b[3] - minus_a[3] + c[3], b[4] - minus_a[4] + c[4])


def _squared(u0: float, u1: float, u2: float) -> _Trig2:
    """(u0 + u1 cos x + u2 sin x)^2 as a trigonometric polynomial of degree 2 (``_Trig2``)."""
    return u0 * u0 + (u1 * u1 + u2 * u2) / 2, 2 * u0 * u1, 2 * u0 * u2, (u1 * u1 - u2 * u2) / 2, u1 * u2


def _discriminant(d: _Trig2, alpha: float) -> float:
    return (d[0] + d[1] * math.cos(alpha) + d[2] * math.sin(alpha) + d[3] * math.cos(2 * alpha)
            + d[4] * math.sin(2 * alpha))


def _quadratic_roots(c0: complex, c1: complex, c2: complex) -> list[complex]:
    """The roots of c2 z^2 + c1 z + c0 (c2 != 0), the larger one without cancellation."""
    root = cmath.sqrt(c1 * c1 - 4 * c2 * c0)
    if (c1.conjugate() * root).real < 0:
        root = -root
    q = -(c1 + root) / 2
    return [q / c2, c0 / q] if q != 0 else [0j, 0j]


def _cubic_root(a: complex, b: complex, c: complex) -> complex:
    """One root of z^3 + a z^2 + b z + c (Cardano, with the larger of the two cube-root candidates)."""
    p = b - a * a / 3
    q = (2 * a * a - 9 * b) * a / 27 + c
    root = cmath.sqrt(q * q / 4 + p * p * p / 27)
    w = -q / 2 + root if abs(-q / 2 + root) >= abs(-q / 2 - root) else -q / 2 - root
    if w == 0:
        return -a / 3
    u = w ** (1 / 3)
    return u - p / (3 * u) - a / 3


def _quartic_roots(c: list[complex]) -> list[complex]:
    """The roots of ``sum(c[k] z^k)`` (ascending, ``c[4] != 0``): Ferrari, then Newton on each root.

    The closed form is not backward stable (a large ``c[3] / c[4]`` costs digits in the shift), so
    each root is polished by Newton on the quartic itself (and ``_polynomial_roots`` checks the
    result). Simple roots come out to rounding; a double root, as from any method, to ~sqrt(eps).
    """
    inverse = 1 / c[4]
    a, b, cc, d = c[3] * inverse, c[2] * inverse, c[1] * inverse, c[0] * inverse
    # Depressed quartic y^4 + p y^2 + q y + r, z = y - a / 4.
    p = b - 3 * a * a / 8
    q = cc - a * b / 2 + a * a * a / 8
    r = d - a * cc / 4 + a * a * b / 16 - 3 * a * a * a * a / 256
    # Resolvent cubic m^3 - (p / 2) m^2 - r m + (p r / 2 - q^2 / 8): (y^2 + m)^2 = (s y - q / 2s)^2
    # with s^2 = 2 m - p. Take the root m with the largest |s| (the others by deflation).
    m = _cubic_root(-p / 2, -r, p * r / 2 - q * q / 8)
    for other in _quadratic_roots(-r + (m - p / 2) * m, m - p / 2, 1 + 0j):
        if abs(2 * other - p) > abs(2 * m - p):
            m = other
    s = cmath.sqrt(2 * m - p)
    if s == 0:  # biquadratic (q = 0)
        ys = [sign * cmath.sqrt(y2) for y2 in _quadratic_roots(r, p, 1 + 0j) for sign in (1, -1)]
    else:
        t = q / (2 * s)
        ys = _quadratic_roots(m + t, -s, 1 + 0j) + _quadratic_roots(m - t, s, 1 + 0j)
    return [_newton_polish(c, y - a / 4) for y in ys]


def _polynomial_roots(ascending: list[complex]) -> list[complex]:
    """The roots of a quadratic or a quartic (ascending coefficients, the leading one nonzero).

    In closed form, checked by multiplying the roots back into the polynomial; where that check
    fails (a widely spread quartic, with a leading coefficient ~1e-4 of the others or less,
    defeats Ferrari's formula), by the eigenvalues of the companion matrix (numpy).
    """
    roots = _quadratic_roots(*ascending) if len(ascending) == 3 else _quartic_roots(ascending)
    expanded = [ascending[-1]]  # ascending[-1] * prod(z - root), descending
    for root in roots:
        expanded = [*expanded, 0j]
        for k in range(len(expanded) - 1, 0, -1):
            expanded[k] -= root * expanded[k - 1]
    scale = max(map(abs, ascending))
    if max(abs(x - y) for x, y in zip(expanded, reversed(ascending), strict=True)) <= 1e-12 * scale:
        return roots
    degree = len(ascending) - 1
    companion = np.zeros((degree, degree), dtype=complex)
    companion[1:, :-1] = np.eye(degree - 1)
    companion[:, -1] = np.array(ascending[:-1]) / -ascending[-1]
    return np.linalg.eigvals(companion).tolist()


def _newton_polish(c: list[complex], z: complex, iterations: int = 4) -> complex:
    """Newton steps on ``sum(c[k] z^k)`` from ``z`` while they lower |p(z)| (and are not tiny)."""
    c0, c1, c2, c3, c4 = c
    best, best_value = z, math.inf
    for _ in range(iterations):
        value = (((c4 * z + c3) * z + c2) * z + c1) * z + c0
        if abs(value) >= best_value:
            break
        best, best_value = z, abs(value)
        slope = ((4 * c4 * z + 3 * c3) * z + 2 * c2) * z + c1
        if value == 0 or slope == 0:
            break
        step = value / slope
        z -= step
        if abs(step) <= 1e-12 * abs(z):  # converged (quadratically): the step needs no check
            return z
    return best


def _circle_zeros(d: _Trig2) -> tuple[list[float], list[tuple[float, float]]]:
    """Real zeros of D(alpha) (merged, sorted), and near-real ones as (angle, width) pairs."""
    one, two = complex(d[1], -d[2]) / 2, complex(d[3], -d[4]) / 2  # z^1, z^2 of D; z^-k: conjugates
    poly = [two.conjugate(), one.conjugate(), complex(d[0]), one, two]  # z^2 D, ascending
    scale = max(map(abs, poly))
    if scale == 0:
        return [], []
    while len(poly) > 1 and abs(poly[-1]) <= 1e-14 * scale:
        poly = poly[1:-1]  # D is symmetric (c_-k = conj c_k): the degree drops at both ends
    if len(poly) < 3:
        return [], []
    roots = _polynomial_roots(poly)
    zeros, near = [], []
    for z in roots:
        log_modulus = abs(math.log(max(abs(z), 1e-300)))
        if log_modulus < _ON_CIRCLE:
            zeros.append(cmath.phase(z))
        elif log_modulus < _NEAR_CIRCLE:
            near.append((cmath.phase(z), log_modulus))
    return _merge_double_zeros(sorted(zeros)), near


def _merge_double_zeros(zeros: list[float]) -> list[float]:
    """Keep the first zero of each cluster closer than _MERGE (clusters may wrap across the seam)."""
    if len(zeros) < 2:
        return zeros
    before = [zeros[-1] - TWO_PI, *zeros[:-1]]
    return [z for z, b in zip(zeros, before, strict=True) if z - b > _MERGE] or zeros[:1]


# --- The pieces of a curve ---------------------------------------------------------------------

class _Piece(NamedTuple):
    """One polyline before the seams are cut: ``alpha = lo + (hi - lo) (1 - cos theta) / 2`` and
    ``beta = phi + sign omega``, theta in [0, pi]; a loop comes back with ``-sign`` for theta in
    [pi, 2 pi]. ``start_beta`` / ``middle_beta``: exact beta at theta = 0 (and 2 pi) / at pi, where
    that end of the loop is a crossing point (alpha = lo / hi is then the node's alpha).
    ``split``: the loop's far end (alpha = hi) lies on a vertical line of the curve, where its two
    halves end at different beta: they are two polylines, not joined across that line.
    """

    lo: float
    hi: float
    loop: bool
    sign: float = 1.0
    start_beta: float | None = None
    middle_beta: float | None = None
    split: bool = False


def _vertical_line(rows: _Form, zero: float) -> float:
    """The alpha of the vertical line near the double zero ``zero`` of D: the root of the largest of
    A, B, C (a simple root) nearest to it."""
    column = max(range(3), key=lambda j: abs(rows[1][j]) + abs(rows[2][j]))
    return _nearest_root((rows[0][column], rows[1][column], rows[2][column]), zero)


def _pieces(form: Array, spacing: float) -> tuple[list[_Piece], list[tuple[float, float]], list[Array]]:
    """The loops/branches of one curve, its near-crossings, and its degenerate parts (isolated
    points, vertical lines) as finished polylines."""
    rows = form.tolist()
    size = sum(map(abs, rows[0] + rows[1] + rows[2]))
    d = _discriminant_form(rows)
    zeros, near = _circle_zeros(d)
    if not zeros:
        branches = [_Piece(-PI, PI, False, 1.0), _Piece(-PI, PI, False, -1.0)]
        return (branches if _discriminant(d, 0.0) > 0 else []), near, []
    count = len(zeros)
    # A zero where A = B = C = 0 carries a whole vertical line: keep the loops' ends off it. Such a
    # zero is double, so only placed to ~1e-8: put it on the line (a simple root of the largest of
    # A, B, C), lest the loops' nudged ends fall on the wrong side of it.
    vertical = [_is_vertical(rows, size, zero) for zero in zeros]
    zeros = [_vertical_line(rows, zero) if on_line else zero
             for zero, on_line in zip(zeros, vertical, strict=True)]
    ends = [*zeros, zeros[0] + TWO_PI]
    # exists[i]: D > 0 between zeros i and i + 1 (a loop there).
    exists = [_discriminant(d, (ends[i] + ends[i + 1]) / 2) > 0 for i in range(count)]
    nodes = [_polish_node(rows, size, zeros[i]) if exists[i] and exists[i - 1] and not vertical[i]
             else None for i in range(count)]  # D touches 0 from above: a crossing
    pieces = []
    for i in range(count):
        j = (i + 1) % count
        lo, hi = ends[i], ends[i + 1]
        if not exists[i] or hi - lo <= 2 * _MERGE:
            continue
        start, end = nodes[i], nodes[j]
        lo = lo + 1e-9 * vertical[i] if start is None else start[0] + TWO_PI * round((lo - start[0]) / TWO_PI)
        hi = hi - 1e-9 * vertical[j] if end is None else end[0] + TWO_PI * round((hi - end[0]) / TWO_PI)
        pieces.append(_Piece(lo, hi, True, 1.0, None if start is None else start[1],
                             None if end is None else end[1], vertical[j]))
    extras = []
    for i, zero in enumerate(zeros):
        if vertical[i]:
            line_alpha = _wrap(zero)
            beta = np.linspace(-PI, PI, math.ceil(TWO_PI / spacing) + 1)
            extras.append(np.stack([np.full_like(beta, line_alpha), beta], axis=-1))
        elif not exists[i] and not exists[i - 1]:  # D touches 0 from below: an isolated point
            beta = _roots_of(_abc(rows, zero))[0]
            extras.append(np.array([[_wrap(zero), _wrap(beta)]] * 2))
    return pieces, near, extras


# --- Sampling all pieces at once ---------------------------------------------------------------

class _Segments(NamedTuple):
    """The segments of all pieces of a curve, in order: a segment is a theta interval [t0, t1] of
    one piece on which the sign of omega is constant.

    ``columns``: per segment ``(lo, hi - lo, sign)``; ``t1``,
    ``min_steps``; ``opens``: True where the segment starts a piece (else it continues the previous
    one and shares its first sample with the previous segment's last). ``grid``: the first-pass
    thetas of each segment with their ``(1 - cos theta) / 2``; ``exact``: (segment, at its end?,
    beta) where a sample is a polished node. ``curves``: where the segments of several curves are
    sampled together (``_joined``), the first segment of each curve after the first.
    """

    columns: list[tuple[float, float, float]]
    t1: list[float]
    min_steps: list[int]
    opens: list[bool]
    grid: list[tuple[Array, Array]]
    exact: list[tuple[int, bool, float]]
    curves: tuple[int, ...] = ()


def _segments(pieces: list[_Piece], near: list[tuple[float, float]]) -> _Segments:
    columns: list[tuple[float, float, float]] = []
    t1s: list[float] = []
    min_steps: list[int] = []
    opens: list[bool] = []
    grid: list[tuple[Array, Array]] = []
    exact: list[tuple[int, bool, float]] = []
    for piece in pieces:
        edges = [0.0, PI, TWO_PI] if piece.loop else [0.0, PI]
        dense: list[float] = []
        for centre, width in near:  # a near-crossing: a sample there, dense first-pass samples around
            centre = (centre - piece.lo) % TWO_PI + piece.lo
            if piece.lo < centre < piece.hi:
                edges += _thetas(piece, centre)
            around = (centre + max(width, 1e-6) * offset for offset in _NEAR_OFFSETS)
            dense += [theta for alpha in around if piece.lo < alpha < piece.hi
                      for theta in _thetas(piece, alpha)]
        if near:
            edges = sorted(set(edges))
        first = len(columns)
        for t0, t1 in itertools.pairwise(edges):
            columns.append((piece.lo, piece.hi - piece.lo, piece.sign if t1 <= PI else -piece.sign))
            t1s.append(t1)
            min_steps.append(max(math.ceil(_MIN_STEPS * (t1 - t0) / PI), 1))
            opens.append(t0 == 0.0 or (t0 == PI and piece.split))
            inside = [theta for theta in dense if t0 < theta < t1]
            standard = _HALF_GRIDS.get((t0, t1))
            grid.append(standard if standard is not None and not inside else
                        _with_sin_squared(np.sort(np.concatenate([t0 + (t1 - t0) * _FIRST_GRID, inside]))))
        if piece.start_beta is not None:
            exact += [(first, False, piece.start_beta), (len(columns) - 1, True, piece.start_beta)]
        if piece.middle_beta is not None:
            exact.append((first + edges.index(PI) - 1, True, piece.middle_beta))
    return _Segments(columns, t1s, min_steps, opens, grid, exact)


def _joined(first: _Segments, second: _Segments) -> _Segments:
    """The segments of two curves, to be sampled in one pass (numpy's per-call cost, not the number
    of samples, is most of the sampling's: two curves together cost little more than one)."""
    shift = len(first.columns)
    return _Segments(first.columns + second.columns, first.t1 + second.t1, first.min_steps + second.min_steps,
                     first.opens + second.opens, first.grid + second.grid,
                     first.exact + [(index + shift, at_end, beta) for index, at_end, beta in second.exact],
                     (shift,))


def _with_sin_squared(theta: Array) -> tuple[Array, Array]:
    """(theta, sin^2(theta / 2)): sin^2(theta / 2) = t^2 / (1 + t^2), t = tan(theta / 2) (numpy's tan
    is several times faster than its cos)."""
    t = np.tan(0.5 * theta)
    t *= t
    return theta, t / (1.0 + t)


def _thetas(piece: _Piece, alpha: float) -> list[float]:
    """The thetas of ``piece`` at ``alpha`` (lo < alpha < hi): one per half."""
    theta = math.acos(min(max(1 - 2 * (alpha - piece.lo) / (piece.hi - piece.lo), -1.0), 1.0))
    return [theta, TWO_PI - theta] if piece.loop else [theta]


def _powers(form: Array) -> Array:
    """``(1 + u^2) (-A, B, C)`` as a quadratic in ``u = tan(alpha / 2)``: rows -A, B, C, columns the
    coefficients of 1, u, u^2 (as ``(1 + u^2) (1, cos alpha, sin alpha) = (1 + u^2, 1 - u^2, 2 u)``).
    ``form``: (3, 3), or (K, 3, 3) for K curves: their rows one after the other, (3 K, 3)."""
    rows = []
    for constant, cosine, sine in form.reshape(-1, 3, 3).tolist():
        rows += [[sign * (constant[j] + cosine[j]), sign * 2 * sine[j], sign * (constant[j] - cosine[j])]
                 for j, sign in ((0, -1.0), (1, 1.0), (2, 1.0))]
    return np.array(rows)


def _curve_points(powers: Array, params: Array, sin_squared: Array, splits: list[int]
                  ) -> tuple[Array, Array]:
    """(alpha, beta) at ``sin_squared`` = sin^2(theta / 2) for per-sample ``params`` (rows lo,
    hi - lo, sign, ...): ``alpha = lo + (hi - lo) sin^2(theta / 2)``, ``beta = phi + sign omega``.
    ``powers``: ``_powers`` of one or more curves, the samples of curve k + 1 from ``splits[k]`` on.

    Both with as few transcendental calls as possible: (A, B, C) is taken times ``1 + u^2`` (which
    changes neither phi nor omega), a quadratic in ``u = tan(alpha / 2)``, and ``beta`` is one
    angle, exp(i beta) ~ (B + i C)(-A + i sign sqrt D), so the samples cost one tan and one atan2.
    """
    alpha = params[1] * sin_squared
    alpha += params[0]
    u = np.empty((3, alpha.size))  # (1, u, u^2)
    u[0] = 1.0
    np.multiply(alpha, 0.5, out=u[1])
    np.tan(u[1], out=u[1])
    np.multiply(u[1], u[1], out=u[2])
    # Rows -A, B, C of each curve at every sample (one product: OpenBLAS does one this small on the
    # calling thread), then each sample's own.
    abc = powers @ u
    for k, (lo, hi) in enumerate(itertools.pairwise([*splits, alpha.size]), start=1):
        abc[:3, lo:hi] = abc[3 * k:3 * k + 3, lo:hi]
    abc = abc[:3]
    root = _DISCRIMINANT @ np.multiply(abc, abc, out=u)
    np.maximum(root, 0.0, out=root)
    np.sqrt(root, out=root)
    root *= params[2]
    minus_a, b, c = abc
    return alpha, np.arctan2(b * root + c * minus_a, b * minus_a - c * root)


def _sample(form: Array, segments: _Segments, spacing: float) -> tuple[Array, list[int]]:
    """All pieces sampled at about ``spacing`` of arc length, beta unwrapped along each piece:
    ((N, 2) points, the index where each piece starts). ``form``: (3, 3), or (K, 3, 3) for the
    K curves of ``segments`` (``_joined``).

    Where a step comes out longer than ``_LONGEST`` spacings (a sharp turn the grid did not
    resolve), the segment is sampled again from a grid refined by the samples just taken.
    """
    powers, grid = _powers(form), list(segments.grid)
    longest = (_LONGEST * spacing) ** 2
    for _ in range(_REFINEMENTS):
        theta, params, begins, ends = _equal_arc(powers, segments, grid, spacing)
        alpha, beta = _curve_points(powers, params, _with_sin_squared(theta)[1],
                                    [begins[index] for index in segments.curves])
        for index, at_end, node_beta in segments.exact:
            beta[ends[index] if at_end else begins[index]] = node_beta
        starts = [begin for begin, opens in zip(begins, segments.opens, strict=True) if opens]
        between = [start - 1 for start in starts[1:]]  # the steps from one piece to the next
        d_beta = beta[1:] - beta[:-1]
        jumps = np.rint(d_beta * (1 / TWO_PI))
        jumps[between] = 0.0
        d_beta -= TWO_PI * jumps
        squares = alpha[1:] - alpha[:-1]
        squares *= squares
        squares += d_beta * d_beta
        squares[between] = 0.0
        if squares.max() <= longest:
            break
        # Step i ends at sample i + 1: refine the segments those samples belong to.
        long = np.flatnonzero(squares > longest) + 1
        for index in set((np.searchsorted(begins, long, side="right") - 1).tolist()):
            grid[index] = _with_sin_squared(np.union1d(grid[index][0], theta[begins[index]:ends[index] + 1]))
    # Columns alpha and beta, beta unwrapped along each piece (1-D arrays until here: contiguous).
    points = np.empty((alpha.size, 2))
    points[:, 0] = alpha
    points[0, 1] = beta[0]
    np.subtract(beta[1:], TWO_PI * np.add.accumulate(jumps, out=jumps), out=points[1:, 1])
    return points, starts


def _equal_arc(powers: Array, segments: _Segments, grid: list[tuple[Array, Array]], spacing: float
               ) -> tuple[Array, Array, list[int], list[int]]:
    """Thetas at about ``spacing`` of arc length along each segment (a continuing one skips its first,
    shared, sample): (theta, per-sample rows lo, hi - lo, sign, ..., each segment's first and last
    sample). The arc length is measured on each segment's ``grid``."""
    counts = tuple(theta.size for theta, _ in grid)
    theta, sin_squared = _joined_grid(grid)
    alpha, beta = _curve_points(powers, np.array(segments.columns).T.repeat(counts, axis=1), sin_squared,
                                [sum(counts[:index]) for index in segments.curves])
    d_beta = beta[1:] - beta[:-1]
    d_beta -= TWO_PI * np.rint(d_beta * (1 / TWO_PI))
    d_alpha = alpha[1:] - alpha[:-1]
    d_alpha *= d_alpha
    d_alpha += d_beta * d_beta
    arc = np.empty(theta.size)
    arc[0] = 0.0
    np.sqrt(d_alpha, out=arc[1:])  # (np.hypot is several times slower)
    gaps, ends_of_grids = _grid_bounds(counts)
    arc[gaps] = 1.0  # a gap between segments: no interpolation across
    np.add.accumulate(arc, out=arc)
    at_ends = arc[ends_of_grids].tolist()
    # Per segment (a few, in Python): samples at arc length base + per_step * k (k: index on the curve).
    columns, samples, begins, ends = [], [], [], []
    end = -1
    count = len(counts)
    for column, opens, min_steps, arc_first, arc_last in zip(
            segments.columns, segments.opens, segments.min_steps, at_ends[:count], at_ends[count:],
            strict=True):
        length = arc_last - arc_first
        steps = min(max(math.ceil(length / spacing), min_steps), _MAX_STEPS)
        begin = end + 1
        per_step = length / steps
        columns.append((*column, arc_first - per_step * (begin - (not opens)), per_step))
        samples.append(steps + opens)
        begins.append(begin)
        end = begin + steps + opens - 1
        ends.append(end)
    params = np.array(columns).T.repeat(samples, axis=1)
    theta = np.interp(params[3] + params[4] * np.arange(params.shape[1]), arc, theta)
    theta[ends] = segments.t1  # exact ends: the vertical tangents and nodes are samples
    theta[[begin for begin, opens in zip(begins, segments.opens, strict=True) if opens]] = 0.0
    return theta, params, begins, ends


def _joined_grid(grid: list[tuple[Array, Array]]) -> tuple[Array, Array]:
    """All segments' first-pass thetas one after the other, and their sin^2(theta / 2)."""
    halves = tuple(_HALF_GRID_IDS.get(id(theta)) for theta, _ in grid)
    if None in halves:
        return np.concatenate([theta for theta, _ in grid]), np.concatenate([square for _, square in grid])
    return _standard_grid(halves)  # type: ignore[arg-type]


# The standard grids of _HALF_GRIDS by id (they live as long as the module: no other array has one).
_HALF_GRID_IDS = {id(theta): key for key, (theta, _) in _HALF_GRIDS.items()}


@functools.lru_cache(maxsize=64)
def _standard_grid(halves: tuple[tuple[float, float], ...]) -> tuple[Array, Array]:
    """``_joined_grid`` where every grid is one of _HALF_GRIDS (no near-crossing): the same few
    layouts every frame, so joined once (read-only)."""
    theta = np.concatenate([_HALF_GRIDS[half][0] for half in halves])
    sin_squared = np.concatenate([_HALF_GRIDS[half][1] for half in halves])
    theta.flags.writeable = sin_squared.flags.writeable = False
    return theta, sin_squared


@functools.lru_cache(maxsize=64)
def _grid_bounds(counts: tuple[int, ...]) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """For grids of ``counts`` points one after the other: the index of each grid's first point but
    the first one's, and of every grid's first point then every grid's last."""
    lasts = [total - 1 for total in itertools.accumulate(counts)]
    firsts = [last - count + 1 for last, count in zip(lasts, counts, strict=True)]
    return np.array(firsts[1:], dtype=np.intp), np.array(firsts + lasts, dtype=np.intp)


# --- Cutting at the seams ----------------------------------------------------------------------

class _SeamPoint(NamedTuple):
    """Where a polyline meets a seam between samples ``after`` and ``after + 1``: the point as the
    end of one part (``closing``) and the start of the next (``opening``), both in the square;
    ``on_sample``: the seam point is sample ``after`` (-1), ``after + 1`` (+1), or neither (0)."""

    after: int
    on_sample: int
    closing: tuple[float, float]
    opening: tuple[float, float]


def _cut(points: Array, starts: list[int], forms: list[Array], firsts: list[int]) -> list[list[Array]]:
    """Cut unwrapped polylines (``points``, each starting at an index of ``starts``) at the seams
    alpha, beta = (2k + 1) pi and fold the parts into the square: all polylines of one or two
    curves at once (curve k, of ``forms[k]``, from polyline ``firsts[k]`` on), the parts per curve.

    A sample in cell (i, j) of the lattice of seams, ``round(point / 2 pi)``, is shifted by
    -2 pi (i, j); a seam point is folded once as the end of the part before it and once as the
    start of the part after it.
    """
    cells = np.rint(points * (1 / TWO_PI))
    folded = points - TWO_PI * cells
    np.maximum(folded, -PI, out=folded)  # a sample a rounding error off [-pi, pi]
    np.minimum(folded, PI, out=folded)
    changed = cells[1:] != cells[:-1]
    crossed = changed[:, 0] | changed[:, 1]
    crossed[[start - 1 for start in starts[1:]]] = False  # from one piece to the next is no crossing
    (crossing,) = crossed.nonzero()
    splits = [starts[first] for first in firsts[1:]]  # the first sample of each curve after the first
    seams = _seam_points(points, crossing, [form.tolist() for form in forms], splits) if crossing.size else []
    joined = np.empty((len(points) + 2 * len(seams), 2))
    bounds: list[tuple[int, int]] = []  # of each part in joined
    curve_bounds = []  # the first part of each curve
    k = size = 0
    for index, (start, end) in enumerate(zip(starts, [*starts[1:], len(points)], strict=True)):
        if index in firsts:
            curve_bounds.append(len(bounds))
        low, begin = start, size
        while k < len(seams) and seams[k].after < end:
            seam = seams[k]
            high = seam.after + (seam.on_sample != -1)
            size += high - low
            joined[size - (high - low):size] = folded[low:high]
            joined[size] = seam.closing
            bounds.append((begin, size + 1))
            joined[size + 1] = seam.opening
            begin, size, low = size + 1, size + 2, seam.after + 1 + (seam.on_sample == 1)
            k += 1
        joined[size:size + end - low] = folded[low:end]
        size += end - low
        bounds.append((begin, size))
    return [[joined[begin:end] for begin, end in bounds[lo:hi]
             if end - begin > 4 or not _is_sliver(joined[begin:end])]  # (only a short part can be one)
            for lo, hi in zip(curve_bounds, [*curve_bounds[1:], len(bounds)], strict=True)]


def _is_sliver(part: Array) -> bool:
    """Fewer than two points, or a few within 1e-7: left over where a seam point was projected
    onto the curve next to a sample (or a corner) on the seam."""
    return len(part) < 2 or (len(part) <= 4 and float(np.abs(np.diff(part, axis=0)).sum()) < 1e-7)


def _seam_points(points: Array, crossing: NDArray[np.intp], forms: list[_Form], splits: list[int]
                 ) -> list[_SeamPoint]:
    """The seam points on the steps ``points[i] -> points[i + 1]`` for ``i`` in ``crossing``, in
    order along the polylines (a step past a corner crosses two seams, ordered along it); the
    samples of curve k + 1 (of ``forms[k + 1]``) start at ``splits[k]``.

    The crossing is interpolated, then its other coordinate is put on the curve in closed form (the
    nearest root of A + B cos x + C sin x on that seam line): at most two per seam line, so a few
    per curve, in plain Python.
    """
    out = []
    for after, (a, b) in zip(crossing.tolist(), points[crossing[:, None] + _STEP].tolist(), strict=True):
        form = forms[bisect.bisect_right(splits, after)]
        cell = [round(a[0] * (1 / TWO_PI)), round(a[1] * (1 / TWO_PI))]  # as _cut's np.rint
        crossings = []
        for axis in (0, 1):
            k, end = cell[axis], round(b[axis] * (1 / TWO_PI))
            while k != end:  # the seams from cell k to cell end (mostly one, on one of the axes)
                step = 1 if end > k else -1
                seam = (2 * k + step) * PI
                t = min(max((seam - a[axis]) / (b[axis] - a[axis]), 0.0), 1.0)
                crossings.append((t, axis, seam, step))
                k += step
        for t, axis, seam, step in sorted(crossings) if len(crossings) > 1 else crossings:
            other = 1 - axis
            guess = a[other] + t * (b[other] - a[other])
            value = _nearest_root(_abc(form, seam) if axis == 0 else _abc_at_beta(form, seam), guess)
            closing = _fold(value - TWO_PI * cell[other], axis, PI * step)
            cell[axis] += step
            opening = _fold(value - TWO_PI * cell[other], axis, -PI * step)
            out.append(_SeamPoint(after, -1 if t == 0.0 else 1 if t == 1.0 else 0, closing, opening))
    return out


def _fold(other: float, axis: int, on_seam: float) -> tuple[float, float]:
    """A seam point in the square: coordinate ``axis`` exactly ``on_seam`` (+-pi), the ``other``
    one (already shifted) snapped onto a seam too where it is within 1e-9 of it (a corner)."""
    other = PI if abs(other - PI) < 1e-9 else -PI if abs(other + PI) < 1e-9 else min(max(other, -PI), PI)
    return (on_seam, other) if axis == 0 else (other, on_seam)


def constraint_curve_polylines(geometry: Geometry, d: float, leg: int, spacing: float = SPACING) -> Polylines:
    """The polylines of one constraint curve, e_leg = 0 with leg length d (leg 0 or 1), in [-pi, pi]^2,
    a sample per ``spacing`` of arc length (radians in the (alpha, beta) plane).

    Remembered (read-only arrays): curve (1) depends on d1 alone and curve (2) on d2 alone, so while a
    student drags one slider the other curve is not recomputed.
    """
    if leg not in (0, 1):
        raise ValueError(f"leg must be 0 or 1 (got {leg!r})")
    return _polylines(geometry, float(d), leg, _checked_spacing(spacing))


def _checked_spacing(spacing: float) -> float:
    if not spacing > 0:
        raise ValueError(f"spacing must be > 0 (got {spacing!r})")
    return float(spacing)


class _Memo:
    """The polylines of the last ``size`` curves used, by (geometry, d, leg, spacing): as
    ``functools.lru_cache``, but it tells which of several curves it lacks, so that those are
    sampled together (``_compute``) while one that is still remembered is not sampled again."""

    def __init__(self, size: int) -> None:
        self._size = size
        self._lines: OrderedDict[tuple[Geometry, float, int, float], Polylines] = OrderedDict()
        self._lock = threading.Lock()  # the server calls in from several threads

    def __call__(self, geometry: Geometry, d: float, leg: int, spacing: float) -> Polylines:
        return self.curves(geometry, [(d, leg)], spacing)[0]

    def curves(self, geometry: Geometry, curves: list[tuple[float, int]], spacing: float) -> list[Polylines]:
        """The polylines of each curve (d, leg) of ``geometry``."""
        keys = [(geometry, d, leg, spacing) for d, leg in curves]
        with self._lock:
            found = [self._lines.get(key) for key in keys]
            for key, lines in zip(keys, found, strict=True):
                if lines is not None:
                    self._lines.move_to_end(key)
        missing = [i for i, lines in enumerate(found) if lines is None]
        if not missing:
            return found  # type: ignore[return-value]
        computed = _compute(geometry, [curves[i] for i in missing], spacing)
        with self._lock:
            for i, lines in zip(missing, computed, strict=True):
                found[i] = self._lines[keys[i]] = lines
            while len(self._lines) > self._size:
                self._lines.popitem(last=False)
        return found  # type: ignore[return-value]

    def cache_clear(self) -> None:
        with self._lock:
            self._lines.clear()


def _compute(geometry: Geometry, curves: list[tuple[float, int]], spacing: float) -> list[Polylines]:
    """The polylines of one or two curves (d, leg): the pieces of each, then all sampled in one pass."""
    forms = [_leg_form(geometry, d, leg) for d, leg in curves]
    found = [_pieces(form, spacing) for form in forms]
    out = [list(extras) for _, _, extras in found]
    drawn = [i for i, (pieces, _, _) in enumerate(found) if pieces]  # those with pieces to sample
    if drawn:
        segments = [_segments(found[i][0], found[i][1]) for i in drawn]
        joined = segments[0] if len(segments) == 1 else _joined(segments[0], segments[1])
        points, starts = _sample(np.array([forms[i] for i in drawn]), joined, spacing)
        firsts = [0, sum(segments[0].opens)][:len(drawn)]  # the first polyline of each curve
        for i, lines in zip(drawn, _cut(points, starts, [forms[i] for i in drawn], firsts), strict=True):
            out[i][:0] = lines
    for lines in out:
        for line in lines:
            line.flags.writeable = False
    return [tuple(lines) for lines in out]


# The curves last drawn (read-only arrays).
_polylines = _Memo(256)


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
        if len(cluster) == 1:  # the usual case: _mean_angle of one angle wraps it
            if real[cluster[0]]:
                points.append([_wrap(alpha[cluster[0]]), _wrap(beta[cluster[0]])])
                multiplicity.append(1)
        elif all(real[i] for i in cluster):
            points.append([_mean_angle([alpha[i] for i in cluster]), _mean_angle([beta[i] for i in cluster])])
            multiplicity.append(len(cluster))
    array = np.array(points, dtype=float).reshape(-1, 2)
    return array, np.array(multiplicity, dtype=int)


def _mean_angle(angles: list[float]) -> float:
    """``circular_mean`` of a few floats, without numpy's per-call cost."""
    centre = angles[0]
    return _wrap(centre + sum((a - centre + PI) % TWO_PI - PI for a in angles) / len(angles))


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
    # Both curves at once: a drag changes both lengths, and they are sampled together.
    curve1, curve2 = _polylines.curves(geometry, [(d1, 0), (d2, 1)], _checked_spacing(spacing))
    points, multiplicity = intersection_points(solution)
    shared: Polylines = ()
    if solution.status == "self-motion":
        shared = _shared(geometry, d2, curve1)
        if not shared and solution.self_motion is not None:
            shared = solution.self_motion.curves
    return ConstraintCurves(geometry, d1, d2, solution.status, curve1, curve2, points,
                            multiplicity, shared)
