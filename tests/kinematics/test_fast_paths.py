"""The fast paths of the forward solver agree with a slow reference.

Reference: Eq. (3) from ``model.characteristic_coefficients``, roots by eigenvalues of the
companion matrix (``numpy.linalg.eigvals``, in the best half-angle rotation), t_beta by the Bezout
back-substitution, then many Newton steps on Eqs. (1)-(2): ``forward.raw_solutions`` with the
eigenvalue solver. No timing here (see benchmarks/bench_forward.py).
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from kinematics import forward, leg_lengths, model, polynomial, preset, solve, solve_batch
from tests.kinematics.strategies import angle, geometries

DEFAULT = preset("paper-default")
CUSP = (0.315911, 0.287575)
FOLD = (0.284, 0.198)


def reference(geometry, d1, d2):
    """(alpha, beta) of shape (N, 8): eigenvalues, back-substitution and full polishing."""
    d1, d2 = np.atleast_1d(d1), np.atleast_1d(d2)
    k = model.characteristic_coefficients(geometry, d1, d2)
    rotated, alpha0 = polynomial.rotate(k)
    monic = rotated[:, :-1] / rotated[:, -1:]
    companion = np.zeros((len(k), 8, 8))
    companion[:, 0, :] = -monic[:, ::-1]
    companion[:, np.arange(1, 8), np.arange(7)] = 1.0
    w = np.linalg.eigvals(companion)
    alpha = alpha0[:, None] + 2 * np.arctan(w)
    forms = model.trig_forms(geometry)
    p = forward.quadratics_in_beta(forms[0], d1[:, None], alpha)
    q = forward.quadratics_in_beta(forms[1], d2[:, None], alpha)
    x, y, _ = forward.bezout_rows(p, q)
    beta = forward.angle_from_homogeneous(x, y)
    alpha, beta, _ = forward.newton_polish(geometry, d1, d2, alpha, beta, 6)
    return forward.wrap(alpha), forward.wrap(beta)


def unmatched(alpha, beta, ref_alpha, ref_beta, tolerance):
    """Per row, the largest distance from a reference solution to the nearest solution found,
    with the same count (a greedy one-to-one matching on exp(i angle))."""
    worst = np.zeros(len(alpha))
    for row in range(len(alpha)):
        mine = list(zip(np.exp(1j * alpha[row]), np.exp(1j * beta[row]), strict=True))
        for a, b in zip(np.exp(1j * ref_alpha[row]), np.exp(1j * ref_beta[row]), strict=True):
            distances = [abs(a - ma) + abs(b - mb) for ma, mb in mine]
            best = int(np.argmin(distances))
            worst[row] = max(worst[row], distances[best])
            if distances[best] < tolerance:
                mine.pop(best)
    return worst


def test_batch_matches_the_reference_on_a_grid():
    d1, d2 = np.meshgrid(np.linspace(0.2, 0.4, 60), np.linspace(0.15, 0.35, 60))
    d1, d2 = d1.ravel(), d2.ravel()
    batch = solve_batch(DEFAULT, d1, d2)
    assert not batch.self_motion.any()
    assert forward.residuals(DEFAULT, d1[:, None], d2[:, None], batch.alpha, batch.beta).max() <= 1e-10
    assert batch.residual.max() <= 1e-10
    rows = np.random.default_rng(3).choice(d1.size, 300, replace=False)
    ref_alpha, ref_beta = reference(DEFAULT, d1[rows], d2[rows])
    # Double roots spread ~1e-8; anything else agrees to rounding.
    assert unmatched(batch.alpha[rows], batch.beta[rows], ref_alpha, ref_beta, 1e-6).max() < 1e-6


def test_batch_residual_field_is_the_model_residual():
    rng = np.random.default_rng(4)
    d1, d2 = rng.uniform(0.2, 0.4, 2000), rng.uniform(0.15, 0.35, 2000)
    batch = solve_batch(DEFAULT, d1, d2)
    true = forward.residuals(DEFAULT, d1[:, None], d2[:, None], batch.alpha, batch.beta)
    assert true.max() <= 1e-10
    # Same measure, evaluated another way: equal up to rounding noise (~1e-15 at a solution).
    np.testing.assert_allclose(batch.residual, true, rtol=1e-3, atol=1e-13)


@pytest.mark.parametrize("centre", [FOLD, CUSP])
def test_batch_near_singular_curves(centre):
    rng = np.random.default_rng(5)
    d1 = centre[0] + rng.uniform(-2e-3, 2e-3, 1500)
    d2 = centre[1] + rng.uniform(-2e-3, 2e-3, 1500)
    batch = solve_batch(DEFAULT, d1, d2)
    assert batch.residual.max() <= 1e-10
    rows = np.arange(0, 1500, 10)
    ref_alpha, ref_beta = reference(DEFAULT, d1[rows], d2[rows])
    # Near a cusp, three roots agree only to ~eps^(1/3) with any float64 method.
    assert unmatched(batch.alpha[rows], batch.beta[rows], ref_alpha, ref_beta, 1e-3).max() < 1e-3


def test_batch_on_a_trajectory_and_on_repeated_points():
    t = np.linspace(0, 1, 3000)
    d1, d2 = 0.314 + (0.284 - 0.314) * t, 0.242 + (0.198 - 0.242) * t
    d1 = np.concatenate([d1, np.full(50, 0.3)])
    d2 = np.concatenate([d2, np.full(50, 0.25)])
    batch = solve_batch(DEFAULT, d1, d2)
    assert batch.residual.max() <= 1e-10
    rows = np.arange(0, len(d1), 97)
    ref_alpha, ref_beta = reference(DEFAULT, d1[rows], d2[rows])
    assert unmatched(batch.alpha[rows], batch.beta[rows], ref_alpha, ref_beta, 1e-6).max() < 1e-6
    np.testing.assert_array_equal(batch.real_count[-50:], batch.real_count[-1])


def test_batch_chunks_do_not_change_the_answer():
    rng = np.random.default_rng(6)
    d1, d2 = rng.uniform(0.2, 0.4, 3000), rng.uniform(0.15, 0.35, 3000)
    whole = solve_batch(DEFAULT, d1, d2)
    pieces = solve_batch(DEFAULT, d1, d2, chunk=700)
    np.testing.assert_array_equal(whole.real_count, pieces.real_count)
    assert pieces.residual.max() <= 1e-10


def test_single_solve_matches_the_reference():
    rng = np.random.default_rng(7)
    for d1, d2 in zip(rng.uniform(0.2, 0.4, 40), rng.uniform(0.15, 0.35, 40), strict=True):
        result = solve(DEFAULT, d1, d2)
        assert result.residual.max() <= 1e-12
        ref_alpha, ref_beta = reference(DEFAULT, d1, d2)
        assert unmatched(result.alpha[None], result.beta[None], ref_alpha, ref_beta, 1e-6).max() < 1e-6


@pytest.mark.parametrize("beta", [0.4, -1.3, 2.9, np.pi])
def test_alpha_equal_pi_is_found(beta):
    d1, d2 = leg_lengths(DEFAULT, np.pi, beta)
    for result_alpha, result_beta, residual in [
        (r.alpha, r.beta, r.residual) for r in (solve(DEFAULT, d1, d2),)
    ] + [(b.alpha[0], b.beta[0], b.residual[0]) for b in (solve_batch(DEFAULT, [d1, 0.3], [d2, 0.25]),)]:
        da = np.abs(np.angle(np.exp(1j * (result_alpha - np.pi))))
        db = np.abs(np.angle(np.exp(1j * (result_beta - beta))))
        assert ((da < 1e-9) & (db < 1e-9)).any()
        assert residual.max() <= 1e-10


def test_newton_certificate_rejects_duplicated_roots():
    # Two starts at the same root of a polynomial whose roots are 1..8: Newton finds root 1 twice
    # and misses another; the disk certificate must not call that row ok.
    monic = np.poly(np.arange(1.0, 9.0))[None]
    start = np.arange(1.0, 9.0)[None].astype(complex) + 0.01
    roots, ok = polynomial.newton_roots(monic, start)
    assert ok.all()
    np.testing.assert_allclose(np.sort(roots.real), np.arange(1.0, 9.0)[None], atol=1e-9)
    start[0, 1] = 1.02
    _, ok = polynomial.newton_roots(monic, start)
    assert not ok.any()


def test_fast_angles_match_numpy():
    rng = np.random.default_rng(8)
    x = rng.normal(size=(8, 50)) + 1j * rng.normal(size=(8, 50))
    y = rng.normal(size=(8, 50)) + 1j * rng.normal(size=(8, 50))
    real, imag = forward._theta(x, y)
    np.testing.assert_allclose(real + 1j * imag, forward.wrap(forward.angle_from_homogeneous(x, y)),
                               atol=1e-12)
    real, imag = forward._theta(x, None)
    np.testing.assert_allclose(real + 1j * imag, 2 * np.arctan(x), atol=1e-12)


@st.composite
def mechanisms(draw):
    geometry = draw(geometries())
    poses = draw(st.lists(st.tuples(angle, angle), min_size=3, max_size=3))
    d1, d2 = leg_lengths(geometry, *np.array(poses).T)
    assume(min(d1.min(), d2.min()) > 0.02)
    return geometry, d1, d2


def _regular(geometry, d1, d2):
    ref_alpha, ref_beta = reference(geometry, d1, d2)
    det = model.det_jacobian(geometry, ref_alpha, ref_beta)
    rows = np.abs(model.jacobian(geometry, ref_alpha, ref_beta)).max(axis=(-1, -2)) ** 2
    residual = forward.residuals(geometry, d1[:, None], d2[:, None], ref_alpha, ref_beta)
    finite = (np.abs(ref_alpha.imag) < 5) & (np.abs(ref_beta.imag) < 5)
    # Simple roots of Eq. (3) only: where two solutions share alpha the reference gives one beta.
    gaps = np.abs(forward.wrap(ref_alpha[:, :, None] - ref_alpha[:, None, :])) + np.eye(8)
    ok = (np.abs(det) > 1e-6 * rows).all() & (residual < 1e-12).all() & finite.all() & (gaps > 1e-3).all()
    return ok, ref_alpha, ref_beta


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(mechanisms())
def test_fast_paths_agree_with_the_reference_on_random_geometries(case):
    geometry, d1, d2 = case
    ok, ref_alpha, ref_beta = _regular(geometry, d1, d2)
    assume(ok)
    batch = solve_batch(geometry, d1, d2)
    assert batch.residual.max() <= 1e-10
    assert unmatched(batch.alpha, batch.beta, ref_alpha, ref_beta, 1e-6).max() < 1e-6
    for row in range(len(d1)):
        single = solve(geometry, d1[row], d2[row])
        assert single.residual.max() <= 1e-10
        assert unmatched(single.alpha[None], single.beta[None], ref_alpha[row:row + 1],
                         ref_beta[row:row + 1], 1e-6).max() < 1e-6


def test_single_point_fallback_chain_agrees_with_the_scalar_chain():
    # The numpy chain runs when the scalar one meets a division by zero (a root at +-i).
    rng = np.random.default_rng(9)
    tab = forward.tables(DEFAULT)
    for d1, d2 in zip(rng.uniform(0.2, 0.4, 10), rng.uniform(0.15, 0.35, 10), strict=True):
        _, candidates = forward.point_coefficients(DEFAULT, d1, d2)
        rotation = int(polynomial.best_rotation(candidates))
        chosen = candidates[rotation]
        w = polynomial.companion_roots(chosen)
        vector = forward._vector_chain(DEFAULT, tab, rotation, chosen, w, d1, d2, 1e-14)
        scalar = forward.point_solutions(DEFAULT, d1, d2, candidates, 1e-14)
        assert vector["residual"].max() <= 1e-12
        np.testing.assert_allclose(np.sort_complex(vector["alpha"]), np.sort_complex(scalar["alpha"]),
                                   atol=1e-9)
        np.testing.assert_allclose(np.sort(vector["route"]), np.sort(scalar["route"]), rtol=1e-6)


def test_canonical_order_and_expansion_round_trip():
    rng = np.random.default_rng(10)
    for real in (0, 2, 4, 6, 8):
        pairs = (8 - real) // 2
        upper = rng.normal(size=(5, pairs)) + 1j * rng.uniform(0.1, 1, size=(5, pairs))
        roots = np.concatenate([rng.normal(size=(5, real)) + 0j, upper, np.conj(upper)], axis=1)
        shuffled = roots[:, rng.permutation(8)]
        ordered, found = polynomial.canonical(shuffled)
        assert (found == pairs).all()
        np.testing.assert_array_equal(polynomial.expand(ordered[:, : 8 - pairs].T, found).T, ordered)
        np.testing.assert_allclose(np.sort_complex(ordered), np.sort_complex(roots))


def test_point_polynomial_matches_point_coefficients_and_best_rotation():
    rng = np.random.default_rng(11)
    for geometry in (DEFAULT, preset("paper-aligned-0")):
        for d1, d2 in zip(rng.uniform(0.2, 0.4, 20), rng.uniform(0.15, 0.35, 20), strict=True):
            k, rotation, chosen = forward.point_polynomial(geometry, d1, d2)
            coefficients, candidates = forward.point_coefficients(geometry, d1, d2)
            np.testing.assert_allclose(k, model.characteristic_coefficients(geometry, d1, d2),
                                       rtol=0, atol=1e-11 * np.abs(k).max())  # (summation order)
            np.testing.assert_array_equal(k, coefficients)
            assert rotation == int(polynomial.best_rotation(candidates))
            np.testing.assert_array_equal(chosen, candidates[rotation])


def test_newton_in_real_arithmetic_for_real_roots_agrees_with_complex_iteration():
    # Real roots are iterated in float64, the complex representatives in complex128: the limits,
    # and the certificate, are those of the all-complex iteration.
    rng = np.random.default_rng(12)
    for real in (2, 4, 6):
        pairs = (8 - real) // 2
        upper = rng.normal(size=(30, pairs)) + 1j * rng.uniform(0.2, 1, size=(30, pairs))
        roots = np.concatenate([rng.normal(size=(30, real)) * 2 + 0j, upper, np.conj(upper)], axis=1)
        monic = np.array([np.poly(row).real for row in roots])
        start, found_pairs = polynomial.canonical(roots)
        start = start.copy()
        start[:, :real] += 1e-4  # still exactly real
        start[:, real:] += 1e-4 * (1 + 1j)
        start[:, 8 - pairs:] = np.conj(start[:, real : 8 - pairs])
        split, ok_split = polynomial.newton_roots(monic, start, pairs=found_pairs)
        full, ok_full = polynomial.newton_roots(monic, start)
        assert ok_split.all() and ok_full.all()
        assert (split[:, :real].imag == 0).all()
        np.testing.assert_allclose(np.sort_complex(split), np.sort_complex(full), atol=1e-10)
        np.testing.assert_allclose(np.sort_complex(split), np.sort_complex(roots), atol=1e-8)


def test_batch_back_substitution_in_real_arithmetic_is_the_complex_one():
    # ``_Chunk.solutions`` works on the real roots in float64: the same numbers as complex128.
    rng = np.random.default_rng(16)
    d1, d2 = rng.uniform(0.2, 0.4, 500), rng.uniform(0.15, 0.35, 500)
    tab = forward.tables(DEFAULT)
    candidates = forward._candidates(tab, d1, d2)
    rotation = polynomial.best_rotation(candidates)
    rotated = forward._pick(candidates, rotation)
    roots, pairs = polynomial.canonical(polynomial.companion_roots(rotated))
    for structure in np.unique(pairs):
        rows = np.flatnonzero(pairs == structure)
        w = np.ascontiguousarray(roots[rows, : 8 - structure].T)
        results = [forward._Chunk(tab, rotation[rows], d1[rows] ** 2, d2[rows] ** 2).solutions(
            w, rotated[rows], real_rows) for real_rows in (8 - 2 * structure, 0)]
        for split, complex_only in zip(*results, strict=True):
            np.testing.assert_array_equal(split, complex_only)


def test_self_motion_prefilter_never_hides_self_motion():
    # solve skips the exact self-motion test when max |k_j| exceeds the tolerance times an upper
    # bound of the resultant's scale: the bound must hold everywhere.
    from kinematics import solver

    rng = np.random.default_rng(13)
    for geometry in (DEFAULT, preset("paper-aligned-0"), preset("paper-aligned-0.01")):
        fixed, count = solver._size_bounds(geometry)
        for d1, d2 in zip(rng.uniform(0.01, 2, 50), rng.uniform(0.01, 2, 50), strict=True):
            bound = ((fixed[0] + count[0] * d1 * d1) * (fixed[1] + count[1] * d2 * d2)) ** 2
            assert bound >= solver._resultant_scale(geometry, d1, d2)
    aligned = preset("paper-aligned-0")
    isolated = [float(d) for d in leg_lengths(aligned, 0.3, -np.pi / 2)]
    k = model.characteristic_coefficients(aligned, *isolated)
    assert solver._may_vanish(aligned, *isolated, float(np.abs(k).max()))
    assert solve(aligned, *isolated).status == "self-motion"


def test_simple_results_are_in_the_documented_order():
    from kinematics import solver

    rng = np.random.default_rng(14)
    for d1, d2 in zip(rng.uniform(0.2, 0.4, 40), rng.uniform(0.15, 0.35, 40), strict=True):
        result = solve(DEFAULT, d1, d2)
        np.testing.assert_array_equal(solver._order(result.alpha, result.beta, result.real), np.arange(8))
        assert result.real.dtype == bool and result.multiplicity.dtype == np.ones(1, dtype=int).dtype


def test_rescue_starts_recover_a_pair_that_crossed_the_real_axis():
    # Six roots found, two real iterates where the polynomial has a complex pair (the real Newton
    # iteration of a start from across a discriminant curve), and a row that found a root twice:
    # the rescued starts certify, and are the roots.
    pair = np.array([0.5 + 0.1j, 0.5 - 0.1j])
    roots = np.array([np.concatenate([[-3, -1.5, 0.2, 1, 2.5, 4], pair]),
                      np.concatenate([[-3, -1.5, 0.2, 1, 2.5, 4], [0.45, 0.58]])]).astype(complex)
    monic = np.array([np.poly(row).real for row in roots])
    iterates = roots.copy()
    iterates[0, 6:] = [0.47, 0.53]
    iterates[1, 7] = iterates[1, 6]
    starts, usable = polynomial.rescue_starts(monic, iterates)
    assert usable.all()
    ordered, structure = polynomial.canonical(starts)
    found, ok = polynomial.newton_roots(monic, ordered, pairs=structure)
    assert ok.all()
    assert (structure == [1, 0]).all()
    np.testing.assert_allclose(np.sort_complex(found), np.sort_complex(roots), atol=1e-12)


def test_rescue_starts_give_up_on_many_unsound_roots():
    monic = np.poly(np.arange(1.0, 9.0))[None]
    iterates = np.arange(1.0, 9.0)[None].astype(complex)
    iterates[0, :4] = 100.0  # four roots lost
    assert not polynomial.rescue_starts(monic, iterates)[1].any()


def test_change_rotation_is_the_change_of_half_angle_origin():
    rng = np.random.default_rng(17)
    w = rng.normal(size=(12, 8)) + 1j * rng.normal(size=(12, 8))
    old, new = np.arange(12) % 4, (np.arange(12) // 4 + np.arange(12)) % 4
    alpha = polynomial.ROTATIONS[old][:, None] + 2 * np.arctan(w)
    expected = np.tan((alpha - polynomial.ROTATIONS[new][:, None]) / 2)
    np.testing.assert_allclose(polynomial.change_rotation(w, old, new), expected, rtol=1e-12, atol=1e-12)


def test_smallest_gap_is_the_smallest_pairwise_distance():
    rng = np.random.default_rng(18)
    roots = rng.normal(size=(8, 40)) + 1j * rng.normal(size=(8, 40))
    distances = np.abs(roots[:, None] - roots[None]) + np.where(np.eye(8, dtype=bool), np.inf, 0)[..., None]
    np.testing.assert_array_equal(polynomial.smallest_gap(roots), distances.min(axis=(0, 1)))


def test_spread_roots_are_the_eigenvalues_warm_rescued_or_cold():
    # Every row of the spread (Newton from a neighbour, rescued, or by eigenvalues) holds the
    # roots of its polynomial in w, in canonical order with its structure.
    d1, d2 = np.meshgrid(np.linspace(0.2, 0.4, 120), np.linspace(0.15, 0.35, 120))
    d1, d2 = d1.ravel(), d2.ravel()
    tab = forward.tables(DEFAULT)
    roots = np.empty((d1.size, 8), dtype=complex)
    spread = forward.spread_roots(tab, d1, d2, np.zeros(d1.size, dtype=bool), forward.spread_plan(d1, d2),
                                  roots)
    assert spread["stats"]["rescued"] > 0
    eigenvalues, pairs = polynomial.canonical(polynomial.companion_roots(spread["rotated"]))
    np.testing.assert_array_equal(pairs, spread["pairs"])
    # Each root next to an eigenvalue and each eigenvalue next to a root (Newton's iteration stops
    # at a predicted error of 1e-9, which the back-substitution's resultant step squares).
    distances = np.abs(roots[:, :, None] - eigenvalues[:, None, :]) / (1 + np.abs(eigenvalues[:, None, :]))
    assert distances.min(axis=2).max() <= 1e-8
    assert distances.min(axis=1).max() <= 1e-8


def test_smallest_gap_of_representatives_is_that_of_all_roots():
    rng = np.random.default_rng(19)
    for pairs in range(1, 5):
        real = 8 - 2 * pairs
        upper = rng.normal(size=(pairs, 30)) + 1j * rng.uniform(0.01, 1, size=(pairs, 30))
        reps = np.concatenate([rng.normal(size=(real, 30)) + 0j, upper])
        roots = polynomial.expand(reps, np.full(30, pairs, dtype=np.int8))
        np.testing.assert_array_equal(polynomial.smallest_gap_of_representatives(reps, pairs),
                                      polynomial.smallest_gap(roots))
