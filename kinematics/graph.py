"""Panel p7: the graph of the characteristic polynomial (3) and its real zeros.

Over alpha in [-pi, pi] the bounded form ``F(alpha) = P(tan(alpha/2)) cos^8(alpha/2)
= sum_j k_j sin^j(alpha/2) cos^(8-j)(alpha/2)`` is drawn: a trigonometric polynomial with the
zeros of Eq. (3), finite at alpha = pi (F(pi) = k_8). It is normalised to max |F| = 1 over the
samples (``scale`` holds the factor). The raw polynomial P(t) over a window of t = tan(alpha/2) is
given as well, normalised the same way over that window (``raw_scale``).

Zeros are the real roots of P (after the change of half-angle origin of ``polynomial``, so a zero
at alpha = pi is found like any other). Their multiplicities follow ``solve``: the multiplicity of a
zero is the number of real solutions, counted with their own multiplicities, whose alpha it is. So a
double zero is either a twofold solution (a tangent touch of the curves, Fig. 3b) or two distinct
regular solutions sharing alpha (``singular`` tells which). When every root of P is far from every
other one (the usual case) all zeros are simple and ``solve`` is not needed; otherwise it is called.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from kinematics import model
from kinematics.curves import circular_mean
from kinematics.forward import wrap
from kinematics.geometry import Geometry
from kinematics.polynomial import companion_roots, rotate
from kinematics.solver import EPS, SELF_MOTION_TOLERANCE, SPREAD, ForwardSolution, check_lengths, solve

Array = NDArray[np.float64]
# Roots of P closer than this (in alpha, relative to 1 + |alpha|) send the zeros through ``solve``:
# well above the float64 spread of a triple root (~6e-5), so the fast path never sees a multiple one.
SEPARATION = 1e-3
T_WINDOW = (-3.0, 3.0)
# The entries of B_i that a length d_i lowers by d_i^2: those of (1 + s^2)(1 + t^2), row-major.
_LENGTH_ENTRIES = (0, 2, 6, 8)


@dataclass(frozen=True)
class PolynomialGraph:
    """Samples of Eq. (3) and its real zeros at (d1, d2).

    ``alpha`` (S,) and ``value`` (S,) = F(alpha) / ``scale`` with ``scale`` = max |F| over the samples
    (so max |value| = 1); ``t`` (T,) and ``raw`` (T,) = P(t) / ``raw_scale``, max over the window.
    ``zeros``: ((alpha, multiplicity), ...) sorted by alpha; ``singular``: per zero, whether it is
    a multiple solution (True) rather than distinct solutions sharing alpha (or a simple zero).
    ``identically_zero``: Eq. (3) vanishes identically (a self-motion): no zeros are reported and
    ``value`` is 0 (the graph carries no information there; see ``curves``).
    ``coefficients``: k0..k8, ascending in t_alpha.
    """

    geometry: Geometry
    d1: float
    d2: float
    alpha: Array
    value: Array
    scale: float
    t: Array
    raw: Array
    raw_scale: float
    zeros: tuple[tuple[float, int], ...]
    singular: tuple[bool, ...]
    identically_zero: bool
    coefficients: Array


def bounded_form(coefficients: Array, alpha: Array) -> Array:
    """F(alpha) = P(tan(alpha/2)) cos^8(alpha/2) = sum_j k_j sin^j cos^(8-j) (alpha/2), without tan.

    Horner in s/c where |cos| >= |sin| (times c^8) and in c/s elsewhere (times s^8): every ratio
    is at most 1 in size, so it is finite and accurate up to alpha = pi.
    """
    s, c = np.sin(np.asarray(alpha, dtype=float) / 2), np.cos(np.asarray(alpha, dtype=float) / 2)
    small_sin = np.abs(c) >= np.abs(s)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(small_sin, s / c, c / s)
    lead = np.where(small_sin, c, s)
    degree = len(coefficients) - 1
    forward = np.full_like(ratio, coefficients[degree])
    backward = np.full_like(ratio, coefficients[0])
    for j in range(degree - 1, -1, -1):
        forward = forward * ratio + coefficients[j]
        backward = backward * ratio + coefficients[degree - j]
    return np.where(small_sin, forward, backward) * lead**degree


def _is_identically_zero(geometry: Geometry, d1: float, d2: float, coefficients: list[float]) -> bool:
    """max |k_j| negligible against (|p| |q|)^2, |.| the sum of the magnitudes of the biquadratics'
    coefficients at (d1, d2) (in plain Python: 2 x 9 numbers)."""
    p, q = (_lowered_size(entries, d * d) for entries, d in zip(_biquadratic_entries(geometry), (d1, d2),
                                                                   strict=True))
    return max(map(abs, coefficients)) <= SELF_MOTION_TOLERANCE * (p * q) ** 2


def _lowered_size(entries: list[float], dsq: float) -> float:
    return sum(abs(v - dsq) if j in _LENGTH_ENTRIES else abs(v) for j, v in enumerate(entries))


@functools.lru_cache(maxsize=64)
def _biquadratic_entries(geometry: Geometry) -> tuple[list[float], list[float]]:
    p, q = model.biquadratics(geometry)
    return p.ravel().tolist(), q.ravel().tolist()


@functools.lru_cache(maxsize=16)
def _alpha_grid(samples: int) -> tuple[Array, Array]:
    """The alpha samples and, per sample, sin^j cos^(8-j) (alpha/2) for j = 0..8: F = basis @ k.

    Each term is at most 1 in size, so the sum is as accurate as ``bounded_form``'s Horner scheme,
    and one product instead of its ~40 numpy calls (the graph is drawn every frame)."""
    alpha = np.linspace(-np.pi, np.pi, samples)
    s, c = np.sin(alpha / 2), np.cos(alpha / 2)
    powers = np.arange(9)
    basis = s[:, None] ** powers * c[:, None] ** powers[::-1]
    alpha.flags.writeable = basis.flags.writeable = False
    return alpha, basis


@functools.lru_cache(maxsize=16)
def _t_grid(t_window: tuple[float, float], t_samples: int) -> tuple[Array, Array]:
    """The t samples and their powers t^0..t^8: P = powers @ k."""
    t = np.linspace(t_window[0], t_window[1], t_samples)
    powers = t[:, None] ** np.arange(9)
    t.flags.writeable = powers.flags.writeable = False
    return t, powers


def _coefficients(geometry: Geometry, d1: float, d2: float) -> Array:
    """``model.characteristic_coefficients`` for scalar lengths, without its broadcasting."""
    a, b = d1 * d1, d2 * d2
    a2, b2 = a * a, b * b
    lengths = np.array([1.0, b, b2, a, a * b, a * b2, a2, a2 * b, a2 * b2])  # kron((1, a, a^2), (1, b, b^2))
    return model.characteristic_matrix(geometry) @ lengths


def polynomial_roots(coefficients: Array) -> NDArray[np.complex128]:
    """The 8 roots of Eq. (3) as complex angles alpha (real parts wrapped), alpha = pi included."""
    rotated, alpha0 = rotate(coefficients[None, :])
    w = companion_roots(rotated)[0]
    with np.errstate(invalid="ignore", divide="ignore"):
        return wrap(alpha0[0] + 2 * np.arctan(w))


def _distance(a: NDArray[np.complex128], b: NDArray[np.complex128]) -> Array:
    difference = wrap(a - b)
    return np.maximum(np.abs(difference.real), np.abs(difference.imag))


def _separated(roots: NDArray[np.complex128]) -> bool:
    finite = roots[np.isfinite(roots)]
    if finite.size < 2:
        return True
    difference = finite[:, None] - finite[None, :]
    real = np.abs(np.mod(difference.real + np.pi, 2 * np.pi) - np.pi)
    gaps = np.maximum(real, np.abs(difference.imag)) / (1 + np.abs(finite.real)[:, None])
    gaps[np.diag_indices(finite.size)] = np.inf
    return bool(gaps.min() > SEPARATION)


def _zeros_from_solution(solution: ForwardSolution, roots: NDArray[np.complex128]
                         ) -> tuple[list[tuple[float, int]], list[bool]]:
    """Group solve's real solutions by alpha; place each group's zero at the centroid of its roots."""
    found = []
    for cluster in solution.clusters:
        members = list(cluster)
        if solution.real[members].all():
            found.append((circular_mean(solution.alpha[members].real), len(members)))
    found.sort()
    groups: list[list[tuple[float, int]]] = []
    for alpha, size in found:
        # Merge like ``solve`` does: total size M, spread below SPREAD eps^(1/M) (1 + |alpha|).
        if groups:
            members = [*groups[-1], (alpha, size)]
            total = sum(m for _, m in members)
            spread = abs(wrap(alpha - groups[-1][0][0]))
            if spread <= SPREAD * EPS ** (1 / total) * (1 + abs(alpha)):
                groups[-1] = members
                continue
        groups.append([(alpha, size)])
    if len(groups) > 1:  # the first and last groups can meet across alpha = +-pi
        first, last = groups[0], groups[-1]
        total = sum(m for _, m in first + last)
        if abs(wrap(first[0][0] - last[-1][0])) <= SPREAD * EPS ** (1 / total) * (1 + np.pi):
            groups = [last + first, *groups[1:-1]]
    zeros, singular = [], []
    finite = np.isfinite(roots)
    for group in groups:
        centre = group[0][0]
        total = sum(m for _, m in group)
        distance = np.where(finite, _distance(roots, np.array(centre)), np.inf)
        nearest = np.argsort(distance)[:total]
        shift = float(np.mean(wrap(roots[nearest] - centre)).real)
        alpha = float(wrap(centre + shift)) if abs(shift) < 1e-4 else centre
        zeros.append((alpha, total))
        singular.append(any(m > 1 for _, m in group))
    order = np.argsort([a for a, _ in zeros])
    return [zeros[i] for i in order], [singular[i] for i in order]


def polynomial_graph(geometry: Geometry, d1: float, d2: float, samples: int = 721,
                     t_window: tuple[float, float] = T_WINDOW, t_samples: int = 601,
                     solution: ForwardSolution | None = None) -> PolynomialGraph:
    """The graph of Eq. (3) at (d1, d2) and its real zeros with multiplicities.

    ``solution`` (``solve(geometry, d1, d2)``) may be passed in; it is only needed, and otherwise
    computed, when roots of Eq. (3) lie close together.

    >>> from kinematics import preset
    >>> len(polynomial_graph(preset("paper-default"), 0.314, 0.242).zeros)
    4
    """
    d1, d2 = check_lengths(d1, d2)
    if solution is not None and (solution.geometry, solution.d1, solution.d2) != (geometry, d1, d2):
        raise ValueError("solution is not solve(geometry, d1, d2)")
    coefficients = _coefficients(geometry, d1, d2)
    alpha, basis = _alpha_grid(samples)
    t, powers = _t_grid((float(t_window[0]), float(t_window[1])), t_samples)
    value, raw = basis @ coefficients, powers @ coefficients
    scale, raw_scale = float(max(value.max(), -value.min())), float(max(raw.max(), -raw.min()))
    zero_graph = _is_identically_zero(geometry, d1, d2, coefficients.tolist())
    if not zero_graph and scale > 0:
        if solution is not None and solution.status != "self-motion" and _separated(solution.alpha):
            # solve's roots are Eq. (3)'s, polished: all simple, the real ones are the zeros
            real = solution.real & np.isfinite(solution.alpha)
            zeros = [(a, 1) for a in sorted(solution.alpha[real].real.tolist())]
            singular = [False] * len(zeros)
        elif solution is None and _separated(roots := polynomial_roots(coefficients)):
            real = np.isfinite(roots) & (np.abs(roots.imag) < SEPARATION / 2)
            zeros = [(a, 1) for a in sorted(roots[real].real.tolist())]
            singular = [False] * len(zeros)
        else:
            if solution is not None:  # the roots were not needed above
                roots = polynomial_roots(coefficients)
            else:
                solution = solve(geometry, d1, d2)
            zero_graph = solution.status == "self-motion"
            zeros, singular = ([], []) if zero_graph else _zeros_from_solution(solution, roots)
    else:
        zeros, singular = [], []
        zero_graph = True
    if zero_graph:
        value, raw = np.zeros_like(value), np.zeros_like(raw)
    else:
        value, raw = value / scale, raw / raw_scale
    # Copies of the shared grids: a caller may keep or change the graph's arrays.
    return PolynomialGraph(geometry, d1, d2, alpha.copy(), value, scale, t.copy(), raw, raw_scale,
                           tuple(zeros), tuple(singular), zero_graph, coefficients)
