"""The numeric model: constraints (1)-(2), inverse kinematics and the Jacobian (4), vectorized.

Every constraint is held as its trigonometric bilinear form (see ``derivation``):
``e_i = f(alpha)^T E_i g(beta)`` with ``f = (1, cos alpha, sin alpha)``, ``g = (1, cos beta, sin beta)``.
Only ``d_i^2`` enters, and only in ``E_i[0, 0]``. All functions broadcast over array arguments and
accept complex angles (the forward solutions are complex in general).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from kinematics import _generated as gen
from kinematics.geometry import Geometry

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]


def _leg_args(geometry: Geometry, leg: int) -> tuple[float, ...]:
    a, b = geometry.legs[leg]
    return (geometry.r, *a, *b)


@lru_cache(maxsize=256)
def trig_forms(geometry: Geometry) -> Array:
    """E_i at d_i = 0, shape (2, 3, 3); subtract d_i^2 from [i, 0, 0] for a given length."""
    return np.array([np.reshape(gen.trig_form(*_leg_args(geometry, i), 0.0), (3, 3))
                     for i in range(2)])


@lru_cache(maxsize=256)
def biquadratics(geometry: Geometry) -> Array:
    """B_i at d_i = 0, shape (2, 3, 3), [i, m, n] the coefficient of s^m t^n (s, t half-angle
    tangents of alpha, beta); a length d_i subtracts d_i^2 (1 + s^2)(1 + t^2)."""
    return np.array([np.reshape(gen.biquadratic(*_leg_args(geometry, i), 0.0), (3, 3))
                     for i in range(2)])


def length_scale(geometry: Geometry) -> Array:
    """Per leg, |a_i|^2 + |c_i|^2 (c_i = b_i + r e_z): the size of the terms that cancel in e_i."""
    return trig_forms(geometry)[:, 0, 0].copy()


def _basis(angle: ArrayLike) -> tuple[CArray, CArray]:
    """f(angle) and f'(angle), stacked on a new last axis of length 3."""
    c, s = np.cos(angle), np.sin(angle)
    one, zero = np.ones_like(c), np.zeros_like(c)
    return np.stack([one, c, s], axis=-1), np.stack([zero, -s, c], axis=-1)


def constraint_values(geometry: Geometry, d1: ArrayLike, d2: ArrayLike, alpha: ArrayLike,
                      beta: ArrayLike) -> tuple[CArray, CArray]:
    """(e1, e2): the left-hand sides of Eqs. (1) and (2)."""
    forms = trig_forms(geometry)
    f, _ = _basis(alpha)
    g, _ = _basis(beta)
    e1 = np.einsum("...i,ij,...j->...", f, forms[0], g) - np.square(d1)
    e2 = np.einsum("...i,ij,...j->...", f, forms[1], g) - np.square(d2)
    return e1, e2


def leg_lengths(geometry: Geometry, alpha: ArrayLike, beta: ArrayLike) -> tuple[Array, Array]:
    """Inverse kinematics: the leg lengths (d1, d2) of the real pose (alpha, beta)."""
    forms = trig_forms(geometry)
    f, _ = _basis(np.asarray(alpha, dtype=float))
    g, _ = _basis(np.asarray(beta, dtype=float))
    squares = np.einsum("...i,kij,...j->k...", f, forms, g)
    # Rounding can leave -1e-18 where a leg has length zero.
    d1, d2 = np.sqrt(np.maximum(squares, 0.0))
    return d1, d2


def jacobian(geometry: Geometry, alpha: ArrayLike, beta: ArrayLike) -> NDArray[np.generic]:
    """J of Eq. (4), shape (..., 2, 2): rows e1, e2; columns d/dalpha, d/dbeta (generated code)."""
    alpha, beta = np.broadcast_arrays(np.asarray(alpha), np.asarray(beta))
    rows = [gen.jacobian_row(alpha, beta, *_leg_args(geometry, i)) for i in range(2)]
    return np.stack([np.stack(np.broadcast_arrays(*row), axis=-1) for row in rows], axis=-2)


def det_jacobian(geometry: Geometry, alpha: ArrayLike, beta: ArrayLike) -> NDArray[np.generic]:
    """det(J) of Eq. (4): zero exactly at the singular configurations."""
    j = jacobian(geometry, alpha, beta)
    return j[..., 0, 0] * j[..., 1, 1] - j[..., 0, 1] * j[..., 1, 0]


@lru_cache(maxsize=256)
def characteristic_matrix(geometry: Geometry) -> Array:
    """C of shape (9, 9): k = C @ kron((1, d1^2, d1^4), (1, d2^2, d2^4)), k ascending (k0..k8)."""
    p, q = biquadratics(geometry)
    return np.reshape(gen.characteristic(*p.ravel(), *q.ravel()), (9, 9))


def characteristic_coefficients(geometry: Geometry, d1: ArrayLike, d2: ArrayLike) -> Array:
    """k0..k8 of Eq. (3) (ascending powers of t_alpha = tan(alpha/2)), shape (..., 9)."""
    d1sq, d2sq = np.square(np.asarray(d1, dtype=float)), np.square(np.asarray(d2, dtype=float))
    d1sq, d2sq = np.broadcast_arrays(d1sq, d2sq)
    powers1 = np.stack([np.ones_like(d1sq), d1sq, d1sq * d1sq], axis=-1)
    powers2 = np.stack([np.ones_like(d2sq), d2sq, d2sq * d2sq], axis=-1)
    lengths = (powers1[..., :, None] * powers2[..., None, :]).reshape(*d1sq.shape, 9)
    return lengths @ characteristic_matrix(geometry).T
