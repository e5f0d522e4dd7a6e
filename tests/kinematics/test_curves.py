"""Panel p8: constraint curves (1) and (2) in the (alpha, beta) plane, and their intersections."""

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from kinematics import Geometry, leg_lengths, model, preset, solve
from kinematics import curves as curves_module
from kinematics.curves import SPACING, constraint_curve_polylines, constraint_curves
from tests.kinematics.strategies import angle, geometries

PI = np.pi
DEFAULT = preset("paper-default")
ALIGNED = preset("paper-aligned-0")
ISOLATED = tuple(float(d) for d in leg_lengths(ALIGNED, 0.3, -PI / 2))

REGULAR_POINTS = [
    ("paper-default", 0.314, 0.242),  # Fig. 2
    ("paper-default", 0.30, 0.26),
    ("paper-default", 0.35, 0.33),  # inside a diamond: six real solutions
    ("paper-aligned-0.01", 0.24042, 0.3),
    ("paper-aligned-0", 0.24042, 0.3),  # Fig. 6b
    ("paper-aligned-0", 0.24042, 0.324),  # Fig. 6c
]


def _wrap(x):
    return np.mod(np.asarray(x) + PI, 2 * PI) - PI


def _form(geometry, d, leg):
    form = model.trig_forms(geometry)[leg].copy()
    form[0, 0] -= d * d
    return form


def _bases(angle):
    """(1, cos, sin) of ``angle`` and its derivative (0, -sin, cos), as (N, 3) rows."""
    cos, sin = np.cos(angle), np.sin(angle)
    return np.stack([np.ones_like(angle), cos, sin], -1), np.stack([np.zeros_like(angle), -sin, cos], -1)


def _residual(geometry, d, leg, points):
    form = _form(geometry, d, leg)
    (f, _), (g, _) = _bases(points[:, 0]), _bases(points[:, 1])
    size = np.einsum("ni,ij,nj->n", np.abs(f), np.abs(form), np.abs(g))
    # Where every term nearly vanishes (e.g. e = c1 sin(beta) + c2 sin(alpha) cos(beta) at (0, pi)),
    # the size of the terms is ~1e-18 and says nothing: measure against a thousandth of the form's.
    size = np.maximum(size, 1e-3 * np.abs(form).sum())
    return np.abs(np.einsum("ni,ij,nj->n", f, form, g)) / size


def _distance(geometry, d, leg, points):
    """The first-order distance |e| / |grad e| from ``points`` to the curve e = 0."""
    form = _form(geometry, d, leg)
    (f, df), (g, dg) = _bases(points[:, 0]), _bases(points[:, 1])
    value = np.einsum("ni,ij,nj->n", f, form, g)
    gradient = np.einsum("ni,ij,nj->n", df, form, g), np.einsum("ni,ij,nj->n", f, form, dg)
    return np.abs(value) / np.hypot(*gradient)


def _segments(lines):
    return np.concatenate([line[:-1] for line in lines]), np.concatenate([line[1:] for line in lines])


def _distance_to(lines, point):
    """Distance from ``point`` to the nearest segment of ``lines`` (wrap-aware at the seams)."""
    p, q = _segments(lines)
    best = np.inf
    for shift in [(0, 0), (2 * PI, 0), (-2 * PI, 0), (0, 2 * PI), (0, -2 * PI)]:
        x = np.asarray(point) + shift
        d = q - p
        t = np.clip(np.einsum("ij,ij->i", x - p, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300), 0, 1)
        best = min(best, np.hypot(*(p + t[:, None] * d - x).T).min())
    return best


def _crossings(lines1, lines2):
    """Proper crossings of the segments of two polyline sets (an independent look at intersections)."""
    p, q = _segments(lines1)
    r, s = _segments(lines2)
    out = []
    for start in range(0, len(p), 256):
        a, b = p[start:start + 256, None], q[start:start + 256, None]
        u, v = b - a, s[None] - r[None]
        w = r[None] - a
        denominator = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (w[..., 0] * v[..., 1] - w[..., 1] * v[..., 0]) / denominator
            k = (w[..., 0] * u[..., 1] - w[..., 1] * u[..., 0]) / denominator
        hit = (t >= 0) & (t <= 1) & (k >= 0) & (k <= 1)
        i, j = np.nonzero(hit)
        out.append(a[i, 0] + t[i, j, None] * u[i, 0])
    return np.concatenate(out)


def _newton(geometry, d1, d2, point):
    alpha, beta = point
    for _ in range(30):
        e1, e2 = model.constraint_values(geometry, d1, d2, alpha, beta)
        j = np.real(model.jacobian(geometry, alpha, beta))
        step = np.linalg.solve(j, np.real([e1, e2]))
        alpha, beta = alpha - step[0], beta - step[1]
        if np.abs(step).max() < 1e-16:
            break
    return np.array([float(_wrap(alpha)), float(_wrap(beta))])


def _check_polylines(geometry, d, leg, lines):
    assert lines, "curve is empty"
    points = np.concatenate(lines)
    assert np.abs(points).max() <= PI  # inside the square, seams included
    assert _residual(geometry, d, leg, points).max() < 1e-12  # every vertex is on the curve
    for line in lines:
        assert line.ndim == 2 and line.shape[1] == 2 and len(line) >= 2
        # dense, and no segment jumps across the square at a seam
        assert np.hypot(*np.diff(line, axis=0).T).max() < 3 * SPACING
    # A piece that ends on a seam continues from the opposite side: the torus closes up.
    ends = np.concatenate([line[[0, -1]] for line in lines])
    for axis in (0, 1):
        on_seam = ends[np.abs(np.abs(ends[:, axis]) - PI) < 1e-12]
        for point in on_seam:
            if (np.abs(np.abs(point) - PI) < 1e-12).all():
                # through a corner: it continues from one of the other three corners
                assert any(np.abs(ends - point * s).max(axis=1).min() < 1e-12
                           for s in ([-1, 1], [1, -1], [-1, -1]))
                continue
            partner = point.copy()
            partner[axis] = -point[axis]
            assert np.abs(ends - partner).max(axis=1).min() < 1e-9


@pytest.mark.parametrize(("name", "d1", "d2"), REGULAR_POINTS)
def test_curves_are_exact_dense_and_wrapped(name, d1, d2):
    geometry = preset(name)
    curves = constraint_curves(geometry, d1, d2)
    assert curves.status == "regular"
    _check_polylines(geometry, d1, 0, curves.curve1)
    _check_polylines(geometry, d2, 1, curves.curve2)
    assert curves.shared == ()


@pytest.mark.parametrize(("name", "d1", "d2"), REGULAR_POINTS)
def test_intersections_are_the_real_solutions_and_where_the_polylines_cross(name, d1, d2):
    geometry = preset(name)
    curves = constraint_curves(geometry, d1, d2)
    result = solve(geometry, d1, d2)
    expected = np.stack([result.alpha[result.real].real, result.beta[result.real].real], axis=-1)
    assert len(curves.intersections) == result.real_count
    assert (curves.multiplicity == 1).all()
    for point in expected:
        assert np.abs(_wrap(curves.intersections - point)).max(axis=1).min() < 1e-9
    # Independently: the polylines cross once near each solution, and Newton from the crossing
    # lands on the same point to 1e-9.
    crossings = _crossings(curves.curve1, curves.curve2)
    refined = np.array([_newton(geometry, d1, d2, c) for c in crossings])
    distinct = []
    for point in refined:
        if all(np.abs(_wrap(point - other)).max() > 1e-7 for other in distinct):
            distinct.append(point)
    assert len(distinct) == len(expected)
    for point in distinct:
        assert np.abs(_wrap(curves.intersections - point)).max(axis=1).min() < 1e-9
    for crossing, point in zip(crossings, refined, strict=True):
        # the crossing is where it should be, up to the chord error (quadratic in the spacing)
        assert np.abs(_wrap(crossing - point)).max() < 10 * SPACING**2


def test_fig2_four_simple_intersections():
    curves = constraint_curves(DEFAULT, 0.314, 0.242)
    assert len(curves.intersections) == 4 and (curves.multiplicity == 1).all()
    e1, e2 = model.constraint_values(DEFAULT, 0.314, 0.242, *curves.intersections.T)
    assert np.abs(e1).max() < 1e-14 and np.abs(e2).max() < 1e-14


def test_fig3_curves_touch_at_the_double_solution():
    # An exact fold point: on det J = 0 near the solution that coalesces at the end of Fig. 3's path.
    alpha, beta = -1.489627944467053, 2.8370332841887844
    assert abs(model.det_jacobian(DEFAULT, alpha, beta)) < 1e-15
    d1, d2 = (float(d) for d in leg_lengths(DEFAULT, alpha, beta))
    curves = constraint_curves(DEFAULT, d1, d2)
    double = curves.intersections[curves.multiplicity == 2]
    assert len(double) == 1
    assert np.abs(double[0] - [alpha, beta]).max() < 1e-6
    # Both curves pass through the point, with parallel normals: a tangent contact.
    assert _distance_to(curves.curve1, double[0]) < 1e-4
    assert _distance_to(curves.curve2, double[0]) < 1e-4
    j = np.real(model.jacobian(DEFAULT, alpha, beta))
    n1, n2 = j[0] / np.linalg.norm(j[0]), j[1] / np.linalg.norm(j[1])
    assert abs(n1[0] * n2[1] - n1[1] * n2[0]) < 1e-9
    assert curves.multiplicity.sum() == solve(DEFAULT, d1, d2).real_count


def _arms(lines, centre, radius):
    """How many times the polylines cross the circle of ``radius`` around ``centre``."""
    count = 0
    for line in lines:
        outside = np.hypot(*(line - centre).T) > radius
        count += int(np.count_nonzero(outside[1:] != outside[:-1]))
    return count


def _nodes_on_minus_half_pi(geometry, d1):
    # On the line beta = -pi/2 of curve (1), de1/dbeta = f(alpha) . E[:, 1] = a + b cos + c sin.
    a, b, c = model.trig_forms(geometry)[0][:, 1]
    phi, omega = np.arctan2(c, b), np.arccos(np.clip(-a / np.hypot(b, c), -1, 1))
    return _wrap(np.array([phi + omega, phi - omega]))


def test_fig6d_isolated_singularity_shared_segment_and_isolated_solutions():
    curves = constraint_curves(ALIGNED, *ISOLATED)
    assert curves.status == "self-motion"
    result = solve(ALIGNED, *ISOLATED)
    assert len(curves.intersections) == 2 == len(result.alpha)
    for a, b in zip(result.alpha.real, result.beta.real, strict=True):
        assert np.abs(_wrap(curves.intersections - [a, b])).max(axis=1).min() < 1e-9
    assert np.abs(curves.intersections[:, 1] + PI / 2).min() > 0.1  # not on the segment
    # The shared component: the horizontal segment beta = -pi/2 over the whole alpha range.
    points = np.concatenate(curves.shared)
    np.testing.assert_allclose(points[:, 1], -PI / 2, atol=1e-9)
    assert points[:, 0].min() == -PI and points[:, 0].max() == PI
    assert max(np.diff(np.sort(points[:, 0]))) < 3 * SPACING
    _check_polylines(ALIGNED, ISOLATED[0], 0, curves.curve1)
    _check_polylines(ALIGNED, ISOLATED[1], 1, curves.curve2)


@pytest.mark.parametrize("d2", [0.3, 0.324, ISOLATED[1]])
def test_fig6_red_curve_has_two_crossing_portions_drawn_through_the_node(d2):
    # Along trajectory gamma d1 stays at the isolated singularity's value (0.24042 rounded in the
    # paper; the exact value makes the red curve two crossing portions rather than nearly so).
    d1 = ISOLATED[0]
    curves = constraint_curves(ALIGNED, d1, d2)
    red = curves.curve1
    _check_polylines(ALIGNED, d1, 0, red)
    # The horizontal portion beta = -pi/2 is drawn over the whole alpha range ...
    flat = np.concatenate(red)
    flat = flat[np.abs(flat[:, 1] + PI / 2) < 1e-9]
    assert flat[:, 0].min() == -PI and flat[:, 0].max() == PI
    assert np.diff(np.unique(flat[:, 0])).max() < 3 * SPACING
    # ... and at each crossing with the sinusoid the node is a vertex with four arms leaving it.
    for alpha in _nodes_on_minus_half_pi(ALIGNED, d1):
        node = np.array([alpha, -PI / 2])
        assert np.abs(np.concatenate(red) - node).max(axis=1).min() < 1e-12
        j = np.real(model.jacobian(ALIGNED, alpha, -PI / 2))
        assert np.abs(j[0]).max() < 1e-15  # a singular point of curve (1) indeed
        for radius in (0.01, 0.05):
            assert _arms(red, node, radius) == 4


def test_fig6_rounded_d1_makes_the_red_crossing_a_near_crossing():
    curves = constraint_curves(ALIGNED, 0.24042, 0.3)
    _check_polylines(ALIGNED, 0.24042, 0, curves.curve1)
    for alpha in _nodes_on_minus_half_pi(ALIGNED, ISOLATED[0]):
        node = np.array([alpha, -PI / 2])
        # d1 is 3.7e-6 off: the branches turn away at ~sqrt(3.7e-6 * 2 d1 / e'') ~ 0.01 from the node.
        assert 0.002 < _distance_to(curves.curve1, node) < 0.02
        assert _arms(curves.curve1, node, 0.05) == 4
        inside = [np.hypot(*(line - node).T) < 0.05 for line in curves.curve1]
        # The sharp turns are sampled densely: ~0.19 rad of curve inside, a sample per SPACING of it.
        assert sum(int(mask.sum()) for mask in inside) >= 17
        for line, mask in zip(curves.curve1, inside, strict=True):
            steps = np.hypot(*np.diff(line, axis=0).T)[mask[1:] & mask[:-1]]
            assert steps.size == 0 or steps.max() <= 1.5 * SPACING


def test_constraint_curve_polylines_is_each_curve_of_constraint_curves():
    curves = constraint_curves(DEFAULT, 0.314, 0.242)
    for leg, d, lines in ((0, 0.314, curves.curve1), (1, 0.242, curves.curve2)):
        alone = constraint_curve_polylines(DEFAULT, d, leg)
        assert len(alone) == len(lines)
        for a, b in zip(alone, lines, strict=True):
            np.testing.assert_array_equal(a, b)


def test_identical_legs_share_the_whole_curve():
    legs = Geometry(r=0.3, a1=(0.1, 0.1, 0), a2=(0.1, 0.1, 0), b1=(0.03, 0.03, 0), b2=(0.03, 0.03, 0))
    d = float(leg_lengths(legs, 0.5, 0.5)[0])
    curves = constraint_curves(legs, d, d)
    assert curves.status == "self-motion"
    assert len(curves.intersections) == 0
    assert sum(len(s) for s in curves.shared) == sum(len(c) for c in curves.curve1)
    assert _distance_to(curves.shared, (0.5, 0.5)) < 1e-4


def test_a_constraint_independent_of_beta_is_a_pair_of_vertical_lines():
    # A1 and B1 on the Z / W axes: |B1 - A1| depends on alpha only.
    geometry = Geometry(r=0.3, a1=(0, 0, 0.1), a2=(0.1, -0.1, 0.03), b1=(0, 0, 0.05), b2=(0.03, -0.03, 0))
    d = float(leg_lengths(geometry, 1.0, 0.3)[0])
    lines = constraint_curve_polylines(geometry, d, 0)
    assert len(lines) == 2
    for line in lines:
        np.testing.assert_allclose(np.abs(line[:, 0]), 1.0, atol=1e-12)
        assert line[:, 1].min() == -PI and line[:, 1].max() == PI


def test_curve_shrinks_to_a_point_at_an_extreme_leg_length():
    alphas, betas = np.meshgrid(np.linspace(-PI, PI, 721), np.linspace(-PI, PI, 721))
    lengths = leg_lengths(DEFAULT, alphas, betas)[0]
    d_max = lengths.max() * 1.001
    assert constraint_curve_polylines(DEFAULT, d_max, 0) == ()
    d_near = lengths.max() * (1 - 1e-6)
    lines = constraint_curve_polylines(DEFAULT, d_near, 0)
    assert lines
    for line in lines:
        assert np.ptp(line, axis=0).max() < 0.05  # small ovals around the maxima


def test_random_poses_lie_on_both_curves_at_an_intersection():
    rng = np.random.default_rng(7)
    checked = 0
    while checked < 12:
        a1, a2, b1, b2 = (tuple(rng.uniform(-0.15, 0.15, 3)) for _ in range(4))
        geometry = Geometry(r=float(rng.uniform(0.1, 0.4)), a1=a1, a2=a2, b1=b1, b2=b2)
        alpha, beta = rng.uniform(-PI, PI, 2)
        d1, d2 = (float(d) for d in leg_lengths(geometry, alpha, beta))
        result = solve(geometry, d1, d2)
        if result.status != "regular":
            continue
        checked += 1
        curves = constraint_curves(geometry, d1, d2)
        _check_polylines(geometry, d1, 0, curves.curve1)
        _check_polylines(geometry, d2, 1, curves.curve2)
        assert np.abs(_wrap(curves.intersections - [alpha, beta])).max(axis=1).min() < 1e-9
        assert _distance_to(curves.curve1, (alpha, beta)) < 1e-3
        assert _distance_to(curves.curve2, (alpha, beta)) < 1e-3
        assert len(curves.intersections) == result.real_count


def test_a_solution_on_the_seam_beta_pi_is_an_intersection_of_pieces_meeting_there():
    d1, d2 = (float(d) for d in leg_lengths(DEFAULT, 0.5, PI))
    curves = constraint_curves(DEFAULT, d1, d2)
    assert np.abs(_wrap(curves.intersections - [0.5, PI])).max(axis=1).min() < 1e-9
    for lines in (curves.curve1, curves.curve2):
        ends = np.concatenate([line[[0, -1]] for line in lines])
        # both curves cross beta = +-pi at alpha = 0.5: a piece ends there and one starts opposite
        for beta in (PI, -PI):
            assert np.abs(ends - [0.5, beta]).max(axis=1).min() < 1e-9


def test_arguments_are_checked():
    with pytest.raises(ValueError, match="leg"):
        constraint_curve_polylines(DEFAULT, 0.3, 2)
    with pytest.raises(ValueError, match="solution"):
        constraint_curves(DEFAULT, 0.3, 0.25, solution=solve(DEFAULT, 0.314, 0.242))
    given = solve(DEFAULT, 0.314, 0.242)
    assert constraint_curves(DEFAULT, 0.314, 0.242, solution=given).intersections.shape == (4, 2)


def _eigenvalue_roots(ascending):
    """The roots of a polynomial by the eigenvalues of its companion matrix (numpy's way)."""
    degree = len(ascending) - 1
    companion = np.zeros((degree, degree), dtype=complex)
    companion[1:, :-1] = np.eye(degree - 1)
    companion[:, -1] = -np.asarray(ascending[:-1]) / ascending[-1]
    return np.linalg.eigvals(companion)


def _matched_distance(ours, theirs):
    """The largest distance from a root of either set to the nearest of the other."""
    ours, theirs = np.asarray(ours), np.asarray(theirs)
    return max(np.abs(ours[:, None] - theirs[None]).min(axis=1).max(),
               np.abs(theirs[:, None] - ours[None]).min(axis=1).max())


def _random_quartic(rng, kind):
    """(ascending coefficients, known roots or None): general, or of the shape z^2 D has (roots in
    pairs z, 1 / conj z), with a double root on the unit circle, or with a tiny leading coefficient."""
    if kind == "general":
        return list(rng.normal(size=5) + 1j * rng.normal(size=5)), None
    if kind == "small leading":
        c = rng.normal(size=5) + 1j * rng.normal(size=5)
        c[4] *= 1e-9
        return list(c), None
    on_circle = np.exp(1j * rng.uniform(-PI, PI, 2))
    off = np.exp(rng.uniform(-1, 1) + 1j * rng.uniform(-PI, PI))
    roots = {"reciprocal": [off, 1 / np.conj(off), *on_circle],
             "double on circle": [on_circle[0], on_circle[0], off, 1 / np.conj(off)],
             "near double": [on_circle[0], on_circle[0] * np.exp(1e-4j), off, 1 / np.conj(off)]}[kind]
    scale = rng.uniform(0.1, 10) * np.exp(1j * rng.uniform(-PI, PI))
    return list(np.poly(roots)[::-1] * scale), np.array(roots)


QUARTICS = ["general", "small leading", "reciprocal", "double on circle", "near double"]


@pytest.mark.parametrize("kind", QUARTICS)
def test_quartic_roots_agree_with_numpy_eigenvalues(kind):
    rng = np.random.default_rng(11)
    for _ in range(300):
        coefficients, known = _random_quartic(rng, kind)
        coefficients = [complex(c) for c in coefficients]
        ours = np.array(curves_module._polynomial_roots(coefficients))
        assert ours.shape == (4,)
        # The roots multiply back into the polynomial ...
        expanded = np.poly(ours)[::-1] * coefficients[4]
        assert np.abs(expanded - coefficients).max() < 1e-10 * np.abs(coefficients).max()
        # ... and those near the unit circle (the ones used) are numpy's, to ~sqrt(eps) at a double
        # root (either method) and to rounding otherwise.
        theirs = _eigenvalue_roots(coefficients)
        tolerance = 1e-6 if kind == "double on circle" else 1e-9
        for reference in (theirs, known):
            if reference is None:
                continue
            near = reference[np.abs(np.log(np.abs(reference))) < 0.5]
            for root in near:
                assert np.abs(ours - root).min() < tolerance
            for root in ours[np.abs(np.log(np.abs(ours))) < 0.5]:
                assert np.abs(reference - root).min() < tolerance


def _zeros_by_eigenvalues(geometry, d, leg, on_circle):
    """The real zeros of D by numpy's companion eigenvalues (the way this module used to): the
    angles of the roots of z^2 D within ``on_circle`` of the unit circle (in log modulus)."""
    form = curves_module._leg_form(geometry, d, leg)
    d0, d1c, d1s, d2c, d2s = curves_module._discriminant_form(form.tolist())
    one, two = complex(d1c, -d1s) / 2, complex(d2c, -d2s) / 2
    roots = _eigenvalue_roots([two.conjugate(), one.conjugate(), complex(d0), one, two])
    return np.sort(np.angle(roots[np.abs(np.log(np.abs(roots))) < on_circle]))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(geometries(), angle, angle, st.sampled_from([0, 1]))
def test_real_zeros_of_the_discriminant_agree_with_eigenvalues(geometry, alpha, beta, leg):
    d = float(leg_lengths(geometry, alpha, beta)[leg])
    ours, _ = curves_module._circle_zeros(curves_module._discriminant_form(
        curves_module._leg_form(geometry, d, leg).tolist()))

    def apart(a, b):  # around the circle
        return np.abs(np.angle(np.exp(1j * (np.subtract.outer(a, b))))).reshape(len(a), len(b))

    # Every zero found is one of numpy's; numpy's are all found (a double zero may come in two),
    # away from the classification's edge (1e-6 of log modulus) where either may round either way.
    if len(ours):
        theirs = _zeros_by_eigenvalues(geometry, d, leg, 2e-6)
        assert len(theirs) and apart(ours, theirs).min(axis=1).max() < 1e-7
    theirs = _zeros_by_eigenvalues(geometry, d, leg, 0.5e-6)
    if len(theirs):
        assert len(ours) and apart(theirs, ours).min(axis=1).max() < 1e-5


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(geometries(), angle, angle, st.sampled_from([0, 1]), st.sampled_from([0.05, 0.02, 0.01]))
def test_no_step_is_longer_than_one_and_a_half_spacings(geometry, alpha, beta, leg, spacing):
    assume(not _near_reducible(geometry))  # a known limit: see the xfail test below
    d = float(leg_lengths(geometry, alpha, beta)[leg])
    lines = constraint_curve_polylines(geometry, d, leg, spacing)
    steps = np.concatenate([np.hypot(*np.diff(line, axis=0).T) for line in lines])
    assert steps.max() <= 1.5 * spacing
    # ... and no more samples than the arc length needs (a few per piece for the exact ends).
    assert len(steps) <= steps.sum() / spacing + 8 * len(lines) + 16
    assert _residual(geometry, d, leg, np.concatenate(lines)).max() < 1e-12
    assert np.abs(np.concatenate(lines)).max() <= PI


def _near_reducible(geometry):
    """A coordinate that is not zero but below 1e-6 of the geometry's size, beside exact zeros: such
    a design is a hair away from one whose curves split into straight lines."""
    values = [geometry.r, *geometry.a1, *geometry.a2, *geometry.b1, *geometry.b2]
    size = max(map(abs, values))
    return any(0 < abs(v) < 1e-6 * size for v in values)


@pytest.mark.xfail(strict=True, reason="known limit: a curve a hair (1e-7) away from a reducible one "
                   "has a stretch 1e-7 wide in alpha that sampling by alpha does not resolve; a chord "
                   "then cuts 0.1 rad across (the sampler before 2026-12 did the same)")
def test_a_near_reducible_curve_keeps_its_chords_on_the_curve():
    geometry = Geometry(r=0.5, a1=(0.0, 0.1875, 0.0), a2=(1.192092896e-07, 0.125, 0.0), b1=(0.0, 0.0625, 0.0),
                        b2=(0.0625, 0.0, 0.0))
    d, spacing = 0.5191639770812811, 0.05
    lines = constraint_curve_polylines(geometry, d, 1, spacing)
    for line in lines:
        for k in np.flatnonzero(np.hypot(*np.diff(line, axis=0).T) > 1.5 * spacing):
            chord = line[k] + np.linspace(0, 1, 33)[:, None] * (line[k + 1] - line[k])
            assert _distance(geometry, d, 1, chord).max() < 0.1 * spacing


@pytest.mark.parametrize("leg", [0, 1])
def test_a_reducible_curve_is_drawn_line_by_line(leg):
    """Found by the property above: leg 2 (``leg`` 1) gives e = -sin(beta) (0.015625 cos(alpha) +
    0.125 sin(alpha)), the lines beta = 0, pi and two vertical lines. D's double zeros on the vertical
    lines were placed 1e-8 off them, the loops' ends fell on the wrong side, and their samples jumped
    by pi between the two horizontal lines."""
    geometry = Geometry(r=0.5, a1=(0.125, 0.0, 0.0), a2=(0.0, 0.125, 0.0), b1=(0.0, 0.0625, 0.0),
                        b2=(0.0625, 0.0, 0.0))
    d, spacing = 0.5191639914323797, 0.05
    lines = constraint_curve_polylines(geometry, d, leg, spacing)
    steps = np.concatenate([np.hypot(*np.diff(line, axis=0).T) for line in lines])
    assert steps.max() <= 1.5 * spacing
    assert _residual(geometry, d, leg, np.concatenate(lines)).max() < 1e-12
    if leg == 1:  # the lines beta = 0 and beta = +-pi are drawn across the whole square
        points = np.concatenate(lines)
        for beta in (0.0, PI):
            on = points[np.abs(np.abs(points[:, 1]) - beta) < 1e-9, 0]
            assert on.min() < -PI + 0.05 and on.max() > PI - 0.05


@pytest.mark.parametrize(("name", "d", "leg"), [("paper-default", 0.314, 0), ("paper-default", 0.242, 1),
                                                 ("paper-aligned-0", 0.3245, 1)])
def test_a_coarse_first_pass_is_refined_until_no_step_is_too_long(name, d, leg):
    geometry = preset(name)
    form = curves_module._leg_form(geometry, d, leg)
    pieces, near, _ = curves_module._pieces(form, SPACING)
    segments = curves_module._segments(pieces, near)
    coarse = [curves_module._with_sin_squared(np.linspace(theta[0], theta[-1], 5))
              for theta, _ in segments.grid]
    points, starts = curves_module._sample(form, segments._replace(grid=coarse), SPACING)
    steps = np.hypot(*np.diff(points, axis=0).T)
    steps[np.array(starts[1:], dtype=int) - 1] = 0.0  # from one piece to the next
    assert steps.max() <= 1.5 * SPACING
    assert curves_module._relative_residual(geometry, d, leg, points).max() < 1e-12


@pytest.mark.parametrize("leg", [0, 1])
def test_a_curve_through_a_corner_of_the_square_is_cut_at_both_seams(leg):
    # e(pi, pi) = 0: a step of the polyline crosses alpha = pi and beta = pi at once.
    d = float(leg_lengths(DEFAULT, PI, PI)[leg])
    lines = constraint_curve_polylines(DEFAULT, d, leg)
    _check_polylines(DEFAULT, d, leg, lines)
    ends = np.concatenate([line[[0, -1]] for line in lines])
    assert (np.abs(np.abs(ends) - PI).max(axis=1) < 1e-9).sum() >= 2
