"""The singularity locus det(J) = 0 (section 2.2): curves in (d1, d2), cusps and isolated points.

Method, vectorized except where noted (numpy only; det J is exact, see ``kinematics.cusps``):

1. Marching squares on a periodic grid of the torus (offset by irrational fractions of a cell, so no
   grid line runs along a special line such as beta = -pi/2); every crossing is polished onto
   det J = 0 inside its grid edge, ambiguous cells are decided by det J at their saddle point.
   On the torus every component of the zero set is a closed curve, so each becomes one closed
   polyline (the +-pi seams are crossed by unwrapping the angles: ``configuration_curves`` are
   continuous lifts, not wrapped into [-pi, pi]).
2. Topology repairs where the grid is too coarse (sequential, only where needed): a neck of the
   zero set narrower than a cell (a saddle of det J with a small value) is rebuilt from its
   quadratic model; an oval smaller than a cell (around an extremum) is added; an edge whose chord
   does not follow the curve's oriented tangent at both ends (a wedge tip or a strip thinner than a
   cell, which the grid cuts across) is replaced by predictor-corrector continuation along the
   curve up to the cut end it meets.
3. Adaptive refinement in the image: each segment's midpoint is projected onto det J = 0 along the
   normal of its chord (which keeps the points ordered) and mapped to (d1, d2); the segment is split
   while that image midpoint lies farther from the image chord than ``DEVIATION`` times its length
   (the sagitta, curvature * chord^2 / 8: about 5 degrees of turning per segment; large where the
   image turns back inside the segment), while the image chord is longer than ``MAX_CHORD`` times
   the curve's extent, or while the (alpha, beta) midpoint is off the chord by more than
   ``CONFIGURATION_SAGITTA``, down to an absolute floor; and where two cusps may hide in one
   segment (``PAIR_SINE``). Cusps therefore get dense sampling.
4. Cusps: the image velocity v = d(d1, d2)/ds along the curve is J_d t, with t the unit tangent
   (perpendicular to grad det J) and J_d = diag(1 / 2 d_i) J. It passes through zero and reverses at a
   cusp, so every reversal v_k . v_{k+1} <= 0 seeds Newton on the cusp system of ``kinematics.cusps``
   (the row of J with the larger norm). Where a whole row of J vanishes (a leg at a critical length)
   the image is smooth, v does not reverse, and nothing is reported. Each cusp is inserted into its
   polyline so the drawn curve has the exact tip.
5. Isolated singularities: components whose image has extent below ``ISOLATED_EXTENT`` times the
   geometry's scale (both leg lengths constant along them, e.g. beta = +-pi/2 in the aligned
   geometries of section 4.2) are reported as ``isolated_points`` with their preimage curves in
   ``isolated_configurations``, not as curves.

Cost: a few milliseconds for the paper's geometries, most of it numpy's per-call overhead on arrays of
a few hundred points. So every stage asks ``DetField.evaluate`` for all it needs at a point set in
one call (det J along a grid edge is a trigonometric polynomial whose coefficients are computed
once), Newton loops run over all points at once and stop as soon as every point has converged
(the critical-point search, nominally a fixed count, once its steps are rounding noise), each
projection starts from the cubic through the segment's ends and tangents (one Newton step fewer),
refinement keeps what it measured at each point (``_sample``) rather than evaluating again, and
rows of point data are gathered with ``np.take``.

Limitation of any grid seed: a component of det J = 0 that never crosses a grid line visibly (thinner
than a cell everywhere, about 2 pi / ``grid``) can still be missed. Small *images* (a diamond 1e-3
wide) are fine: their preimages are long.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from kinematics.cusps import (
    GRADIENT,
    HESSIAN,
    LENGTHS2,
    ROWS,
    DetField,
    ScalarDet,
    cusp_residual,
    refine_cusps,
    trig_bases,
)
from kinematics.geometry import Geometry

__all__ = ["DetField", "SingularLocus", "cusp_residual", "refine_cusps", "singular_locus", "wrap_pieces"]

Array = NDArray[np.float64]

TWO_PI = 2.0 * np.pi
GRID = 96
# Grid offsets as fractions of a cell: irrational, so no node lies on alpha, beta in {0, +-pi/2, pi}.
_OFFSETS = (0.38196601125, 0.27639320225)
DEVIATION = 0.01
MAX_CHORD = 0.02
# Refinement stops at image segments shorter than this times the extent of all curves.
MIN_CHORD = 1e-7
MAX_ROUNDS = 24
# Segments whose (alpha, beta) midpoint lies farther than this from their chord are split too, so
# the configuration curves draw smoothly (1 pixel of a 2 pi wide panel of 2000 pixels).
CONFIGURATION_SAGITTA = 3e-3
# Two cusps closer than a segment cancel in the reversal test: segments whose ends both have a
# kernel sine (see _kernel_sine) below PAIR_SINE are also split while a parabola through its signed
# values predicts a pair of zeros inside, down to CUSP_GAP radians.
PAIR_SINE = 0.05
CUSP_GAP = 1e-7
ISOLATED_EXTENT = 1e-9


@dataclass(frozen=True, eq=False)
class SingularLocus:
    """The singular set of one geometry, in (d1, d2) and in (alpha, beta).

    ``curves[i]`` and ``configuration_curves[i]`` correspond point for point; every curve is a
    closed loop on the torus, given with its first point repeated at the end. Configuration curves
    are continuous lifts (angles may leave [-pi, pi] across a seam; see ``configuration_pieces`` to
    draw them wrapped). ``cusp_curves[k]`` is the index of the curve carrying cusp k, and
    ``isolated_configurations[l]`` the preimage (a closed (alpha, beta) polyline) of isolated point l.
    Cusps are ordered by curve, then along it; ``cusp_configurations`` are wrapped into [-pi, pi).
    ``everywhere_singular``: det J vanishes identically (e.g. two identical legs); nothing is traced.
    Arrays are read-only, so a locus can be cached and shared (``Geometry`` is hashable).
    """

    geometry: Geometry
    curves: tuple[Array, ...]
    configuration_curves: tuple[Array, ...]
    cusps: Array
    cusp_configurations: Array
    isolated_points: Array
    cusp_curves: NDArray[np.intp] = field(default_factory=lambda: np.zeros(0, dtype=np.intp))
    isolated_configurations: tuple[Array, ...] = ()
    everywhere_singular: bool = False

    def configuration_pieces(self, index: int) -> list[Array]:
        """Curve ``index`` in (alpha, beta) wrapped into [-pi, pi], split where it crosses a seam.

        The split points are put on the seam itself, projected onto det J = 0 along it, so the
        pieces meet the panel's edges without spurious segments across it.
        """
        return wrap_pieces(DetField(self.geometry), self.configuration_curves[index])


def _wrap(x: Array) -> Array:
    """Angles into [-pi, pi)."""
    return (x + np.pi) % TWO_PI - np.pi


def _nearest(x: Array) -> Array:
    """Differences of angles as their representatives nearest zero (exact where already small;
    cheaper than ``_wrap``)."""
    return x - TWO_PI * np.rint(x / TWO_PI)


def wrap_pieces(det: DetField, curve: Array) -> list[Array]:
    """Split a lifted (alpha, beta) polyline into pieces inside [-pi, pi]^2 (see SingularLocus)."""
    cell = np.floor((curve + np.pi) / TWO_PI)
    wrapped = curve - cell * TWO_PI
    pieces: list[Array] = []
    start = 0
    head: list[Array] = []
    for k in np.flatnonzero(np.any(cell[1:] != cell[:-1], axis=1)):
        p, q = curve[k], curve[k + 1]
        events = sorted(((max(cell[k, axis], cell[k + 1, axis]) * TWO_PI - np.pi - p[axis])
                         / (q[axis] - p[axis]), axis) for axis in (0, 1)
                        if cell[k, axis] != cell[k + 1, axis])
        current = cell[k].copy()
        body = [*head, *wrapped[start:k + 1]]
        for t, axis in events:
            point = p + t * (q - p)
            point[axis] = max(cell[k, axis], cell[k + 1, axis]) * TWO_PI - np.pi
            other = 1 - axis
            guess = point.copy()
            for _ in range(12):  # Newton along the seam back onto det J = 0 (shallow crossings too)
                d, da, db = det.det_grad(point[None, 0], point[None, 1])
                slope = float((da, db)[other][0])
                if slope == 0.0 or d[0] == 0.0:
                    break
                point[other] -= d[0] / slope
            if not abs(point[other] - guess[other]) <= 2 * np.hypot(*(q - p)):
                point = guess  # Newton wandered off: keep the interpolated seam point
            body.append(point - current * TWO_PI)
            pieces.append(np.array(body))
            current[axis] = cell[k + 1, axis]
            body = [point - current * TWO_PI]
        head = body
        start = k + 1
    pieces.append(np.array([*head, *wrapped[start:]]))
    return [piece for piece in pieces if len(piece) > 1]


_EPS = float(np.finfo(float).eps)


def _edge_roots(lines: Array, low: Array, h: float, v0: Array, v1: Array) -> Array:
    """The zero of det J on grid edges: Newton from the linear interpolant, safeguarded by
    bisection so it never leaves the bracket. Edge k runs from ``low[k]`` (the free angle) over a
    length h, det J has the values v0, v1 of opposite signs at its ends and the coefficients
    ``lines[:, :, k]`` (``DetField.line`` of det J and its derivative) along it.

    Newton converges quadratically: a step s after a Newton step s' predicts the next as
    s^2 |s / s'^2|, so iterating stops as soon as every edge's next step would be rounding too
    (the evaluation that would only confirm it is saved)."""
    lo = low
    hi = lo + h
    positive_low = v0 > 0
    x = lo + h * v0 / (v0 - v1)
    previous = np.zeros_like(x)  # the last Newton step (0: none yet, or bisection)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for _ in range(50):
            d, slope = DetField.on_line(lines, x)
            above = (d > 0) == positive_low  # det J has the sign of the low end: the root is above x
            lo = np.where(above, x, lo)
            hi = np.where(above | (d == 0), hi, x)
            newton = x - d / slope
            inside = np.isfinite(newton) & (newton >= lo) & (newton <= hi)
            moved = np.where(inside, newton, (lo + hi) / 2)
            step = np.abs(moved - x)
            rounding = 4 * _EPS * (1 + np.abs(x))
            done = (step <= rounding) | (step**3 <= rounding * previous**2)
            x = moved
            if done.all():
                break
            previous = np.where(inside, step, 0.0)
    return x


_SECOND_ORDER = GRADIENT + HESSIAN
# Newton steps this small (radians) are rounding noise: the iterates only wander by a few ulps.
_ROUNDING_STEP = 1e-14


def _critical_newton(det: DetField, point: Array, h: float, iterations: int) -> tuple[Array, Array]:
    """Newton on grad det J = 0 from ``point`` (steps clipped to h), with det J, its gradient and
    its Hessian at the result (rows of ``_SECOND_ORDER``): the critical points of det J (saddles,
    extrema) near the starting points. At most ``iterations`` steps, fewer once every point has
    converged to rounding."""
    point = point.T.copy()  # (2, n): alpha, beta
    for _ in range(iterations):
        values = det.evaluate(point[0], point[1], _SECOND_ORDER)
        _, da, db, daa, dab, dbb = values
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.array([dbb * da - dab * db, daa * db - dab * da]) / (daa * dbb - dab * dab)
        step = np.where(np.isfinite(step), step.clip(-h, h), 0.0)
        if np.abs(step).max(initial=0.0) <= _ROUNDING_STEP:
            return point.T, values  # the step is rounding noise: these values are the result's
        point -= step
    return point.T, det.evaluate(point[0], point[1], _SECOND_ORDER)


def _saddle_value(det: DetField, alpha: Array, beta: Array, h: float) -> Array:
    """The value that decides how an ambiguous cell (four crossings) connects: det J at the saddle
    point of det J inside the cell (Newton on grad det J = 0 from the centre), or at the centre when
    there is none. The exact counterpart of the asymptotic decider: right even when the neck between
    the two branches is much narrower than the cell."""
    centre = np.stack([alpha, beta], axis=-1)
    point, (d, da, db, daa, dab, dbb) = _critical_newton(det, centre, h, 8)
    saddle = ((daa * dbb - dab * dab) < 0) & (np.abs(point - centre).max(axis=1) <= h / 2) & (
        np.hypot(da, db) <= 1e-9 * (np.abs(daa) + np.abs(dab) + np.abs(dbb)) * h)
    return np.where(saddle, d, det.det(alpha, beta))


def _grid_graph(det: DetField, n: int) -> tuple[Array, NDArray[np.intp], float]:
    """Marching squares on the periodic n x n grid: crossing points and the segments joining them."""
    h = TWO_PI / n
    alpha = -np.pi + (np.arange(n) + _OFFSETS[0]) * h
    beta = -np.pi + (np.arange(n) + _OFFSETS[1]) * h
    # Nodes 0..n, node n a copy of node 0 (periodically): neighbours are then shifted views.
    u_alpha, u_beta = trig_bases(alpha)[0], trig_bases(beta)[0]
    extended = np.empty((n + 1, n + 1))
    values = extended[:-1, :-1]
    values[...] = u_alpha @ det.matrix @ u_beta.T
    extended[-1, :-1], extended[:, -1] = values[0], extended[:, 0]
    scale = float(np.abs(values).max())
    positive = extended > 0
    # Sign changes on the edges (i, j)-(i+1, j) and (i, j)-(i, j+1), for j resp. i in 0..n.
    alpha_edges = positive[1:] != positive[:-1]
    beta_edges = positive[:, 1:] != positive[:, :-1]
    across_alpha, across_beta = alpha_edges[:, :-1], beta_edges[:-1]
    ids_alpha = np.full((n, n), -1, dtype=np.intp)
    ids_beta = np.full((n, n), -1, dtype=np.intp)
    ia, ja = across_alpha.nonzero()
    ib, jb = across_beta.nonzero()
    ids_alpha[ia, ja] = np.arange(len(ia))
    ids_beta[ib, jb] = len(ia) + np.arange(len(ib))
    # Every crossing polished at once: alpha free on the first edges, beta on the others.
    lines = np.concatenate([det.line(beta[ja], 0, ("det", "det_a")),
                            det.line(alpha[ib], 1, ("det", "det_b"))], axis=2)
    roots = _edge_roots(lines, np.concatenate([alpha[ia], beta[jb]]), h,
                        np.concatenate([values[ia, ja], values[ib, jb]]),
                        np.concatenate([extended[ia + 1, ja], extended[ib, jb + 1]]))
    vertices = np.empty((len(roots), 2))
    vertices[:, 0] = np.concatenate([roots[:len(ia)], alpha[ib]])
    vertices[:, 1] = np.concatenate([beta[ja], roots[len(ia):]])
    # Cell (i, j): edges bottom (i, j)-(i+1, j), right (i+1, j)-(i+1, j+1), top, left.
    count = (across_alpha.view(np.int8) + beta_edges[1:].view(np.int8)
             + alpha_edges[:, 1:].view(np.int8) + across_beta.view(np.int8))

    flat_alpha, flat_beta = ids_alpha.ravel(), ids_beta.ravel()

    def cell_edges(cells: NDArray[np.intp]) -> list[NDArray[np.intp]]:
        """The crossing ids of the four edges (bottom, right, top, left) of the cells with flat
        indices n i + j, -1 where an edge has none. (Flat ``take``s: gathers with two index arrays
        cost several times more.) Cell (i + 1, j) is n cells on, (i, j + 1) one, periodically."""
        up = cells + n
        up[up >= n * n] -= n * n
        right = cells + 1
        right[cells % n == n - 1] -= n
        return [flat_alpha.take(cells), flat_beta.take(up), flat_alpha.take(right), flat_beta.take(cells)]

    # A cell crossed twice joins its two crossings: the larger id and the other (the sum of the
    # four is theirs minus 2), in increasing order.
    e0, e1, e2, e3 = cell_edges(np.flatnonzero(count == 2))
    high = np.maximum(np.maximum(e0, e1), np.maximum(e2, e3))
    pairs = [np.stack([e0 + e1 + e2 + e3 + 2 - high, high], axis=-1)]
    ambiguous = np.flatnonzero(count == 4)
    if len(ambiguous):
        i, j = np.divmod(ambiguous, n)
        centre = _saddle_value(det, alpha[i] + h / 2, beta[j] + h / 2, h) > 0
        cut_odd = centre == positive[i, j]  # corners 1 and 3 are cut off
        e = np.stack(cell_edges(ambiguous), axis=-1)
        pairs.append(np.where(cut_odd[:, None], e[:, [0, 1]], e[:, [3, 0]]))
        pairs.append(np.where(cut_odd[:, None], e[:, [2, 3]], e[:, [1, 2]]))
    return vertices, np.vstack(pairs), scale


def _distinct(points: Array, tolerance: float) -> NDArray[np.intp]:
    """Indices of the points left when those closer than ``tolerance`` (max-norm, on the torus) to
    an earlier one are dropped."""
    if len(points) < 2:
        return np.arange(len(points))
    order = np.arange(len(points))
    close = _close(points, tolerance) & (order[:, None] < order)
    return np.flatnonzero(~close.any(axis=0))


def _close(points: Array, tolerance: float) -> NDArray[np.bool_]:
    """Which pairs of the points lie within ``tolerance`` of each other (max-norm, on the torus):
    an (n, n) matrix, computed per angle (broadcasts over a last axis of length 2 are slow)."""
    alpha, beta = points[:, 0], points[:, 1]
    return ((np.abs(_nearest(alpha[:, None] - alpha)) <= tolerance)
            & (np.abs(_nearest(beta[:, None] - beta)) <= tolerance))


def _critical_points(det: DetField, n: int) -> tuple[Array, Array, Array, Array]:
    """All critical points of det J on the torus (Newton on grad det J = 0 from every grid cell in
    which both partials change sign): points (wrapped), values, Hessian eigenvalues (ascending) and
    eigenvectors (columns), per point."""
    h = TWO_PI / n
    nodes = -np.pi + (np.arange(n) + 0.5) * h
    u, u1 = trig_bases(nodes, 2)
    # The first node repeated after the last (periodically): the corners of all cells are then
    # shifted views of one grid.
    u, u1 = np.vstack([u, u[:1]]), np.vstack([u1, u1[:1]])
    cells = np.ones((n, n), dtype=bool)
    for grid in (u1 @ det.matrix @ u.T, u @ det.matrix @ u1.T):
        for sign in (grid > 0, grid < 0):  # some corner of the cell has this sign
            sign = sign[1:] | sign[:-1]
            cells &= sign[:, 1:] | sign[:, :-1]
    i, j = cells.nonzero()
    point = np.stack([nodes[i], nodes[j]], axis=-1) + h / 2
    point, (d, da, db, daa, dab, dbb) = _critical_newton(det, point, h, 12)
    size = np.abs(daa) + np.abs(dab) + np.abs(dbb)
    found = (np.sqrt(da * da + db * db) <= 1e-10 * size * h).nonzero()[0]
    found = found[_distinct(point[found], 1e-7)]
    hessian = np.empty((len(found), 2, 2))
    hessian[:, 0, 0], hessian[:, 0, 1], hessian[:, 1, 0], hessian[:, 1, 1] = (
        daa[found], dab[found], dab[found], dbb[found])
    values, vectors = np.linalg.eigh(hessian)
    return _wrap(point[found]), d[found], values, vectors


class _Graph:
    """The marching-squares graph, editable: vertices (wrapped) and undirected edges."""

    def __init__(self, vertices: Array, pairs: NDArray[np.intp]) -> None:
        self.vertices = vertices
        self.pairs = pairs
        self.alive = np.ones(len(vertices), dtype=bool)

    def cut(self, centre: Array, radius: float) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
        """Remove the vertices within ``radius`` of ``centre`` and the edges passing that close;
        return the vertices left with one edge (the cut ends) and the edge mask kept (not applied)."""
        relative = _nearest(self.vertices - centre)
        inside = _norm(relative) < radius
        p = relative[self.pairs[:, 0]]
        q = p + _nearest(self.vertices[self.pairs[:, 1]] - self.vertices[self.pairs[:, 0]])
        chord = q - p
        t = np.clip(-_dot(p, chord) / np.maximum(_dot(chord, chord), 1e-300), 0.0, 1.0)
        near = _norm(p + t[:, None] * chord) < radius
        keep = ~(near | inside[self.pairs[:, 0]] | inside[self.pairs[:, 1]])
        degree = np.bincount(self.pairs[keep].ravel(), minlength=len(self.vertices))
        return np.flatnonzero((degree == 1) & self.alive), keep

    def apply(self, keep: NDArray[np.bool_], new_vertices: Array, new_pairs: list[tuple[int, int]]) -> None:
        """Keep the edges ``keep``, drop vertices left without edges, add vertices and edges (new
        vertex k is numbered ``len(vertices) + k`` before the call)."""
        self.pairs = np.vstack([self.pairs[keep], np.array(new_pairs, dtype=np.intp).reshape(-1, 2)])
        self.vertices = np.vstack([self.vertices, _wrap(new_vertices.reshape(-1, 2))])
        degree = np.bincount(self.pairs.ravel(), minlength=len(self.vertices))
        self.alive = degree > 0

    def compact(self) -> tuple[Array, NDArray[np.intp]]:
        index = np.cumsum(self.alive) - 1
        return self.vertices[self.alive], index[self.pairs]


def _onto_zero(det: DetField, start: Array, direction: Array) -> Array:
    """Newton along fixed directions from ``start`` onto det J = 0 (no safeguard: near start)."""
    t = np.zeros(len(start))
    for _ in range(12):
        point = start + t[:, None] * direction
        d, da, db = det.det_grad(point[:, 0], point[:, 1])
        slope = da * direction[:, 0] + db * direction[:, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = t - np.where(slope != 0, d / slope, 0.0)
        t = np.where(np.isfinite(t), t, 0.0)
    return start + t[:, None] * direction


def _neck_branches(det: DetField, point: Array, value: float, lam: Array, vec: Array, across: int,
                   h: float) -> tuple[Array, Array] | None:
    """Points on the two branches of det J = 0 through the neck at the saddle ``point``, from the
    quadratic model (x_across = +-sqrt(r^2 + k^2 x_along^2)) projected along the across direction;
    each branch ordered by increasing coordinate along the other eigenvector. None if one fails."""
    radius2 = 2 * abs(value) / abs(lam[across])
    slope2 = abs(lam[1 - across]) / abs(lam[across])
    reach = np.sqrt(max(1.44 * h * h - radius2, 0.0) / (1 + slope2))
    along = reach * np.linspace(-1.0, 1.0, 13)
    half = np.sqrt(radius2 + slope2 * along**2)
    e_across, e_along = vec[:, across], vec[:, 1 - across]
    branches = []
    for sign in (1.0, -1.0):
        model = point + along[:, None] * e_along + sign * half[:, None] * e_across
        projected = _onto_zero(det, model, np.broadcast_to(e_across, model.shape))
        shift = (projected - model) @ e_across
        residual = np.abs(det.det(projected[:, 0], projected[:, 1]))
        if not (np.all(np.abs(shift) < 0.5 * half) and np.all(residual <= 1e-12 * np.abs(det.matrix).sum())):
            return None
        branches.append(projected)
    return branches[0], branches[1]


def _repair(det: DetField, vertices: Array, pairs: NDArray[np.intp],
            n: int) -> tuple[Array, NDArray[np.intp]]:
    """Fix what a grid cannot see: necks, ovals and strips of det J = 0 thinner than a cell.

    At a saddle S of det J with a small value, det J = 0 is locally a hyperbola whose two branches
    come within 2 r of each other, r = sqrt(2 |D(S)| / |lambda|) along the Hessian's eigenvector e of
    the eigenvalue lambda of sign opposite to D(S); the branches lie on either side of the other
    eigenvector's line. When r is below a cell, marching squares may join the arms the wrong way.
    The graph is cut around S and the four arm ends are joined by side, through points of the
    model branches projected onto det J = 0 along e. An extremum E whose value has the sign
    opposite to its Hessian's encloses an oval (radii sqrt(2 |D(E)| / |lambda_i|)); one smaller
    than a cell is replaced by 24 points projected radially onto det J = 0, if no other curve
    passes near. Last, edges that cut across the curve are retraced (``_bridge_graph``).
    """
    h = TWO_PI / n
    points, values, eigenvalues, eigenvectors = _critical_points(det, n)
    graph = _Graph(vertices, pairs)
    # The tests on plain floats: most critical points need no repair.
    for k, (value, (low, high)) in enumerate(zip(values.tolist(), eigenvalues.tolist(), strict=True)):
        if value == 0.0:
            continue
        point, lam, vec = points[k], eigenvalues[k], eigenvectors[k]
        if low < 0 < high:  # a saddle: lam[0] along vec[:, 0]
            across = 0 if value > 0 else 1  # the branch vertices lie along this eigenvector
            radius = math.sqrt(2 * abs(value) / abs((low, high)[across]))
            if radius >= h:
                continue
            ends, keep = graph.cut(point, 1.5 * h)
            relative = _nearest(graph.vertices[ends] - point)
            side = np.sign(relative @ vec[:, across])
            if len(ends) != 4 or (side > 0).sum() != 2 or (side < 0).sum() != 2:
                continue
            branches = _neck_branches(det, point, value, lam, vec, across, h)
            if branches is None:
                continue
            new_points, links = [], []
            base = len(graph.vertices)
            for sign, branch in zip((1.0, -1.0), branches, strict=True):
                pair = ends[side == sign]
                pair = pair[np.argsort(relative[side == sign] @ vec[:, 1 - across])]
                chain = [int(pair[0]), *range(base, base + len(branch)), int(pair[1])]
                links += list(itertools.pairwise(chain))
                new_points.append(branch)
                base += len(branch)
            graph.apply(keep, np.vstack(new_points), links)
        elif low * high > 0 and value * low < 0:  # an extremum enclosing an oval
            if math.sqrt(2 * abs(value) / min(abs(low), abs(high))) >= h:
                continue
            radii = np.sqrt(2 * abs(value) / np.abs(lam))
            ends, keep = graph.cut(point, 1.5 * radii.max() + 1e-3 * h)
            if len(ends):  # another curve passes close: leave it to the grid
                continue
            angle = np.linspace(0.0, TWO_PI, 24, endpoint=False)
            direction = (np.cos(angle)[:, None] * radii[0] * vec[:, 0]
                         + np.sin(angle)[:, None] * radii[1] * vec[:, 1])
            oval = _onto_zero(det, point + direction, direction / np.hypot(*direction.T)[:, None])
            base = len(graph.vertices)
            graph.apply(keep, oval, [(base + k, base + (k + 1) % 24) for k in range(24)])
    _bridge_graph(det, graph, h, float(np.abs(det.matrix).sum()))
    return graph.compact()


def _cycles(pairs: NDArray[np.intp], count: int) -> list[NDArray[np.intp]]:
    """The closed vertex cycles of a graph in which every vertex has degree two."""
    ends = np.concatenate([pairs[:, 0], pairs[:, 1]])
    others = np.concatenate([pairs[:, 1], pairs[:, 0]])
    if np.bincount(ends, minlength=count).max(initial=2) != 2 or len(ends) != 2 * count:
        raise RuntimeError("marching squares produced a vertex of degree other than two")
    neighbours = others[np.argsort(ends, kind="stable")].reshape(count, 2)
    first = neighbours[:, 0].tolist()
    # The neighbour of a vertex other than the one the walk came from is their sum minus that one
    # (also in a two-vertex cycle, where both neighbours are the same vertex): no branch per step.
    both = neighbours.sum(axis=1).tolist()
    seen = np.zeros(count, dtype=bool)
    cycles = []
    start = 0
    while start < count:
        cycle = [start]
        previous, current = start, first[start]
        while current != start:  # (a two-vertex cycle returns to start through its second edge)
            cycle.append(current)
            previous, current = current, both[current] - previous
        cycles.append(np.array(cycle, dtype=np.intp))
        seen[cycles[-1]] = True
        unseen = np.flatnonzero(~seen[start:])
        start += int(unseen[0]) if len(unseen) else count
    return cycles


def _lift(vertices: Array, cycles: list[NDArray[np.intp]]) -> tuple[list[Array], Array]:
    """Closed polylines on the torus as continuous lifts: each vertex plus the multiple of 2 pi
    (per angle) that keeps every step short, and per cycle its offset (last to first point)."""
    if not cycles:
        return [], np.zeros((0, 2))
    wrapped = vertices[np.concatenate(cycles)]
    sizes = [len(cycle) for cycle in cycles]
    last = np.cumsum(sizes) - 1
    # Turns of 2 pi gained at each step: integers, so the lift is exact (no summed rounding).
    jumps = np.rint((wrapped[:-1] - wrapped[1:]) / TWO_PI)
    jumps[last[:-1]] = 0.0  # no step from one cycle into the next
    turns = np.vstack([np.zeros((1, 2)), np.cumsum(jumps, axis=0)])
    turns -= np.repeat(turns[last - np.array(sizes) + 1], sizes, axis=0)
    points = wrapped + TWO_PI * turns
    first = wrapped[last - np.array(sizes) + 1]
    offsets = TWO_PI * (turns[last] + np.rint((wrapped[last] - first) / TWO_PI))
    return np.split(points, last[:-1] + 1), offsets


def _take(array: NDArray, index: NDArray[np.intp]) -> NDArray:
    """``array[index]`` along the first axis (``take`` copies whole rows: much faster than fancy
    indexing for arrays of short rows; the method skips the dispatch of ``np.take``)."""
    return array.take(index, axis=0)


@dataclass
class _Loops:
    """Closed lifted polylines, concatenated: point k is followed by k + 1 within its loop, and the
    last point of loop l by its first point plus ``offset[l]`` (a multiple of 2 pi per angle)."""

    points: Array
    loop: NDArray[np.intp]
    offset: Array

    def bounds(self) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        counts = np.bincount(self.loop, minlength=len(self.offset))
        ends = counts.cumsum() - 1
        return ends - counts + 1, ends

    def successors(self) -> tuple[NDArray[np.intp], Array]:
        """For each point k, the index of the next point and the shift to add to it (the loop's
        offset after its last point, else 0): point k is followed by points[next[k]] + shift[k]."""
        starts, ends = self.bounds()
        following = np.arange(1, len(self.points) + 1)
        following[ends] = starts
        shift = np.zeros_like(self.points)
        shift[ends] = self.offset
        return following, shift

    def insert(self, after: NDArray[np.intp], points: Array,
               order: Array | None = None) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """Insert ``points`` after the given indices, increasing unless ``order`` (in (0, 1)) is
        given, which sorts several in one segment. Returns, per new position, the index of its
        point in the old points followed by the inserted ones (to reorder data kept alongside,
        see ``_inserted``), and the new positions of the inserted points."""
        count = len(self.points)
        # Sorted by segment, inserted point k moves behind the k inserted before it; an old point
        # behind all those inserted in segments before its own.
        if order is None:
            new = after + np.arange(1, len(after) + 1)
            ordered = after
        else:
            rank = np.lexsort((order, after))
            ordered = after[rank]
            new = np.empty(len(after), dtype=np.intp)
            new[rank] = ordered + np.arange(1, len(after) + 1)
        source = np.empty(count + len(after), dtype=np.intp)
        old = np.arange(count)
        source[old + ordered.searchsorted(old)] = old
        source[new] = np.arange(count, count + len(after))
        self.points = _inserted(self.points, points, source)
        self.loop = _inserted(self.loop, self.loop[after], source)
        return source, new


def _inserted(existing: NDArray, added: NDArray, source: NDArray[np.intp]) -> NDArray:
    """Rows of ``existing`` and ``added`` reordered by ``source`` (from ``_Loops.insert``)."""
    return _take(np.concatenate([existing, added]), source)


# Columns of the samples taken at every curve point (``_sample``): det J, its gradient, the rows
# of J (de_k/dalpha for both legs, then de_k/dbeta), the image (d1, d2), the kernel sine and J t.
_DET, _GRAD, _ROW_A, _ROW_B, _IMAGE, _SINE, _MOVED = (0, slice(1, 3), slice(3, 5), slice(5, 7),
                                                      slice(7, 9), 9, slice(10, 12))
_SAMPLED = GRADIENT + ROWS + LENGTHS2


def _sample(det: DetField, alpha: Array, beta: Array) -> Array:
    """Everything refinement and the cusp search need at the points, from one evaluation of the
    forms: shape (n, 12), one row per point, columns as named above."""
    return _samples(det.evaluate(alpha, beta, _SAMPLED))


def _samples(values: Array) -> Array:
    """``_sample`` from the values of the forms ``_SAMPLED``, shape (9, n)."""
    samples = np.empty((12, values.shape[1]))
    samples[:9] = values
    image = samples[_IMAGE]
    np.sqrt(np.maximum(image, 0.0, out=image), out=image)
    samples[_SINE], samples[_MOVED] = _kernel_sine(values[1], values[2], values[_ROW_A], values[_ROW_B])
    return samples.T.copy()


def _dot(a: Array, b: Array) -> Array:
    """Row-wise dot products of two (n, 2) arrays."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]


def _norm(a: Array) -> Array:
    """Row-wise lengths of an (n, 2) array (``np.hypot`` is several times slower; no overflow here)."""
    return np.sqrt(a[:, 0] * a[:, 0] + a[:, 1] * a[:, 1])


# perp(x) = x[::-1] * _PERP: a quarter turn counterclockwise.
_PERP = np.array([-1.0, 1.0])


def _project(det: DetField, start: Array, direction: Array, scale: float, reach: Array,
             guess: Array) -> tuple[Array, Array, NDArray[np.bool_], Array]:
    """Newton along a fixed unit direction onto det J = 0, from ``start`` + ``guess`` times the
    direction; ``ok`` where it converged (last step below 1e-10 of the reach: quadratic convergence
    leaves an error far below that) within reach of ``start``. Returns the points, their offsets
    along the direction, ``ok`` and the samples there (``_sample``).

    From the cubic guess one step converges (the next is rounding noise), so the iterations after
    the first evaluate all of ``_SAMPLED``, not just det J and its gradient: the last one, which
    only confirms convergence, gives the samples. Its step (below 1e-10 of the reach, in practice
    ~1e-14) is still taken; det J and the squared lengths, whose gradients are sampled, follow it
    to first order (exact to rounding), the other columns are that close to their values."""
    tolerance = 1e-10 * reach
    t = guess
    names = GRADIENT
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for _ in range(8):
            point = start + t[:, None] * direction
            values = det.evaluate(point[:, 0], point[:, 1], names)
            slope = values[1] * direction[:, 0] + values[2] * direction[:, 1]
            step = values[0] / slope
            step[~np.isfinite(step)] = 0.0  # no step where it is not finite (slope 0: ``ok`` decides)
            t = t - step
            converged = np.abs(step) <= tolerance
            if converged.all():
                break
            names = _SAMPLED
    point = start + t[:, None] * direction
    if names is GRADIENT:  # converged from the guess (or the last evaluation did not sample)
        samples = _sample(det, point[:, 0], point[:, 1])
    else:
        values[0] -= step * slope
        values[7:9] -= step * (values[_ROW_A] * direction[:, 0] + values[_ROW_B] * direction[:, 1])
        samples = _samples(values)
    ok = converged & (np.abs(samples[:, _DET]) <= 1e-11 * scale) & (np.abs(t) <= reach)
    return point, t, ok, samples


def _bridge(field: ScalarDet, start: Array, direction: Array, targets: Array, arrivals: Array, h: float,
            tolerance: float) -> tuple[int, Array] | None:
    """Predictor-corrector continuation along det J = 0 from ``start`` (leaving along
    ``direction``) until the curve passes one of ``targets`` (wrapped points) head-on, i.e. moving
    against that target's ``arrivals`` direction (the way its cut curve leaves it). Returns the
    target's index and the points strictly between, or None when none is met within 40 cells."""
    x0, x1 = float(start[0]), float(start[1])
    _, da, db = field(x0, x1)
    norm = math.hypot(da, db) or 1.0
    # The orientation of perp(grad det J) is kept: a step onto a nearby part of the curve that runs
    # the other way (the far wall of a wedge) then fails the tangent test below.
    sign = 1.0 if -db * direction[0] + da * direction[1] >= 0 else -1.0
    t0, t1 = -sign * db / norm, sign * da / norm
    step, travelled, out = h / 8, 0.0, []
    while step >= 1e-12 and travelled <= 40 * h and len(out) < 4000:
        n0, n1 = -t1, t0
        y0, y1 = x0 + step * t0, x1 + step * t1
        offset = 0.0
        for _ in range(8):  # Newton along the normal, to convergence (not just to the tolerance)
            value, da, db = field(y0 + offset * n0, y1 + offset * n1)
            slope = da * n0 + db * n1
            if slope == 0.0:
                break
            offset -= value / slope
            if abs(value / slope) <= 1e-14 * step:
                break
        z0, z1 = y0 + offset * n0, y1 + offset * n1
        value, da, db = field(z0, z1)
        norm = math.hypot(da, db) or 1.0
        s0, s1 = -sign * db / norm, sign * da / norm
        if abs(value) > tolerance or abs(offset) > 0.2 * step or s0 * t0 + s1 * t1 < 0.94:
            step /= 2
            continue
        # Did this step pass a target? (within the swept segment x -> z, met head-on)
        d0, d1 = z0 - x0, z1 - x1
        length = math.hypot(d0, d1)
        rel = _nearest(targets - np.array([x0, x1]))
        along = (rel[:, 0] * d0 + rel[:, 1] * d1) / (length * length)
        gap = np.abs(rel[:, 0] * d1 - rel[:, 1] * d0) / length
        hit = np.flatnonzero((along >= -0.1) & (along <= 1.1) & (gap <= 0.1 * length + 1e-12)
                             & (arrivals[:, 0] * s0 + arrivals[:, 1] * s1 < -0.5))
        if len(hit):
            return int(hit[np.argmin(along[hit])]), np.array(out).reshape(-1, 2)
        out.append((z0, z1))
        x0, x1, t0, t1 = z0, z1, s0, s1
        travelled += step
        step = min(1.5 * step, h / 2)
    return None


def _bridge_graph(det: DetField, graph: _Graph, h: float, scale: float) -> None:
    """Edges whose chord does not follow the curve's oriented tangent at both ends skip a piece of the
    curve the grid cannot see (a wedge tip, a strip narrower than a cell running between grid
    lines, a thin oval). They are removed and every cut end is continued along the curve until it
    meets another cut end head-on; the graph is left unchanged if that does not pair all ends."""
    vertices, pairs = graph.vertices, graph.pairs
    _, da, db = det.evaluate(vertices[:, 0], vertices[:, 1], GRADIENT)
    tangent = np.stack([-db, da], axis=-1) / np.maximum(np.sqrt(da * da + db * db), 1e-300)[:, None]
    chord = _nearest(_take(vertices, pairs[:, 1]) - _take(vertices, pairs[:, 0]))
    chord /= np.maximum(_norm(chord), 1e-300)[:, None]
    # perp(grad det J) is one continuous orientation along a curve: an edge that follows the curve
    # has it pointing along the chord (or against it) at both ends alike.
    first = _dot(chord, _take(tangent, pairs[:, 0]))
    second = _dot(chord, _take(tangent, pairs[:, 1]))
    bad = (np.abs(first) < 0.5) | (np.abs(second) < 0.5) | (first * second <= 0)
    if not bad.any():
        return
    kept = pairs[~bad]
    degree = np.bincount(kept.ravel(), minlength=len(vertices))
    ends = np.unique(pairs[bad].ravel())
    if (degree[ends] != 1).any():
        return  # a vertex with both edges bad: too tangled to fix locally
    neighbour = np.empty(len(vertices), dtype=np.intp)
    neighbour[kept[:, 0]], neighbour[kept[:, 1]] = kept[:, 1], kept[:, 0]
    outward = _nearest(vertices[ends] - vertices[neighbour[ends]])
    outward = tangent[ends] * np.sign(_dot(tangent[ends], outward))[:, None]
    field = ScalarDet(det.matrix)
    free = np.ones(len(ends), dtype=bool)
    links: list[tuple[int, int]] = []
    new_points: list[Array] = [np.zeros((0, 2))]
    base = len(vertices)
    for k in range(len(ends)):
        if not free[k]:
            continue
        free[k] = False
        others = np.flatnonzero(free)
        found = _bridge(field, vertices[ends[k]], outward[k], vertices[ends[others]], outward[others],
                        h, 1e-13 * scale)
        if found is None:
            return
        target, points = found
        free[others[target]] = False
        chain = [int(ends[k]), *range(base, base + len(points)), int(ends[others[target]])]
        links += list(itertools.pairwise(chain))
        new_points.append(points)
        base += len(points)
    graph.apply(~bad, np.vstack(new_points), links)


def _kernel_sine(da: Array, db: Array, ea: Array, eb: Array) -> tuple[Array, Array]:
    """|sin| of the angle between the curve's tangent and the kernel of J (0 exactly at cusps): the
    unit tangent dotted with the unit direction of the larger row of J; and J t (t = perp(grad
    det J), one orientation along a curve, shape (2, n)), which reverses at a cusp. ``ea``, ``eb``:
    the rows of J, shape (2, n). (Squared norms: ``np.hypot`` costs several multiplications.)"""
    norms2 = ea * ea + eb * eb
    first = norms2[0] >= norms2[1]  # the larger row (the first on a tie)
    moved = eb * da - ea * db
    scale = np.sqrt(np.where(first, norms2[0], norms2[1]) * (da * da + db * db))
    return np.abs(np.where(first, moved[0], moved[1])) / np.maximum(scale, 1e-300), moved


def _parabola_minimum(first: Array, middle: Array, last: Array) -> Array:
    """Minimum over [0, 1] of the parabola through (0, first), (1/2, middle), (1, last)."""
    curvature = 2 * (first + last - 2 * middle)  # the parabola is first + b u + curvature u^2
    b = 4 * middle - 3 * first - last
    with np.errstate(divide="ignore", invalid="ignore"):
        vertex = np.clip(np.where(curvature > 0, -b / (2 * curvature), 0.0), 0.0, 1.0)
    inside = first + b * vertex + curvature * vertex**2
    return np.minimum(np.minimum(first, last), np.minimum(middle, inside))


def _hidden_pairs(at_p: Array, at_q: Array, at_m: Array, length: Array) -> NDArray[np.intp]:
    """Segments that may hide a pair of cusps, from the samples at their ends and midpoints (their
    indices, increasing).

    A pair of cusps may hide in a segment across which J t does not reverse (an even number of
    cusps inside) when the kernel sine is small at both ends: the signed kernel sine (sign of J t
    against its value at p) through p, the midpoint and q is a parabola whose dip below zero
    predicts the pair; split until the pair is separated.
    """
    # The rare small sines first: the other tests only where they can matter.
    candidates = (np.maximum(at_p[:, _SINE], at_q[:, _SINE]) < PAIR_SINE).nonzero()[0]
    if not len(candidates):
        return candidates
    p, q, m = _take(at_p, candidates), _take(at_q, candidates), _take(at_m, candidates)
    moved_p = p[:, _MOVED]
    signed_m = m[:, _SINE] * np.sign(_dot(m[:, _MOVED], moved_p))
    hidden = ((_dot(moved_p, q[:, _MOVED]) > 0) & (_take(length, candidates) > CUSP_GAP)
              & (_parabola_minimum(p[:, _SINE], signed_m, q[:, _SINE]) < 0))
    return candidates[hidden]


def _cubic_offset(normal: Array, length: Array, grads: Array) -> Array:
    """Where the curve crosses the perpendicular bisector of its chord p -> q, as an offset along
    the chord's unit normal: the cubic through p and q with the curve's tangents there gives
    length (m_p - m_q) / 8, m the slope of a tangent against the chord (error ~ length^4, so that
    projection from there takes one Newton step fewer than from the chord's midpoint). 0 where
    the tangents are too steep for that (beyond a quarter of the length). ``grads``: grad det J
    at p and at q, shape (2, n, 2) (both ends in one pass of each operation)."""
    # The tangent is perp(grad det J), so its slope against the chord, along (n_b, -n_a), is
    # -(grad . chord) / (grad . normal).
    grad_a, grad_b = grads[..., 0], grads[..., 1]
    normal_a, normal_b = normal[:, 0], normal[:, 1]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        m_p, m_q = (grad_b * normal_a - grad_a * normal_b) / (grad_a * normal_a + grad_b * normal_b)
        offset = length * (m_p - m_q) / 8
    return np.where(np.abs(offset) <= 0.25 * length, offset, 0.0)  # (NaN fails the test too)


def _refine(det: DetField, loops: _Loops, samples: Array, scale: float) -> Array:
    """Split segments until the image is resolved (module docstring, step 3), in place; returns
    the samples (``_sample``) of the refined points. Each round handles, vectorized, the segments
    next to the points inserted in the previous one."""
    images = samples[:, _IMAGE]
    starts, _ = loops.bounds()
    highs, lows = np.maximum.reduceat(images, starts), np.minimum.reduceat(images, starts)
    longest = MAX_CHORD * (highs - lows).max(axis=1)
    floor = MIN_CHORD * float((highs.max(axis=0) - lows.min(axis=0)).max())  # the extent of all
    index = np.arange(len(loops.points))
    for _ in range(MAX_ROUNDS):
        if not len(index):
            break
        successor, shift = loops.successors()
        following = successor[index]
        p = _take(loops.points, index)
        chord = _take(loops.points, following) + _take(shift, index) - p
        length = _norm(chord)
        normal = chord[:, ::-1] * _PERP / np.maximum(length, 1e-300)[:, None]
        ends = _take(samples, np.concatenate([index, following])).reshape(2, len(index), -1)
        at_p, at_q = ends[0], ends[1]
        guess = _cubic_offset(normal, length, ends[:, :, _GRAD])
        middle, offset, ok, sampled = _project(det, p + chord / 2, normal, scale, length, guess)
        image_p = at_p[:, _IMAGE]
        image_step = at_q[:, _IMAGE] - image_p
        image_m = sampled[:, _IMAGE] - image_p
        image_chord = _norm(image_step)
        # Distance of the image midpoint from the image chord (the segment, not its line): the
        # sagitta, about curvature * chord^2 / 8, and large when the image turns back inside.
        along = (_dot(image_m, image_step) / np.maximum(image_chord * image_chord, 1e-300)).clip(0.0, 1.0)
        deviation = _norm(image_m - along[:, None] * image_step)
        split = (((deviation > DEVIATION * image_chord) & (deviation > floor))
                 | (image_chord > longest[loops.loop[index]]) | (np.abs(offset) > CONFIGURATION_SAGITTA))
        split[_hidden_pairs(at_p, at_q, sampled, length)] = True
        split &= ok & (length > 1e-12)
        chosen = split.nonzero()[0]
        after = index[chosen]
        source, new = loops.insert(after, _take(middle, chosen))  # ``after`` is increasing
        samples = _inserted(samples, _take(sampled, chosen), source)
        # The segments on either side of each inserted point: from the point before it, and from it.
        index = np.empty(2 * len(new), dtype=np.intp)
        index[0::2], index[1::2] = new - 1, new
    return samples


def _cusps(det: DetField, loops: _Loops, samples: Array) -> tuple[Array, NDArray[np.intp], NDArray[np.intp]]:
    """Cusp configurations (lifted), the loop of each and the segment (point index) it lies in."""
    # The tangents, oriented along the loops, and the image velocity J_d t there; t is not
    # normalized (|t| = |grad det J|): the reversal test does not see positive factors, and the
    # speeds that place the seeds are divided by |t| below.
    grad = samples[:, _GRAD]
    tangent = grad[:, ::-1] * _PERP
    successor, shift = loops.successors()
    # The point before k is the one whose successor is k (shifted back by the same offset).
    predecessor = np.empty_like(successor)
    predecessor[successor] = np.arange(len(successor))
    following = _take(loops.points, successor) + shift
    preceding = _take(loops.points, predecessor) - _take(shift, predecessor)
    sign = np.sign(_dot(tangent, following - preceding))
    tangent *= np.where(sign == 0, 1.0, sign)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        velocity = np.nan_to_num((samples[:, _ROW_A] * tangent[:, :1] + samples[:, _ROW_B] * tangent[:, 1:])
                                 / (2.0 * samples[:, _IMAGE]))
    following = _take(velocity, successor)
    index = (_dot(velocity, following) <= 0).nonzero()[0]
    if not len(index):
        return np.zeros((0, 2)), np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
    p = _take(loops.points, index)
    q = _take(loops.points, successor[index]) + _take(shift, index)
    speed_p = _norm(velocity[index]) / np.maximum(_norm(grad[index]), 1e-300)
    speed_q = _norm(following[index]) / np.maximum(_norm(grad[successor[index]]), 1e-300)
    weight = speed_p / np.maximum(speed_p + speed_q, 1e-300)
    seeds = p + weight[:, None] * (q - p)
    points, converged = refine_cusps(det, seeds)
    near = _norm(points - seeds) <= 2.0 * _norm(q - p) + 1e-6
    keep = converged & near
    points, index = points[keep], index[keep]
    # The same cusp found from two adjacent segments (it sat on a point): keep one.
    close = _close(points, 1e-8).tolist()
    unique: list[int] = []
    for k in range(len(points)):
        if not any(close[k][u] for u in unique):
            unique.append(k)
    return points[unique], loops.loop[index[unique]], index[unique]


def _insert_cusps(loops: _Loops, images: Array, cusp_points: Array, cusp_images: Array,
                  segment: NDArray[np.intp]) -> Array:
    """Put each cusp into its segment so the drawn curve has the exact tip, in place; returns the
    images of the points updated alike."""
    successor, shift = loops.successors()
    p, q = loops.points[segment], loops.points[successor[segment]] + shift[segment]
    chord = q - p
    position = _dot(cusp_points - p, chord) / np.maximum(_dot(chord, chord), 1e-300)
    # A cusp on a point (to rounding) replaces it; otherwise it is inserted in its segment.
    on_p = _norm(cusp_points - p) <= 1e-13
    on_q = ~on_p & (_norm(cusp_points - q) <= 1e-13)
    images = images.copy()
    loops.points[segment[on_p]] = cusp_points[on_p]
    images[segment[on_p]] = cusp_images[on_p]
    loops.points[successor[segment[on_q]]] = cusp_points[on_q] - shift[segment[on_q]]
    images[successor[segment[on_q]]] = cusp_images[on_q]
    inside = ~(on_p | on_q)
    source, _ = loops.insert(segment[inside], cusp_points[inside], np.clip(position[inside], 1e-6, 1 - 1e-6))
    return _inserted(images, cusp_images[inside], source)


def singular_locus(geometry: Geometry, grid: int = GRID) -> SingularLocus:
    """The singular curves, cusps and isolated singularities of ``geometry`` (module docstring).

    >>> from kinematics import preset
    >>> locus = singular_locus(preset("paper-default"))
    >>> len(locus.cusps)
    8
    """
    if isinstance(grid, bool) or not isinstance(grid, int) or not 16 <= grid <= 2048:
        raise ValueError(f"grid must be an integer in [16, 2048] (got {grid!r})")
    det = DetField(geometry)
    vertices, pairs, scale = _grid_graph(det, grid)
    empty = np.zeros((0, 2))
    derivative_part = det.forms.copy()
    derivative_part[:, 0, 0] = 0.0  # E_i[0, 0] does not enter J
    size = float(np.sqrt((derivative_part * derivative_part).sum(axis=(1, 2))).prod())  # Frobenius norms
    if scale <= 1e-12 * size or not len(vertices):
        return _frozen(SingularLocus(geometry, (), (), empty, empty.copy(), empty.copy(),
                                     everywhere_singular=scale <= 1e-12 * size))
    vertices, pairs = _repair(det, vertices, pairs, grid)
    lifts, lift_offsets = _lift(vertices, _cycles(pairs, len(vertices)))
    everything = np.vstack(lifts) if lifts else np.zeros((0, 2))
    samples = _sample(det, everything[:, 0], everything[:, 1])
    lifted, offsets, isolated, isolated_curves = [], [], [], []
    kept = np.ones(len(everything), dtype=bool)
    sizes = [len(points) for points in lifts]
    images = samples[:, _IMAGE]
    first = np.cumsum([0, *sizes[:-1]])
    extents = (np.maximum.reduceat(images, first) - np.minimum.reduceat(images, first)).max(axis=1)
    tiny = (extents <= ISOLATED_EXTENT * geometry.scale).tolist()
    start = 0
    for points, offset, small in zip(lifts, lift_offsets, tiny, strict=True):
        images = samples[start:start + len(points), _IMAGE]
        if small:
            isolated.append(images.mean(axis=0))
            isolated_curves.append(np.vstack([points, points[:1] + offset]))
            kept[start:start + len(points)] = False
        else:
            lifted.append(points)
            offsets.append(offset)
        start += len(points)
    isolated_points = np.array(isolated).reshape(-1, 2)
    if not lifted:
        return _frozen(SingularLocus(geometry, (), (), empty, empty.copy(), isolated_points,
                                     isolated_configurations=tuple(isolated_curves)))
    loop_ids = np.repeat(np.arange(len(lifted)), [len(points) for points in lifted])
    loops = _Loops(np.vstack(lifted), loop_ids, np.array(offsets))
    samples = _refine(det, loops, samples[kept], scale)
    cusp_points, cusp_loops, segment = _cusps(det, loops, samples)
    cusp_images = det.lengths(*_wrap(cusp_points).T)
    images = samples[:, _IMAGE]
    if len(cusp_points):
        images = _insert_cusps(loops, images, cusp_points, cusp_images, segment)
    order = np.lexsort((segment, cusp_loops)) if len(cusp_points) else np.zeros(0, dtype=np.intp)
    cusp_configurations = _wrap(cusp_points[order]).reshape(-1, 2)
    cusps = cusp_images[order].reshape(-1, 2)
    starts, ends = loops.bounds()
    # Each closed loop repeats its first point (lifted by the offset) at the end; d1, d2 are
    # periodic, so its image too.
    configurations, curves = [], []
    for start, end, offset in zip(starts.tolist(), ends.tolist(), loops.offset, strict=True):
        points = loops.points[start:end + 1]
        configurations.append(np.vstack([points, points[:1] + offset]))
        curves.append(np.vstack([images[start:end + 1], images[start:start + 1]]))
    return _frozen(SingularLocus(geometry, tuple(curves), tuple(configurations), cusps,
                                 cusp_configurations, isolated_points, cusp_loops[order],
                                 tuple(isolated_curves)))


def _frozen(locus: SingularLocus) -> SingularLocus:
    for value in (*locus.curves, *locus.configuration_curves, locus.cusps, locus.cusp_configurations,
                  locus.isolated_points, locus.cusp_curves, *locus.isolated_configurations):
        value.flags.writeable = False
    return locus
