"""The public forward solver: ``solve`` for one point, ``solve_batch`` for many.

``solve`` classifies what ``forward.rotated_point_lists`` finds (the pipeline of
``forward.raw_solutions``, solutions polished only where their residual exceeds ``POLISH_ABOVE``);
when all eight are simple and well conditioned, as at most points, it returns early (``_simple``):

* **Repair.** Where the back-substitution for t_beta is ill-conditioned (the two quadratics in
  t_beta are nearly proportional, so the Bezout kernel is noise), each root of either quadratic
  is tried and the one that best satisfies Eqs. (1)-(2) is polished. Two roots of Eq. (3) on the
  same *simple* solution (resolved to ``error_bound`` <= ``SIMPLE_BOUND``, see below) have the same
  alpha and different beta: they are given the two roots of the quadratic (``_split_shared_alpha``,
  run whenever two solutions are close: the Bezout row may look sound there).
* **Multiplicity.** A root of multiplicity m, computed in float64, spreads over about eps^(1/m)
  (1.5e-8 for m = 2, 6e-6 for m = 3). Alpha comes from the roots of Eq. (3), so m coalesced
  solutions agree in alpha to ``SPREAD * eps**(1/m) * size`` (max-norm over complex alpha, real
  part wrapped; size = 1 + the angles' magnitude). Beta is recovered from alpha, and where the
  kernel of J points along beta (as at the paper's cusps) a small error in alpha becomes a large
  one in beta: there the members spread up to ~2e-3 in beta. So m solutions are one m-fold
  solution when their alpha diameter is within that bound and either their beta diameter is too,
  or it is within ``BETA_SPREAD * size``, their centroid (the well-conditioned estimate of a
  cluster) is a singular solution (residual <= ``CENTROID_RESIDUAL``, |det D J| <=
  ``CENTROID_DET``) and they have genuinely coalesced (below). Two simple solutions closer than
  the alpha bound in both angles cannot be told from a multiple one in float64; two farther
  apart in alpha are never merged. The cluster is reported at its centroid, real when its
  imaginary parts are within the alpha bound or the cluster's own diameter (its conjugate, an
  m-fold solution of the real equations too, is then within the cluster's spread: the two are
  one, real).
* **Coalescence.** D J is J with each row divided by the size of its equation's terms (the scale
  of ``forward.residuals``): entries of at most ~1, the same for the geometry scaled by any
  factor, and a leg at an extreme length (a row of J vanishing) makes it singular, as it is,
  rather than being divided back to size one. ``error_bound`` = ||(D J)^-1|| (residual + eps) is
  how far a member may be from the solution it approximates, to first order. The members of an
  m-fold solution are each about as uncertain as the cluster is wide (x^m = eps has roots
  eps^(1/m) apart, each with the bound eps^(1/m) / m: diameter / bound ~ 2m, measured <= 3.5 at
  the paper's cusps and folds), whereas simple solutions delta apart near a fold have bounds of
  ~eps / delta, a ratio growing like delta^2 / eps (7e4 for two solutions 2e-5 apart on one
  alpha). So a cluster must have its diameter within ``COALESCENCE`` = SPREAD^2 times its
  members' largest bound: simple solutions are resolved down to ~SPREAD sqrt(eps) apart, the
  alpha bound's limit. (The centroid alone cannot tell: between two simple solutions on either
  side of a singular curve it may sit on the curve itself.)
* **Self-motion.** When Eq. (3) vanishes identically (all k_j below ``SELF_MOTION_TOLERANCE``
  relative to the scale |p|^2 |q|^2 of the resultant's terms), see ``self_motion``.
"""

from __future__ import annotations

import cmath
import itertools
import math
from dataclasses import dataclass, field
from functools import lru_cache
from operator import itemgetter
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kinematics import forward, model
from kinematics.geometry import Geometry, GeometryError
from kinematics.polynomial import reduce_rows
from kinematics.self_motion import SelfMotion, solve_self_motion

Status = Literal["regular", "singular", "self-motion"]
EPS = float(np.finfo(float).eps)
SPREAD = 10.0
BETA_SPREAD = 1e-2
CENTROID_RESIDUAL = 1e-6
CENTROID_DET = 1e-5
# A cluster's diameter over its members' largest ``error_bound``: ~2m for an m-fold solution.
COALESCENCE = SPREAD**2
# A solution float64 resolves this well is simple (see ``_split_shared_alpha``).
SIMPLE_BOUND = EPS**0.5 / SPREAD
# Clusters of up to this many solutions are looked for (the alpha bound grows with m).
MAX_MULTIPLICITY = 4
# Solutions this far from the real axis whose residual stays above RESIDUAL_AT_INFINITY are
# solutions at infinity (see ``_at_infinity``), flagged rather than passed off as solutions.
IM_INFINITY = 8.0
RESIDUAL_AT_INFINITY = 1e-8
SELF_MOTION_TOLERANCE = 1e-10
# A root of Eq. (3) whose Bezout row is this small relative to its quadratics is re-derived.
ROUTE_TOLERANCE = forward.DEGENERATE_ROUTE
# Solutions whose residual exceeds this after polishing get the alternative routes too.
RESIDUAL_TOLERANCE = 1e-12
MAX_LEG_LENGTH = 1e3


@dataclass(frozen=True)
class ForwardSolution:
    """All solutions at one point (d1, d2); arrays have one entry per solution.

    For a regular or singular point there are eight entries (an m-fold solution appears m times,
    each with ``multiplicity`` m); for self-motion only the isolated solutions.
    """

    geometry: Geometry
    d1: float
    d2: float
    status: Status
    alpha: NDArray[np.complex128]
    beta: NDArray[np.complex128]
    real: NDArray[np.bool_]
    multiplicity: NDArray[np.int_]
    residual: NDArray[np.float64]
    coefficients: NDArray[np.float64]
    self_motion: SelfMotion | None = None
    clusters: tuple[tuple[int, ...], ...] = field(default=())
    at_infinity: NDArray[np.bool_] | None = None

    @property
    def real_count(self) -> int:
        """Real solutions counted with multiplicity (a real double root counts twice)."""
        return int(self.real.sum())


def check_lengths(d1: object, d2: object) -> tuple[float, float]:
    """Validated leg lengths; ``GeometryError`` names the field and the allowed range."""
    checked = []
    for name, value in (("d1", d1), ("d2", d2)):
        if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
            raise GeometryError(name, "must be a number", value)
        number = float(value)
        if not math.isfinite(number) or not 0 < number <= MAX_LEG_LENGTH:
            raise GeometryError(name, f"must be a finite length in (0, {MAX_LEG_LENGTH:g}]", value)
        checked.append(number)
    return checked[0], checked[1]


def _wrapped_distance(a: NDArray[np.complex128], b: NDArray[np.complex128]) -> NDArray[np.float64]:
    difference = forward.wrap(a - b)
    return np.maximum(np.abs(difference.real), np.abs(difference.imag))


_PAIR_SPREAD = SPREAD * EPS ** 0.5
_TWO_PI = 2 * math.pi
_NO_SELF = np.diag(np.full(8, np.inf))


def _distances(alpha: NDArray[np.complex128], beta: NDArray[np.complex128]) -> NDArray[np.float64]:
    """The (n, n) matrix of ``_wrapped_distance`` maxed over alpha and beta."""
    angles = np.stack((alpha, beta))
    difference = angles[:, :, None] - angles[:, None, :]
    turns = np.mod(difference.real, 2 * np.pi)  # |wrap(x)| = min(x mod 2 pi, 2 pi - x mod 2 pi)
    distance = np.maximum(np.minimum(turns, 2 * np.pi - turns), np.abs(difference.imag))
    return distance.max(axis=0)


def _cluster(alpha: NDArray[np.complex128], beta: NDArray[np.complex128],
             distance: NDArray[np.float64] | None = None) -> list[list[int]]:
    n = len(alpha)
    if distance is None:
        distance = _distances(alpha, beta)
    # Groups grow from pairs of singletons, and a pair merges only within the pair threshold,
    # which is at most SPREAD eps^(1/2) (1 + hypot(max |alpha|, max |beta|)): past it, nothing does.
    nearest = (distance + _NO_SELF).min() if n == 8 else (distance + np.diag(np.full(n, np.inf))).min()
    if nearest > _PAIR_SPREAD * (1 + np.hypot(np.abs(alpha).max(), np.abs(beta).max())):
        return [[i] for i in range(n)]
    groups: list[list[int]] = [[i] for i in range(n)]
    owner = list(range(n))
    pairs = sorted((distance[i, j], i, j) for i in range(n) for j in range(i + 1, n))
    for _, i, j in pairs:
        gi, gj = owner[i], owner[j]
        if gi == gj:
            continue
        members = groups[gi] + groups[gj]
        diameter = distance[np.ix_(members, members)].max()
        size = np.hypot(np.abs(alpha[members]).mean(), np.abs(beta[members]).mean())
        if diameter <= SPREAD * EPS ** (1 / len(members)) * (1 + size):
            groups[gi] = members
            groups[gj] = []
            for m in members:
                owner[m] = gi
    return [g for g in groups if g]


def _scaled_jacobian(geometry: Geometry, d1: float, d2: float, alpha: complex, beta: complex
                     ) -> NDArray[np.complex128]:
    """J of Eq. (4) with row i divided by the size of e_i's terms, the scale of ``forward.residuals``.

    Its entries are at most ~1 (a term's derivative is bounded by the term for real angles), so
    |det| is singularity relative to the Jacobian's scale; unlike dividing by the rows' own norms,
    it does not blow a vanishing row (a leg at an extreme length) back up to size one.
    """
    forms = np.abs(model.trig_forms(geometry))
    f = np.array([1.0, abs(cmath.cos(alpha)), abs(cmath.sin(alpha))])
    g = np.array([1.0, abs(cmath.cos(beta)), abs(cmath.sin(beta))])
    scale = np.array([f @ forms[0] @ g + d1 * d1, f @ forms[1] @ g + d2 * d2])
    return model.jacobian(geometry, alpha, beta) / scale[:, None]


def _scaled_det(j: NDArray[np.complex128]) -> float:
    return float(abs(j[0, 0] * j[1, 1] - j[0, 1] * j[1, 0]))


def error_bound(geometry: Geometry, d1: float, d2: float, alpha: complex, beta: complex) -> float:
    """First-order bound on the distance (max-norm, radians) from (alpha, beta) to the solution it
    approximates: ||(D J)^-1|| (residual + EPS), D J the ``_scaled_jacobian``, the residual that of
    ``forward.residuals`` in the same scale (EPS: evaluating e_i rounds at that level). It is the
    size of the Newton correction a backward error of that size can call for; infinite where J is
    singular."""
    j = _scaled_jacobian(geometry, d1, d2, alpha, beta)
    det = _scaled_det(j)
    residual = float(np.ravel(forward.residuals(geometry, d1, d2, alpha, beta))[0])
    inverse_norm = max(abs(j[1, 1]) + abs(j[0, 1]), abs(j[1, 0]) + abs(j[0, 0]))
    return inverse_norm / det * (residual + EPS) if det > 0 else math.inf


def _angle_distances(angle: NDArray[np.complex128]) -> NDArray[np.float64]:
    difference = angle[:, None] - angle[None, :]
    turns = np.mod(difference.real, 2 * np.pi)
    return np.maximum(np.minimum(turns, 2 * np.pi - turns), np.abs(difference.imag))


def _centroid(angle: NDArray[np.complex128]) -> complex:
    return complex(angle[0] + forward.wrap(angle - angle[0]).mean())


def multiplicity_groups(geometry: Geometry, d1: float, d2: float, alpha: NDArray[np.complex128],
                        beta: NDArray[np.complex128]) -> list[list[int]]:
    """The solutions grouped into coincident ones (see the module docstring's multiplicity rule)."""
    n = len(alpha)
    size = 1 + float(np.hypot(np.abs(alpha).max(), np.abs(beta).max()))
    da, db = _angle_distances(alpha), _angle_distances(beta)

    def coincide(members: tuple[int, ...]) -> bool:
        index = np.ix_(members, members)
        bound = SPREAD * EPS ** (1 / len(members)) * size
        if da[index].max() > bound:
            return False
        spread_beta = db[index].max()
        if spread_beta <= bound:
            return True
        if spread_beta > BETA_SPREAD * size:
            return False
        a, b = _centroid(alpha[list(members)]), _centroid(beta[list(members)])
        residual = float(np.ravel(forward.residuals(geometry, d1, d2, a, b))[0])
        if residual > CENTROID_RESIDUAL or _scaled_det(
                _scaled_jacobian(geometry, d1, d2, a, b)) > CENTROID_DET:
            return False
        # Genuine coalescence: no member is a resolved simple solution (see the module docstring).
        diameter = max(da[index].max(), spread_beta)
        return diameter <= COALESCENCE * max(error_bound(geometry, d1, d2, alpha[i], beta[i])
                                             for i in members)

    linked = (da <= SPREAD * EPS ** (1 / MAX_MULTIPLICITY) * size) & (db <= BETA_SPREAD * size)
    np.fill_diagonal(linked, False)
    groups: list[list[int]] = []
    unseen = set(range(n))
    while unseen:  # connected components of the link graph, each split into coincident groups
        stack, component = [unseen.pop()], []
        while stack:
            i = stack.pop()
            component.append(i)
            for j in np.flatnonzero(linked[i]):
                if int(j) in unseen:
                    unseen.remove(int(j))
                    stack.append(int(j))
        rest = sorted(component)
        while rest:
            best: tuple[int, ...] = (rest[0],)
            for m in range(min(len(rest), MAX_MULTIPLICITY), 1, -1):
                found = next((c for c in itertools.combinations(rest, m) if coincide(c)), None)
                if found is not None:
                    best = found
                    break
            groups.append(list(best))
            rest = [i for i in rest if i not in best]
    return sorted(groups)


def _candidates(geometry: Geometry, d1: float, d2: float, alpha: complex) -> list[complex]:
    """Every root of either quadratic in t_beta at this alpha, as angles beta."""
    forms = model.trig_forms(geometry)
    out = []
    for form, d in ((forms[0], d1), (forms[1], d2)):
        c0, c1, c2 = forward.quadratics_in_beta(form, d, np.array(alpha))
        scale = abs(c0) + abs(c1) + abs(c2)
        if scale == 0:
            continue
        if abs(c2) > 1e-12 * scale:
            roots = np.roots([c2, c1, c0])
            out += [complex(forward.angle_from_homogeneous(np.array(t), np.array(1.0)))
                    for t in roots]
        else:  # a root at t = infinity
            out.append(complex(np.pi))
        if abs(c0) > 1e-12 * scale:  # roots near t = infinity, from the reversed quadratic
            roots = np.roots([c0, c1, c2])
            out += [complex(forward.angle_from_homogeneous(np.array(1.0), np.array(u)))
                    for u in roots]
        else:  # a root at t = 0
            out.append(0j)
    return out


def _polish_one(geometry: Geometry, d1: float, d2: float, alpha: complex,
                beta: complex) -> tuple[complex, complex, float]:
    a, b, _ = forward.newton_polish(geometry, d1, d2, np.array([[alpha]]), np.array([[beta]]), 8)
    a, b = forward.wrap(a), forward.wrap(b)
    res = forward.residuals(geometry, d1, d2, a, b)
    return complex(a[0, 0]), complex(b[0, 0]), float(res[0, 0])


def _repair(geometry: Geometry, d1: float, d2: float, alpha: NDArray[np.complex128],
            beta: NDArray[np.complex128], residual: NDArray[np.float64],
            route: NDArray[np.float64]) -> None:
    """Alternative routes for t_beta, in place (see the module docstring)."""
    bad = [int(i) for i in np.flatnonzero((route < ROUTE_TOLERANCE) | (residual > RESIDUAL_TOLERANCE))]
    while bad:
        # Roots of Eq. (3) that share alpha (a double root) are solutions with distinct beta: give
        # them the distinct candidates that stay on that alpha, best first.
        i = bad.pop(0)
        group = [i] + [j for j in bad if _wrapped_distance(alpha[j], alpha[i]) < 1e-6]
        bad = [j for j in bad if j not in group]
        found: list[tuple[float, complex, complex]] = []
        for candidate in _candidates(geometry, d1, d2, alpha[i]):
            a, b, res = _polish_one(geometry, d1, d2, alpha[i], candidate)
            if _wrapped_distance(a, alpha[i]) > 1e-4 or not math.isfinite(res):
                continue
            if all(_wrapped_distance(b, other) > 1e-6 for _, _, other in found):
                found.append((res, a, b))
        found.sort(key=itemgetter(0))
        for k, j in enumerate(group if found else []):
            res, a, b = found[min(k, len(found) - 1)]
            if res < residual[j]:
                alpha[j], beta[j], residual[j] = a, b, res


def _split_shared_alpha(geometry: Geometry, d1: float, d2: float, alpha: NDArray[np.complex128],
                        beta: NDArray[np.complex128], residual: NDArray[np.float64]) -> None:
    """Two roots of Eq. (3) on one simple solution: they share alpha, and the back-substitution
    (or the repair) gave both the same beta; the other beta is missing. In place.

    Simple: float64 resolves it to ``error_bound`` <= ``SIMPLE_BOUND``, far below what the members
    of a multiple solution have (eps^(1/m) / m >= 7e-9 for m >= 2). The Bezout route may look
    sound there (a double root of Eq. (3) makes it only nearly degenerate), so this runs whenever
    two solutions are close.
    """
    for group in _cluster(alpha, beta):
        if len(group) < 2 or not error_bound(geometry, d1, d2, alpha[group[0]], beta[group[0]]) <= (
                SIMPLE_BOUND):
            continue
        taken = [beta[group[0]]]
        for i in group[1:]:
            for candidate in _candidates(geometry, d1, d2, alpha[i]):
                a, b, res = _polish_one(geometry, d1, d2, alpha[i], candidate)
                if res <= RESIDUAL_TOLERANCE and all(_wrapped_distance(b, t) > 1e-6 for t in taken):
                    alpha[i], beta[i], residual[i] = a, b, res
                    taken.append(b)
                    break


def _order(alpha: NDArray[np.complex128], beta: NDArray[np.complex128],
           real: NDArray[np.bool_]) -> NDArray[np.intp]:
    # Real solutions first, then by real part of alpha, then beta: a stable, readable table.
    return np.lexsort((beta.real, alpha.imag, alpha.real, ~real))


# Solutions of the single-point path whose residual exceeds this get Newton steps on Eqs. (1)-(2).
POLISH_ABOVE = 1e-14
_SINGLETONS = tuple((i,) for i in range(8))


def solve(geometry: Geometry, d1: float, d2: float) -> ForwardSolution:
    """All solutions of the forward kinematics at (d1, d2), classified.

    >>> from kinematics import preset
    >>> solve(preset("paper-default"), 0.314, 0.242).real_count
    4
    """
    d1, d2 = check_lengths(d1, d2)
    k, rotation, chosen = forward.point_polynomial(geometry, d1, d2)
    coefficients = np.array(k)
    largest = max(max(k), -min(k))
    if _may_vanish(geometry, d1, d2, largest) and largest <= (
            SELF_MOTION_TOLERANCE * _resultant_scale(geometry, d1, d2)):
        motion, alpha, beta, residual = solve_self_motion(geometry, d1, d2)
        real = (np.abs(alpha.imag) <= forward.REAL_TOLERANCE) & (
            np.abs(beta.imag) <= forward.REAL_TOLERANCE)
        order = _order(alpha, beta, real)
        return ForwardSolution(geometry, d1, d2, "self-motion", alpha[order], beta[order],
                               real[order], np.ones(len(alpha), dtype=int), residual[order],
                               coefficients, motion, tuple((i,) for i in range(len(alpha))),
                               np.zeros(len(alpha), dtype=bool))
    alpha, beta, residual, route = forward.rotated_point_lists(geometry, d1, d2, rotation, chosen,
                                                               POLISH_ABOVE)
    if min(route) >= ROUTE_TOLERANCE and max(residual) <= RESIDUAL_TOLERANCE:
        rows = _sorted_rows(alpha, beta)
        if not _close_pair(rows, alpha, beta):
            return _simple(geometry, d1, d2, alpha, beta, residual, rows, coefficients, k)
    alpha, beta = np.array(alpha, dtype=complex), np.array(beta, dtype=complex)
    residual, route = np.array(residual), np.array(route)
    if ((route < ROUTE_TOLERANCE) | (residual > RESIDUAL_TOLERANCE)).any():
        _repair(geometry, d1, d2, alpha, beta, residual, route)
    _split_shared_alpha(geometry, d1, d2, alpha, beta, residual)
    groups = multiplicity_groups(geometry, d1, d2, alpha, beta)
    size = 1 + float(np.hypot(np.abs(alpha).max(), np.abs(beta).max()))
    multiplicity = np.ones(8, dtype=int)
    real = np.zeros(8, dtype=bool)
    for group in groups:
        multiplicity[group] = len(group)
        if len(group) == 1:
            i = group[0]
            real[i] = abs(alpha[i].imag) <= forward.REAL_TOLERANCE and abs(beta[i].imag) <= (
                forward.REAL_TOLERANCE)
            if real[i]:
                alpha[i], beta[i] = alpha[i].real, beta[i].real
            continue
        # A cluster is one solution, at its centroid (far better conditioned than its members).
        a, b = _centroid(alpha[group]), _centroid(beta[group])
        # Real when its conjugate, an m-fold solution too, is within the float64 spread of an
        # m-fold solution (the bound of ``multiplicity_groups``) or the cluster's own diameter.
        spread = max(SPREAD * EPS ** (1 / len(group)) * size,
                     float(_distances(alpha[group], beta[group]).max()))
        is_real = max(abs(a.imag), abs(b.imag)) <= spread
        if is_real:
            a, b = complex(a.real), complex(b.real)
        alpha[group], beta[group] = a, b
        residual[group] = float(np.ravel(forward.residuals(geometry, d1, d2, a, b))[0])
        real[group] = is_real
    order = _order(alpha, beta, real)
    rank = np.empty(8, dtype=int)
    rank[order] = np.arange(8)
    clusters = tuple(sorted(tuple(sorted(int(rank[i]) for i in g)) for g in groups))
    status: Status = "singular" if (multiplicity > 1).any() else "regular"
    # Also at infinity: solutions whose |Im| is so large that no float64 pose satisfies the
    # equations (t_beta = +-i when the legs' spherical joints lie on the body's own axis).
    unreachable = ((np.abs(alpha.imag) > IM_INFINITY) | (np.abs(beta.imag) > IM_INFINITY)) & (
        residual > RESIDUAL_AT_INFINITY)
    at_infinity = _at_infinity(coefficients, alpha) | unreachable
    return ForwardSolution(geometry, d1, d2, status, alpha[order], beta[order], real[order],
                           multiplicity[order], residual[order], coefficients, None, clusters,
                           at_infinity[order])


def _sorted_rows(alpha: list[complex], beta: list[complex]) -> list[tuple[float, float, float, int, bool]]:
    """(Re alpha, Im alpha, Re beta, index, is real) per solution, sorted: the order of both
    ``_close_pair`` (by Re alpha) and ``_simple`` (Im alpha is 0 for the real ones, as in _order)."""
    tolerance = forward.REAL_TOLERANCE
    rows = []
    for i, a in enumerate(alpha):
        b = beta[i]
        if abs(a.imag) <= tolerance and abs(b.imag) <= tolerance:
            rows.append((a.real, 0.0, b.real, i, True))
        else:
            rows.append((a.real, a.imag, b.real, i, False))
    rows.sort()
    return rows


def _close_pair(rows: list[tuple[float, float, float, int, bool]], alpha: list[complex],
                beta: list[complex]) -> bool:
    """Whether two solutions are linked as in ``multiplicity_groups`` (no multiple solution
    otherwise). Candidates come from ``rows``, sorted on Re(alpha): a linked pair is close in it."""
    size = 1 + math.hypot(max(map(abs, alpha)), max(map(abs, beta)))
    bound = SPREAD * EPS ** (1 / MAX_MULTIPLICITY) * size
    beta_bound = BETA_SPREAD * size
    count = len(rows)
    for position in range(count):
        i = rows[position][3]
        a, b = alpha[i], beta[i]
        for step in range(1, count):
            j = rows[(position + step) % count][3]
            c = alpha[j]
            gap = c.real - a.real if position + step < count else c.real - a.real + _TWO_PI
            if gap > bound:
                break
            if abs(a.imag - c.imag) <= bound:
                d = beta[j]
                rb = abs(b.real - d.real) % _TWO_PI
                if abs(b.imag - d.imag) <= beta_bound and min(rb, _TWO_PI - rb) <= beta_bound:
                    return True
    return False


_ONES = np.ones(8, dtype=int)
_NONE_AT_INFINITY = np.zeros(8, dtype=bool)
_REAL_FIRST = [np.array([True] * real + [False] * (8 - real)) for real in range(9)]


def _simple(geometry: Geometry, d1: float, d2: float, alpha: list[complex], beta: list[complex],
            residual: list[float], rows: list[tuple[float, float, float, int, bool]],
            coefficients: NDArray[np.float64], k: list[float]) -> ForwardSolution:
    """``solve``'s result when the eight solutions are simple and need no repair: as _order,
    real solutions first, each group by real part of alpha, imaginary part of alpha, beta."""
    real = [row[3] for row in rows if row[4]]
    order = real + [row[3] for row in rows if not row[4]]
    count = len(real)
    angles = np.array(([complex(alpha[i].real) for i in real] + [alpha[i] for i in order[count:]],
                       [complex(beta[i].real) for i in real] + [beta[i] for i in order[count:]]),
                      dtype=complex)
    at_infinity = (np.abs(angles[0].imag) > 8.0 if _has_infinite_factor(k)
                   else _NONE_AT_INFINITY.copy())
    return ForwardSolution(geometry, d1, d2, "regular", angles[0], angles[1],
                           _REAL_FIRST[count].copy(), _ONES.copy(),
                           np.array([residual[i] for i in order]), coefficients, None, _SINGLETONS,
                           at_infinity)


def _resultant_scale(geometry: Geometry, d1: float, d2: float) -> float:
    """|p|^2 |q|^2 with |.| the sum of the biquadratics' coefficient magnitudes at (d1, d2)."""
    p_size, q_size = _biquadratic_sizes(geometry, d1 * d1, d2 * d2)
    return float((p_size * q_size) ** 2)


def _biquadratic_sizes(geometry: Geometry, d1sq: ArrayLike, d2sq: ArrayLike) -> tuple[ArrayLike, ArrayLike]:
    fixed, shifted = _size_terms(geometry)
    return tuple(fixed[i] + sum(abs(v - dsq) for v in shifted[i])  # type: ignore[return-value]
                 for i, dsq in enumerate((d1sq, d2sq)))


def _may_vanish(geometry: Geometry, d1: float, d2: float, largest: float) -> bool:
    """A cheap necessary condition for self-motion: ``largest`` = max |k_j| within
    ``SELF_MOTION_TOLERANCE`` of an upper bound of ``_resultant_scale`` (|v - d^2| <= |v| + d^2)."""
    fixed, count = _size_bounds(geometry)
    # (1 + 1e-12): the bound's terms are summed in another order than the scale's.
    bound = (fixed[0] + count[0] * d1 * d1) * (fixed[1] + count[1] * d2 * d2) * (1 + 1e-12)
    return largest <= SELF_MOTION_TOLERANCE * bound * bound


@lru_cache(maxsize=64)
def _size_bounds(geometry: Geometry) -> tuple[tuple[float, float], tuple[int, int]]:
    """Per leg: sum |B_mn| (at d = 0) and the number of entries the length lowers."""
    fixed, shifted = _size_terms(geometry)
    return ((fixed[0] + sum(map(abs, shifted[0])), fixed[1] + sum(map(abs, shifted[1]))),
            (len(shifted[0]), len(shifted[1])))


@lru_cache(maxsize=64)
def _size_terms(geometry: Geometry) -> tuple[tuple[float, float], tuple[tuple[float, ...], ...]]:
    """Per leg: the summed |B_mn| of the entries the length does not touch, and those it lowers."""
    biq = model.biquadratics(geometry)
    mask = _LENGTH_TERM > 0
    fixed = tuple(float(np.abs(b[~mask]).sum()) for b in biq)
    shifted = tuple(tuple(float(v) for v in b[mask]) for b in biq)
    return fixed, shifted  # type: ignore[return-value]


def _at_infinity(coefficients: NDArray[np.float64] | list[float], alpha: NDArray[np.complex128]
                 ) -> NDArray[np.bool_]:
    """Roots of Eq. (3) at t_alpha = +-i: Im(alpha) is infinite there, not a finite solution.

    The half-angle substitution multiplies Eq. (1) by (1 + t_alpha^2); when both constraints'
    leading parts at Im(alpha) -> infinity share a root, Eq. (3) gains the factor (1 + t^2)
    (the aligned geometries of section 4.2 do). Such roots are reported with the large
    imaginary part float64 finds for them, and flagged.
    """
    k = coefficients if isinstance(coefficients, list) else coefficients.tolist()
    return np.abs(alpha.imag) > 8.0 if _has_infinite_factor(k) else np.zeros(len(alpha), dtype=bool)


def _has_infinite_factor(k: list[float]) -> bool:
    """Whether Eq. (3) has the factor 1 + t^2: P(i) = (k0 - k2 + k4 - k6 + k8) + i (k1 - k3 + k5 - k7)."""
    value = complex(k[0] - k[2] + k[4] - k[6] + k[8], k[1] - k[3] + k[5] - k[7])
    return abs(value) <= 1e-10 * sum(map(abs, k))


_LENGTH_TERM = np.array([[1.0, 0.0, 1.0], [0.0, 0.0, 0.0], [1.0, 0.0, 1.0]])


@dataclass(frozen=True)
class BatchSolution:
    """Solutions at N points: arrays of shape (N, 8) (``coefficients``: (N, 9)).

    Unclassified (no multiplicities), for maps and trajectories; ``real`` uses
    ``forward.REAL_TOLERANCE``. Rows where Eq. (3) vanishes identically are flagged in
    ``self_motion`` and their solutions are NaN.
    """

    alpha: NDArray[np.complex128]
    beta: NDArray[np.complex128]
    real: NDArray[np.bool_]
    residual: NDArray[np.float64]
    coefficients: NDArray[np.float64]
    self_motion: NDArray[np.bool_]

    @property
    def real_count(self) -> NDArray[np.int_]:
        return self.real.sum(axis=-1)


def _outputs(n: int) -> tuple[NDArray[np.generic], ...]:
    """Uninitialized alpha, beta (n, 8) complex, residual (n, 8), coefficients (n, 9) and
    self_motion (n,), as views of one buffer.

    Why one buffer: the first write to each fresh page of memory faults (~3 us a 4 KiB page on
    this VM). As five arrays (16 MB for 40,000 points) the outputs were handed back to the kernel
    when freed and faulted in again by the next call: ~2,900 faults, ~8% of the batch. One buffer
    of that size stays with the allocator between calls (measured: 0 faults a call), and numpy
    asks for huge pages for it, which leaves few faults for its first use.
    """
    shapes = (((n, 8), complex), ((n, 8), complex), ((n, 8), float), ((n, 9), float), ((n,), bool))
    sizes = [math.prod(shape) * np.dtype(dtype).itemsize for shape, dtype in shapes]
    buffer = np.empty(sum(sizes), dtype=np.uint8)
    out: list[NDArray[np.generic]] = []
    start = 0
    for (shape, dtype), size in zip(shapes, sizes, strict=True):  # (each start a multiple of 8)
        out.append(buffer[start : start + size].view(dtype).reshape(shape))
        start += size
    return tuple(out)


# Batch rows with a solution whose residual stays above this go through ``solve``.
BATCH_TOLERANCE = 1e-10


def solve_batch(geometry: Geometry, d1s: ArrayLike, d2s: ArrayLike,
                chunk: int = 65536) -> BatchSolution:
    """``solve`` for N points at once, vectorized; memory bounded by processing in chunks.

    Points are solved ``chunk`` at a time by ``forward.batch_solutions`` (seed-and-spread warm
    starts, a resultant correction, polishing where needed); the rare rows it cannot settle to
    ``BATCH_TOLERANCE``, and those with a double root of Eq. (3), go through ``solve`` (which
    tells a double solution from two solutions sharing alpha).
    """
    d1s = np.ravel(np.asarray(d1s, dtype=float))
    d2s = np.ravel(np.asarray(d2s, dtype=float))
    if d1s.shape != d2s.shape:
        raise GeometryError("d2", f"must have as many values as d1 ({d1s.size})", d2s.size)
    for name, values in (("d1", d1s), ("d2", d2s)):
        bad = ~(np.isfinite(values) & (values > 0) & (values <= MAX_LEG_LENGTH))
        if bad.any():
            raise GeometryError(name, f"must be finite lengths in (0, {MAX_LEG_LENGTH:g}]",
                                float(values[bad][0]))
    n = d1s.size
    alpha, beta, residual, coefficients, self_motion = _outputs(n)
    chunk = max(int(chunk), 1)
    suspect = np.zeros(n, dtype=bool)
    for start in range(0, n, chunk):
        rows = slice(start, start + chunk)
        suspect[rows] = forward.batch_solutions(
            geometry, d1s[rows], d2s[rows], SELF_MOTION_TOLERANCE,
            (alpha[rows], beta[rows], residual[rows], coefficients[rows], self_motion[rows]))["suspect"]
    # (a NaN residual is not <= the tolerance either way; the rows of the transposed view are
    # reduced, as numpy's reduction along a short inner axis is slow)
    unsettled = ~(reduce_rows(np.maximum, residual.T) <= BATCH_TOLERANCE)
    for i in np.flatnonzero((suspect | unsettled) & ~self_motion):
        single = solve(geometry, d1s[i], d2s[i])
        if len(single.alpha) == 8:
            alpha[i], beta[i], residual[i] = single.alpha, single.beta, single.residual
    alpha[self_motion] = beta[self_motion] = np.nan
    real = (np.abs(alpha.imag) <= forward.REAL_TOLERANCE) & (
        np.abs(beta.imag) <= forward.REAL_TOLERANCE)
    return BatchSolution(alpha, beta, real, residual, coefficients, self_motion)
