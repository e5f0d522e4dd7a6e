"""Root tracking: the paper's eight colours (section 3, panels p4/p5) follow one solution each.

Label k (0..7, colour ``COLOURS[k]``) is a continuous branch of solutions (alpha, beta) of
Eqs. (1)-(2) as (d1, d2) moves. Between two points the segment is continued adaptively:

* **Step.** From the known solutions at d, Newton on Eqs. (1)-(2) at d' in complex (alpha, beta),
  all eight at once (the same equations as ``forward.newton_polish``, with the per-solution step
  sizes the checks need). The predictor is the Euler step J dx = d(d_i^2), with J kept from the
  previous step; one to four corrector steps follow. A step is accepted when every solution
  converged, moved less than a quarter of its distance to the nearest other solution (so two
  well-separated solutions never swap), and its corrector is small beside that distance and beside
  the predictor step (a Taylor trust region: no rushing past a near singularity while another
  solution takes the vacated place). Otherwise the step is halved; it grows again after successes.
* **Coalescence.** When the only solutions that fail are within ``CLUSTER_SEP`` of another failing
  one (``NEAR_SEP`` once steps are below ``CROSS_STEP``), a singular point is at hand and the path
  *crosses* it: the others are continued by Newton, ``solve`` gives the cluster's new members, and
  the continuity rule below assigns them. Any other failure on a very short step falls back to
  ``solve`` and an assignment (Hungarian) on the predicted positions.

Distances are max-norms over complex alpha and beta, real parts measured on the circle.

Continuity rule through a coalescence (a cluster of 2 or 3 solutions), the same whichever labels
the members carry and whichever side the path comes from. Let c be the midpoint of the cluster's
centres before and after, and v the kernel direction of J at c (the right singular vector of its
smallest singular value, a unit vector, real at a real fold) with a fixed phase: for a pair, det J
increases along v (d det J / dv real and > 0); for a triple (a cusp, where that derivative
vanishes), the larger component of v is real and > 0. Each member's offset from its side's centre
(real parts on the circle) projects onto v as p = v^H offset, and on both sides the members are
ranked by Re(p) + Im(p); labels keep their rank. So at a fold, the real solution on the det J > 0
side (the larger projection on v) takes Im(p) > 0 and the other Im(p) < 0, and back again; two
real solutions that touch and separate keep their order along v. This is a fixed bijection between
the two sides, so retracing a path undoes it and one long jump gives the labels of dense sampling.
When a step ends on the coalescence itself (the members coincide, ranks tied within
``TIE``), the tracker remembers each label's rank from before and breaks the tie by it on the way
out, so stopping there composes to the same bijection. (Only a start on a coalescence has no such
memory: there ties go by label, the labels being indistinguishable.)

First colours (``first_labels``): real solutions take colours from the start of the palette and
complex-conjugate pairs from its end, each nearest the home pose (alpha, beta) = (0, 0) first. At
the paper's Fig. 2 point this gives its colours: blue and cyan are the pair that coalesces on the
way to (0.284, 0.198) (Fig. 3), red, black and white the three that meet at the cusp (Fig. 4).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from functools import cmp_to_key

import numpy as np
from numpy.typing import NDArray

from kinematics import forward, model
from kinematics.geometry import Geometry, GeometryError
from kinematics.solver import ForwardSolution, check_lengths, solve

CArray = NDArray[np.complex128]
COLOURS = ("red", "green", "blue", "cyan", "magenta", "yellow", "black", "white")
# Failing solutions closer than this to another are a cluster about to coalesce: the path crosses
# instead of refining; so are those closer than NEAR_SEP once steps are shorter than CROSS_STEP (m).
CLUSTER_SEP = 1e-4
NEAR_SEP = 1e-2
CROSS_STEP = 1e-9
# A step may move a solution at most this fraction of its distance to the nearest other one ...
MOVE_FRACTION = 0.25
# ... and the corrector (after the Euler predictor) at most this fraction of it, and at most TRUST
# times the predictor's own step (a Taylor trust region: the step is short beside the distance to the
# nearest singularity, so a solution cannot rush past and let another take its place).
CORRECTOR_FRACTION = 0.1
TRUST = 0.25
# Newton converges quadratically: after a last step of size t the error left is about t^2 / sep
# (sep: the distance to the nearest other solution, the scale of J's variation). It must be below
# CONVERGED; more corrector steps (up to MAX_CORRECTORS) are taken only while it is not.
CONVERGED = 1e-15
MAX_CORRECTORS = 4
# |Im| beyond which a solution is taken to be at infinity (t_alpha = +-i, see ``solver``).
IM_INFINITY = 8.0
# Steps shorter than this (in metres of (d1, d2)) accept the best assignment instead of refining;
# after MAX_SOLVES full solves in one update, or after such a guess, the target is re-seeded.
MIN_STEP = 1e-13
MAX_SOLVES = 40
# Cluster members whose rank keys (continuity rule) differ by at most this coincide: a tie.
TIE = 1e-12
# Step (rad) of the central difference for d det J / dv, which orients a pair's kernel direction.
DET_STEP = 1e-6
_EPS = float(np.finfo(float).eps)
_TWO_PI = 2 * np.pi
_SIGNS = np.array([[-1.0], [1.0]])
# J of every solution as rows (de1/dalpha, de1/dbeta), (de2/dalpha, de2/dbeta) and det J.
_Jacobian = tuple[CArray, CArray, CArray]


@dataclass(frozen=True, eq=False)
class TrackedSample:
    """The eight solutions at ``d`` in label order: index k of every array is label k (``COLOURS[k]``).

    ``steps`` counts the continuation steps tried since the previous sample and ``solves`` the full
    solves among them (0 on the fast path); ``uncertain`` says a step had to accept a best guess
    (steps below ``MIN_STEP``, e.g. at a self-motion point). Roots ``at_infinity`` (section 4.2's
    aligned geometry) are no solutions of Eqs. (1)-(2): they keep the solver's value from the start.
    """

    geometry: Geometry
    d: tuple[float, float]
    alpha: CArray
    beta: CArray
    real: NDArray[np.bool_]
    multiplicity: NDArray[np.int_]
    at_infinity: NDArray[np.bool_]
    steps: int = 0
    solves: int = 0
    uncertain: bool = False

    @property
    def residual(self) -> NDArray[np.float64]:
        """The relative backward error of each label's solution (``forward.residuals``)."""
        return forward.residuals(self.geometry, self.d[0], self.d[1], self.alpha, self.beta)

    @property
    def det_jacobian(self) -> NDArray[np.complex128]:
        """det(J) of Eq. (4) at each label's solution."""
        return model.det_jacobian(self.geometry, self.alpha, self.beta)


def distances(x: CArray, y: CArray) -> NDArray[np.float64]:
    """Max-norm distance between solutions x (2, n) and y (2, n) (rows alpha, beta), real parts wrapped."""
    diff = x - y
    re = np.abs((diff.real + np.pi) % _TWO_PI - np.pi)
    return np.maximum(re, np.abs(diff.imag)).max(axis=0)


def _pairwise(x: CArray) -> NDArray[np.float64]:
    table = distances(x[:, :, None], x[:, None, :])
    np.fill_diagonal(table, np.inf)
    return table


def _assignment(cost: NDArray[np.float64]) -> list[int]:
    """Hungarian algorithm on a square cost matrix: column assigned to each row, total cost minimal."""
    n = len(cost)
    rows = [[float(c) for c in row] for row in np.minimum(cost, 1e300)]
    u, v, owner, way = [0.0] * (n + 1), [0.0] * (n + 1), [0] * (n + 1), [0] * (n + 1)
    for i in range(1, n + 1):
        owner[0], j0 = i, 0
        slack, used = [np.inf] * (n + 1), [False] * (n + 1)
        while owner[j0]:
            used[j0], i0, delta, j1 = True, owner[j0], np.inf, 0
            for j in range(1, n + 1):
                if not used[j]:
                    reduced = rows[i0 - 1][j - 1] - u[i0] - v[j]
                    if reduced < slack[j]:
                        slack[j], way[j] = reduced, j0
                    if slack[j] < delta:
                        delta, j1 = slack[j], j
            for j in range(n + 1):
                if used[j]:
                    u[owner[j]] += delta
                    v[j] -= delta
                else:
                    slack[j] -= delta
            j0 = j1
        while j0:
            owner[j0] = owner[way[j0]]
            j0 = way[j0]
    result = [0] * n
    for j in range(1, n + 1):
        result[owner[j] - 1] = j - 1
    return result


def _centre(z: CArray) -> CArray:
    """The centre (2, 1) of solutions z (2, m), real parts averaged on the circle."""
    return z[:, :1] + forward.wrap(z - z[:, :1]).mean(axis=1, keepdims=True)


def _offsets(z: CArray) -> CArray:
    """Offsets (2, m) of solutions z (2, m) from their centre, real parts on the circle."""
    wrapped = forward.wrap(z - z[:, :1])
    return wrapped - wrapped.mean(axis=1, keepdims=True)


def kernel_direction(geometry: Geometry, centre: CArray, size: int) -> CArray:
    """The continuity rule's direction (2,) for a cluster of ``size`` at ``centre`` (2, 1): the unit
    kernel direction of J with its fixed phase (module docstring)."""
    a, b = complex(centre[0, 0]), complex(centre[1, 0])
    with np.errstate(all="ignore"):
        jac = np.asarray(model.jacobian(geometry, a, b), dtype=complex)
        v = np.linalg.svd(jac)[2][-1].conj() if np.isfinite(jac).all() else np.array([1.0, 0.0])
        rate = 0j
        if size == 2:  # d det J / dv: nonzero at a fold
            ahead = model.det_jacobian(geometry, a + DET_STEP * v[0], b + DET_STEP * v[1])
            behind = model.det_jacobian(geometry, a - DET_STEP * v[0], b - DET_STEP * v[1])
            rate = complex(ahead - behind)
    if rate != 0 and np.isfinite(rate):
        return v * (np.conj(rate) / abs(rate))
    k = int(np.argmax(np.abs(v)))
    return v * (np.conj(v[k]) / abs(v[k]))


def _rank_keys(z: CArray, direction: CArray) -> NDArray[np.float64]:
    p = direction.conj() @ _offsets(z)
    return p.real + p.imag


def _rank(keys: NDArray[np.float64], tie_break: Sequence[int]) -> list[int]:
    """Indices by increasing key; keys within ``TIE`` of each other go by ``tie_break``."""
    def compare(i: int, j: int) -> int:
        if abs(keys[i] - keys[j]) > TIE:
            return -1 if keys[i] < keys[j] else 1
        return (tie_break[i] > tie_break[j]) - (tie_break[i] < tie_break[j])
    return sorted(range(len(keys)), key=cmp_to_key(compare))


def _tied(keys: NDArray[np.float64]) -> bool:
    return bool((np.diff(np.sort(keys)) <= TIE).any())


def match_cluster(before: CArray, after: CArray, direction: CArray,
                  held: Sequence[int] | None = None) -> list[int]:
    """The continuity rule: for cluster members before (2, m) and after (2, m) a coalescence, the
    index in ``after`` of each member of ``before`` (see the module docstring), ranked along
    ``direction`` (``kernel_direction``). ``held``: the members' ranks remembered from before they
    coincided, to break ties in ``before`` (default: their order)."""
    m = before.shape[1]
    order_before = _rank(_rank_keys(before, direction), range(m) if held is None else held)
    order_after = _rank(_rank_keys(after, direction), range(m))
    result = [0] * m
    for b, a in zip(order_before, order_after, strict=True):
        result[b] = a
    return result


def multiplicities(x: CArray) -> NDArray[np.int_]:
    """Multiplicity of each solution, by the solver's float64 spread of an m-fold root (``solver``)."""
    table = _pairwise(x)
    result = np.ones(x.shape[1], dtype=int)
    if table.min() > 1e-3:
        return result
    size = 1 + np.abs(x).max(axis=0)
    for m in (3, 2):
        close = table <= 10 * _EPS ** (1 / m) * np.maximum(size[:, None], size[None, :])
        counts = close.sum(axis=1) + 1
        result = np.where((counts >= m) & (result == 1), m, result)
    return result


class Tracker:
    """Incremental tracking for a dragged point: ``update(d1, d2)`` labels the new solutions by
    continuity from the previous call, subdividing a long jump internally.

    >>> from kinematics import preset
    >>> tracker = Tracker(preset("paper-default"))
    >>> first = tracker.update(0.314, 0.242)
    >>> second = tracker.update(0.3141, 0.2421)
    >>> bool(np.all(np.abs(second.alpha - first.alpha) < 1e-2)), second.solves
    (True, 0)
    """

    def __init__(self, geometry: Geometry) -> None:
        self.reset(geometry)

    def reset(self, geometry: Geometry | None = None) -> None:
        """Forget the solutions (and switch geometry if given): the next update labels afresh."""
        if geometry is not None:
            self.geometry = geometry
            self._forms = model.trig_forms(geometry).astype(complex)
            self._g = np.ones((3, 5, 8), dtype=complex)
            self._f = np.ones((3, 5, 8), dtype=complex)
            self._g[0, 2] = self._f[0, 1::3] = 0.0  # derivatives of the constant 1
        self._d: NDArray[np.float64] | None = None
        self._known: ForwardSolution | None = None  # the solution at the target of ``update``, if given
        self._x: CArray = np.zeros((2, 8), dtype=complex)
        self._sep = np.full(8, np.inf)
        self._jac: _Jacobian | None = None
        self._self_motion_at: NDArray[np.float64] | None = None
        self._uncertain = False
        # Clusters left coinciding by a crossing: (labels, their ranks, their positions), see ``_cross``.
        self._held: list[tuple[list[int], list[int], CArray]] = []

    @property
    def sample(self) -> TrackedSample | None:
        """The current state, or None before the first update."""
        return None if self._d is None else self._sample(0, 0, False)

    def update(self, d1: float, d2: float, solution: ForwardSolution | None = None) -> TrackedSample:
        """Continue the labels to (d1, d2). ``solution``: ``solve(self.geometry, d1, d2)``, if the
        caller has it (the web lab's worker solved the point already): wherever the tracker needs the
        solver at (d1, d2) itself, it takes that instead of solving again."""
        d = np.array(check_lengths(d1, d2))
        self._known = solution
        if self._d is None:
            x = self._first_solve(d)
            if x is None:
                # a GeometryError (a ValueError) so the REST API answers 422 instead of failing
                raise GeometryError("d", "is a self-motion point (infinitely many solutions): tracking "
                                    "cannot start there", tuple(float(x) for x in d))
            self._d, self._x, self._sep, self._jac = d, x, _pairwise(x).min(axis=1), None
            return self._sample(0, 1, False)
        return self._advance(d)

    # -- the segment from self._d to target -------------------------------------------------------

    def _advance(self, target: NDArray[np.float64]) -> TrackedSample:
        start, x, sep, jac = self._d, self._x, self._sep, self._jac
        assert start is not None
        length = float(np.abs(target - start).max())
        if length == 0.0:  # not moved: nothing to continue (and on a coalescence, nothing to guess)
            return self._sample(0, 0, self._uncertain)
        d_from = start
        s, h, steps, solves, uncertain, grow = 0.0, 1.0, 0, 0, False, 2.0
        while s < 1.0:
            if solves >= MAX_SOLVES or self._uncertain:
                # Continuity is lost (a self-motion point, or a pathological stretch): re-seed at the
                # target by an assignment to the last positions, and say so.
                x, jac, solves = self._reassign(x, sep, x, target, True), None, solves + 1
                sep = _pairwise(x).min(axis=1)
                self._d, self._x, self._sep, self._jac, self._uncertain = target, x, sep, jac, False
                return self._sample(steps, solves, True)
            h = min(h, 1.0 - s)
            s_next = 1.0 if s + h >= 1.0 - 1e-15 else s + h
            d = target if s_next == 1.0 else start + s_next * (target - start)
            steps += 1
            new, ok, new_jac = self._newton(x, sep, jac, d_from, d)
            if ok.all():
                new_sep = _pairwise(new).min(axis=1)
                if (new_sep >= 0.5 * sep).all():  # no two came together (implied unless at infinity)
                    x, sep, jac, d_from, s, h, grow = new, new_sep, new_jac, d, s_next, grow * h, 2.0
                    continue
            forced, short = h * length < MIN_STEP, h * length < CROSS_STEP
            clusters = _clusters(x, sep, ~ok, CLUSTER_SEP if not short else NEAR_SEP)
            if clusters is not None:
                crossed = self._cross(x, sep, new, d, clusters, forced)
                solves += 1
            elif short:
                crossed = self._reassign(x, sep, new, d, forced)
                solves += 1
            else:
                crossed = None
            if crossed is None and (forced or (s_next == 1.0 and self._self_motion_at is d)):
                # a self-motion point (no eight solutions to match): keep the best guess
                crossed, forced = np.where(np.isfinite(new).all(axis=0), new, x), True
            if crossed is not None:
                x, jac, d_from, s, grow = crossed, None, d, s_next, 2.0
                sep = _pairwise(x).min(axis=1)
                uncertain |= forced
                continue
            h, grow = h / 2, 1.0
        self._d, self._x, self._sep, self._jac, self._uncertain = target, x, sep, jac, uncertain
        return self._sample(steps, solves, uncertain)

    def _newton(self, x0: CArray, sep: NDArray[np.float64], jac: _Jacobian | None,
                d_from: NDArray[np.float64], d: NDArray[np.float64]
                ) -> tuple[CArray, NDArray[np.bool_], _Jacobian]:
        """Predictor + corrector steps on all eight, the per-solution verdict (module docstring) and J
        at the last iterate but one. ``jac`` (J at x0, if known) makes the predictor cost nothing."""
        forms = self._forms.copy()
        forms[:, 0, 0] -= np.square(d)  # E_i for the length d_i: e_i = f^T E_i g (``model``)
        x, predicted, last = x0, None, np.inf
        with np.errstate(all="ignore"):
            if jac is not None:  # Euler: J dx = d(d_i^2), with the J kept from the previous step
                ea_eb0, ea_eb1, det = jac
                change = np.square(d) - np.square(d_from)
                t = ea_eb0 * change[1] - ea_eb1 * change[0]
                predicted = x = x0 + t[::-1] * (_SIGNS / det)
            for k in range(MAX_CORRECTORS + (jac is None)):
                if k >= 1 + (jac is None) and (last * last <= CONVERGED * sep).all():
                    break
                a, b = self._evaluate(x, forms)  # rows e, de/dalpha, de/dbeta, e, de/dalpha per leg
                # cross product of the two legs' rows: (det J, -det J * step)
                c = a[1:4] * b[2:5] - a[2:5] * b[1:4]
                step = c[1:] / c[0]
                x = x + step
                last = np.abs(step).max(axis=0)
                if predicted is None:
                    predicted = x
            # Taylor trust region: the corrector (~ x'' h^2 / 2) small beside the predictor (x' h).
            # (x moves continuously from x0, unwrapped: plain differences are the distances.)
            prediction, correction = np.abs(predicted - x0).max(axis=0), np.abs(x - predicted).max(axis=0)
            ok = ((np.abs(x - x0).max(axis=0) <= MOVE_FRACTION * sep) & (last * last <= CONVERGED * sep)
                  & (correction <= np.minimum(CORRECTOR_FRACTION * sep,
                                              TRUST * prediction + 1e-3 * sep)))
            far = _at_infinity(x0)
            if far.any():
                x = np.where(far, x0, x)
                ok |= far
        return x, ok, (a[1:3], b[1:3], c[0])

    def _evaluate(self, x: CArray, forms: CArray) -> CArray:
        """Per leg i, e_i = f(alpha)^T E_i g(beta), de_i/dalpha, de_i/dbeta, e_i, de_i/dalpha: (2, 5, 8)."""
        c, s = np.cos(x), np.sin(x)
        g = self._g  # (3, 5, 8): g(beta), g(beta), g'(beta), g(beta), g(beta)
        g[1], g[2] = c[1], s[1]
        g[1, 2], g[2, 2] = -s[1], c[1]
        f = self._f  # (3, 5, 8): f(alpha), f'(alpha), f(alpha), f(alpha), f'(alpha)
        f[1], f[2] = c[0], s[0]
        f[1, 1::3], f[2, 1::3] = -s[0], c[0]
        h = forms @ g.reshape(3, 40)
        return np.einsum("mn,kmn->kn", f.reshape(3, 40), h).reshape(2, 5, 8)

    def _first_solve(self, d: NDArray[np.float64]) -> CArray | None:
        x = self._solve_at(d)
        return None if x is None else x[:, first_labels(x[0], x[1])]

    def _solve_at(self, d: NDArray[np.float64]) -> CArray | None:
        at = self._known
        if at is None or (at.d1, at.d2) != (d[0], d[1]):
            at = solve(self.geometry, d[0], d[1])
        self._self_motion_at = d if at.status == "self-motion" else None
        return np.array([at.alpha, at.beta]) if len(at.alpha) == 8 else None

    def _cross(self, x: CArray, sep: NDArray[np.float64], new: CArray, d: NDArray[np.float64],
               clusters: list[list[int]], forced: bool) -> CArray | None:
        """Across a coalescence: Newton for the free solutions, the solver and the rule for clusters."""
        y = self._solve_at(d)
        if y is None:
            return None
        free = np.ones(8, dtype=bool)
        for members in clusters:
            free[members] = False
        cost = np.empty((8, 8))
        for i in np.flatnonzero(free):
            cost[i] = distances(new[:, i, None], y)
        centres = {}
        for members in clusters:
            centre = _centre(x[:, members])
            for i in members:
                centres[i] = centre
                cost[i] = distances(centre, y)
        columns = _assignment(cost)
        result = x.copy()
        free &= ~_at_infinity(x)
        free_error = max((cost[i, columns[i]] / sep[i] for i in np.flatnonzero(free)), default=0.0)
        if free_error > 1e-3 and not forced:
            return None
        held = []
        for members in clusters:
            taken = [columns[i] for i in members]
            after = y[:, taken]
            centre = centres[members[0]]
            local = distances(after, centre).max()
            if local > max(100 * CLUSTER_SEP, 4 * sep[members].max()) and not forced:
                return None
            # the rule (module docstring): rank along the kernel direction at the midpoint
            middle = centre + forward.wrap(_centre(after) - centre) / 2
            direction = kernel_direction(self.geometry, middle, len(members))
            ranks = self._held_ranks(members, x[:, members])
            order = match_cluster(x[:, members], after, direction, ranks)
            for i, k in zip(members, order, strict=True):
                result[:, i] = after[:, k]
            if _tied(_rank_keys(after, direction)):  # stopped on the coalescence: remember the ranks
                tie_break = range(len(members)) if ranks is None else ranks
                rank_of = np.argsort(_rank(_rank_keys(x[:, members], direction), tie_break))
                held.append((list(members), [int(r) for r in rank_of], result[:, members].copy()))
        for i in np.flatnonzero(free):
            result[:, i] = y[:, columns[i]]
        crossed = {i for members in clusters for i in members}
        self._held = [h for h in self._held if not crossed & set(h[0])] + held
        return result

    def _held_ranks(self, members: list[int], at: CArray) -> list[int] | None:
        """The ranks remembered for ``members`` if they still sit where a crossing left them together."""
        for labels, ranks, where in self._held:
            if labels == members and distances(forward.wrap(at), forward.wrap(where)).max() <= TIE:
                return ranks
        return None

    def _reassign(self, x: CArray, sep: NDArray[np.float64], new: CArray, d: NDArray[np.float64],
                  forced: bool) -> CArray | None:
        """Newton failed on a short step without a cluster: solve and assign to the prediction."""
        y = self._solve_at(d)
        if y is None:
            return x if forced else None
        cost = np.array([distances(new[:, i, None], y) for i in range(8)])
        columns = _assignment(cost)
        error = np.array([cost[i, columns[i]] for i in range(8)])
        far = _at_infinity(x)
        if not forced and (error > MOVE_FRACTION * sep)[~far].any():
            return None
        return np.where(far, x, y[:, columns])

    def _sample(self, steps: int, solves: int, uncertain: bool) -> TrackedSample:
        assert self._d is not None
        x = forward.wrap(self._x)
        self._x = x
        tight = self._sep.min() < 1e-3
        multiplicity = multiplicities(x) if tight else np.ones(8, dtype=int)
        imag = np.abs(x.imag).max(axis=0)
        real = imag <= forward.REAL_TOLERANCE
        if tight:
            real |= (multiplicity > 1) & (imag <= 10 * _EPS ** (1 / multiplicity))
        return TrackedSample(self.geometry, (float(self._d[0]), float(self._d[1])), x[0].copy(),
                             x[1].copy(), real, multiplicity, _at_infinity(x), steps, solves, uncertain)


def first_labels(alpha: CArray, beta: CArray) -> NDArray[np.intp]:
    """Which solution gets each label at the start: reals from the palette's start, conjugate pairs
    from its end, nearest the home pose first (see the module docstring)."""
    real = (np.abs(alpha.imag) <= forward.REAL_TOLERANCE) & (np.abs(beta.imag) <= forward.REAL_TOLERANCE)
    home = np.hypot(forward.wrap(alpha.real), forward.wrap(beta.real))
    home = np.where(np.abs(alpha.imag) > IM_INFINITY, np.inf, home)
    reals = [int(i) for i in np.flatnonzero(real)[np.argsort(home[real], kind="stable")]]
    rest = [int(i) for i in np.flatnonzero(~real)]
    pairs: list[list[int]] = []
    while rest:  # pair each complex solution with its nearest conjugate
        i = rest.pop(0)
        if rest:
            gap = [abs(alpha[j] - np.conj(alpha[i])) + abs(beta[j] - np.conj(beta[i])) for j in rest]
            j = rest.pop(int(np.argmin(gap)))
            pairs.append(sorted((i, j), key=lambda k: -alpha[k].imag))
        else:
            pairs.append([i])
    pairs.sort(key=lambda pair: min(home[k] for k in pair))
    tail = [k for pair in reversed(pairs) for k in pair]
    return np.array(reals + tail, dtype=np.intp)


def _at_infinity(x: CArray) -> NDArray[np.bool_]:
    """Roots at t_alpha = +-i (``solver._at_infinity``): no solution of Eqs. (1)-(2), so not tracked;
    they keep the solver's value from the start."""
    return np.abs(x.imag).max(axis=0) > IM_INFINITY


def _clusters(x: CArray, sep: NDArray[np.float64], failing: NDArray[np.bool_], near: float
              ) -> list[list[int]] | None:
    """The failing solutions as coalescing clusters, or None unless every one of them is within
    ``near`` of another failing one. Linked: closer than twice the larger of their separations."""
    if not failing.any() or (sep[failing] >= near).any():
        return None
    table = _pairwise(x)
    groups: list[list[int]] = []
    for i in np.flatnonzero(failing):
        linked = [g for g in groups if any(table[i, j] <= 2 * max(sep[i], sep[j]) for j in g)]
        merged = sorted([int(i)] + [j for g in linked for j in g])
        groups = [g for g in groups if g not in linked] + [merged]
    return None if any(len(g) < 2 for g in groups) else groups


def track(geometry: Geometry, path: Iterable[Sequence[float]]) -> list[TrackedSample]:
    """Labelled solutions at every point (d1, d2) of ``path``, each label following one solution
    continuously from the first point (labels there: ``first_labels``)."""
    tracker = Tracker(geometry)
    points = list(path)
    try:
        first = tracker.update(float(points[0][0]), float(points[0][1])) if points else None
    except GeometryError as error:
        raise GeometryError("path[0]", error.rule, error.value) from None
    return ([first] if first is not None else []) + [tracker.update(float(p[0]), float(p[1]))
                                                     for p in points[1:]]
