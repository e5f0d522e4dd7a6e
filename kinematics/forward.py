"""Forward kinematics: all eight solutions (alpha, beta) of Eqs. (1)-(2) for given leg lengths.

Pipeline: Eq. (3) coefficients -> roots in t_alpha (after the change of half-angle origin of
``polynomial``) -> t_beta by back-substitution (the kernel of the 2x2 Bezout matrix of the two
quadratics in t_beta) -> Newton polishing on the original Eqs. (1)-(2) in complex (alpha, beta).
``solver.solve`` then classifies one point: multiplicities, reality, degenerate back-substitution
and self-motion.

Three implementations of that pipeline:

* ``raw_solutions``: the straightforward vectorized one (eigenvalues or cold Aberth roots, complex
  trigonometry, always polished). The reference of the tests.
* ``batch_solutions`` (``solver.solve_batch``): seed-and-spread warm starts (Newton's method with
  a certificate, from the roots of a nearby point), a Newton step on the directly evaluated
  resultant, rational back-substitution and residuals, in blocks of ``CHUNK`` points; polishing
  only where the residual exceeds ``POLISH_TOLERANCE``.
* ``point_polynomial`` / ``rotated_point_lists`` (``solver.solve``): one point, one matrix product
  for Eq. (3) in all rotations, eigenvalues, then scalar Python arithmetic per root
  (``point_solutions`` / ``point_lists`` wrap them for arrays).
"""

from __future__ import annotations

import cmath
import itertools
import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kinematics import model
from kinematics.geometry import Geometry
from kinematics.polynomial import (
    QUADRATIC_ROTATIONS,
    ROTATION_MATRICES,
    ROTATIONS,
    aberth_roots,
    best_rotation,
    canonical,
    change_rotation,
    companion_eigenvalues,
    companion_roots,
    expand,
    newton_roots,
    reduce_rows,
    rescue_starts,
    rotate,
)

CArray = NDArray[np.complex128]
Array = NDArray[np.float64]

# (1 + t^2) g(beta) = (1 + t^2, 1 - t^2, 2t): maps E's columns to the coefficients of t^0, t^1, t^2.
_HALF_ANGLE_BETA = np.array([[1.0, 0.0, 1.0], [1.0, 0.0, -1.0], [0.0, 2.0, 0.0]])
# Rows counted as real, after polishing: simple real roots polish to |Im| ~ 1e-16, and complex
# pairs closer to the real axis than ~1e-8 have merged into a double root already (see classify).
REAL_TOLERANCE = 1e-9
# A Bezout row this small relative to its quadratics means the back-substitution for t_beta has
# degenerated (the quadratics are nearly proportional): ``solver`` re-derives beta another way.
DEGENERATE_ROUTE = 1e-6
UNSOUND_RESIDUAL = 1e-6
# Batches at most this large go to the eigenvalue solver; larger ones to Aberth's iteration.
_EIGVALS_BELOW = 64


def wrap(angle: ArrayLike) -> NDArray[np.generic]:
    """Real parts wrapped into (-pi, pi]; imaginary parts untouched."""
    angle = np.asarray(angle)
    real = np.pi - np.mod(np.pi - angle.real, 2 * np.pi)
    return real + 1j * angle.imag if np.iscomplexobj(angle) else real


def angle_from_homogeneous(x: CArray, y: CArray) -> CArray:
    """The angle theta with tan(theta / 2) = x / y, without dividing by a small number."""
    small_y = np.abs(y) < np.abs(x)
    with np.errstate(divide="ignore", invalid="ignore"):
        direct = 2 * np.arctan(x / y)
        reverse = np.pi - 2 * np.arctan(y / x)
    return np.where(small_y, reverse, direct)


def quadratics_in_beta(form: Array, d: ArrayLike, alpha: CArray) -> CArray:
    """Coefficients (t^0, t^1, t^2) of (1 + t^2) e(alpha, beta) in t = tan(beta/2), per alpha.

    ``form`` is one leg's E at d = 0. Bounded in alpha (it is p_j(s) / (1 + s^2)), so alpha = pi
    needs no special care.
    """
    f = np.stack([np.ones_like(alpha), np.cos(alpha), np.sin(alpha)], axis=-1)
    lengths = np.square(np.asarray(d, dtype=float))[..., None] * _HALF_ANGLE_BETA[0]
    return f @ (form @ _HALF_ANGLE_BETA) - lengths


def bezout_rows(p: CArray, q: CArray) -> tuple[CArray, CArray, CArray]:
    """Homogeneous (x, y) of the common root t = x / y of two quadratics, and the row's size.

    Both rows of the Bezout matrix annihilate (t, 1) at a common root; the larger one is used.
    A size near zero means the quadratics are proportional: the route has degenerated.
    """
    p0, p1, p2 = p[..., 0], p[..., 1], p[..., 2]
    q0, q1, q2 = q[..., 0], q[..., 1], q[..., 2]
    a1, b1 = p1 * q2 - q1 * p2, p0 * q2 - q0 * p2
    a2, b2 = p2 * q0 - q2 * p0, p1 * q0 - q1 * p0
    size1 = np.abs(a1) + np.abs(b1)
    size2 = np.abs(a2) + np.abs(b2)
    first = size1 >= size2
    x = np.where(first, -b1, -b2)
    y = np.where(first, a1, a2)
    return x, y, np.maximum(size1, size2)


def newton_polish(geometry: Geometry, d1: ArrayLike, d2: ArrayLike, alpha: CArray, beta: CArray,
                  iterations: int = 2) -> tuple[CArray, CArray, Array]:
    """Newton steps on Eqs. (1)-(2) in complex (alpha, beta), each kept only if it lowers the
    residual (so a multiple root, where J is singular, is never thrown away). Returns the
    polished angles and their residuals (see ``residuals``)."""
    forms = model.trig_forms(geometry)
    d1sq = np.square(np.asarray(d1, dtype=float))[..., None]
    d2sq = np.square(np.asarray(d2, dtype=float))[..., None]
    scale = _residual_scale(geometry, d1sq, d2sq)

    def evaluate(a: CArray, b: CArray) -> tuple[CArray, ...]:
        ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
        values, slopes_a, slopes_b = [], [], []
        for leg, dsq in ((0, d1sq), (1, d2sq)):
            e = forms[leg]
            g0 = e[:, 0, None, None] + e[:, 1, None, None] * cb + e[:, 2, None, None] * sb
            gd = -e[:, 1, None, None] * sb + e[:, 2, None, None] * cb
            values.append(g0[0] + ca * g0[1] + sa * g0[2] - dsq)
            slopes_a.append(-sa * g0[1] + ca * g0[2])
            slopes_b.append(gd[0] + ca * gd[1] + sa * gd[2])
        return (*values, *slopes_a, *slopes_b)

    with np.errstate(over="ignore", invalid="ignore"):
        return _newton_loop(evaluate, scale, alpha, beta, iterations)


def _newton_loop(evaluate, scale, alpha, beta, iterations):  # type: ignore[no-untyped-def]
    e1, e2, j11, j21, j12, j22 = evaluate(alpha, beta)
    residual = np.maximum(np.abs(e1) / scale[0], np.abs(e2) / scale[1])
    for _ in range(iterations):
        det = j11 * j22 - j12 * j21
        with np.errstate(divide="ignore", invalid="ignore"):
            step_a = (j22 * e1 - j12 * e2) / det
            step_b = (j11 * e2 - j21 * e1) / det
        candidate_a, candidate_b = alpha - step_a, beta - step_b
        n1, n2, c11, c21, c12, c22 = evaluate(candidate_a, candidate_b)
        new_residual = np.maximum(np.abs(n1) / scale[0], np.abs(n2) / scale[1])
        better = np.isfinite(new_residual) & (new_residual < residual)
        alpha, beta = np.where(better, candidate_a, alpha), np.where(better, candidate_b, beta)
        e1, e2 = np.where(better, n1, e1), np.where(better, n2, e2)
        j11, j21 = np.where(better, c11, j11), np.where(better, c21, j21)
        j12, j22 = np.where(better, c12, j12), np.where(better, c22, j22)
        residual = np.where(better, new_residual, residual)
    return alpha, beta, residual


def _residual_scale(geometry: Geometry, d1sq: ArrayLike, d2sq: ArrayLike) -> tuple[Array, Array]:
    # |e_i| relative to |a_i|^2 + |b_i + r e_z|^2 + d_i^2, the size of the terms that cancel in
    # e_i at a real pose. (Complex poses use ``residuals``, which also weighs |cos|, |sin|.)
    base = model.length_scale(geometry)
    return base[0] + np.asarray(d1sq), base[1] + np.asarray(d2sq)


def residuals(geometry: Geometry, d1: ArrayLike, d2: ArrayLike, alpha: ArrayLike,
              beta: ArrayLike) -> Array:
    """A dimensionless residual of Eqs. (1)-(2): max_i |e_i| / sum of the magnitudes of its terms.

    That is the relative backward error: it stays meaningful for complex angles, whose cosines
    grow like exp|Im|, as well as for real poses.
    """
    forms = np.abs(model.trig_forms(geometry))
    alpha, beta = np.asarray(alpha), np.asarray(beta)
    f = np.stack([np.ones_like(alpha, dtype=float), np.abs(np.cos(alpha)), np.abs(np.sin(alpha))], -1)
    g = np.stack([np.ones_like(beta, dtype=float), np.abs(np.cos(beta)), np.abs(np.sin(beta))], -1)
    e1, e2 = model.constraint_values(geometry, d1, d2, alpha, beta)
    s1 = np.einsum("...i,ij,...j->...", f, forms[0], g) + np.square(d1)
    s2 = np.einsum("...i,ij,...j->...", f, forms[1], g) + np.square(d2)
    return np.maximum(np.abs(e1) / s1, np.abs(e2) / s2)


def raw_solutions(geometry: Geometry, d1: ArrayLike, d2: ArrayLike,
                  iterations: int = 2) -> dict[str, NDArray[np.generic]]:
    """The unclassified pipeline for N points: shapes (N, 8) and (N, 9) for ``coefficients``.

    ``route`` is the size of the Bezout row used for t_beta, relative to the quadratics' scale:
    near zero it says the back-substitution degenerated (``classify`` repairs it).
    """
    d1 = np.atleast_1d(np.asarray(d1, dtype=float))
    d2 = np.atleast_1d(np.asarray(d2, dtype=float))
    coefficients = model.characteristic_coefficients(geometry, d1, d2)
    scale = np.abs(coefficients).max(axis=-1)
    identically_zero = scale <= 0
    rotated, alpha0 = rotate(np.where(identically_zero[:, None], 1.0, coefficients))
    w = companion_roots(rotated) if len(rotated) < _EIGVALS_BELOW else aberth_roots(rotated)
    alpha = alpha0[:, None] + 2 * np.arctan(w)
    forms = model.trig_forms(geometry)
    p = quadratics_in_beta(forms[0], d1[:, None], alpha)
    q = quadratics_in_beta(forms[1], d2[:, None], alpha)
    x, y, size = bezout_rows(p, q)
    beta = angle_from_homogeneous(x, y)
    route = size / np.maximum(np.abs(p).sum(-1) * np.abs(q).sum(-1), 1e-300)
    alpha, beta, _ = newton_polish(geometry, d1, d2, alpha, beta, iterations)
    alpha, beta = wrap(alpha), wrap(beta)
    with np.errstate(over="ignore", invalid="ignore"):
        residual = residuals(geometry, d1[:, None], d2[:, None], alpha, beta)
    return {"alpha": alpha, "beta": beta, "residual": residual,
            "coefficients": coefficients, "route": route, "alpha0": alpha0}


# --------------------------------------------------------------------------------------------
# Batch fast path. The roots w of Eq. (3) in the rotated half-angle variable of ``polynomial``,
# w = tan((alpha - alpha0)/2), give t_alpha = num / den with (num, den) = (c w + s, c - s w),
# (c, s) proportional to (cos, sin)(alpha0 / 2); t_beta = x / y comes from the Bezout kernel. The
# cosines and sines of both angles are rational in these pairs, and so are Eqs. (1)-(2): each
# constraint is the biquadratic F = P0 y^2 + P1 x y + P2 x^2 = (num^2 + den^2)(x^2 + y^2) e, where
# P_n = B_0n den^2 + B_1n num den + B_2n num^2 - d^2 L_n (num^2 + den^2) has the geometry's scalars
# ``model.biquadratics`` as coefficients. The only transcendental calls left are one real atan2
# and one real log per angle (numpy's complex arctan costs ~50 complex multiplications).
#
# Accuracy: the expanded coefficients k_j of Eq. (3) lose digits to cancellation (roots off by up
# to ~1e-11 relative), and the back-substitution amplifies an error of alpha into beta. One Newton
# step on the resultant evaluated directly, Res = (p2 q0 - p0 q2)^2 - (p2 q1 - p1 q2)(p1 q0 - p0 q1)
# (exactly (c^2 + s^2)^4 times the rotated Eq. (3)), with the expanded polynomial's derivative,
# removes that: residuals drop from ~1e-11 to ~1e-15, and only ~0.1% of the rows need polishing.
#
# Arrays of this section are laid out (8, n): roots along axis 0, points along axis 1, so that
# per-point coefficients broadcast along the outer axis (much faster in numpy than along a short
# inner one), and short reductions are unrolled (``reduce_rows``). Only one member of each
# complex-conjugate pair of roots is computed (``polynomial.canonical``): the arithmetic keeps
# exact conjugate symmetry, so the other member's results are the conjugates.
# --------------------------------------------------------------------------------------------

_TWO_PI = 2 * np.pi


@dataclass(frozen=True)
class Tables:
    """Per-geometry constants of the fast paths (see ``tables``)."""

    characteristic: Array  # (9, 9): k = characteristic @ length_powers
    rotated: Array  # (9, 36): length_powers @ rotated = the 4 rotations' coefficients, 9 each
    forms: Array  # (2, 3, 3): model.trig_forms
    point_forms: Array  # (2, 2, 3, 3): forms and |forms|
    point_quadratics: CArray  # (4, 3, 6): [rotation, power of w, (leg, power of t)] at d = 0
    scalar_quadratics: tuple[tuple[float, ...], ...]  # per rotation, point_quadratics[r].T flat
    scalar_abs_forms: tuple[float, ...]  # |forms| flat (18)
    scalar_forms: tuple[tuple[tuple[float, ...], ...], ...]  # forms as nested tuples
    homogeneous: Array  # (6, 3): [(leg, power of t), (den^2, num den, num^2)], the biquadratics
    point_matrix: Array  # (9, 45): length_powers @ point_matrix = k0..k8, then ``rotated``'s 36
    abs_forms: Array  # (6, 3): |forms| as [(leg, row), column]


@lru_cache(maxsize=64)
def tables(geometry: Geometry) -> Tables:
    characteristic = model.characteristic_matrix(geometry)
    rotated = np.concatenate([m @ characteristic for m in ROTATION_MATRICES]).T.copy()
    biquadratic = model.biquadratics(geometry)
    forms = model.trig_forms(geometry)
    # The biquadratics' columns (quadratics in t_alpha) re-expanded in w, per rotation.
    quadratics = np.einsum("rij,ljn->riln", QUADRATIC_ROTATIONS, biquadratic)
    point_quadratics = np.ascontiguousarray(quadratics.reshape(len(ROTATIONS), 3, 6)).astype(complex)
    homogeneous = np.ascontiguousarray(biquadratic.transpose(0, 2, 1).reshape(6, 3))
    point_forms = np.stack((forms, np.abs(forms)))
    point_matrix = np.concatenate((characteristic.T, rotated), axis=1)
    abs_forms = np.abs(forms).reshape(6, 3)
    for array in (characteristic, rotated, point_quadratics, homogeneous, point_forms, point_matrix,
                  abs_forms):
        array.flags.writeable = False
    return Tables(characteristic, rotated, forms, point_forms, point_quadratics,
                  tuple(tuple(q.real.T.ravel().tolist()) for q in point_quadratics),
                  tuple(np.abs(forms).ravel().tolist()),
                  tuple(tuple(tuple(row) for row in leg) for leg in forms.tolist()), homogeneous,
                  point_matrix, abs_forms)


def length_powers(d1sq: Array, d2sq: Array) -> Array:
    """kron((1, d1^2, d1^4), (1, d2^2, d2^4)) per point, shape (N, 9) (a transposed view: built
    row by row, as numpy's arithmetic on columns three wide is several times slower)."""
    out = np.empty((9, len(d1sq)))
    out[0] = 1.0
    out[1] = d2sq
    np.multiply(d2sq, d2sq, out=out[2])
    np.multiply(out[0:3], d1sq, out=out[3:6])
    np.multiply(out[3:6], d1sq, out=out[6:9])
    return out.T


def _half_angle(x: NDArray[np.generic], y: NDArray[np.generic], yy: NDArray[np.generic],
                xy: NDArray[np.generic], xx: NDArray[np.generic], square_sum: NDArray[np.generic],
                out: CArray, sizes: Array) -> None:
    """The angle theta with tan(theta/2) = x/y into ``out``, given the products yy = y^2, xy = x y,
    xx = x^2 and square_sum = xx + yy (complex, or real for real x, y); and (|x^2 + y^2|,
    |y^2 - x^2|, |2 x y|) into ``sizes`` (3, ...): |cos theta| and |sin theta| times the first.

    theta = -i log(zeta), zeta = (y + i x)/(y - i x), so Re = atan2(2 Re(x conj y), |y|^2 - |x|^2)
    in (-pi, pi] and Im = log(|y - i x| / |y + i x|), by real functions only (numpy's complex
    arctan costs ~50 complex multiplications). On real x, y the complex formulas give exactly the
    real ones: Re = atan2(2 x y, y^2 - x^2) and Im = 0, NaN where x^2 + y^2 is 0 or not finite
    (0 / 0, inf - inf: theta is undetermined there)."""
    cos = yy - xx
    sin = xy * 2.0
    np.abs(square_sum, out=sizes[0])
    np.abs(cos, out=sizes[1])
    np.abs(sin, out=sizes[2])
    if cos.dtype != complex:
        np.arctan2(sin, cos, out=out.real)
        np.subtract(square_sum, square_sum, out=out.imag)
        np.divide(out.imag, square_sum, out=out.imag)
        return
    u = np.conj(y)
    np.multiply(x, u, out=u)
    total = np.abs(x)
    total *= total
    y_size = np.abs(y)
    y_size *= y_size
    # (numpy's arctan2 and log are ~2x slower on strided operands: contiguous ones instead)
    part = u.real * 2.0
    np.arctan2(part, y_size - total, out=part)
    out.real = part
    total += y_size
    twice = u.imag * 2.0
    np.add(total, twice, out=part)
    total -= twice
    part /= total
    np.log(part, out=part)
    part *= 0.5
    out.imag = part


def _theta(x: CArray, y: CArray | None) -> tuple[Array, Array]:
    """(Re, Im) of the angle theta with tan(theta/2) = x/y (y = 1 when None), by ``_half_angle``."""
    y = np.ones_like(x) if y is None else y
    yy, xy, xx = y * y, x * y, x * x
    out, sizes = np.empty(np.shape(x), dtype=complex), np.empty((3, *np.shape(x)))
    with np.errstate(all="ignore"):
        _half_angle(x, y, yy, xy, xx, xx + yy, out, sizes)
    return out.real, out.imag


# (c, s) with (cos h, sin h) proportional to them, h = alpha0 / 2: t_alpha = (c w + s) / (c - s w).
# (rows c and s, a column per rotation: ``take`` then gives both rows in one call)
_HALF_TURNS = np.array([[1.0, 1.0, 0.0, 1.0], [0.0, 1.0, 1.0, -1.0]])


class _Chunk:
    """The solutions of n points, layout (8, n), from their roots w (see the section comment).

    The biquadratics are evaluated in the homogeneous pair (num, den) = (c w + s, c - s w) of
    t_alpha = num / den, so that their coefficients are the geometry's scalars; Res(num, den) is
    then (c^2 + s^2)^4 times the rotated Eq. (3).
    """

    def __init__(self, tab: Tables, rotation: NDArray[np.intp], d1sq: Array, d2sq: Array) -> None:
        self.tab, self.d1sq, self.d2sq = tab, d1sq, d2sq
        self.c, self.s = _HALF_TURNS.take(rotation, axis=1)
        self._factors = {np.dtype(float): (self.c, self.s, -self.s, d1sq, d2sq)}

    def factors(self, dtype: np.dtype) -> tuple[NDArray[np.generic], ...]:
        """(c, s, -s, d1^2, d2^2) per point in ``dtype``: numpy multiplies a complex array by a
        float one through a casting buffer, about twice as slowly as by the same numbers as
        complex."""
        if dtype not in self._factors:
            self._factors[dtype] = tuple(f.astype(dtype) for f in self._factors[np.dtype(float)])
        return self._factors[dtype]

    def evaluate(self, w: CArray | Array) -> None:
        """num, den, their products and [P0, P1, P2, Q0, Q1, Q2] at w (complex or real)."""
        c, s, minus_s, d1sq, d2sq = self.factors(w.dtype)
        self.w = w
        self.num = w * c
        self.num += s
        self.den = w * minus_s
        self.den += c
        monomials = np.empty((3, *w.shape), dtype=w.dtype)  # den^2, num den, num^2
        np.multiply(self.den, self.den, out=monomials[0])
        np.multiply(self.num, self.den, out=monomials[1])
        np.multiply(self.num, self.num, out=monomials[2])
        self.monomials = monomials
        flat = monomials.reshape(3, -1)
        if w.dtype == complex:  # real coefficients: one real product on the interleaved (re, im) parts
            pq = (self.tab.homogeneous @ flat.view(float)).view(complex).reshape(6, *w.shape)
        else:
            pq = (self.tab.homogeneous @ flat).reshape(6, *w.shape)
        self.square_sum = monomials[0] + monomials[2]  # (1 + t_alpha^2) den^2
        for leg, dsq in ((0, d1sq), (1, d2sq)):
            length = self.square_sum * dsq
            pq[3 * leg] -= length
            pq[3 * leg + 2] -= length
        self.pq = pq

    def bezout(self) -> tuple[CArray, CArray, CArray]:
        """(-a1, b1, b2) of ``bezout_rows`` (its a2 is -b1): -a1 spares ``solve`` two negations."""
        p0, p1, p2, q0, q1, q2 = self.pq
        minus_a1 = q1 * p2
        minus_a1 -= p1 * q2
        b1 = p0 * q2
        b1 -= q0 * p2
        b2 = p1 * q0
        b2 -= q1 * p0
        return minus_a1, b1, b2

    def derivative(self, rotated: Array) -> Array:
        """The coefficients (9, n) of the derivative of Res = (c^2 + s^2)^4 times the rotated Eq.
        (3), ``rotated`` (n, 9) (ascending in w), C-ordered: a row of a transposed array is a
        strided view, and numpy's arithmetic on it is several times slower."""
        factor = (self.c * self.c + self.s * self.s) ** 4
        return np.ascontiguousarray(rotated.T * (factor * np.arange(9.0)[:, None]))

    def correct(self, w: CArray | Array, c: Array) -> CArray | Array:
        """One Newton step on the direct resultant b1^2 + a1 b2, with the derivative of the same
        polynomial expanded (``derivative``)."""
        self.evaluate(w)
        minus_a1, b1, b2 = self.bezout()
        resultant = b1 * b1
        resultant -= minus_a1 * b2
        slope = np.empty_like(w)
        slope[...] = c[8]
        for j in range(7, 0, -1):
            slope *= w
            slope += c[j]
        with np.errstate(all="ignore"):
            step = resultant / slope
        return np.where(np.isfinite(step), w - step, w)

    def solutions(self, w: CArray, rotated: Array, real_rows: int) -> tuple[CArray, CArray, Array]:
        """(alpha, beta, residual) at the roots w (width, n), from ``solve`` and ``finish``. The
        first ``real_rows`` rows of w are real in every column (canonical order) unless some
        imaginary part there is nonzero: they are worked on in float64, which gives exactly the
        numbers complex arithmetic gives on a zero imaginary part, in about half the time."""
        c = self.derivative(rotated)
        if real_rows <= 0 or w[:real_rows].imag.any():
            real_rows = 0
        parts = []
        for part in (w[:real_rows].real, w[real_rows:]):
            if len(part):
                self.solve(part, c if part.dtype == c.dtype else c.astype(part.dtype))
                parts.append(self.finish())
        if len(parts) == 1:
            return parts[0]
        return tuple(np.concatenate(column) for column in zip(*parts, strict=True))  # type: ignore[return-value]

    def solve(self, w: CArray | Array, c: Array) -> None:
        """Correct w, then back-substitute: t_beta = x / y, from the larger Bezout row (|a1| + |b1|
        against |a2| + |b2|, a2 = -b1): -b1 / a1 = b1 / minus_a1, or -b2 / a2 = b2 / b1."""
        self.evaluate(self.correct(w, c))
        minus_a1, b1, b2 = self.bezout()
        first = np.abs(minus_a1) >= np.abs(b2)
        self.x = np.where(first, b1, b2)
        self.y = np.where(first, minus_a1, b1)

    def finish(self) -> tuple[CArray, CArray, Array]:
        """(alpha, beta, residual) after ``solve``: both angles by ``_half_angle``, then the residual
        from the same products."""
        x, y = self.x, self.y
        xx, xy, yy = x * x, x * y, y * y
        dd, nd, nn = self.monomials
        angles = np.empty((2, *x.shape), dtype=complex)
        sizes = np.empty((2, 3, *x.shape))  # ``_half_angle``'s, of alpha and beta
        with np.errstate(all="ignore"):
            _half_angle(self.num, self.den, dd, nd, nn, self.square_sum, angles[0], sizes[0])
            _half_angle(x, y, yy, xy, xx, xx + yy, angles[1], sizes[1])
            residual = self.residual(xx, xy, yy, sizes)
        return angles[0], angles[1], residual

    def residual(self, xx: NDArray[np.generic], xy: NDArray[np.generic], yy: NDArray[np.generic],
                 sizes: Array) -> Array:
        """``residuals`` of each solution, from rational cosines and sines (NaN becomes inf): per leg,
        |e| = |P0 y^2 + P1 x y + P2 x^2| / (|num^2 + den^2| |x^2 + y^2|) over the size of its terms
        f^T |E| g + d^2, f and g the (1, |cos|, |sin|) of alpha and beta. Both are multiplied by
        the two square sums: ``sizes`` (``_half_angle``'s) are those vectors times them."""
        first, second = sizes
        # |E| g |x^2 + y^2| for both legs in one product, (6, 3) @ (3, points)
        weighted = (self.tab.abs_forms @ second.reshape(3, -1)).reshape(2, 3, *xx.shape)
        squares = first[0] * second[0]
        out = None
        for leg, dsq in enumerate((self.d1sq, self.d2sq)):
            p0, p1, p2 = self.pq[3 * leg : 3 * leg + 3]
            e = p0 * yy
            e += p1 * xy
            e += p2 * xx
            scale = squares * dsq
            for f, g in zip(first, weighted[leg], strict=True):
                scale += f * g
            value = np.abs(e)
            value /= scale
            out = value if out is None else np.maximum(out, value, out=out)
        out[np.isnan(out)] = np.inf
        return out


# Seed-and-spread: points are ordered along a Z-order (Morton) curve of their (d1, d2) bounding box,
# so that each quadtree cell is a contiguous run. Level by level, the point in the middle of each
# cell's run is solved from the roots of its parent cell's point; the coarsest cells' points are
# solved cold (eigenvalues), and so is every row Newton's method cannot certify.
_MORTON_BITS = 16
CHUNK = 2048
ROOT_CHUNK = 2048
_COLD_CELLS = 1024  # the coarsest level used has at least N / _COLD_CELLS cells
POLISH_TOLERANCE = 1e-12


def _interleave(v: NDArray[np.int64]) -> NDArray[np.int64]:
    v = (v | (v << 8)) & 0x00FF00FF
    v = (v | (v << 4)) & 0x0F0F0F0F
    v = (v | (v << 2)) & 0x33333333
    return (v | (v << 1)) & 0x55555555


def spread_plan(d1: Array, d2: Array) -> list[tuple[NDArray[np.intp], ...]]:
    """The levels of the spread: (seeds, parents) per level, the indices of the points to solve at
    that level and of the points whose roots start them (-1: cold). A last level holds all the
    remaining points. (The quadtree is built on the points sorted along the Z curve.)"""
    n = len(d1)
    top = (1 << _MORTON_BITS) - 1
    codes = np.zeros(n, dtype=np.int64)
    for shift, d in ((1, d1), (0, d2)):
        low, span = d.min(), np.ptp(d)
        scaled = (d - low) * (top / span) if span > 0 else np.zeros(n)
        codes |= _interleave(np.minimum(scaled.astype(np.int64), top)) << shift
    order = np.argsort(codes, kind="stable")
    codes = codes[order]
    levels: list[tuple[NDArray[np.intp], ...]] = []
    solved = np.zeros(n, dtype=bool)
    # Per position, the index of its cell at the previous level used (a running count of the cell
    # starts: the same as a binary search of the starts, in one pass).
    previous_cell = previous_seeds = None
    key = np.empty_like(codes)
    changes = np.empty(n, dtype=bool)
    changes[0] = False
    for level in range(1, _MORTON_BITS + 1):
        np.right_shift(codes, 2 * (_MORTON_BITS - level), out=key)
        np.not_equal(key[1:], key[:-1], out=changes[1:])
        starts = np.flatnonzero(changes)
        count = len(starts) + 1
        if previous_cell is None and count * _COLD_CELLS < n and level < _MORTON_BITS:
            continue
        starts = np.concatenate(([0], starts))
        ends = np.concatenate((starts[1:], [n]))
        seeds = (starts + ends - 1) >> 1  # (numpy's integer division is several times slower)
        parents = np.full(len(seeds), -1) if previous_seeds is None else previous_seeds[previous_cell[seeds]]
        fresh = ~solved[seeds]
        levels.append((seeds[fresh], parents[fresh]))
        solved[seeds] = True
        previous_cell, previous_seeds = np.cumsum(changes, dtype=np.intp), seeds
        if 2 * count >= n:
            break
    rest = np.flatnonzero(~solved)
    if rest.size:
        levels.append((rest, previous_seeds[previous_cell[rest]]))  # type: ignore[index]
    return [(order[seeds], np.where(parents >= 0, order[parents], -1)) for seeds, parents in levels]


def _pieces(keys: NDArray[np.generic], size: int) -> list[slice]:
    """Slices of at most ``size`` that cover ``keys`` (equal keys together, as the rows sorted by
    structure), in near-equal pieces. Runs of equal keys are kept apart, as a piece of one
    structure needs the least work, unless one side of the boundary is shorter than size / 8: a
    piece costs ~0.3 ms of numpy calls whatever its size."""
    if not len(keys):
        return []
    edges = [0, *(np.flatnonzero(keys[1:] != keys[:-1]) + 1).tolist(), len(keys)]
    least = size // 8
    cuts = [0, *(b for a, b, c in zip(edges, edges[1:], edges[2:], strict=False)
                 if min(b - a, c - b) >= least), len(keys)]
    out = []
    for start, end in itertools.pairwise(cuts):
        step = -(-(end - start) // -(-(end - start) // size))  # ceil(length / ceil(length / size))
        out.extend(slice(a, min(a + step, end)) for a in range(start, end, step))
    return out


def _candidates(tab: Tables, d1: Array, d2: Array) -> Array:
    """Eq. (3) in all four rotations, (N, 4, 9)."""
    return (length_powers(d1 * d1, d2 * d2) @ tab.rotated).reshape(len(d1), 4, 9)


def _pick(candidates: Array, rotation: NDArray[np.intp]) -> Array:
    """``candidates[arange(N), rotation]`` for (N, 4, 9): ``take`` is ~3x faster than fancy indexing."""
    index = np.arange(0, 4 * len(candidates), 4) + rotation
    return candidates.reshape(-1, 9).take(index, axis=0)


def _monic_rows(chosen: Array) -> Array:
    """The monic polynomials (9, n), highest power first, of the rows ``chosen`` (n, 9): in the
    layout of ``newton_roots``, which takes their transpose without a copy."""
    with np.errstate(all="ignore"):
        return chosen.T[::-1] / chosen.T[-1]


def _cold(candidates: Array) -> tuple[CArray, NDArray[np.int8], NDArray[np.intp]]:
    """(roots in canonical order, pairs, rotation) by eigenvalues, in the best rotation."""
    rotation = best_rotation(candidates)
    roots, pairs = canonical(companion_roots(_pick(candidates, rotation)))
    return roots, pairs, rotation


def spread_roots(tab: Tables, d1: Array, d2: Array, skip: NDArray[np.bool_],
                 levels: list[tuple[NDArray[np.intp], ...]], roots: CArray,
                 rotated: Array | None = None) -> dict[str, NDArray[np.generic]]:
    """Roots in w of Eq. (3) at the points, spread along ``spread_plan``'s ``levels``, written to
    ``roots`` (N, 8) in canonical order (``polynomial.canonical``; NaN where ``skip``) with
    their ``pairs``, ``rotated`` (N, 9) the polynomials in w (written to the given array, if
    any), ``rotation`` (index into ROTATIONS), ``close`` (rows solved by eigenvalues or rescued,
    with two roots within 1e-6 of each other: see ``_close_roots``), and ``stats``."""
    n = len(d1)
    # Every row not skipped is written by some level: only the skipped ones need filling.
    roots[skip] = np.nan
    pairs = np.full(n, 4, dtype=np.int8)  # (skipped rows: not to widen their chunk)
    if rotated is None:
        rotated = np.empty((n, 9))
    rotated[skip] = 1.0
    rotation = np.zeros(n, dtype=np.int8)
    close = np.zeros(n, dtype=bool)
    stats = {"cold": 0, "warm": 0, "certified": 0, "rescued": 0}

    def cold(rows: NDArray[np.intp]) -> None:
        for start in range(0, len(rows), ROOT_CHUNK):
            block = rows[start : start + ROOT_CHUNK]
            candidates = _candidates(tab, d1[block], d2[block])
            roots[block], pairs[block], rot = _cold(candidates)
            rotation[block], rotated[block] = rot, _pick(candidates, rot)
            # Certified rows have distinct roots; these may have a double one.
            close[block] = _close_roots(roots[block].T)
        stats["cold"] += len(rows)

    def rescue(rows: NDArray[np.intp], monic: Array, found: CArray) -> NDArray[np.bool_]:
        """Newton's method again, from ``rescue_starts``, in the rotation and the canonical order
        the eigenvalues would have used; returns the rows it certified."""
        starts, usable = rescue_starts(monic, found)
        candidates = _candidates(tab, d1[rows], d2[rows])
        best = best_rotation(candidates)
        starts = change_rotation(starts, rotation[rows].astype(np.intp), best)
        chosen = _pick(candidates, best)
        with np.errstate(all="ignore"):
            monic = chosen[:, ::-1] / chosen[:, -1:]
        starts, structure = canonical(starts)
        # (conjugate pairs that do not match exactly: no structure to iterate)
        usable &= (structure > 0) | ~starts.imag.any(axis=1)
        usable &= np.isfinite(monic).all(axis=1) & np.isfinite(starts).all(axis=1)
        certified, ok = newton_roots(monic[usable], starts[usable], pairs=structure[usable])
        picked = np.flatnonzero(usable)[ok]
        done = rows[picked]
        roots[done], pairs[done] = certified[ok], structure[picked]
        rotation[done], rotated[done] = best[picked], chosen[picked]
        close[done] = _close_roots(certified[ok].T)  # as for ``cold`` rows
        rescued = np.zeros(len(rows), dtype=bool)
        rescued[picked] = True
        return rescued

    for seeds, parents in levels:
        if (parents < 0).all():
            cold(seeds[~skip[seeds]])
            continue
        # Rows with as many complex pairs together: Newton iterates one member of each pair.
        grouped = np.argsort(-pairs[parents], kind="stable")
        seeds, parents = seeds[grouped], parents[grouped]
        failed = []
        for piece in _pieces(pairs[parents], ROOT_CHUNK):
            rows = seeds[piece]
            keep = ~skip[rows]
            rows = rows[keep]
            if not rows.size:
                continue
            parent_rows = parents[piece][keep]
            rot = rotation[parent_rows].astype(np.intp)
            chosen = _pick(_candidates(tab, d1[rows], d2[rows]), rot)
            monic = _monic_rows(chosen)
            found, ok = newton_roots(monic.T, roots.take(parent_rows, axis=0), pairs=pairs[parent_rows])
            ok &= np.isfinite(monic).all(axis=0)
            monic = monic.T
            roots[rows], pairs[rows], rotation[rows], rotated[rows] = found, pairs[parent_rows], rot, chosen
            stats["warm"] += len(rows)
            stats["certified"] += int(ok.sum())
            failed.append((rows[~ok], monic[~ok], found[~ok]))
        # The rows Newton could not certify (about 3.5% on a fine grid), pooled: ``rescue`` (most),
        # then eigenvalues (~10 us a row) for the rest.
        if failed:
            rows, monic, found = (np.concatenate(column) for column in zip(*failed, strict=True))
            rescued = rescue(rows, monic, found)
            stats["rescued"] += int(rescued.sum())
            cold(rows[~rescued])
    return {"pairs": pairs, "rotated": rotated, "rotation": rotation, "close": close,
            "stats": stats}  # type: ignore[dict-item]


def batch_solutions(geometry: Geometry, d1: Array, d2: Array, self_motion_tolerance: float,
                    out: tuple[NDArray[np.generic], ...] | None = None) -> dict[str, NDArray[np.generic]]:
    """The fast path of ``solver.solve_batch``: alpha, beta (N, 8), residual, coefficients (N, 9)
    and self_motion (N,), written to ``out`` in that order when given; and ``suspect`` (N,) and
    ``stats``.

    Eq. (3) vanishing identically (``self_motion``, relative to the size |p|^2 |q|^2 of the
    resultant's terms) leaves NaN. Rows whose residual exceeds ``POLISH_TOLERANCE`` after the
    back-substitution get ``newton_polish``. ``suspect`` rows have two roots of Eq. (3) within
    ~1e-6 of each other: a double root, which may be one solution of multiplicity two or two
    solutions with the same alpha (the back-substitution gives one beta for both), for
    ``solver.solve`` to settle.
    """
    tab = tables(geometry)
    n = len(d1)
    if out is None:
        out = (np.empty((n, 8), dtype=complex), np.empty((n, 8), dtype=complex), np.empty((n, 8)),
               np.empty((n, 9)), np.empty(n, dtype=bool))
    alpha, beta, residual, coefficients, self_motion = out
    biquadratic_size = np.abs(model.biquadratics(geometry)).sum(axis=(1, 2))
    for start in range(0, n, CHUNK):
        rows = slice(start, start + CHUNK)
        d1sq, d2sq = d1[rows] ** 2, d2[rows] ** 2
        k = np.matmul(length_powers(d1sq, d2sq), tab.characteristic.T, out=coefficients[rows])
        size = (biquadratic_size[0] + 4 * d1sq) * (biquadratic_size[1] + 4 * d2sq)
        # (numpy's reduction along a short inner axis is slow: rows of the transposed view instead)
        self_motion[rows] = reduce_rows(np.maximum, np.abs(k).T) <= self_motion_tolerance * size**2
    # The roots are kept in ``alpha``, and the polynomials in w in ``beta`` (9 of its 16 floats a
    # row), until their rows are back-substituted (each row is read before it is written): other
    # arrays as large would cost their first-touch page faults (~0.5 ms a MiB here) and their
    # share of the cache.
    polynomials = beta.view(float)  # (``take`` copies a whole array that is not contiguous)
    spread = spread_roots(tab, d1, d2, self_motion, spread_plan(d1, d2), alpha, polynomials[:, :9])
    pairs, rotation = spread["pairs"], spread["rotation"]
    suspect = spread["close"]
    # Rows with as many complex pairs together (one width per chunk).
    by_structure = np.argsort(-pairs, kind="stable")
    worst = np.empty(n)  # the largest residual of each row
    for piece in _pieces(pairs[by_structure], CHUNK):
        rows = by_structure[piece]
        structure = pairs[rows]
        width = 8 - int(structure.min())  # the representatives of each row (see ``canonical``)
        chunk = _Chunk(tab, rotation[rows].astype(np.intp), d1[rows] ** 2, d2[rows] ** 2)
        # (``take`` gathers rows several times faster than fancy indexing; the roots and the
        # polynomials before alpha[rows] and beta[rows] are written.)
        chunk_roots = alpha.take(rows, axis=0)
        a, b, res = chunk.solutions(np.ascontiguousarray(chunk_roots[:, :width].T),
                                    polynomials.take(rows, axis=0)[:, :9], 8 - 2 * int(structure.max()))
        alpha[rows] = expand(a, structure).T
        beta[rows] = expand(b, structure).T
        residual[rows] = expand(res, structure, conjugate=False).T
        worst[rows] = res.max(axis=0)  # (a conjugate's residual is its partner's)
    bad = np.flatnonzero(~(worst <= POLISH_TOLERANCE) & ~self_motion)
    if bad.size:
        with np.errstate(all="ignore"):
            pa, pb, _ = newton_polish(geometry, d1[bad], d2[bad], alpha[bad], beta[bad], 3)
            pa, pb = wrap(pa), wrap(pb)
            new = residuals(geometry, d1[bad, None], d2[bad, None], pa, pb)
        better = new < residual[bad]
        alpha[bad] = np.where(better, pa, alpha[bad])
        beta[bad] = np.where(better, pb, beta[bad])
        residual[bad] = np.where(better, new, residual[bad])
    stats = spread["stats"]
    stats["polished"] = int(bad.size)  # type: ignore[index]
    stats["suspect"] = int(suspect.sum())  # type: ignore[index]
    return {"alpha": alpha, "beta": beta, "residual": residual, "coefficients": coefficients,
            "self_motion": self_motion, "suspect": suspect, "stats": stats}  # type: ignore[dict-item]


def _close_roots(w: CArray) -> NDArray[np.bool_]:
    """Per column of (8, m) roots: whether two are within 1e-6 (1 + |w|) of each other."""
    ring = np.concatenate((w, w[: DEGREE_HALF]))
    scale = 1.0 + np.abs(w)
    close = np.zeros(w.shape[1], dtype=bool)
    for shift in range(1, DEGREE_HALF + 1):
        close |= reduce_rows(np.logical_or, np.abs(w - ring[shift : shift + 8]) <= 1e-6 * scale)
    return close


DEGREE_HALF = 4


# --------------------------------------------------------------------------------------------
# Single-point fast path: the same mathematics on 8-vectors, with as few numpy calls as possible
# (each costs ~1 us whatever its size) and complex transcendental functions where they save calls.
# --------------------------------------------------------------------------------------------

_COMPANION = np.eye(8, k=-1)
_DERIVATIVE = np.arange(1.0, 9.0)
_POWERS = np.arange(9)
# pq columns P0, P1, P2, Q0, Q1, Q2: (a1, b1, b2) of the Bezout matrix = left products - right products.
_BEZOUT_LEFT = np.array([1, 0, 1, 5, 5, 3])
_BEZOUT_RIGHT = np.array([4, 3, 4, 2, 2, 0])
_LENGTH_ROWS = np.array([1.0, 0.0, 1.0])  # the length term d^2 (1 + w^2)(1 + t^2), in w


def point_coefficients(geometry: Geometry, d1: float, d2: float) -> tuple[Array, Array]:
    """(k0..k8 of Eq. (3), the four rotations' coefficients (4, 9)) at one point."""
    values = _point_values(tables(geometry), d1 * d1, d2 * d2)
    return values[:9], values[9:].reshape(4, 9)


def _point_values(tab: Tables, a: float, b: float) -> Array:
    """k0..k8 then the four rotations' coefficients (36), from d1^2 = a, d2^2 = b: one product."""
    ab = a * b
    return np.array([1.0, b, b * b, a, ab, ab * b, a * a, a * ab, ab * ab]) @ tab.point_matrix


def point_polynomial(geometry: Geometry, d1: float, d2: float) -> tuple[list[float], int, list[float]]:
    """(k0..k8, the best rotation of ``polynomial.best_rotation``, its coefficients in w), as
    Python floats: the single-point path works on scalars (a numpy call on 9 values costs as much
    as ~25 scalar operations)."""
    values = _point_values(tables(geometry), d1 * d1, d2 * d2).tolist()
    best, rotation = -1.0, 0
    for r in range(4):
        row = values[9 + 9 * r : 18 + 9 * r]
        largest = max(max(row), -min(row))
        lead = abs(row[8]) / largest if largest > 0 else 0.0
        if lead > best:  # the first of equal ones, as numpy.argmax
            best, rotation = lead, r
    return values[:9], rotation, values[9 + 9 * rotation : 18 + 9 * rotation]


def point_solutions(geometry: Geometry, d1: float, d2: float, candidates: Array,
                    polish_above: float) -> dict[str, NDArray[np.generic]]:
    """The eight solutions at one point, as ``raw_solutions`` gives them for a row (its ``route``
    included), from ``point_coefficients``' candidates; solutions whose residual exceeds
    ``polish_above`` are polished by ``newton_polish``."""
    alpha, beta, residual, route = point_lists(geometry, d1, d2, candidates, polish_above)
    return {"alpha": np.array(alpha, dtype=complex), "beta": np.array(beta, dtype=complex),
            "residual": np.array(residual), "route": np.array(route)}


def point_lists(geometry: Geometry, d1: float, d2: float, candidates: Array, polish_above: float
                ) -> tuple[list[complex], list[complex], list[float], list[float]]:
    """``point_solutions`` as lists (alpha, beta, residual, route)."""
    rotation = int(best_rotation(candidates))
    return rotated_point_lists(geometry, d1, d2, rotation, candidates[rotation].tolist(), polish_above)


def rotated_point_lists(geometry: Geometry, d1: float, d2: float, rotation: int, chosen: list[float],
                        polish_above: float) -> tuple[list[complex], list[complex], list[float], list[float]]:
    """``point_lists`` from Eq. (3) in w for ``ROTATIONS[rotation]`` (``point_polynomial``).

    After the eigenvalues, the work is done on Python scalars root by root, once per
    complex-conjugate pair, and in real arithmetic for the real roots.
    """
    tab = tables(geometry)
    companion = _COMPANION.copy()
    lead = chosen[8]
    finite = lead != 0 and all(map(math.isfinite, chosen))
    if finite:
        companion[0] = [-c / lead for c in chosen[7::-1]]
    else:
        with np.errstate(all="ignore"):
            np.divide(np.array(chosen[7::-1]), -lead, out=companion[0])
    w = companion_eigenvalues(companion, finite=finite)
    a, b = d1 * d1, d2 * d2
    try:
        lists = _scalar_chain(tab, rotation, chosen, w.tolist(), a, b)
    except (ZeroDivisionError, OverflowError, ValueError):  # a root at +-i or at infinity
        arrays = _vector_chain(geometry, tab, rotation, np.array(chosen), w, d1, d2, polish_above)
        return tuple(arrays[key].tolist() for key in ("alpha", "beta", "residual", "route"))  # type: ignore[return-value]
    residual = lists[2]
    if max(residual) > polish_above or not all(map(math.isfinite, residual)):
        alpha, beta = np.array(lists[0], dtype=complex), np.array(lists[1], dtype=complex)
        residual = np.array(residual)
        # Where the back-substitution degenerated (a tiny Bezout row, or a beta that misses the
        # equations by far), beta is noise: polishing would drag alpha off its root of Eq. (3)
        # too. Those are left, unpolished, for the solver's alternative routes.
        sound = (np.array(lists[3]) >= DEGENERATE_ROUTE) & (residual <= UNSOUND_RESIDUAL)
        _polish_point(geometry, tab, d1, d2, alpha, beta, residual, ~(residual <= polish_above) & sound)
        return alpha.tolist(), beta.tolist(), residual.tolist(), lists[3]
    return lists


def _polish_point(geometry: Geometry, tab: Tables, d1: float, d2: float, alpha: CArray, beta: CArray,
                  residual: Array, bad: NDArray[np.bool_]) -> None:
    """Newton steps on Eqs. (1)-(2) for the ``bad`` solutions, in place, each kept only if it
    lowers the residual (so a multiple root, where J is singular, is never thrown away)."""
    residual[~np.isfinite(residual)] = np.inf
    for i in np.flatnonzero(bad):
        try:
            alpha[i], beta[i], residual[i] = _polish_scalar(tab, d1 * d1, d2 * d2, complex(alpha[i]),
                                                            complex(beta[i]))
        except (ZeroDivisionError, OverflowError, ValueError):  # as newton_polish, with numpy
            pa, pb, _ = newton_polish(geometry, d1, d2, alpha[None, i : i + 1], beta[None, i : i + 1], 3)
            candidate = np.stack((wrap(pa[0]), wrap(pb[0])))
            with np.errstate(all="ignore"):
                value = point_residuals(tab, d1 * d1, d2 * d2, candidate)[0]
            if value < residual[i]:
                alpha[i], beta[i], residual[i] = candidate[0, 0], candidate[1, 0], value
    residual[~np.isfinite(residual)] = np.inf


def _polish_scalar(tab: Tables, a: float, b: float, alpha: complex, beta: complex,
                   iterations: int = 3) -> tuple[complex, complex, float]:
    """Up to ``iterations`` Newton steps on Eqs. (1)-(2) in complex (alpha, beta), on scalars, while
    they lower the residual (that of ``residuals``); returns the best point and its residual."""

    def evaluate(alpha: complex, beta: complex) -> tuple[list[complex], list[complex], list[complex], float]:
        ca, sa, cb, sb = cmath.cos(alpha), cmath.sin(alpha), cmath.cos(beta), cmath.sin(beta)
        aca, asa, acb, asb = abs(ca), abs(sa), abs(cb), abs(sb)
        values, slopes_a, slopes_b, worst = [], [], [], 0.0
        for leg, dsq in ((0, a), (1, b)):
            (e00, e01, e02), (e10, e11, e12), (e20, e21, e22) = tab.scalar_forms[leg]
            m0, m1, m2 = e00 + e01 * cb + e02 * sb, e10 + e11 * cb + e12 * sb, e20 + e21 * cb + e22 * sb
            n0, n1, n2 = e02 * cb - e01 * sb, e12 * cb - e11 * sb, e22 * cb - e21 * sb
            value = m0 + ca * m1 + sa * m2 - dsq
            scale = (abs(e00) + abs(e01) * acb + abs(e02) * asb
                     + aca * (abs(e10) + abs(e11) * acb + abs(e12) * asb)
                     + asa * (abs(e20) + abs(e21) * acb + abs(e22) * asb) + dsq)
            worst = max(worst, abs(value) / scale)
            values.append(value)
            slopes_a.append(ca * m2 - sa * m1)
            slopes_b.append(n0 + ca * n1 + sa * n2)
        return values, slopes_a, slopes_b, worst

    values, slopes_a, slopes_b, residual = evaluate(alpha, beta)
    for _ in range(iterations):
        det = slopes_a[0] * slopes_b[1] - slopes_b[0] * slopes_a[1]
        if not det:
            break
        trial_alpha = alpha - (slopes_b[1] * values[0] - slopes_b[0] * values[1]) / det
        trial_beta = beta - (slopes_a[0] * values[1] - slopes_a[1] * values[0]) / det
        trial = evaluate(trial_alpha, trial_beta)
        if not trial[3] < residual:
            break
        alpha, beta = trial_alpha, trial_beta
        values, slopes_a, slopes_b, residual = trial
    return wrap_scalar(alpha), wrap_scalar(beta), residual


def wrap_scalar(angle: complex) -> complex:
    """``wrap`` for one complex angle."""
    real = math.pi - (math.pi - angle.real) % _TWO_PI
    return complex(real, angle.imag)


def _scalar_chain(tab: Tables, rotation: int, chosen: list[float], roots: list[complex], a: float,
                  b: float) -> tuple[list[complex], list[complex], list[float], list[float]]:
    """Per root w: one Newton step on the direct resultant, the Bezout back-substitution, the
    angles and the residual (rational cosines and sines, as in ``_Chunk.residual``)."""
    (q00, q10, q20, q01, q11, q21, q02, q12, q22,
     q03, q13, q23, q04, q14, q24, q05, q15, q25) = tab.scalar_quadratics[rotation]
    q00 -= a
    q02 -= a
    q20 -= a
    q22 -= a
    q03 -= b
    q05 -= b
    q23 -= b
    q25 -= b
    _, c1, c2, c3, c4, c5, c6, c7, c8 = chosen
    c2, c3, c4, c5, c6, c7, c8 = 2 * c2, 3 * c3, 4 * c4, 5 * c5, 6 * c6, 7 * c7, 8 * c8
    e00, e01, e02, e10, e11, e12, e20, e21, e22, f00, f01, f02, f10, f11, f12, f20, f21, f22 = (
        tab.scalar_abs_forms)
    e00 += a
    f00 += b
    alpha0 = float(ROTATIONS[rotation])
    odd = rotation % 2 == 1
    alphas, betas, residuals, routes = [], [], [], []
    conjugate = False
    for index, w in enumerate(roots):
        if conjugate:  # the partner of the previous root: everything is conjugated
            alphas.append(alphas[-1].conjugate())
            betas.append(betas[-1].conjugate())
            residuals.append(residuals[-1])
            routes.append(routes[-1])
            conjugate = False
            continue
        if w.imag:
            conjugate = index + 1 < len(roots) and roots[index + 1] == w.conjugate()
        else:
            w = w.real  # a real root: everything below stays real, in float arithmetic
        w2 = w * w
        p0 = q00 + q10 * w + q20 * w2
        p1 = q01 + q11 * w + q21 * w2
        p2 = q02 + q12 * w + q22 * w2
        r0 = q03 + q13 * w + q23 * w2
        r1 = q04 + q14 * w + q24 * w2
        r2 = q05 + q15 * w + q25 * w2
        a1 = p1 * r2 - r1 * p2
        b1 = p0 * r2 - r0 * p2
        b2 = p1 * r0 - r1 * p0
        slope = ((((((c8 * w + c7) * w + c6) * w + c5) * w + c4) * w + c3) * w + c2) * w + c1
        if slope:  # one Newton step on the direct resultant b1^2 + a1 b2 (see the batch section)
            step = (b1 * b1 + a1 * b2) / slope
            if cmath.isfinite(step):
                w = w - step
                # The same lines as above, at the improved w: written out, not looped, because this
                # per-root scalar code is the hot path of ``solve`` (a loop costs ~10% of a call).
                w2 = w * w
                p0 = q00 + q10 * w + q20 * w2
                p1 = q01 + q11 * w + q21 * w2
                p2 = q02 + q12 * w + q22 * w2
                r0 = q03 + q13 * w + q23 * w2
                r1 = q04 + q14 * w + q24 * w2
                r2 = q05 + q15 * w + q25 * w2
                a1 = p1 * r2 - r1 * p2
                b1 = p0 * r2 - r0 * p2
                b2 = p1 * r0 - r1 * p0
        s0, s1, s2 = abs(a1), abs(b1), abs(b2)
        if s0 >= s2:  # the larger Bezout row; t_beta = x / y with x = -minus_x
            minus_x, y, row = b1, a1, s0 + s1
        else:
            minus_x, y, row = b2, -b1, s1 + s2
        routes.append(row / ((abs(p0) + abs(p1) + abs(p2)) * (abs(r0) + abs(r1) + abs(r2))))
        if isinstance(w, float):
            alpha = alpha0 + 2 * math.atan(w)
            if abs(y) >= abs(minus_x):
                beta = -2 * math.atan(minus_x / y)
            else:  # as angle_from_homogeneous: pi - 2 atan(y / x), wrapped
                beta = math.pi + 2 * math.atan(y / minus_x)
                if beta > math.pi:
                    beta -= 2 * math.pi
        else:
            alpha = alpha0 + 2 * cmath.atan(w)
            ix = 1j * minus_x  # beta = -i log((y + i x) / (y - i x)), real part in (-pi, pi]
            beta = -1j * cmath.log((y - ix) / (y + ix))
        if alpha.real > math.pi:
            alpha -= 2 * math.pi
        elif alpha.real <= -math.pi:
            alpha += 2 * math.pi
        alphas.append(alpha)
        betas.append(beta)
        xx, xy, yy = minus_x * minus_x, -minus_x * y, y * y
        size_a, size_b = abs(1 + w2), abs(xx + yy)
        cos_a, sin_a = abs(1 - w2) / size_a, 2 * abs(w) / size_a
        if odd:
            cos_a, sin_a = sin_a, cos_a
        cos_b, sin_b = abs(yy - xx) / size_b, 2 * abs(xy) / size_b
        scale_1 = (e00 + e01 * cos_b + e02 * sin_b + cos_a * (e10 + e11 * cos_b + e12 * sin_b)
                   + sin_a * (e20 + e21 * cos_b + e22 * sin_b))
        scale_2 = (f00 + f01 * cos_b + f02 * sin_b + cos_a * (f10 + f11 * cos_b + f12 * sin_b)
                   + sin_a * (f20 + f21 * cos_b + f22 * sin_b))
        size_a *= size_b
        residuals.append(max(abs(p0 * yy + p1 * xy + p2 * xx) / (size_a * scale_1),
                             abs(r0 * yy + r1 * xy + r2 * xx) / (size_a * scale_2)))
    return alphas, betas, residuals, routes


def _vector_chain(geometry: Geometry, tab: Tables, rotation: int, chosen: Array, w: CArray, d1: float,
                  d2: float, polish_above: float) -> dict[str, NDArray[np.generic]]:
    """``_scalar_chain`` with numpy on 8-vectors, where floating-point exceptions are mere infs."""
    a, b = d1 * d1, d2 * d2
    quad = tab.point_quadratics[rotation] - np.multiply.outer(_LENGTH_ROWS, [a, 0.0, a, b, 0.0, b])
    slope = chosen[1:] * _DERIVATIVE
    with np.errstate(all="ignore"):
        for correction in range(2):
            powers = np.power.outer(w, _POWERS)  # (8, 9)
            pq = powers[:, :3] @ quad  # (8, 6)
            left, right = pq[:, _BEZOUT_LEFT], pq[:, _BEZOUT_RIGHT]
            terms = left[:, :3] * left[:, 3:] - right[:, :3] * right[:, 3:]  # (8, 3): a1, b1, b2
            if correction:
                break
            # One Newton step on the direct resultant b1^2 + a1 b2 (see the batch section).
            step = (terms[:, 1] ** 2 + terms[:, 0] * terms[:, 2]) / (powers[:, :8] @ slope)
            step[~np.isfinite(step)] = 0.0
            w = w - step
        sizes = np.abs(terms)
        first = sizes[:, 0] >= sizes[:, 2]
        x = np.where(first, terms[:, 1], terms[:, 2])  # -x, in fact
        y = np.where(first, terms[:, 0], -terms[:, 1])
        scale = np.abs(pq).reshape(8, 2, 3).sum(axis=2).prod(axis=1)
        route = (np.maximum(sizes[:, 0], sizes[:, 2]) + sizes[:, 1]) / np.maximum(scale, 1e-300)
        angles = np.empty((2, 8), dtype=complex)
        np.arctan(w, out=angles[0])
        angles[0] *= 2.0
        if rotation:  # alpha0 + (-pi, pi) wrapped into (-pi, pi]
            alpha0 = ROTATIONS[rotation]
            turns = (angles[0].real > np.pi - alpha0) if alpha0 > 0 else (angles[0].real <= -np.pi - alpha0)
            angles[0] += alpha0 - np.copysign(_TWO_PI, alpha0) * turns
        # beta = -i log((y + i x) / (y - i x)): the real part is in (-pi, pi] already.
        x *= 1j
        np.log((y - x) / (y + x), out=angles[1])
        angles[1] *= -1j
        residual = point_residuals(tab, a, b, angles)
    alpha, beta = angles
    bad = ~(residual <= polish_above)
    if bad.any():
        _polish_point(geometry, tab, d1, d2, alpha, beta, residual, bad)
    return {"alpha": alpha, "beta": beta, "residual": residual, "route": route}


def point_residuals(tab: Tables, d1sq: float, d2sq: float, angles: CArray) -> Array:
    """``residuals`` for solutions (alpha, beta) = ``angles`` (2, n) at one point."""
    n = angles.shape[1]
    # [signed, magnitude] x [f(alpha), g(beta)] x (1, cos, sin): e_i = f^T E_i g, s_i = |f|^T |E_i| |g|.
    basis = np.empty((2, 2, 3, n), dtype=complex)
    basis[:, :, 0] = 1.0
    np.cos(angles, out=basis[0, :, 1])
    np.sin(angles, out=basis[0, :, 2])
    np.abs(basis[0, :, 1:], out=basis[1, :, 1:].real)
    basis[1, :, 1:].imag = 0.0
    forms = tab.point_forms.copy()  # (2 signed/magnitude, 2 legs, 3, 3)
    forms[:, :, 0, 0] += np.array([[-d1sq, -d2sq], [d1sq, d2sq]])
    both = ((forms @ basis[:, 1:2]) * basis[:, 0:1]).sum(axis=2)  # (2, 2 legs, n)
    return (np.abs(both[0]) / both[1].real).max(axis=0)
