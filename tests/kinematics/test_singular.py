"""The singularity locus: curves, cusps and isolated singularities (paper sections 2.2 and 4)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from kinematics import model, preset, solve
from kinematics.cusps import FORMS
from kinematics.geometry import PRESETS, Geometry
from kinematics.singular import DetField, SingularLocus, cusp_residual, refine_cusps, singular_locus

PAPER_CUSP = np.array([0.315911, 0.287575])  # section 4.1, six digits
ISOLATED = {  # paper-aligned-0 (section 4.2 gives the first one as (0.24042, 0.3245))
    -np.pi / 2: np.array([0.24042, 0.3245]),
    np.pi / 2: np.array([0.214009, 0.351141]),
}


def aligned(a2y: float) -> Geometry:
    return preset("paper-aligned-0").replace(a2=[0.15, a2y, 0.0])


@pytest.fixture(scope="module")
def loci() -> dict[str, SingularLocus]:
    return {name: singular_locus(geometry) for name, geometry in PRESETS.items()}


def relative_det(geometry: Geometry, points: np.ndarray) -> np.ndarray:
    """|det J| / |J|_F^2 (at most 1/2), evaluated by the model (not by ``DetField``)."""
    j = model.jacobian(geometry, points[:, 0], points[:, 1])
    det = j[:, 0, 0] * j[:, 1, 1] - j[:, 0, 1] * j[:, 1, 0]
    return np.abs(det) / np.einsum("nij,nij->n", j, j)


def wrapped(x: np.ndarray) -> np.ndarray:
    return (x + np.pi) % (2 * np.pi) - np.pi


def extent(points: np.ndarray) -> float:
    return float(np.ptp(points, axis=0).max())


@pytest.mark.parametrize("name", list(PRESETS))
def test_curve_points_are_singular_and_map_to_their_images(loci, name):
    locus, geometry = loci[name], PRESETS[name]
    assert len(locus.curves) == len(locus.configuration_curves) > 0
    for curve, configuration in zip(locus.curves, locus.configuration_curves, strict=True):
        assert curve.shape == configuration.shape and curve.shape[1] == 2
        assert relative_det(geometry, configuration).max() < 1e-12
        d1, d2 = model.leg_lengths(geometry, configuration[:, 0], configuration[:, 1])
        np.testing.assert_allclose(np.stack([d1, d2], axis=-1), curve, rtol=0, atol=1e-13)


@pytest.mark.parametrize("name", list(PRESETS))
def test_curves_are_closed_ordered_and_without_jumps(loci, name):
    for curve, configuration in zip(loci[name].curves, loci[name].configuration_curves, strict=True):
        np.testing.assert_allclose(curve[0], curve[-1], atol=1e-14)  # one closed polyline
        turns = (configuration[-1] - configuration[0]) / (2 * np.pi)
        np.testing.assert_allclose(turns, np.round(turns), atol=1e-12)
        image_steps = np.hypot(*np.diff(curve, axis=0).T)
        assert image_steps.max() <= 0.021 * extent(curve)
        # Consecutive preimages are neighbours on the torus: no seam jump, no skipped stretch.
        assert np.hypot(*np.diff(configuration, axis=0).T).max() < 2 * (2 * np.pi / 96)


def test_seam_crossings_stay_one_polyline(loci):
    locus = loci["paper-default"]
    crossing = [i for i, c in enumerate(locus.configuration_curves) if np.abs(c).max() > np.pi]
    assert crossing, "paper-default has singular curves that cross the +-pi seams"
    for index in crossing:
        pieces = locus.configuration_pieces(index)
        assert len(pieces) >= 2
        for piece in pieces:
            assert np.all(np.abs(piece) <= np.pi + 1e-12)
            assert relative_det(locus.geometry, piece).max() < 1e-12
            assert np.hypot(*np.diff(piece, axis=0).T).max() < 2 * (2 * np.pi / 96)
        # Pieces end and start on a seam, at the same point of the torus.
        for first, second in itertools.pairwise(pieces):
            assert np.isclose(np.abs(first[-1]), np.pi).any()
            np.testing.assert_allclose(wrapped(first[-1] - second[0]), 0, atol=1e-12)
        total = sum(len(p) for p in pieces)
        assert total == len(locus.configuration_curves[index]) + 2 * (len(pieces) - 1)


@pytest.mark.parametrize("name", ["paper-default", "paper-aligned-0.01", "paper-aligned-0.001"])
def test_density_follows_the_curvature_of_the_image(loci, name):
    locus = loci[name]
    for k, curve in enumerate(locus.curves):
        step = np.diff(curve, axis=0)
        length = np.hypot(*step.T)
        turn = np.abs(np.arctan2(step[1:, 0] * step[:-1, 1] - step[1:, 1] * step[:-1, 0],
                                 np.einsum("ij,ij->i", step[1:], step[:-1])))
        tips = []
        for cusp in locus.cusps[locus.cusp_curves == k]:
            at = np.flatnonzero(np.hypot(*(curve - cusp).T) < 1e-15)
            assert len(at) == 1, "each cusp is a vertex of its curve (the exact tip)"
            tips.append(at[0])
            assert turn[at[0] - 1] > 3.0  # the image turns back there
            # Short segments next to a cusp, long ones where the image is straight.
            assert length[at[0] - 1:at[0] + 1].max() < 0.25 * np.median(length)
        smooth = np.ones(len(turn), dtype=bool)
        smooth[np.array(tips, dtype=int) - 1] = False
        assert turn[smooth].max() < 0.1  # about 5 degrees per segment elsewhere


@pytest.mark.parametrize("name", ["paper-default", "paper-aligned-0"])
def test_every_form_of_the_det_field_matches_the_model(name):
    """``DetField.evaluate``'s forms against the generated model: values exactly, first and second
    partials against central differences of the model's J."""
    geometry = preset(name)
    det = DetField(geometry)
    rng = np.random.default_rng(7)
    alpha, beta = rng.uniform(-4.0, 4.0, 40), rng.uniform(-4.0, 4.0, 40)
    form = dict(zip(FORMS, det.evaluate(alpha, beta, tuple(FORMS)), strict=True))
    j = model.jacobian(geometry, alpha, beta)
    size = np.abs(j).max()
    np.testing.assert_allclose(form["det"], model.det_jacobian(geometry, alpha, beta), rtol=0,
                               atol=1e-13 * size**2)
    d1, d2 = model.leg_lengths(geometry, alpha, beta)
    step = 1e-5
    for leg, length in enumerate((d1, d2)):
        np.testing.assert_allclose(form[f"length2_{leg}"], length**2, rtol=1e-12)
        np.testing.assert_allclose(form[f"e_a_{leg}"], j[:, leg, 0], rtol=0, atol=1e-13 * size)
        np.testing.assert_allclose(form[f"e_b_{leg}"], j[:, leg, 1], rtol=0, atol=1e-13 * size)
        for suffix, (column, da, db) in {"aa": (0, step, 0), "ab": (0, 0, step), "bb": (1, 0, step)}.items():
            difference = (model.jacobian(geometry, alpha + da, beta + db)[:, leg, column]
                          - model.jacobian(geometry, alpha - da, beta - db)[:, leg, column]) / (2 * step)
            np.testing.assert_allclose(form[f"e_{suffix}_{leg}"], difference, rtol=0, atol=1e-8 * size)
    for suffix, (da, db) in {"a": (step, 0), "b": (0, step)}.items():
        difference = (model.det_jacobian(geometry, alpha + da, beta + db)
                      - model.det_jacobian(geometry, alpha - da, beta - db)) / (2 * step)
        np.testing.assert_allclose(form[f"det_{suffix}"], difference, rtol=0, atol=1e-8 * size**2)
    for suffix, first in {"aa": "det_a", "ab": "det_a", "bb": "det_b"}.items():
        da, db = (step, 0) if suffix == "aa" else (0, step)
        difference = (det.evaluate(alpha + da, beta + db, (first,))[0]
                      - det.evaluate(alpha - da, beta - db, (first,))[0]) / (2 * step)
        np.testing.assert_allclose(form[f"det_{suffix}"], difference, rtol=0, atol=1e-8 * size**2)
    # Restricted to grid lines, the forms are trigonometric polynomials in the free angle.
    for axis, names in ((0, ("det", "det_a")), (1, ("det", "det_b"))):
        fixed, free = (beta, alpha) if axis == 0 else (alpha, beta)
        np.testing.assert_allclose(DetField.on_line(det.line(fixed, axis, names), free),
                                   det.evaluate(alpha, beta, names), rtol=0, atol=1e-14 * size**2)


def test_paper_cusp_is_found_and_refined(loci):
    locus = loci["paper-default"]
    distance = np.abs(locus.cusps - PAPER_CUSP).max(axis=1)
    k = int(np.argmin(distance))
    assert distance[k] <= 5e-7 + 1e-9  # equal to the six digits printed in the paper
    assert cusp_residual(locus.geometry, locus.cusp_configurations).max() < 1e-12
    # Newton from a seed 0.02 rad away converges onto the same cusp, to 1e-9 in (d1, d2).
    det = DetField(locus.geometry)
    again, converged = refine_cusps(det, locus.cusp_configurations[k] + np.array([0.02, -0.015]))
    assert converged.all()
    image = det.lengths(again[:, 0], again[:, 1])[0]
    assert np.abs(image - locus.cusps[k]).max() < 1e-9


def test_paper_default_has_two_diamonds_of_four_cusps(loci):
    locus = loci["paper-default"]
    assert locus.cusps.shape == locus.cusp_configurations.shape == (8, 2)
    carriers, counts = np.unique(locus.cusp_curves, return_counts=True)
    assert counts.tolist() == [4, 4]
    for k in carriers:
        diamond = locus.curves[k]
        others = max(extent(c) for i, c in enumerate(locus.curves) if i not in carriers)
        assert extent(diamond) < 0.2 * others  # small closed curves: the diamonds
        corners = locus.cusps[locus.cusp_curves == k]
        assert np.all(corners >= diamond.min(axis=0) - 1e-15)
        assert np.all(corners <= diamond.max(axis=0) + 1e-15)
    d1, d2 = model.leg_lengths(locus.geometry, *locus.cusp_configurations.T)
    np.testing.assert_allclose(np.stack([d1, d2], axis=-1), locus.cusps, atol=1e-14)


def test_solver_finds_the_threefold_solution_at_cusps(loci):
    locus = loci["paper-default"]
    for cusp, configuration in zip(locus.cusps, locus.cusp_configurations, strict=True):
        solution = solve(locus.geometry, float(cusp[0]), float(cusp[1]))
        distance = np.maximum(np.abs(wrapped(solution.alpha.real - configuration[0])),
                              np.abs(wrapped(solution.beta.real - configuration[1])))
        distance = np.maximum(distance, np.maximum(np.abs(solution.alpha.imag),
                                                   np.abs(solution.beta.imag)))
        nearest = np.argsort(distance)[:3]
        # Eq. (3) has a triple root at the cusp's alpha.
        assert np.abs(wrapped(solution.alpha[nearest].real - configuration[0])).max() < 1e-4
        # The kernel of J is along beta at these cusps, so beta, recovered from alpha, spreads like
        # the square root of alpha's float64 spread (~5e-6): a few 1e-3 (see the next test).
        assert distance[nearest].max() < 1e-2
        assert np.sort(distance)[3] > 0.1  # and exactly three coalesce


def test_solver_reports_a_threefold_solution_at_every_cusp(loci):
    locus = loci["paper-default"]
    for cusp, configuration in zip(locus.cusps, locus.cusp_configurations, strict=True):
        solution = solve(locus.geometry, float(cusp[0]), float(cusp[1]))
        assert solution.status == "singular"
        triple = [c for c in solution.clusters if len(c) == 3]
        assert len(triple) == 1
        members = list(triple[0])
        assert solution.real[members].all()
        # alpha comes from Eq. (3)'s roots and is sharp; beta is recovered from alpha, and ker J
        # points along beta at these cusps, so the centroid is ~1e-3 off there (see solver).
        assert np.abs(wrapped(solution.alpha[members].real - configuration[0])).max() < 1e-5
        assert np.abs(wrapped(solution.beta[members].real - configuration[1])).max() < 2e-3


def _critical_points(det: DetField, leg: int) -> np.ndarray:
    """Critical points of e_leg on the torus (both partials zero): Newton from a grid."""
    axis = -np.pi + (np.arange(16) + 0.5) * 2 * np.pi / 16
    points = np.stack(np.meshgrid(axis, axis, indexing="ij"), axis=-1).reshape(-1, 2)
    for _ in range(40):
        ea, eb = det.rows(points[:, 0], points[:, 1])
        eaa, eab, ebb = det.row_hessian(points[:, 0], points[:, 1])
        hessian = np.stack([np.stack([eaa[leg], eab[leg]], -1), np.stack([eab[leg], ebb[leg]], -1)], -2)
        step = np.linalg.solve(hessian, np.stack([ea[leg], eb[leg]], -1)[:, :, None])[:, :, 0]
        points = points - np.clip(step, -0.3, 0.3)
    ea, eb = det.rows(points[:, 0], points[:, 1])
    points = wrapped(points[np.hypot(ea[leg], eb[leg]) < 1e-14])
    unique: list[np.ndarray] = []
    for p in points:
        if all(np.abs(wrapped(p - u)).max() > 1e-8 for u in unique):
            unique.append(p)
    return np.array(unique)


def test_legs_at_extreme_length_are_not_cusps(loci):
    locus = loci["paper-default"]
    geometry = locus.geometry
    det = DetField(geometry)
    for leg in (0, 1):
        critical = _critical_points(det, leg)
        assert len(critical) >= 4  # a function on the torus: a minimum, a maximum, two saddles
        # A whole row of J vanishes there, so det J = 0 and the naive cusp test r_leg x grad det J
        # is zero too: a false positive unless the other row is used.
        ea, eb = det.rows(critical[:, 0], critical[:, 1])
        d, da, db = det.det_grad(critical[:, 0], critical[:, 1])
        assert np.abs(d).max() < 1e-12 * np.abs(det.matrix).sum()
        naive = ea[leg] * db - eb[leg] * da
        assert np.abs(naive).max() < 1e-12 * np.abs(det.matrix).sum() * np.abs(ea[1 - leg]).max()
        assert cusp_residual(geometry, critical).min() > 1e-3  # the true cusp system is far from zero
        distance = np.abs(wrapped(critical[:, None, :] - locus.cusp_configurations[None])).max(axis=-1)
        assert distance.min() > 1e-3
        # They lie on the traced curves (det J = 0 there), yet are not reported.
        points = wrapped(np.vstack(locus.configuration_curves))
        near = np.abs(wrapped(critical[:, None, :] - points[None])).max(axis=-1).min(axis=1)
        assert near.max() < 0.05
        # The image is smooth there: the curve passes through at non-zero speed.
        tangent = np.stack([-db, da], axis=-1) / np.hypot(da, db)[:, None]
        assert np.hypot(*det.image_velocity(critical, tangent).T).min() > 1e-3


def test_aligned_geometry_has_two_isolated_points(loci):
    locus = loci["paper-aligned-0"]
    assert locus.isolated_points.shape == (2, 2)
    assert len(locus.cusps) == 0
    for points, configuration in zip(locus.isolated_points, locus.isolated_configurations, strict=True):
        beta = float(np.median(configuration[:, 1]))
        line = min(ISOLATED, key=lambda b: abs(wrapped(np.array(beta - b))))
        np.testing.assert_allclose(wrapped(configuration[:, 1] - line), 0, atol=1e-12)
        assert np.ptp(configuration[:, 0]) >= 2 * np.pi - 1e-12  # the whole line, alpha free
        assert np.abs(points - ISOLATED[line]).max() < 5e-6
        d1, d2 = model.leg_lengths(locus.geometry, configuration[:, 0], configuration[:, 1])
        assert max(np.ptp(d1), np.ptp(d2)) < 1e-12
        assert relative_det(locus.geometry, configuration).max() < 1e-12
    # The isolated points are not drawn as curves: no curve collapses to a point.
    assert min(extent(c) for c in locus.curves) > 1e-2


def _diamond(locus: SingularLocus, centre: np.ndarray) -> np.ndarray:
    """The four cusps nearest to ``centre``; they must lie on one curve."""
    nearest = np.argsort(np.hypot(*(locus.cusps - centre).T))[:4]
    assert len(set(locus.cusp_curves[nearest].tolist())) == 1
    return locus.cusps[nearest]


@pytest.mark.parametrize("line", list(ISOLATED))
def test_diamonds_shrink_into_the_isolated_points(loci, line):
    point = loci["paper-aligned-0"].isolated_points[
        np.argmin(np.abs(loci["paper-aligned-0"].isolated_points - ISOLATED[line]).max(axis=1))]
    sizes, offsets = [], []
    for name in ("paper-aligned-0.01", "paper-aligned-0.001"):
        locus = loci[name]
        assert len(locus.cusps) == 8 and len(locus.isolated_points) == 0
        diamond = _diamond(locus, point)
        sizes.append(extent(diamond))
        offsets.append(float(np.hypot(*(diamond.mean(axis=0) - point))))
    assert sizes[1] < sizes[0] / 5
    assert offsets[1] < offsets[0]
    assert offsets[1] < sizes[1]


def test_a_diamond_a_thousandth_wide_has_four_cusps():
    geometry = aligned(2.5e-4)
    locus = singular_locus(geometry)
    for point in ISOLATED.values():
        diamond = _diamond(locus, point)
        assert 2e-4 < extent(diamond) < 1.2e-3
        assert cusp_residual(geometry, locus.cusp_configurations).max() < 1e-12


def test_result_does_not_depend_on_the_seed_grid(loci):
    coarse = singular_locus(preset("paper-default"), grid=64)
    fine = loci["paper-default"]
    assert len(coarse.cusps) == len(fine.cusps)
    distance = np.abs(coarse.cusps[:, None, :] - fine.cusps[None]).max(axis=-1)
    assert distance.min(axis=1).max() < 1e-12
    assert len(coarse.curves) == len(fine.curves)


def _cusps_from_cells(geometry: Geometry, n: int = 400) -> np.ndarray:
    """Cusps found without tracing: Newton from every grid cell where det J and one of the cusp
    scalars r_k x grad det J both change sign, keeping converged points where no row vanishes."""
    det = DetField(geometry)
    axis = -np.pi + (np.arange(n) + 0.5) * 2 * np.pi / n
    a, b = np.meshgrid(axis, axis, indexing="ij")
    d, da, db = det.det_grad(a, b)
    ea, eb = det.rows(a, b)

    def changes(values: np.ndarray) -> np.ndarray:
        corners = np.stack([values, np.roll(values, -1, 0), np.roll(values, -1, 1),
                            np.roll(np.roll(values, -1, 0), -1, 1)])
        return (corners > 0).any(axis=0) & (corners < 0).any(axis=0)

    seeds = []
    for k in (0, 1):
        cells = changes(d) & changes(-ea[k] * db + eb[k] * da)
        seeds.append(np.stack([a[cells], b[cells]], axis=-1) + np.pi / n)
    points, converged = refine_cusps(det, np.vstack(seeds))
    points = wrapped(points[converged])
    ea, eb = det.rows(points[:, 0], points[:, 1])
    points = points[(cusp_residual(geometry, points) < 1e-10) & (np.hypot(ea, eb).min(axis=0) > 1e-8)]
    unique: list[np.ndarray] = []
    for p in points:
        if all(np.abs(wrapped(p - u)).max() > 1e-7 for u in unique):
            unique.append(p)
    return np.array(unique).reshape(-1, 2)


@pytest.mark.parametrize("seed", range(6))
def test_cusps_agree_with_an_untraced_search_on_random_designs(seed):
    rng = np.random.default_rng(seed)
    geometry = Geometry(r=float(rng.uniform(0.05, 0.5)), a1=tuple(rng.uniform(-0.2, 0.2, 3)),
                        a2=tuple(rng.uniform(-0.2, 0.2, 3)), b1=tuple(rng.uniform(-0.1, 0.1, 3)),
                        b2=tuple(rng.uniform(-0.1, 0.1, 3)))
    locus = singular_locus(geometry)
    reference = _cusps_from_cells(geometry)
    assert len(locus.cusps) == len(reference)
    if len(reference):
        distance = np.abs(wrapped(reference[:, None] - locus.cusp_configurations[None])).max(axis=-1)
        assert distance.min(axis=1).max() < 1e-9
    for curve, configuration in zip(locus.curves, locus.configuration_curves, strict=True):
        # 1e-11: where both rows of J nearly vanish, |J|^2 is tiny and rounding in det J shows.
        assert relative_det(geometry, configuration).max() < 1e-11
        assert np.hypot(*np.diff(curve, axis=0).T).max() <= 0.021 * extent(curve)


def test_identical_legs_are_singular_everywhere(loci):
    geometry = preset("paper-default").replace(a2=[0.1, 0.1, 0.0], b2=[0.03, 0.03, 0.0])
    locus = singular_locus(geometry)
    assert locus.everywhere_singular
    assert locus.curves == () and locus.cusps.shape == (0, 2)
    assert not any(other.everywhere_singular for other in loci.values())


NECK = Geometry(r=0.29661294571971747, a1=(0.0886560874078649, -0.047415652240641704, 0.13225626936479679),
                a2=(0.16778533852215483, -0.045027081075742215, -0.14487353826002758),
                b1=(0.052074659198036444, 0.09858977174972122, -0.07040237024758707),
                b2=(0.04253513521229296, 0.06506468006000807, 0.08411438899927223))
OVALS = Geometry(r=0.46413103261796196, a1=(-0.17533834615115584, 0.08770190881585549, -0.15586887714222902),
                 a2=(0.1617255700119976, -0.07653593243846131, 0.04580483756488235),
                 b1=(-0.03925364768494724, 0.028650153636051612, -0.008685785273098337),
                 b2=(-0.04913318683326302, -0.08531936947139335, 0.08356616356874047))


def test_a_neck_narrower_than_a_grid_cell_is_traced_through():
    # det J = 0 has a saddle at about (-0.0926, -1.8027) with value 9e-7: its two branches pass
    # within 0.02 rad of each other, in one cell of the grid, and a cusp sits on one of them.
    locus = singular_locus(NECK)
    reference = _cusps_from_cells(NECK, 600)
    assert len(locus.cusps) == len(reference) == 8
    distance = np.abs(wrapped(reference[:, None] - locus.cusp_configurations[None])).max(axis=-1)
    assert distance.min(axis=1).max() < 1e-9
    neck = np.array([-0.0926, -1.8027])
    det = DetField(NECK)
    for configuration in locus.configuration_curves:
        # No chord jumps across the neck: near it, every segment runs along the curve's tangent.
        near = np.flatnonzero(np.abs(wrapped(configuration[:-1] - neck)).max(axis=1) < 0.1)
        chord = configuration[near + 1] - configuration[near]
        chord /= np.hypot(*chord.T)[:, None]
        for end in (near, near + 1):
            _, da, db = det.det_grad(configuration[end, 0], configuration[end, 1])
            tangent = np.stack([-db, da], axis=-1) / np.hypot(da, db)[:, None]
            assert np.abs(np.einsum("ij,ij->i", chord, tangent)).min(initial=1) > 0.95


def test_ovals_smaller_than_a_grid_cell_are_found():
    locus = singular_locus(OVALS)
    small = [k for k, c in enumerate(locus.configuration_curves) if np.ptp(c, axis=0).max() < 0.1]
    assert len(small) == 2  # two ovals about 0.07 rad across, each with three cusps
    assert sorted(np.bincount(locus.cusp_curves, minlength=len(locus.curves))[small].tolist()) == [3, 3]
    reference = _cusps_from_cells(OVALS, 600)
    assert len(locus.cusps) == len(reference)
    coarse = singular_locus(OVALS, grid=48)
    assert len(coarse.cusps) == len(locus.cusps)


@pytest.mark.parametrize("grid", [8, 4096, 96.0, True])
def test_grid_must_be_a_sensible_integer(grid):
    with pytest.raises(ValueError, match="grid"):
        singular_locus(preset("paper-default"), grid=grid)


def test_locus_arrays_are_read_only(loci):
    locus = loci["paper-default"]
    with pytest.raises(ValueError):
        locus.cusps[0, 0] = 0.0
    with pytest.raises(ValueError):
        locus.curves[0][0, 0] = 0.0


STRIPS = Geometry(r=0.3533084761155871,
                  a1=(-0.006400813437121011, 0.005039775367309207, -0.14863740325869546),
                  a2=(-0.17900278511423454, 0.061344734223923614, 0.13103337360559159),
                  b1=(0.05251871447926079, -0.02940073619642783, 0.04996740809469025),
                  b2=(0.03910337418634163, -0.049799018868704414, 0.036209806215891704))
PAIR = Geometry(r=0.1959526477868611, a1=(0.17524269309891982, 0.08495041968817185, 0.14471965497186096),
                a2=(-0.14106944251724152, -0.03988653414144516, 0.07065191151485162),
                b1=(0.09468573208367034, 0.05052391350663529, -0.05747623685107006),
                b2=(0.09937907729205794, 0.08334348100284358, -0.003251037402348042))


def test_wedges_and_strips_thinner_than_a_cell_are_followed():
    # Near alpha = 3.02 det J = 0 bounds strips and wedges narrower than a grid cell running along
    # beta, between grid lines; two of the four cusps sit at wedge tips the grid cuts across.
    locus = singular_locus(STRIPS)
    reference = _cusps_from_cells(STRIPS, 600)
    assert len(reference) == len(locus.cusps) == 4
    distance = np.abs(wrapped(reference[:, None] - locus.cusp_configurations[None])).max(axis=-1)
    assert distance.min(axis=1).max() < 1e-9
    for curve, configuration in zip(locus.curves, locus.configuration_curves, strict=True):
        assert relative_det(STRIPS, configuration).max() < 1e-11
        assert np.hypot(*np.diff(curve, axis=0).T).max() <= 0.021 * extent(curve)


def test_two_cusps_closer_than_a_segment_are_both_found():
    locus = singular_locus(PAIR)
    reference = _cusps_from_cells(PAIR, 600)
    gaps = np.abs(wrapped(reference[:, None] - reference[None])).max(axis=-1) + 9 * np.eye(len(reference))
    assert gaps.min() < 0.01  # a pair 0.005 rad apart (a swallowtail about to form)
    assert len(locus.cusps) == len(reference) == 8
    distance = np.abs(wrapped(reference[:, None] - locus.cusp_configurations[None])).max(axis=-1)
    assert distance.min(axis=1).max() < 1e-9
