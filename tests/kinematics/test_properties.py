"""Laws of the forward solver over random non-degenerate geometries (hypothesis)."""

import numpy as np
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from kinematics import Geometry, leg_lengths, solve
from kinematics.forward import wrap
from kinematics.model import jacobian
from kinematics.solver import error_bound
from tests.kinematics.strategies import angle, geometries


@st.composite
def posed_mechanisms(draw):
    geometry = draw(geometries())
    alpha, beta = draw(angle), draw(angle)
    d1, d2 = leg_lengths(geometry, alpha, beta)
    assume(min(d1, d2) > 0.02)
    j = jacobian(geometry, alpha, beta)
    # Regular poses: the two constraint curves cross at an angle, and float64 determines the pose
    # to a tenth of the round trip's 1e-9 (J's rows scaled by their equations' sizes: a row that is
    # tiny against them, a leg at an extreme length, is a singular pose however its norm compares).
    assume(abs(np.linalg.det(j)) > 1e-2 * np.linalg.norm(j[0]) * np.linalg.norm(j[1]))
    assume(error_bound(geometry, float(d1), float(d2), alpha, beta) < 1e-10)
    return geometry, alpha, beta, float(d1), float(d2)


def _posed(geometry, alpha, beta):
    d1, d2 = leg_lengths(geometry, alpha, beta)
    return geometry, alpha, beta, float(d1), float(d2)


# Found by hypothesis. Leg 1 is at an extreme length at (0, 0) in both geometries. The two simple
# solutions (0, +-b) were merged into one double solution at their singular centroid (found at
# b = 1e-5, a pose float64 determines to 3e-10, now just outside the strategy; 3e-4 is inside)...
SHARED_ALPHA = _posed(Geometry(r=0.25, a1=(0, 0.125, 0), a2=(0.125, -0.125, 0), b1=(0, -0.0625, 0),
                               b2=(0.0625, -0.0625, 0)), 0.0, 3e-4)
# ... and the double solution at (0, 0) came out as a real one and an unpaired complex one (a
# singular pose, which the strategy leaves out, but the law holds everywhere).
SADDLE = _posed(Geometry(r=0.5, a1=(1.1754943508222875e-38, 0.125, 0.0), a2=(0.125, 0.0, 0.0),
                         b1=(0.0, 0.03125, 0.0), b2=(0.0625, 0.0, 0.0)), 0.0, 0.0)
# Complex solutions with beta's real part at -pi and at pi.
AT_PI = _posed(Geometry(r=0.21166904537940356, a1=(0.03678081605153846, 0.0, 0.0), a2=(0.0, 0.1, 0.0),
                        b1=(0.02303617901426898, 0.0, 0.0),
                        b2=(-0.07787050129453661, 0.0, -0.07787050129453661)), -1.0631719195857556, 0.0)
# All joints on the X axis: four roots of Eq. (3) at t_alpha = +-i, flagged at infinity.
ON_AXIS = _posed(Geometry(r=0.3990357551043672, a1=(0.0309411653895737, 0.0, 0.0),
                          a2=(-0.05643298860485463, 0.0, 0.0), b1=(0.0703125, 0.0, 0.0),
                          b2=(-0.078125, 0.0, 0.0)), 1.6875, 0.5)


@settings(max_examples=80, deadline=None)
@given(posed_mechanisms())
def test_every_solution_satisfies_the_equations(case):
    geometry, _, _, d1, d2 = case
    result = solve(geometry, d1, d2)
    finite = ~result.at_infinity
    assert result.residual[finite].max() < 1e-10


@settings(max_examples=80, deadline=None)
@given(posed_mechanisms())
@example(SHARED_ALPHA)
def test_eight_solutions_counted_with_multiplicity(case):
    geometry, _, _, d1, d2 = case
    result = solve(geometry, d1, d2)
    assert result.status != "self-motion"
    assert len(result.alpha) == 8
    for cluster in result.clusters:
        assert (result.multiplicity[list(cluster)] == len(cluster)).all()


@settings(max_examples=80, deadline=None)
@given(posed_mechanisms())
@example(SHARED_ALPHA)
def test_pose_round_trips_through_inverse_and_forward_kinematics(case):
    geometry, alpha, beta, d1, d2 = case
    result = solve(geometry, d1, d2)
    da = np.abs(np.angle(np.exp(1j * (result.alpha.real - alpha))))
    db = np.abs(np.angle(np.exp(1j * (result.beta.real - beta))))
    assert (result.real & (da < 1e-9) & (db < 1e-9)).any()


@settings(max_examples=80, deadline=None)
@given(posed_mechanisms())
@example(SHARED_ALPHA)
@example(SADDLE)
@example(AT_PI)
@example(ON_AXIS)
def test_complex_solutions_come_in_conjugate_pairs(case):
    geometry, _, _, d1, d2 = case
    result = solve(geometry, d1, d2)
    complex_ = np.flatnonzero(~result.real & ~result.at_infinity)  # (not solutions: beta is arbitrary)
    for i in complex_:
        # Angles: real parts modulo 2 pi (a beta of -pi + 0.8i pairs with pi - 0.8i).
        conjugate = np.abs(wrap(result.alpha[complex_] - np.conj(result.alpha[i]))) + np.abs(
            wrap(result.beta[complex_] - np.conj(result.beta[i])))
        assert conjugate.min() < 1e-7 * (1 + abs(result.alpha[i]) + abs(result.beta[i]))
