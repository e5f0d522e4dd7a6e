"""Root tracking: labels follow solutions continuously (paper section 3, panels p4/p5; section 4)."""

from __future__ import annotations

from itertools import pairwise

import numpy as np
import pytest

from kinematics import preset, solve, tracking
from kinematics.model import det_jacobian
from kinematics.tracking import (
    COLOURS,
    TrackedSample,
    Tracker,
    distances,
    first_labels,
    kernel_direction,
    match_cluster,
    track,
)

GEOMETRY = preset("paper-default")
START = np.array([0.314, 0.242])  # the magenta square of Fig. 2
FIG3_END = np.array([0.284, 0.198])  # the rounded end of the red trajectory (Fig. 3)
CUSP = np.array([0.315911, 0.287575])  # the end of the green trajectory (Fig. 4)


def _x(sample: TrackedSample) -> np.ndarray:
    return np.array([sample.alpha, sample.beta])


def _matching(sample: TrackedSample) -> tuple[np.ndarray, float]:
    """For each label, the index of the nearest of solve's solutions, and the worst such distance."""
    reference = solve(sample.geometry, *sample.d)
    table = distances(_x(sample)[:, :, None], np.array([reference.alpha, reference.beta])[:, None, :])
    return table.argmin(axis=1), float(table.min(axis=1).max())


def _real_count(d: np.ndarray) -> int:
    return solve(GEOMETRY, float(d[0]), float(d[1])).real_count


def _segment(a: np.ndarray, b: np.ndarray, n: int) -> list[np.ndarray]:
    return [a + s * (b - a) for s in np.linspace(0.0, 1.0, n)]


def _first(geometry, d):
    reference = solve(geometry, *d)
    order = first_labels(reference.alpha, reference.beta)
    return reference.alpha[order], reference.beta[order], reference.real[order]


def test_labels_start_with_the_first_colouring_rule_and_name_the_paper_colours() -> None:
    first = Tracker(GEOMETRY).update(*START)
    alpha, beta, real = _first(GEOMETRY, START)
    assert len(COLOURS) == 8 and COLOURS[0] == "red" and COLOURS[-1] == "white"
    np.testing.assert_allclose(first.alpha, alpha, rtol=0, atol=1e-14)
    np.testing.assert_allclose(first.beta, beta, rtol=0, atol=1e-14)
    np.testing.assert_array_equal(first.real, real)
    assert first.real[:4].all() and not first.real[4:].any()  # reals take the palette's start
    assert first.solves == 1 and first.real.sum() == 4


def test_smooth_path_labels_are_a_permutation_of_solve_and_move_continuously() -> None:
    # A regular region: the real count stays 4 and every solution stays far from the others.
    path = _segment(START, np.array([0.335, 0.262]), 80)
    samples = track(GEOMETRY, path)
    assert {_real_count(d) for d in path} == {4}
    jumps, separations = [], []
    for previous, sample in pairwise(samples):
        match, worst = _matching(sample)
        assert sorted(match) == list(range(8)), "labels are a permutation of the solutions"
        assert worst < 1e-10, "each label is one of solve's solutions"
        reference = solve(GEOMETRY, *sample.d)
        np.testing.assert_array_equal(sample.real, reference.real[match])
        np.testing.assert_array_equal(sample.multiplicity, np.ones(8))
        assert sample.residual.max() < 1e-12
        jumps.append(distances(_x(previous), _x(sample)).max())
        table = distances(_x(sample)[:, :, None], _x(sample)[:, None, :])
        separations.append(table[~np.eye(8, dtype=bool)].min())
    assert min(separations) > 0.05
    assert max(jumps) < 0.02 < 0.25 * min(separations)


def test_small_updates_take_the_fast_path() -> None:
    tracker = Tracker(GEOMETRY)
    tracker.update(*START)
    for i in range(1, 200):
        sample = tracker.update(START[0] + 1e-5 * i, START[1] + 5e-6 * i)
        assert (sample.steps, sample.solves, sample.uncertain) == (1, 0, False)
    assert sample.residual.max() < 1e-12
    assert _matching(sample)[1] < 1e-10


@pytest.mark.parametrize(("a", "b"), [
    (START, np.array([0.275, 0.1848])),  # the Fig. 3 trajectory, on across the fold
    (np.array([0.3175, 0.2885]), np.array([0.314, 0.287])),  # through the cusp's wedge, 2e-4 from it
    (np.array([0.30, 0.26]), np.array([0.33, 0.30])),  # into and out of the wedge
])
def test_one_large_jump_labels_like_dense_tracking(a: np.ndarray, b: np.ndarray) -> None:
    dense = track(GEOMETRY, _segment(a, b, 300))
    counts = {int(s.real.sum()) for s in dense}
    assert len(counts) > 1, "the segment crosses singular curves"
    tracker = Tracker(GEOMETRY)
    tracker.update(*a)
    jump = tracker.update(*b)
    assert jump.steps > 1 and not jump.uncertain
    assert distances(_x(jump), _x(dense[-1])).max() < 1e-10
    np.testing.assert_array_equal(jump.real, dense[-1].real)
    assert sorted(_matching(jump)[0]) == list(range(8))


def test_retracing_a_path_across_singular_curves_restores_the_labels() -> None:
    a, b = np.array([0.30, 0.26]), np.array([0.33, 0.30])
    samples = track(GEOMETRY, _segment(a, b, 120) + _segment(b, a, 37))
    assert len({int(s.real.sum()) for s in samples}) > 1
    assert distances(_x(samples[0]), _x(samples[-1])).max() < 1e-10


def _fig3_crossing() -> float:
    """The parameter s of START + s (FIG3_END - START) where the real count drops from 4 to 2."""
    at = lambda s: START + s * (FIG3_END - START)  # noqa: E731
    low, high = 1.0, 1.1
    assert _real_count(at(low)) == 4 and _real_count(at(high)) == 2
    while high - low > 1e-13:
        middle = (low + high) / 2
        low, high = (middle, high) if _real_count(at(middle)) == 4 else (low, middle)
    return low


def test_fig3_two_real_solutions_coalesce_at_the_end_and_turn_into_a_conjugate_pair() -> None:
    crossing = _fig3_crossing()
    assert 1.0 < crossing < 1.02, "the singularity lies just past the rounded endpoint"
    near = [crossing - 10.0**-k for k in range(3, 9)]
    params = [*np.linspace(0.0, 1.0, 101), *near]
    samples = track(GEOMETRY, [START + s * (FIG3_END - START) for s in params])
    end = _x(samples[-1])
    table = distances(end[:, :, None], end[:, None, :])
    np.fill_diagonal(table, np.inf)
    i, j = np.unravel_index(table.argmin(), table.shape)
    gap = np.array([distances(_x(s)[:, i], _x(s)[:, j]) for s in samples])
    assert gap[0] > 1.0 and gap[-1] < 1e-3, "the two labels approach each other"
    assert np.all(np.diff(gap[-20:]) < 0)
    # sqrt behaviour of a fold: the gap shrinks by sqrt(10) per decade of distance to the crossing
    np.testing.assert_allclose(gap[-len(near):-1] / gap[-len(near) + 1:], np.sqrt(10), rtol=0.02)
    assert all(s.real[i] and s.real[j] for s in samples)
    others = np.delete(np.delete(table, [i, j], axis=0), [i, j], axis=1)
    assert others.min() > 0.5
    # Past the fold: the same two labels are a conjugate pair.
    tracker = Tracker(GEOMETRY)
    for s in [0.0, 0.5, 1.0, crossing - 1e-6]:
        before = tracker.update(*(START + s * (FIG3_END - START)))
    after = tracker.update(*(START + (crossing + 1e-6) * (FIG3_END - START)))
    assert not after.real[i] and not after.real[j] and after.real.sum() == 2
    assert abs(after.alpha[i] - np.conj(after.alpha[j])) < 1e-9
    # The pairing through the fold is a fixed rule: going back restores each label's solution.
    back = tracker.update(*(START + (crossing - 1e-6) * (FIG3_END - START)))
    assert back.real[i] and back.real[j]
    assert distances(_x(back)[:, i], _x(before)[:, i]) < 1e-9
    assert distances(_x(back)[:, j], _x(before)[:, j]) < 1e-9


def test_match_cluster_rule() -> None:
    along_alpha = np.array([1.0, 0.0], dtype=complex)
    real_pair = np.array([[0.1, -0.1], [0.5, 0.5]], dtype=complex)
    conjugate_pair = np.array([[0.05j, -0.05j], [0.5 + 0.01j, 0.5 - 0.01j]])
    match = lambda before, after: match_cluster(before, after, along_alpha)  # noqa: E731
    assert match(real_pair, conjugate_pair) == [0, 1]  # larger projection -> Im(projection) > 0
    assert match(real_pair, conjugate_pair[:, ::-1]) == [1, 0]
    assert match(conjugate_pair, real_pair) == [0, 1]  # and back
    assert match(real_pair, real_pair[:, ::-1] * 0.5) == [1, 0]  # touching reals keep order
    # alpha wraps: 3.1 and -3.1 are 0.08 apart, -3.1 being the larger angle across pi
    wrapped = np.array([[3.1, -3.1], [0.0, 0.0]], dtype=complex)
    assert match(wrapped, np.array([[np.pi - 0.02j, np.pi + 0.02j], [0.0, 0.0]])) == [0, 1]
    # the rank is along the direction, not along alpha: here beta decides, reversed
    diagonal = np.array([0.1, -1.0], dtype=complex) / np.hypot(0.1, 1.0)
    sideways = np.array([[0.1, -0.1], [-0.2, 0.2]], dtype=complex)
    assert match_cluster(sideways, conjugate_pair, diagonal) == [1, 0]
    # members that coincide: the ranks held from before break the tie
    together = np.array([[0.3, 0.3], [0.5, 0.5]], dtype=complex)
    assert match_cluster(together, conjugate_pair, along_alpha, held=[1, 0]) == [0, 1]
    assert match_cluster(together, conjugate_pair, along_alpha, held=[0, 1]) == [1, 0]
    # permuting the members permutes the answer: the rule does not look at their order
    for perm in ([0, 1], [1, 0]):
        for after in (conjugate_pair, conjugate_pair[:, ::-1]):
            base = match_cluster(real_pair, after, diagonal)
            assert match_cluster(real_pair[:, perm], after, diagonal) == [base[k] for k in perm]


def test_fold_direction_points_to_positive_det_and_pairs_it_with_positive_imaginary_part() -> None:
    crossing = _fig3_crossing()
    at = lambda s: START + s * (FIG3_END - START)  # noqa: E731
    tracker = Tracker(GEOMETRY)
    for s in [0.0, 0.5, 1.0, crossing - 1e-6]:
        before = tracker.update(*at(s))
    after = tracker.update(*at(crossing + 1e-6))
    pair = np.flatnonzero(before.real & ~after.real)
    assert len(pair) == 2
    centre = _x(before)[:, pair].mean(axis=1, keepdims=True)
    v = kernel_direction(GEOMETRY, centre, 2)
    assert np.abs(v.imag).max() < 1e-12 and abs(np.linalg.norm(v) - 1) < 1e-12
    along = v.real @ (_x(before)[:, pair] - centre).real  # the real side: projections on v
    plus, minus = pair[np.argsort(along)[::-1]]
    assert det_jacobian(GEOMETRY, before.alpha[plus].real, before.beta[plus].real) > 0
    assert det_jacobian(GEOMETRY, before.alpha[minus].real, before.beta[minus].real) < 0
    # the complex side: the det J > 0 member takes Im(v . offset) > 0
    assert (v.real @ (_x(after)[:, plus] - centre[:, 0])).imag > 0
    assert (v.real @ (_x(after)[:, minus] - centre[:, 0])).imag < 0


def _label_map(order: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """For labels started as solve's solutions ``order`` (label k = solution order[k]), the label
    each one has when started as ``reference``."""
    inverse = np.empty(8, dtype=int)
    inverse[reference] = np.arange(8)
    return inverse[order]


def _first_orders() -> list:
    rng = np.random.default_rng(7)
    shuffles = [rng.permutation(8) for _ in range(2)]
    return [
        lambda alpha, beta: np.arange(8),  # solve's order: the labelling before first_labels
        lambda alpha, beta: first_labels(alpha, beta)[::-1],
        *[lambda alpha, beta, p=p: first_labels(alpha, beta)[p] for p in shuffles],
    ]


def _assert_label_order_independent(monkeypatch: pytest.MonkeyPatch, run) -> None:
    """``run()`` (a list of samples) gives the same branches whatever labels the start gives."""
    reference = run()
    start = solve(GEOMETRY, *reference[0].d)
    first = first_labels(start.alpha, start.beta)
    for order_of in _first_orders():
        with monkeypatch.context() as patch:
            patch.setattr(tracking, "first_labels", order_of)
            samples = run()
        relabel = _label_map(order_of(start.alpha, start.beta), first)
        assert sorted(relabel) == list(range(8))
        for sample, expected in zip(samples, reference, strict=True):
            assert distances(_x(sample), _x(expected)[:, relabel]).max() < 1e-9
            np.testing.assert_array_equal(sample.real, expected.real[relabel])


def test_branches_do_not_depend_on_the_first_labels_through_the_fig3_fold(monkeypatch) -> None:
    crossing = _fig3_crossing()
    at = lambda s: START + s * (FIG3_END - START)  # noqa: E731

    def retrace():  # the crossing of the Fig. 3 test, forward and back
        tracker = Tracker(GEOMETRY)
        return [tracker.update(*at(s)) for s in [0.0, 0.5, 1.0, crossing - 1e-6, crossing + 1e-6,
                                                 crossing - 1e-6, crossing + 1e-3, 0.9]]

    def dense():  # across the fold and back, densely
        far = np.array([0.275, 0.1848])
        return track(GEOMETRY, _segment(START, far, 120) + _segment(far, START, 37))

    _assert_label_order_independent(monkeypatch, retrace)
    _assert_label_order_independent(monkeypatch, dense)
    samples = dense()
    assert distances(_x(samples[0]), _x(samples[-1])).max() < 1e-10


def test_stopping_on_the_fold_composes_to_the_same_crossing() -> None:
    crossing = _fig3_crossing()
    at = lambda s: START + s * (FIG3_END - START)  # noqa: E731
    for side in (1e-6, -1e-6):
        direct, stopping = Tracker(GEOMETRY), Tracker(GEOMETRY)
        for s in [0.0, 1.0, crossing - 1e-6]:
            direct.update(*at(s))
            before = stopping.update(*at(s))
        on = stopping.update(*at(crossing))
        pair = np.flatnonzero(on.multiplicity == 2)
        assert len(pair) == 2 and distances(_x(on)[:, pair[0]], _x(on)[:, pair[1]]) == 0.0
        stopping.update(*at(crossing))  # staying on the fold keeps the labels' ranks
        expected, got = direct.update(*at(crossing + side)), stopping.update(*at(crossing + side))
        assert distances(_x(got), _x(expected)).max() < 1e-9
    stopping.update(*at(crossing + 1e-6))
    stopping.update(*at(crossing))
    back = stopping.update(*at(crossing - 1e-6))
    assert distances(_x(back), _x(before)).max() < 1e-9


def _cusp_loop() -> list[np.ndarray]:
    radius = 5e-3  # near the cusp, yet the loop resolves it (crossings > 1e-3 apart in angle)
    scan = np.linspace(0.0, 2 * np.pi, 144, endpoint=False)
    counts = np.array([_real_count(CUSP + radius * np.array([np.cos(t), np.sin(t)])) for t in scan])
    assert set(counts) == {4, 6}
    inside = scan[counts == 6]  # the cusp's wedge: more real solutions
    assert np.ptp(inside) < np.pi, "one wedge"
    theta = inside.mean() + np.linspace(0.0, 2 * np.pi, 721)
    return [CUSP + radius * np.array([np.cos(t), np.sin(t)]) for t in theta]


def test_monodromy_around_the_cusp() -> None:
    samples = track(GEOMETRY, _cusp_loop())
    assert not any(s.uncertain for s in samples)
    real_counts = np.array([s.real.sum() for s in samples])
    assert real_counts[0] == 6 and real_counts.min() == 4, "the loop crosses the singular curves"
    first, last = _x(samples[0]), _x(samples[-1])
    table = distances(last[:, :, None], first[:, None, :])
    ends_as = table.argmin(axis=1)
    assert table.min(axis=1).max() < 1e-9 and sorted(ends_as) == list(range(8))
    swapped = [k for k in range(8) if ends_as[k] != k and all(s.real[k] for s in samples)]
    assert swapped, "a real solution comes back as a different real solution"
    for k in swapped:
        assert samples[0].real[ends_as[k]]
        dets = np.array([det_jacobian(GEOMETRY, s.alpha[k].real, s.beta[k].real) for s in samples])
        assert np.all(np.sign(dets) == np.sign(dets[0])), "it never passes a singular configuration"
        assert np.abs(dets).min() > 1e-2 * np.abs(dets).max()
    # The loop does cross singular curves: there other labels turn from real to complex and back.
    changed = {k for k in range(8) if len({bool(s.real[k]) for s in samples}) > 1}
    assert changed and not changed & set(swapped)


def test_cusp_monodromy_does_not_depend_on_the_first_labels(monkeypatch) -> None:
    loop = _cusp_loop()
    _assert_label_order_independent(monkeypatch, lambda: track(GEOMETRY, loop))


def test_reset_labels_afresh_and_switches_geometry() -> None:
    tracker = Tracker(GEOMETRY)
    tracker.update(*START)
    tracker.update(0.33, 0.30)
    tracker.reset()
    again = tracker.update(*START)
    assert again.solves == 1
    np.testing.assert_allclose(again.alpha, _first(GEOMETRY, START)[0], rtol=0, atol=1e-14)
    other = preset("paper-aligned-0.01")
    tracker.reset(other)
    assert tracker.sample is None
    sample = tracker.update(0.24042, 0.3)
    assert sample.geometry == other
    np.testing.assert_allclose(sample.beta, _first(other, (0.24042, 0.3))[1], rtol=0, atol=1e-14)


def test_aligned_geometry_roots_at_infinity_are_carried_and_the_rest_tracked() -> None:
    # Section 4.2, Fig. 6: d1 = 0.24042, d2 from 0.3 towards the isolated singularity at 0.3245.
    geometry = preset("paper-aligned-0")
    samples = track(geometry, [(0.24042, d2) for d2 in np.linspace(0.3, 0.3245, 60)])
    for sample in samples[::5] + samples[-1:]:
        assert sample.at_infinity.sum() == 4
        reference = solve(geometry, *sample.d)
        finite = _x(sample)[:, ~sample.at_infinity]
        table = distances(finite[:, :, None], np.array([reference.alpha, reference.beta])[:, None, :])
        assert table.min(axis=1).max() < 1e-9
        assert len(set(table.argmin(axis=1))) == finite.shape[1]
        assert sample.real.sum() == 4


def test_first_colours_tell_the_papers_story():
    """Fig. 3: blue and cyan coalesce towards (0.284, 0.198); Fig. 4: red, black and white at the cusp."""
    start = np.array([0.314, 0.242])
    fold = start + 1.0103 * (np.array([0.284, 0.198]) - start)  # just short of the fold
    end = track(preset("paper-default"), [start, fold])[-1]
    gaps = np.hypot(np.abs(end.alpha[:, None] - end.alpha[None]), np.abs(end.beta[:, None] - end.beta[None]))
    gaps[np.diag_indices(8)] = np.inf
    i, j = np.unravel_index(np.argmin(gaps), gaps.shape)
    assert {COLOURS[i], COLOURS[j]} == {"blue", "cyan"}
    assert gaps[i, j] < 0.05

    cusp = track(preset("paper-default"), [start, (0.315911, 0.287575)])[-1]
    near = np.flatnonzero(np.hypot(np.abs(cusp.alpha), np.abs(cusp.beta)) < 0.05)
    assert {COLOURS[k] for k in near} == {"red", "black", "white"}


def test_a_known_solution_at_the_target_is_used_instead_of_solving_again(monkeypatch) -> None:
    # The web lab's worker has solved the point already: a new tracker (a new geometry) starts
    # from that solution, and a crossing of the fold ending at the point takes it too.
    path = [START, 0.5 * (START + FIG3_END), FIG3_END]
    known = [solve(GEOMETRY, *d) for d in path]
    plain = Tracker(GEOMETRY)
    expected = [_x(plain.update(*d)) for d in path]
    tracker = Tracker(GEOMETRY)
    calls: list[tuple[float, float]] = []
    real_solve = tracking.solve

    def counted(geometry, d1, d2):  # type: ignore[no-untyped-def]
        calls.append((d1, d2))
        return real_solve(geometry, d1, d2)

    monkeypatch.setattr(tracking, "solve", counted)
    got = [_x(tracker.update(*d, solution)) for d, solution in zip(path, known, strict=True)]
    for a, b in zip(got, expected, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)
    assert tuple(START) not in calls and tuple(FIG3_END) not in calls  # never at a known point
