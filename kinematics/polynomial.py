"""Batched roots of the degree-8 characteristic polynomial, and the change of half-angle variable.

Coefficients are ascending (``c[..., j]`` multiplies ``t**j``), as in ``numpy.polynomial``.

Roots at t = tan(alpha/2) = infinity (alpha = pi) make the leading coefficient vanish. Rather than
special-casing them, each polynomial is rewritten in ``w = tan((alpha - alpha0)/2)`` for the
``alpha0`` of ``ROTATIONS`` that makes its leading coefficient largest: the leading coefficient in
``w`` is the value of the polynomial at ``alpha0 + pi`` (times cos^8), so the chosen ``w`` has no root
near infinity and every root is finite and well scaled.

Three root finders: ``companion_roots`` (eigenvalues, cold, about 12 us per polynomial),
``aberth_roots`` (cold, vectorized) and ``newton_roots`` (warm: from approximations of all eight
roots, e.g. those of a nearby polynomial, a few Newton steps with a cheap certificate that the eight
limits are eight distinct roots; the rows it cannot certify are reported, and ``rescue_starts``
turns most of them into new starts for a second try before a cold finder).
"""

from __future__ import annotations

import numpy as np
from numpy.polynomial import polynomial as npoly
from numpy.typing import NDArray

DEGREE = 8
ROTATIONS = np.array([0.0, np.pi / 2, np.pi, -np.pi / 2])
_EPS = np.finfo(float).eps

try:  # The gufunc behind numpy.linalg.eigvals, without its per-call checks (about 2x faster).
    from numpy.linalg import _umath_linalg

    _EIGVALS = _umath_linalg.eigvals
except (ImportError, AttributeError):  # pragma: no cover - other numpy layouts
    _EIGVALS = None


def _rotation_matrix(alpha0: float, degree: int = DEGREE) -> NDArray[np.float64]:
    """M with coefficients_in_w = M @ coefficients_in_t, for t = tan(alpha/2), w = tan((alpha-alpha0)/2).

    t = (w cos h + sin h) / (cos h - w sin h) with h = alpha0/2; multiplying P(t) by
    (cos h - w sin h)^degree gives sum_j c_j (w cos h + sin h)^j (cos h - w sin h)^(degree-j).
    """
    h = alpha0 / 2
    up, down = np.array([np.sin(h), np.cos(h)]), np.array([np.cos(h), -np.sin(h)])
    matrix = np.zeros((degree + 1, degree + 1))
    for j in range(degree + 1):
        column = npoly.polymul(npoly.polypow(up, j), npoly.polypow(down, degree - j))
        matrix[: len(column), j] = column
    matrix[np.abs(matrix) < 1e-15] = 0.0
    return matrix


ROTATION_MATRICES = np.stack([_rotation_matrix(a) for a in ROTATIONS])
# The same change of variable for the quadratics in t_alpha (the biquadratics' columns).
QUADRATIC_ROTATIONS = np.stack([_rotation_matrix(a, 2) for a in ROTATIONS])
_STACKED_ROTATIONS = ROTATION_MATRICES.reshape(-1, DEGREE + 1).T.copy()


def best_rotation(candidates: NDArray[np.float64]) -> NDArray[np.intp]:
    """Index into ``ROTATIONS`` of the largest relative leading coefficient, for (..., 4, 9)."""
    size = np.abs(candidates)
    lead = size[..., -1] / np.maximum(size.max(axis=-1), 1e-300)
    return np.argmax(lead, axis=-1)


def rotate(coefficients: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(coefficients in w, alpha0) per polynomial, for the best-conditioned half-angle origin."""
    candidates = (coefficients @ _STACKED_ROTATIONS).reshape(*coefficients.shape[:-1], len(ROTATIONS), -1)
    best = best_rotation(candidates)
    chosen = np.take_along_axis(candidates, best[..., None, None], axis=-2)[..., 0, :]
    return chosen, ROTATIONS[best]


def change_rotation(w: NDArray[np.complex128], old: NDArray[np.intp], new: NDArray[np.intp]
                    ) -> NDArray[np.complex128]:
    """Roots w (N, 8) in the variable of ``ROTATIONS[old]`` (per row) re-expressed in that of
    ``ROTATIONS[new]``: tan(theta - phi) for w = tan(theta), phi = half the change of origin (a
    real Moebius map: real roots stay real, conjugate pairs conjugate)."""
    phi = 0.5 * (ROTATIONS[new] - ROTATIONS[old])[:, None]
    cos, sin = np.cos(phi), np.sin(phi)
    with np.errstate(all="ignore"):
        return (w * cos - sin) / (w * sin + cos)


def companion_eigenvalues(companion: NDArray[np.float64], finite: bool = False) -> NDArray[np.complex128]:
    """Eigenvalues of a stack of real matrices (..., n, n), as complex (``finite``: known finite)."""
    if _EIGVALS is not None and (finite or np.isfinite(companion).all()):
        # float64 input selects the d->D loop; spelling out the signature costs ~0.6 us a call.
        return _EIGVALS(companion)
    return np.linalg.eigvals(companion).astype(complex)


def derivative(monic: NDArray[np.float64], z: NDArray[np.complex128]) -> NDArray[np.complex128]:
    """p'(z) for (N, 9) monic polynomials (highest power first) at (N, m) points."""
    slope = np.full(z.shape, float(DEGREE), dtype=complex)
    for k in range(1, DEGREE):
        slope *= z
        slope += (DEGREE - k) * monic[:, k : k + 1]
    return slope


def companion_roots(coefficients: NDArray[np.float64]) -> NDArray[np.complex128]:
    """Roots of a stack of degree-8 polynomials with nonzero leading coefficient, by eigenvalues."""
    n = coefficients.shape[-1] - 1
    stack = coefficients.reshape(-1, n + 1)
    companion = np.zeros((stack.shape[0], n, n))
    companion[:, 0, :] = -stack[:, -2::-1] / stack[:, -1:]
    companion[:, np.arange(1, n), np.arange(n - 1)] = 1.0
    return companion_eigenvalues(companion).reshape(*coefficients.shape[:-1], n)


def aberth_roots(coefficients: NDArray[np.float64], max_iterations: int = 40,
                 chunk: int = 4096) -> NDArray[np.complex128]:
    """Roots of an (N, 9) stack by the Aberth-Ehrlich iteration, vectorized over polynomials.

    Converges cubically to simple roots; rows that have not converged after ``max_iterations``
    (clusters of roots converge only linearly) are finished by ``companion_roots``.
    """
    n = coefficients.shape[-1] - 1
    monic = coefficients[:, ::-1] / coefficients[:, -1:]  # highest power first
    roots = np.empty((len(monic), n), dtype=complex)
    for start in range(0, len(monic), chunk):
        rows = slice(start, start + chunk)
        roots[rows], unconverged = _aberth_chunk(monic[rows], max_iterations)
        if unconverged.size:
            roots[rows][unconverged] = companion_roots(coefficients[rows][unconverged])
    return roots


def _aberth_chunk(monic: NDArray[np.float64], max_iterations: int
                  ) -> tuple[NDArray[np.complex128], NDArray[np.intp]]:
    count, n = monic.shape[0], monic.shape[1] - 1
    # Start on a circle of the roots' geometric-mean radius, off the real axis.
    radius = np.abs(monic[:, -1]) ** (1.0 / n)
    radius = np.where(radius > 0, radius, 1.0)
    start = np.exp(1j * (2 * np.pi * np.arange(n) / n + 0.4))
    roots = radius[:, None] * start
    active = np.arange(count)
    diagonal = np.arange(n)
    for _ in range(max_iterations):
        z, a = roots[active], monic[active]
        value, slope = np.ones_like(z), np.zeros_like(z)
        for k in range(1, n + 1):
            slope = slope * z + value
            value = value * z + a[:, k : k + 1]
        differences = z[:, :, None] - z[:, None, :]
        differences[:, diagonal, diagonal] = 1.0
        repulsion = np.reciprocal(differences).sum(axis=-1) - 1.0
        newton = value / slope
        step = newton / (1.0 - newton * repulsion)
        step[~np.isfinite(step)] = 0.0
        roots[active] = z - step
        done = (np.abs(step) <= 4 * _EPS * np.abs(z)).all(axis=1)
        active = active[~done]
        if not active.size:
            break
    return roots, active


# A root is accepted when its Newton step is at rounding level, or when the steps contract
# quadratically and the error left after the last step, about |s_k|^3 / |s_(k-1)|^2, is this small.
# (The callers finish with one Newton step on a better-conditioned form of the polynomial, which
# squares the error once more: 1e-9 is ample.)
_STEP_FLOOR = 1e-12
_PREDICTED = 1e-9
_UNCHECKED = 1  # iterations before the step sizes are watched (warm starts need at least 3)
_TESTED = (2, 3, 5, 7)  # iterations after which converged rows are taken out


def reduce_rows(function: np.ufunc, array: NDArray[np.generic]) -> NDArray[np.generic]:
    """``function.reduce(array, axis=0)`` for a short leading axis: numpy's own reduction when the
    rows are contiguous (it is the faster then), else row by row (over the strided rows of a
    transposed array numpy's is several times slower)."""
    if array.flags.c_contiguous:
        return function.reduce(array, axis=0)
    out = array[0].copy()
    for row in array[1:]:
        function(out, row, out=out)
    return out


# Roots of a real polynomial in canonical order: the real ones, then one member of each complex
# pair (Im > 0), then the other members, conjugate, in the same order. With ``pairs`` p such pairs,
# the first 8 - p columns (the representatives) determine the rest: full = reps[_EXPAND[p]],
# conjugated where _CONJUGATE[p]. Newton's iteration and the back-substitution keep exact
# conjugate symmetry, so the representatives are all they need to work on.
_EXPAND = np.array([list(range(8 - p)) + list(range(8 - 2 * p, 8 - p)) for p in range(5)])
_CONJUGATE = np.array([[False] * (8 - p) + [True] * p for p in range(5)])


def canonical(roots: NDArray[np.complex128]) -> tuple[NDArray[np.complex128], NDArray[np.int8]]:
    """(roots in canonical order, pairs) for (N, 8) roots of real polynomials; rows whose complex
    roots do not come in exact conjugate pairs (or hold NaN) keep their order with pairs = 0."""
    imag = roots.imag
    key = (imag < 0).astype(np.int8) * 2 + (imag > 0)
    # By class, then real part and |imaginary part|: the conjugates line up with their partners.
    order = np.lexsort((np.abs(imag), roots.real, key), axis=-1)
    out = np.take_along_axis(roots, order, axis=1)
    upper, lower = (key == 1).sum(axis=1), (key == 2).sum(axis=1)
    pairs = np.where(upper == lower, upper, 0).astype(np.int8)
    columns = np.arange(DEGREE)
    first_upper = DEGREE - 2 * pairs
    uppers = np.take_along_axis(out, np.minimum(first_upper[:, None] + (columns[None, :4] % 4), 7),
                                axis=1)
    lowers = np.take_along_axis(out, np.minimum((DEGREE - pairs)[:, None] + (columns[None, :4] % 4), 7),
                                axis=1)
    exact = ((uppers == np.conj(lowers)) | (columns[None, :4] >= pairs[:, None])).all(axis=1)
    exact &= np.isfinite(roots).all(axis=1)
    pairs[~exact] = 0
    out[~exact] = roots[~exact]
    return out, pairs


def expand(reps: NDArray[np.complex128], pairs: NDArray[np.int8], conjugate: bool = True
           ) -> NDArray[np.generic]:
    """The 8 columns (layout (8, n)) from the representatives ``reps`` (width >= 8 - pairs, n)."""
    if len(pairs) and pairs.min() == pairs.max():  # one structure: a plain gather
        p = int(pairs[0])
        full = reps[_EXPAND[p]]
        if conjugate and p:
            np.conjugate(full[DEGREE - p :], out=full[DEGREE - p :])
        return full
    index = _EXPAND[pairs].T
    index = np.minimum(index, len(reps) - 1)
    full = np.take_along_axis(reps, index, axis=0)
    if conjugate:
        flags = _CONJUGATE[pairs].T
        if flags.any():
            np.conjugate(full, out=full, where=flags)
    return full


def newton_roots(monic: NDArray[np.float64], start: NDArray[np.complex128], max_iterations: int = 8,
                 pairs: NDArray[np.int8] | None = None) -> tuple[NDArray[np.complex128], NDArray[np.bool_]]:
    """All roots of (N, 9) monic polynomials (highest power first, ``monic[:, 0] == 1``) by Newton's
    method from approximations ``start`` (N, 8) of all of them: (roots, ok), ``ok`` marking the
    certified rows (the others' roots are unspecified). With ``pairs`` (``start`` in canonical
    order), only the representatives are iterated and the roots come back in canonical order.

    Certificate: a polynomial of degree n has a root within n |p(z)/p'(z)| of any z. If the eight
    disks of radius 8 |step| around the last iterates are pairwise disjoint, each holds exactly one
    root, so the eight limits are the eight roots (no root was found twice and none was missed).
    Rows whose iteration stalls (a cluster of roots, a start in the wrong basin) are not ``ok``.
    """
    count = len(monic)
    if pairs is None:
        pairs = np.zeros(count, dtype=np.int8)
    width = DEGREE - int(pairs.min()) if count else DEGREE
    if not count:
        return np.zeros((count, width), dtype=complex), np.zeros(count, dtype=bool)
    # Roots along axis 0 and polynomials along axis 1: per-polynomial coefficients then broadcast
    # along the outer axis, which numpy does much faster than along a short inner one.
    z = np.array(start[:, :width].T, dtype=complex, order="C")
    a = np.ascontiguousarray(monic.T)  # (rows of a strided view add ~3x slower)
    # The first rows are real in every column (canonical order): Newton's iteration from a real
    # start stays real, so they are iterated in real arithmetic (the same up to rounding, about
    # twice as cheap per element).
    real_rows = DEGREE - 2 * int(pairs.max())
    with np.errstate(all="ignore"):
        if real_rows > 0 and not z[:real_rows].imag.any():
            reps, radius = _newton_iterate(a, z[:real_rows].real.copy(), max_iterations)
            if real_rows < width:
                reps_complex, radius_complex = _newton_iterate(a, z[real_rows:],
                                                               max_iterations)
                reps = np.concatenate((reps, reps_complex))
                np.maximum(radius, radius_complex, out=radius)
            reps = reps.astype(complex, copy=False)
        else:
            reps, radius = _newton_iterate(a, z, max_iterations)
        # Disjoint disks of radius 8 |s| around the iterates before the last step: the eight
        # pairwise gaps exceed 18 times the largest step.
        found = expand(reps, pairs)
        # (no pairs: all real, or no structure at all)
        paired = int(pairs.min()) == int(pairs.max()) > 0
        gap = smallest_gap_of_representatives(reps, int(pairs[0])) if paired else smallest_gap(found)
        ok = np.isfinite(radius) & (gap > 18.0 * radius)
    return found.T, ok


# The pairs (i, j), i < j, of eight roots, grouped by j (1 to 7), and where each group starts.
_EARLIER = np.array([(i, j) for j in range(1, DEGREE) for i in range(j)]).T
_EARLIER_STARTS = np.array([j * (j - 1) // 2 for j in range(1, DEGREE)])
# A rescue start keeps a root whose Newton step is below this (relative to 1 + |root|); the
# certificate of ``newton_roots``, run again from the rescued starts, decides.
_RESCUE_STEP = 1e-6


def rescue_starts(monic: NDArray[np.float64], iterates: NDArray[np.complex128]
                  ) -> tuple[NDArray[np.complex128], NDArray[np.bool_]]:
    """Starting values for rows ``newton_roots`` could not certify, from its last iterates (N, 8):
    (starts (N, 8), usable).

    The typical failure is a start from a point across a discriminant curve: a pair of real roots
    has become complex or the other way round, and six iterates are sound while two are not. A
    root is sound when its Newton step is small and its disk of radius 9 |step| (the certificate's
    8 |step|, with a margin) meets no earlier converged root's (a root found twice is kept once).
    Two unsound roots are replaced by the roots of w^2 - s w + P, s and P the sum and the product
    of all eight roots (Vieta: -monic[1] and monic[8]) less or divided by the six sound ones'; one
    unsound root (real, as the others come in pairs) by the sum alone. Rows with no unsound root
    start from their iterates' Newton steps; rows with more than two are not usable. These are
    only starts: the rows still have to pass ``newton_roots``' certificate.
    """
    z = np.ascontiguousarray(iterates.T)  # (8, N), as in newton_roots
    a = np.ascontiguousarray(monic.T)
    with np.errstate(all="ignore"):
        value, slope = np.empty_like(z), np.empty_like(z)
        _value_and_slope(a[1:], z, value, slope)
        step = value / slope
        improved = z - step
        size = np.abs(step)
        sound = np.isfinite(improved) & (size <= _RESCUE_STEP * (1.0 + np.abs(z)))
        radius = 9.0 * size
        # (a root found twice is kept once)
        earlier, later = _EARLIER
        meets = np.abs(improved[earlier] - improved[later]) <= radius[earlier] + radius[later]
        meets &= sound[earlier]
        sound[1:] &= ~np.logical_or.reduceat(meets, _EARLIER_STARTS, axis=0)
        unsound = DEGREE - sound.sum(axis=0)
        kept = np.where(sound, improved, 0.0)
        total = -a[1] - kept.sum(axis=0)
        product = a[8] / np.where(sound, improved, 1.0).prod(axis=0)
        # The six sound roots are real or conjugate pairs: s and P are real up to rounding.
        half, product = 0.5 * total.real, product.real
        discriminant = half * half - product
        root = np.sqrt(np.abs(discriminant))
        # Real roots without cancellation (q = s/2 + sign(s) sqrt(D), the other P / q), else a pair.
        large = half + np.copysign(root, half)
        real = discriminant >= 0
        first = np.where(real, large, half + 1j * root)
        second = np.where(real, product / np.where(large != 0, large, 1.0), half - 1j * root)
        # The unsound positions of each row, in order, get the new roots.
        starts = improved.copy()
        rank = np.cumsum(~sound, axis=0) * ~sound
        for count, position, roots in ((1, 1, total.real), (2, 1, first), (2, 2, second)):
            replace = (unsound == count) & (rank == position)
            starts[replace] = np.broadcast_to(roots, starts.shape)[replace]
        usable = (unsound <= 2) & np.isfinite(starts).all(axis=0)
    return starts.T, usable


def smallest_gap(roots: NDArray[np.complex128]) -> NDArray[np.float64]:
    """The smallest distance between two of the eight roots, per column of (8, n): root i against
    root i + shift (cyclically) for shifts 1-3, and against i + 4 for i < 4 only (the other four
    differences of that shift are the same pairs again)."""
    half = DEGREE // 2
    ring = np.concatenate((roots, roots[: half - 1]))
    gap = reduce_rows(np.minimum, np.abs(roots[:half] - roots[half:]))
    for shift in range(1, half):
        np.minimum(gap, reduce_rows(np.minimum, np.abs(roots - ring[shift : shift + DEGREE])), out=gap)
    return gap


def smallest_gap_of_representatives(reps: NDArray[np.complex128], pairs: int) -> NDArray[np.float64]:
    """``smallest_gap`` of the eight roots from their representatives (canonical order, ``pairs``
    > 0 complex pairs in every column): the distances to a conjugate are those of the conjugates, so
    real against real (in float64), real against each upper root, each upper root against its
    conjugate (2 |Im|), and upper roots against each other and their conjugates: 16 to 22
    distances rather than 28, the same smallest one."""
    real_count = DEGREE - 2 * pairs
    real, upper = reps[:real_count].real, reps[real_count : DEGREE - pairs]
    distances = [np.abs(real[:-shift] - real[shift:]) for shift in range(1, real_count)]
    if pairs:
        distances.append(2.0 * np.abs(upper.imag))
        if real_count:
            distances.append(np.abs(real[:, None] - upper[None]).reshape(-1, reps.shape[1]))
        for shift in range(1, pairs):
            distances.append(np.abs(upper[:-shift] - upper[shift:]))
            distances.append(np.abs(upper[:-shift] - np.conj(upper[shift:])))
    gap = reduce_rows(np.minimum, distances[0])
    for rows in distances[1:]:
        np.minimum(gap, reduce_rows(np.minimum, rows), out=gap)
    return gap


def _value_and_slope(a: NDArray[np.generic], z: NDArray[np.generic], value: NDArray[np.generic],
                     slope: NDArray[np.generic]) -> None:
    """p(z) and p'(z) into ``value`` and ``slope`` (Horner), for the monic polynomials with
    coefficients ``a`` (highest power first, the leading 1 left out: a[k - 1] multiplies
    z**(8 - k); each of shape (polynomials,) or that of ``z``) at the columns of ``z`` (roots,
    polynomials)."""
    np.add(z, a[0], out=value)
    np.add(z, value, out=slope)  # the first Horner step of the slope, from slope = 1
    value *= z
    value += a[1]
    for k in range(2, DEGREE):
        slope *= z
        slope += value
        value *= z
        value += a[k]


def _newton_iterate(a: NDArray[np.float64], z: NDArray[np.generic], max_iterations: int
                    ) -> tuple[NDArray[np.generic], NDArray[np.float64]]:
    """Newton's iteration on the columns of ``z`` (roots, polynomials) for the monic polynomials
    ``a`` (9, polynomials), in ``z``'s dtype: (the limits or last iterates, radius), ``radius``
    the largest last step of each converged column (inf where it did not converge).

    The converged columns are gathered once, at the end (a scatter into the result at every
    test cost more than the iteration)."""
    count = z.shape[1]
    active = np.arange(count)
    # The coefficients repeated for every root, (8, roots, polynomials), in z's dtype: numpy adds
    # an array of z's shape about twice as fast as one broadcast along the outer axis (and a float
    # array to a complex one ~2x slower), which repays the copy within one evaluation.
    coefficients = np.empty((DEGREE, *z.shape), dtype=z.dtype)
    coefficients[...] = a[1:, None, :]
    value, slope = np.empty_like(z), np.empty_like(z)
    previous = None
    limits: list[tuple[NDArray[np.intp], NDArray[np.generic], NDArray[np.float64]]] = []
    for iteration in range(max_iterations):
        _value_and_slope(coefficients, z, value, slope)
        step = np.divide(value, slope, out=value)
        z -= step
        if iteration < _UNCHECKED:
            continue
        size = np.abs(step)
        if previous is None or iteration not in _TESTED:
            previous = size
            continue
        # ratio = size / previous, a previous step below 10 _STEP_FLOOR scale (rounding level)
        # counted as that: then exactly the steps at the floor pass, as they do for any previous
        # step, and the floor needs no test of its own.
        scale = np.abs(z)
        scale += 1.0
        ratio = np.multiply(scale, _STEP_FLOOR / 0.1)
        np.maximum(ratio, previous, out=ratio)
        np.divide(size, ratio, out=ratio)
        accepted = ratio <= 0.1
        ratio *= ratio
        ratio *= size
        scale *= _PREDICTED
        accepted &= ratio <= scale
        converged = accepted.all(axis=0)
        done = np.flatnonzero(converged)
        if not done.size:
            previous = size
            continue
        limits.append((active[done], z.take(done, axis=1), size.take(done, axis=1).max(axis=0)))
        keep = np.flatnonzero(~converged)
        if not keep.size:
            break
        active, z = active[keep], z.take(keep, axis=1)
        # (the next iteration's step is the previous one of a test, or not needed)
        previous = size.take(keep, axis=1) if iteration + 1 in _TESTED else None
        coefficients = np.empty((DEGREE, *z.shape), dtype=z.dtype)  # (repeating them again is
        coefficients[...] = a[1:].take(active, axis=1)[:, None, :]  # cheaper than a take of theirs)
        value, slope = np.empty_like(z), np.empty_like(z)
    else:  # the last iterates of the unconverged columns, for a rescue
        limits.append((active, z, np.full(len(active), np.inf)))
    return _gather(limits, count)


def _gather(pieces: list[tuple[NDArray[np.intp], NDArray[np.generic], NDArray[np.float64]]], count: int
            ) -> tuple[NDArray[np.generic], NDArray[np.float64]]:
    """(values, radius) of ``count`` columns from pieces (columns, values, radius)."""
    if len(pieces) == 1 and len(pieces[0][0]) == count:
        _, values, radius = pieces[0]
        return values, radius  # (columns in order: no earlier column left)
    # The pieces' columns are a permutation of range(count): the values are gathered through its
    # inverse (``take`` along the last axis is several times faster than a scatter along it).
    inverse = np.empty(count, dtype=np.intp)
    inverse[np.concatenate([piece[0] for piece in pieces])] = np.arange(count)
    values = np.concatenate([piece[1] for piece in pieces], axis=1).take(inverse, axis=1)
    return values, np.concatenate([piece[2] for piece in pieces]).take(inverse)
