"""Numerical corners of the forward solver."""

import numpy as np
import pytest

from kinematics import Geometry, GeometryError, leg_lengths, preset, solve, solve_batch
from kinematics.solver import SPREAD, error_bound

DEFAULT = preset("paper-default")


def _contains(result, alpha, beta, tolerance=1e-9):
    da = np.angle(np.exp(1j * (result.alpha.real - alpha)))
    db = np.angle(np.exp(1j * (result.beta.real - beta)))
    return bool((result.real & (np.abs(da) < tolerance) & (np.abs(db) < tolerance)).any())


def test_root_at_alpha_equal_pi_is_returned():
    d1, d2 = leg_lengths(DEFAULT, np.pi, 0.4)
    result = solve(DEFAULT, d1, d2)
    assert len(result.alpha) == 8
    assert _contains(result, np.pi, 0.4)
    assert result.residual.max() < 1e-12


def test_root_at_beta_equal_pi_is_returned():
    d1, d2 = leg_lengths(DEFAULT, 0.7, np.pi)
    result = solve(DEFAULT, d1, d2)
    assert _contains(result, 0.7, np.pi)


def test_degenerate_back_substitution_uses_another_route():
    # Symmetric about the XZ plane: every solution (alpha, beta) has a twin (alpha, -beta), so each
    # root of Eq. (3) is double and the two quadratics in t_beta are proportional there.
    symmetric = Geometry(r=0.3, a1=(0.1, 0, 0.02), a2=(-0.12, 0, 0.0), b1=(0.03, 0, 0.01), b2=(-0.04, 0, 0.0))
    d1, d2 = leg_lengths(symmetric, 0.4, 0.7)
    result = solve(symmetric, d1, d2)
    assert result.status == "regular" and (result.multiplicity == 1).all()
    assert _contains(result, 0.4, 0.7) and _contains(result, 0.4, -0.7)
    assert result.residual.max() < 1e-12
    pairs = np.abs(result.alpha[:, None] - result.alpha[None]) < 1e-9
    assert (pairs.sum(axis=1) == 2).all()  # alpha values come in twins, beta values differ


def test_double_root_is_one_solution_of_multiplicity_two():
    start, end = np.array([0.314, 0.242]), np.array([0.284, 0.198])
    lo, hi = 1.0, 1.05
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if solve(DEFAULT, *(start + mid * (end - start))).real_count == 4 else (lo, mid)
    result = solve(DEFAULT, *(start + lo * (end - start)))
    assert result.status == "singular"
    assert sorted(result.multiplicity.tolist()) == [1] * 6 + [2] * 2
    assert [len(c) for c in result.clusters].count(2) == 1


def test_close_simple_roots_are_not_merged():
    # 1e-4 away from the fold in d the two real solutions are ~1e-2 apart: far beyond the spread.
    result = solve(DEFAULT, 0.28378, 0.19767)
    assert (result.multiplicity == 1).all()
    assert SPREAD * np.finfo(float).eps ** 0.5 < 1e-6


# Leg 1 is at an extreme length at (0, 0) (its row of J vanishes there), so the poses (0, +-b) have
# the same leg lengths: two simple real solutions on one alpha, 2b apart, whose centroid is singular.
SHARED_ALPHA = Geometry(r=0.25, a1=(0, 0.125, 0), a2=(0.125, -0.125, 0), b1=(0, -0.0625, 0),
                        b2=(0.0625, -0.0625, 0))


@pytest.mark.parametrize("beta", [1e-5, 1e-4, 3e-4])
def test_simple_solutions_around_a_singular_centroid_are_not_merged(beta):
    d1, d2 = leg_lengths(SHARED_ALPHA, 0.0, beta)
    result = solve(SHARED_ALPHA, float(d1), float(d2))
    assert result.status == "regular" and (result.multiplicity == 1).all()
    assert _contains(result, 0.0, beta) and _contains(result, 0.0, -beta)
    # float64 resolves each to far better than their distance: neither is a member of a cluster.
    assert error_bound(SHARED_ALPHA, float(d1), float(d2), 0.0, beta) < 1e-3 * beta


def test_two_solutions_sharing_alpha_with_a_sound_looking_route_are_both_found():
    # (0, 0) and (0, pi) have the same leg lengths: a double root of Eq. (3), where the Bezout row
    # is small (2e-6) but above the degenerate-route tolerance, so both got beta = pi.
    geometry = Geometry(r=0.20715471595850476, a1=(0.03255623434231744, 0.0, 0.0),
                        a2=(0.0, 0.03255623434231744, -0.043233316024687544), b1=(1e-15, 0.03125, 0.0),
                        b2=(0.03125, 0.0, 0.0))
    d1, d2 = leg_lengths(geometry, 0.0, 0.0)
    result = solve(geometry, float(d1), float(d2))
    assert result.status == "regular" and (result.multiplicity == 1).all()
    assert _contains(result, 0.0, 0.0) and _contains(result, 0.0, np.pi)
    assert result.residual.max() < 1e-12


@pytest.mark.parametrize("geometry", [
    Geometry(r=0.5, a1=(a1x, 0.125, 0.0), a2=(0.125, 0.0, 0.0), b1=(0.0, 0.03125, 0.0), b2=(0.0625, 0.0, 0.0))
    for a1x in (0.0, 1.1754943508222875e-38)] + [
    Geometry(r=0.125, a1=(0.125, 0.0, 0.0), a2=(0.0, 0.17578125, 0.0234375), b1=(0.046875, 0.0, 0.015625),
             b2=(0.0, 0.07982654754547862, 0.0))])
def test_solutions_stay_conjugate_where_a_leg_is_at_an_extreme_length(geometry):
    # At (0, 0) a leg is at a critical length (its row of J is zero, or ~1e-38 against the
    # equation's scale ~0.3): its constraint curve crosses itself there and the other leg's passes
    # through the crossing, a double solution. Dividing J's rows by their own norms made the first
    # two look regular (a real solution and an unpaired complex one came out); in the third the
    # repaired pair landed 5e-7 off the real axis, within the float64 spread of a double solution.
    d1, d2 = leg_lengths(geometry, 0.0, 0.0)
    result = solve(geometry, float(d1), float(d2))
    assert result.status == "singular" and len(result.alpha) == 8
    (double,) = [list(c) for c in result.clusters if len(c) > 1]
    assert len(double) == 2 and result.real[double].all()
    assert np.abs(result.alpha[double]).max() < 1e-9 and np.abs(result.beta[double]).max() < 1e-5
    unreal = np.flatnonzero(~result.real)
    assert len(unreal) % 2 == 0
    for i in unreal:
        assert np.abs(result.alpha[unreal] - np.conj(result.alpha[i])).min() < 1e-12
        assert np.abs(result.beta[unreal] - np.conj(result.beta[i])).min() < 1e-12


@pytest.mark.parametrize("factor", [2.0**-4, 2.0**4])
def test_classification_does_not_depend_on_the_unit_of_length(factor):
    # Eqs. (1)-(2) scale by factor^2 as a whole: angles, multiplicities and error bounds are unchanged.
    def scaled(geometry):
        return Geometry(r=geometry.r * factor, **{name: tuple(v * factor for v in getattr(geometry, name))
                                                 for name in ("a1", "a2", "b1", "b2")})

    for geometry, alpha, beta in ((SHARED_ALPHA, 0.0, 1e-5), (DEFAULT, 0.3, -0.2)):
        d1, d2 = (float(d) for d in leg_lengths(geometry, alpha, beta))
        base, other = solve(geometry, d1, d2), solve(scaled(geometry), d1 * factor, d2 * factor)
        assert base.multiplicity.tolist() == other.multiplicity.tolist()
        np.testing.assert_allclose(other.alpha, base.alpha, atol=1e-9)
        np.testing.assert_allclose(other.beta, base.beta, atol=1e-9)
        assert error_bound(scaled(geometry), d1 * factor, d2 * factor, alpha, beta) == pytest.approx(
            error_bound(geometry, d1, d2, alpha, beta), rel=1e-6)
    cusp = (0.31591065790334627, 0.28757530485669797)  # a cusp of paper-default: a threefold solution
    base, other = solve(DEFAULT, *cusp), solve(scaled(DEFAULT), cusp[0] * factor, cusp[1] * factor)
    assert sorted(map(len, base.clusters)) == sorted(map(len, other.clusters)) == [1] * 5 + [3]


def test_unreachable_lengths_give_eight_complex_solutions():
    result = solve(DEFAULT, 5.0, 5.0)
    assert result.real_count == 0 and len(result.alpha) == 8
    assert np.isfinite(result.alpha).all()


@pytest.mark.parametrize(("d1", "d2", "field"), [(np.nan, 0.2, "d1"), (0.2, -1.0, "d2"), (0.0, 0.2, "d1"),
                                                 (np.inf, 0.2, "d1"), ("0.3", 0.2, "d1")])
def test_bad_lengths_are_rejected_by_name(d1, d2, field):
    with pytest.raises(GeometryError) as error:
        solve(DEFAULT, d1, d2)
    assert error.value.field == field


def test_batch_agrees_with_single_solves():
    rng = np.random.default_rng(11)
    d1 = rng.uniform(0.2, 0.4, 300)
    d2 = rng.uniform(0.15, 0.35, 300)
    batch = solve_batch(DEFAULT, d1, d2)
    assert batch.alpha.shape == (300, 8)
    assert batch.residual.max() < 1e-10
    for i in range(0, 300, 30):
        single = solve(DEFAULT, d1[i], d2[i])
        assert batch.real_count[i] == single.real_count
        for a, b in zip(single.alpha, single.beta, strict=True):
            distance = np.abs(np.exp(1j * batch.alpha[i]) - np.exp(1j * a)) + np.abs(
                np.exp(1j * batch.beta[i]) - np.exp(1j * b))
            assert distance.min() < 1e-7


def test_batch_rejects_bad_lengths_by_name():
    with pytest.raises(GeometryError, match="d2"):
        solve_batch(DEFAULT, [0.3, 0.3], [0.2, np.nan])
