"""det(J) as an exact trigonometric polynomial, and the cusp system of the singular curves.

det(J) is of degree 2 in alpha and in beta (each row of J is bilinear in f(alpha) = (1, cos, sin) and
g(beta)), so ``DetField`` holds it exactly as a 5x5 matrix ``M`` on the basis
u(x) = (1, cos x, sin x, cos 2x, sin 2x): det J = u(alpha)^T M u(beta), with exact derivatives.

Evaluation: u'(x) = D u(x) for a constant matrix D, so every partial derivative of det J, every row
of J (and its derivatives) and every squared leg length is again a bilinear form u(alpha)^T X u(beta)
(the rows' forms E_k padded from f = u[:3] to 5 x 5). ``DetField.evaluate`` computes any set of them
at once: one cos and one sin per angle build u, one matrix product with the stacked X^T and one
contraction give all the values. Callers ask for everything they need at a point set in one call
(the trigonometric basis is the expensive part; numpy's per-call overhead the other).

A cusp of the image of det J = 0 in (d1, d2) is where the curve's tangent t = perp(grad det J) lies
in the kernel of J: {det J = 0, r_k . t = 0}, r_k a row of J. The row must not vanish: where leg k is
at a critical length, r_k = 0 and r_k . t = 0 holds with no cusp (the image is smooth there), so
``refine_cusps`` uses the row with the larger norm at each seed, and ``cusp_residual`` measures
J t as a whole.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from kinematics import model
from kinematics.geometry import Geometry

Array = NDArray[np.float64]

TWO_PI = 2.0 * np.pi
CUSP_TOLERANCE = 1e-12


def trig_bases(x: Array, orders: int = 1) -> list[Array]:
    """u(x) = (1, cos x, sin x, cos 2x, sin 2x) and its derivatives up to ``orders`` - 1 (at most 3
    arrays), each of shape (..., 5), from one evaluation of cos and sin."""
    x = np.asarray(x, dtype=float)
    c, s = np.cos(x), np.sin(x)
    c2, s2 = c * c - s * s, 2.0 * s * c
    out = []
    for order in range(orders):
        u = np.empty((*x.shape, 5))
        if order == 0:
            u[..., 0], u[..., 1], u[..., 2], u[..., 3], u[..., 4] = 1.0, c, s, c2, s2
        elif order == 1:
            u[..., 0], u[..., 1], u[..., 2], u[..., 3], u[..., 4] = 0.0, -s, c, -2.0 * s2, 2.0 * c2
        else:
            u[..., 0], u[..., 1], u[..., 2], u[..., 3], u[..., 4] = 0.0, -c, -s, -4.0 * c2, -4.0 * s2
        out.append(u)
    return out


def trig_basis(x: Array, order: int = 0) -> Array:
    """u(x) = (1, cos x, sin x, cos 2x, sin 2x) or its derivative of the given order, shape (..., 5)."""
    return trig_bases(x, order + 1)[order]


def _trig3(x: Array) -> tuple[Array, Array, Array]:
    """f(x), f'(x), f''(x) with f = (1, cos, sin), each of shape (..., 3)."""
    c, s = np.cos(x), np.sin(x)
    f, f1, f2 = np.empty((*c.shape, 3)), np.empty((*c.shape, 3)), np.empty((*c.shape, 3))
    f[..., 0], f[..., 1], f[..., 2] = 1.0, c, s
    f1[..., 0], f1[..., 1], f1[..., 2] = 0.0, -s, c
    f2[..., 0], f2[..., 1], f2[..., 2] = 0.0, -c, -s
    return f, f1, f2


def _basis(x: Array) -> Array:
    """u(x) for a flat array x, transposed: shape (5, n), one row per basis function."""
    u = np.empty((5, len(x)))
    u[0] = 1.0
    c, s = np.cos(x, out=u[1]), np.sin(x, out=u[2])
    squares = u[1:3] * u[1:3]
    np.subtract(squares[0], squares[1], out=u[3])
    np.multiply(s, c, out=u[4])
    u[4] *= 2.0
    return u


# u'(x) = D u(x): (0, -sin x, cos x, -2 sin 2x, 2 cos 2x). A derivative of u(alpha)^T X u(beta)
# in alpha is u(alpha)^T D^T X u(beta), in beta u(alpha)^T X D u(beta): every derivative of det J
# or of a row of J is again a bilinear form on u, so one basis per angle serves all of them. D only
# permutes, negates and doubles entries, so D^T X and X D are exact.
_D = np.zeros((5, 5))
_D[1, 2], _D[2, 1], _D[3, 4], _D[4, 3] = -1.0, 1.0, -2.0, 2.0
# Differentiating 0, 1, 2 times in alpha (on the left) and in beta (on the right).
_LEFT = np.array([np.eye(5), _D.T, _D.T @ _D.T])
_RIGHT = np.array([np.eye(5), _D, _D @ _D])

# det J is sampled on a 5 x 5 grid of (alpha, beta) and interpolated exactly in the basis u.
_NODES = -np.pi + TWO_PI * np.arange(5) / 5
_F, _F1, _ = _trig3(np.meshgrid(_NODES, _NODES, indexing="ij")[0])
_G, _G1, _ = _trig3(np.meshgrid(_NODES, _NODES, indexing="ij")[1])
_INVERSE = np.linalg.inv(trig_basis(_NODES))

# The bilinear forms ``DetField.evaluate`` knows, by name: det J and its partials ("det", "det_a",
# ..., "det_bb"); per leg k the squared length d_k^2 ("length2_k"), the row of J ("e_a_k" = de_k/dalpha,
# "e_b_k") and its second partials ("e_aa_k", "e_ab_k", "e_bb_k"). Bases: M, then the forms E_k
# padded to 5 x 5 (f(x) is u(x)[:3]).
_DERIVATIVES = {"": (0, 0), "_a": (1, 0), "_b": (0, 1), "_aa": (2, 0), "_ab": (1, 1), "_bb": (0, 2)}


def _form_name(base: int, suffix: str) -> str:
    if base == 0:
        return "det" + suffix
    return f"e{suffix}_{base - 1}" if suffix else f"length2_{base - 1}"


def _form_names() -> dict[str, int]:
    """Name -> index into ``DetField``'s table of matrices: base, then alpha order, beta order."""
    return {_form_name(base, suffix): (base * 3 + da) * 3 + db
            for base in range(3) for suffix, (da, db) in _DERIVATIVES.items()}


FORMS = _form_names()
GRADIENT = ("det", "det_a", "det_b")
HESSIAN = ("det_aa", "det_ab", "det_bb")
ROWS = ("e_a_0", "e_a_1", "e_b_0", "e_b_1")
ROW_HESSIAN = ("e_aa_0", "e_aa_1", "e_ab_0", "e_ab_1", "e_bb_0", "e_bb_1")
LENGTHS2 = ("length2_0", "length2_1")


# From this many forms on, ``DetField.evaluate`` contracts with the products u_i(alpha) u_j(beta)
# (25 n of them) in one matrix product rather than with u(alpha), then u(beta) (measured).
_MANY_FORMS = 6


@lru_cache(maxsize=64)
def _indices(names: tuple[str, ...]) -> NDArray[np.intp]:
    """Where the named forms are in ``DetField``'s table (a pure function of the names)."""
    return np.array([FORMS[name] for name in names], dtype=np.intp)


class DetField:
    """det J and the rows of J of one geometry, with exact derivatives, at arrays of (alpha, beta).

    ``evaluate`` computes any set of the bilinear forms in ``FORMS`` at once from one trigonometric
    basis per angle (one product with their stacked matrices); the named methods are shortcuts.
    """

    def __init__(self, geometry: Geometry) -> None:
        self.forms = model.trig_forms(geometry)
        ea = np.einsum("...i,kij,...j->k...", _F1, self.forms, _G)
        eb = np.einsum("...i,kij,...j->k...", _F, self.forms, _G1)
        values = ea[0] * eb[1] - eb[0] * ea[1]
        self.matrix = _INVERSE @ values @ _INVERSE.T
        base = np.zeros((3, 5, 5))
        base[0], base[1:, :3, :3] = self.matrix, self.forms
        # Every form, transposed (for ``evaluate``): base k differentiated i times in alpha and j
        # times in beta at index 9 k + 3 i + j. _D only permutes, negates and doubles: exact.
        table = _LEFT[None, :, None] @ base[:, None, None] @ _RIGHT[None, None, :]
        self._table = table.transpose(0, 1, 2, 4, 3).reshape(27, 5, 5)
        self._stacks: dict[tuple[str, ...], Array] = {}
        self._flats: dict[tuple[str, ...], Array] = {}

    def _stack(self, names: tuple[str, ...]) -> Array:
        """The transposed matrices of the named forms, stacked: shape (5 len(names), 5)."""
        stack = self._stacks.get(names)
        if stack is None:
            stack = self._stacks[names] = self._table[_indices(names)].reshape(-1, 5)
        return stack

    def _flat(self, names: tuple[str, ...]) -> Array:
        """The matrices X of the named forms, flattened: shape (len(names), 25), entry 5 i + j."""
        flat = self._flats.get(names)
        if flat is None:
            flat = self._flats[names] = self._table[_indices(names)].transpose(0, 2, 1).reshape(-1, 25)
        return flat

    def evaluate(self, alpha: Array, beta: Array, names: tuple[str, ...]) -> Array:
        """The named forms (see ``FORMS``) at flat arrays alpha, beta: shape (len(names), n)."""
        n = len(alpha)
        u = _basis(np.concatenate([alpha, beta]))  # one pass of cos and sin for both angles
        if len(names) >= _MANY_FORMS:  # one product with all 25 u_i(alpha) u_j(beta) is cheaper
            return self._flat(names) @ (u[:, None, :n] * u[None, :, n:]).reshape(25, n)
        left = (self._stack(names) @ u[:, :n]).reshape(len(names), 5, n)
        return np.einsum("kjn,jn->kn", left, u[:, n:])

    def line(self, fixed: Array, axis: int, names: tuple[str, ...]) -> Array:
        """The named forms restricted to lines: alpha free and beta = ``fixed`` (axis 0), or beta
        free and alpha = ``fixed`` (axis 1). Each is a trigonometric polynomial of degree 2 in the
        free angle; returns its coefficients on u, shape (len(names), 5, n) (see ``on_line``)."""
        stack = self._stack(names)
        if axis == 0:  # u(a)^T X u(b) = u(a) . (X u(b)): the rows of X^T are the columns of X
            stack = stack.reshape(-1, 5, 5).transpose(0, 2, 1).reshape(-1, 5)
        return (stack @ _basis(fixed)).reshape(len(names), 5, len(fixed))

    @staticmethod
    def on_line(coefficients: Array, x: Array) -> Array:
        """Forms restricted by ``line``, at the free angles x: shape (len(names), n)."""
        return np.einsum("kjn,jn->kn", coefficients, _basis(x))

    def _at(self, alpha: Array, beta: Array, names: tuple[str, ...]) -> tuple[Array, ...]:
        """``evaluate`` for arrays of any (common, broadcast) shape: one array per name."""
        alpha, beta = np.broadcast_arrays(np.asarray(alpha, dtype=float), np.asarray(beta, dtype=float))
        values = self.evaluate(alpha.ravel(), beta.ravel(), names)
        return tuple(v.reshape(alpha.shape) for v in values)

    def det(self, alpha: Array, beta: Array) -> Array:
        return self._at(alpha, beta, ("det",))[0]

    def det_grad(self, alpha: Array, beta: Array) -> tuple[Array, Array, Array]:
        d, da, db = self._at(alpha, beta, GRADIENT)
        return d, da, db

    def det_hessian(self, alpha: Array, beta: Array) -> tuple[Array, Array, Array]:
        daa, dab, dbb = self._at(alpha, beta, HESSIAN)
        return daa, dab, dbb

    def rows(self, alpha: Array, beta: Array) -> tuple[Array, Array]:
        """(de_i/dalpha, de_i/dbeta), each of shape (2, ...)."""
        ea0, ea1, eb0, eb1 = self._at(alpha, beta, ROWS)
        return np.stack([ea0, ea1]), np.stack([eb0, eb1])

    def row_hessian(self, alpha: Array, beta: Array) -> tuple[Array, Array, Array]:
        """(e_aa, e_ab, e_bb) of both constraints, each of shape (2, ...)."""
        values = self._at(alpha, beta, ROW_HESSIAN)
        return np.stack(values[0:2]), np.stack(values[2:4]), np.stack(values[4:6])

    def lengths(self, alpha: Array, beta: Array) -> Array:
        """(d1, d2) stacked on a last axis of length 2."""
        squares = self._at(alpha, beta, LENGTHS2)
        return np.sqrt(np.maximum(np.stack(squares, axis=-1), 0.0))

    def image_velocity(self, points: Array, tangent: Array) -> Array:
        """d(d1, d2) along the unit configuration tangent, shape (n, 2)."""
        values = self.evaluate(points[:, 0], points[:, 1], ROWS + LENGTHS2)
        lengths = np.sqrt(np.maximum(values[4:6], 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            velocity = (values[0:2] * tangent[:, 0] + values[2:4] * tangent[:, 1]) / (2.0 * lengths)
        return np.nan_to_num(velocity.T)

    def cusp_system(self, points: Array, row: NDArray[np.intp]) -> tuple[Array, Array]:
        """F = (det J, r_k . t) with t = (-D_b, D_a), and its 2x2 Jacobian, per point."""
        leg = np.broadcast_to(np.asarray(row, dtype=np.intp), (len(points),))
        value, jac = _cusp_system(self.evaluate(points[:, 0], points[:, 1], _CUSP_FORMS), leg)
        return np.stack(value, axis=-1), np.moveaxis(np.array(jac), (0, 1), (1, 2))


# Everything the cusp system needs, in one evaluation: det J to second order and, per leg, the row
# of J with its first partials (e_a, e_b, e_aa, e_ab, e_bb: rows 6 to 15, leg 0 then leg 1 each).
_CUSP_FORMS = GRADIENT + HESSIAN + ROWS + ROW_HESSIAN


Pair = tuple[Array, Array]


def _cusp_system(values: Array, leg: NDArray[np.intp]) -> tuple[Pair, tuple[Pair, Pair]]:
    """(det J, r_k . t) and its Jacobian ((j00, j01), (j10, j11)) from ``_CUSP_FORMS`` values;
    ``leg``: k per point."""
    d, da, db, daa, dab, dbb = values[:6]
    # The chosen leg's forms, gathered in one indexing (rather than one per form).
    ea, eb, eaa, eab, ebb = values[6:16].reshape(5, 2, -1)[:, leg, np.arange(len(leg))]
    c = eb * da - ea * db
    j10 = eab * da + eb * daa - eaa * db - ea * dab
    j11 = ebb * da + eb * dab - eab * db - ea * dbb
    return (d, c), ((da, db), (j10, j11))


class ScalarDet:
    """det J and its gradient at one point, in plain Python floats (continuation is sequential)."""

    def __init__(self, matrix: Array) -> None:
        self.rows = matrix.tolist()

    def __call__(self, alpha: float, beta: float) -> tuple[float, float, float]:
        ca, sa, cb, sb = math.cos(alpha), math.sin(alpha), math.cos(beta), math.sin(beta)
        ua = (1.0, ca, sa, ca * ca - sa * sa, 2.0 * sa * ca)
        ua1 = (0.0, -sa, ca, -4.0 * sa * ca, 2.0 * (ca * ca - sa * sa))
        ub = (1.0, cb, sb, cb * cb - sb * sb, 2.0 * sb * cb)
        ub1 = (0.0, -sb, cb, -4.0 * sb * cb, 2.0 * (cb * cb - sb * sb))
        mb = [sum(m * u for m, u in zip(row, ub, strict=True)) for row in self.rows]
        mb1 = [sum(m * u for m, u in zip(row, ub1, strict=True)) for row in self.rows]
        value = sum(u * m for u, m in zip(ua, mb, strict=True))
        return (value, sum(u * m for u, m in zip(ua1, mb, strict=True)),
                sum(u * m for u, m in zip(ua, mb1, strict=True)))


def refine_cusps(det: DetField, seeds: Array, iterations: int = 30) -> tuple[Array, NDArray[np.bool_]]:
    """Newton on {det J = 0, r_k . t = 0} from each seed (k: the larger row of J at the seed).

    Returns the points and whether each converged (step below ``CUSP_TOLERANCE``).
    """
    point = np.array(seeds, dtype=float).reshape(-1, 2).T.copy()  # (2, n): alpha, beta
    step = np.full(point.shape[1], np.inf)
    leg = None
    for _ in range(iterations):
        values = det.evaluate(point[0], point[1], _CUSP_FORMS)
        if leg is None:  # at the seeds: the rows of J are values[6:8] (e_a) and values[8:10] (e_b)
            norms2 = values[6:8] ** 2 + values[8:10] ** 2
            leg = (norms2[1] > norms2[0]).view(np.int8).astype(np.intp)  # the first on a tie
        (f0, f1), ((j00, j01), (j10, j11)) = _cusp_system(values, leg)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            # Cramer's rule on the 2 x 2 systems
            delta = np.array([j11 * f0 - j01 * f1, j00 * f1 - j10 * f0]) / (j00 * j11 - j01 * j10)
        delta = np.where(np.isfinite(delta), delta, 0.0).clip(-0.1, 0.1)
        point -= delta
        step = np.sqrt(delta[0] ** 2 + delta[1] ** 2)
        if (step < CUSP_TOLERANCE).all():
            break
    return point.T.copy(), step < 1e3 * CUSP_TOLERANCE


def cusp_residual(geometry: Geometry, configurations: Array) -> Array:
    """Relative residual of the cusp system at (alpha, beta): max(|det J| / (|r1| |r2|),
    |J t| / (|J| |t|)) with t = perp(grad det J); about 1e-16 at a cusp."""
    det = DetField(geometry)
    points = np.asarray(configurations, dtype=float).reshape(-1, 2)
    d, da, db = det.det_grad(points[:, 0], points[:, 1])
    ea, eb = det.rows(points[:, 0], points[:, 1])
    norms = np.hypot(ea, eb)
    tangent = np.stack([-db, da], axis=-1) / np.hypot(da, db)[:, None]
    moved = ea * tangent[:, 0] + eb * tangent[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        singular = np.abs(d) / (norms[0] * norms[1])
        kernel = np.hypot(*moved) / np.hypot(*norms)
    return np.maximum(np.nan_to_num(singular, posinf=1.0), np.nan_to_num(kernel, posinf=1.0))
