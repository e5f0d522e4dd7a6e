"""Benchmark of the p7 / p8 / region views against naive baselines, in one run.

    python benchmarks/bench_views.py [--quick]

Each line: the median wall time of our function, of a naive baseline doing the same job in the same
run, and the ratio baseline / ours (> 1: ours is faster). CPU medians are printed too: on a loaded
machine they are the steadier number.

* constraint_curves: ``kinematics.curves`` (both curves, intersections from ``solve``), and the
  curves alone (at the default spacing and at the app's, ``app.views.CURVE_SPACING``), vs. a
  1000 x 1000 grid evaluation of e1, e2 with linear interpolation of the sign changes (unconnected
  points, about 1e-3 rad apart; no intersections).
* polynomial_graph: ``kinematics.graph`` vs. ``numpy.polyval`` on 721 samples of tan(alpha/2)
  times cos^8 plus ``numpy.roots`` (no multiplicities), at a regular point and at a fold.
* real_count_map 300 x 300: ``kinematics.regions`` vs. a Python loop of ``solve`` over a 30 x 30
  subsample, extrapolated to 90 000 points.
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.views import CURVE_SPACING
from kinematics import curves as curves_module
from kinematics import leg_lengths, model, preset, solve
from kinematics.curves import constraint_curve_polylines, constraint_curves
from kinematics.graph import polynomial_graph
from kinematics.regions import real_count_map

DEFAULT = preset("paper-default")
MAP_RANGE = ((0.15, 0.45), (0.1, 0.45))


def measure(fn: Callable[[], object], repeat: int) -> tuple[float, float]:
    """(median wall seconds, median CPU seconds) over ``repeat`` calls, after one warm-up call."""
    fn()
    wall, cpu = [], []
    for _ in range(repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        fn()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return statistics.median(wall), statistics.median(cpu)


def naive_contour(d1: float, d2: float, n: int = 1000) -> list[np.ndarray]:
    """Points of e_i = 0 on an n x n grid: sign changes along rows and columns, interpolated."""
    angles = np.linspace(-np.pi, np.pi, n)
    basis = np.stack([np.ones(n), np.cos(angles), np.sin(angles)], axis=-1)
    out = []
    for leg, d in ((0, d1), (1, d2)):
        form = model.trig_forms(DEFAULT)[leg].copy()
        form[0, 0] -= d * d
        values = basis @ form @ basis.T  # [i, j] = e(alpha_i, beta_j)
        points = []
        for axis in (0, 1):
            a, b = (values[:-1], values[1:]) if axis == 0 else (values[:, :-1], values[:, 1:])
            i, j = np.nonzero(np.sign(a) != np.sign(b))
            t = a[i, j] / (a[i, j] - b[i, j])
            step = angles[1] - angles[0]
            alpha = angles[i] + (t * step if axis == 0 else 0.0)
            beta = angles[j] + (t * step if axis == 1 else 0.0)
            points.append(np.stack([alpha, beta], axis=-1))
        out.append(np.concatenate(points))
    return out


def naive_graph(d1: float, d2: float, samples: int = 721) -> tuple[np.ndarray, np.ndarray]:
    k = model.characteristic_coefficients(DEFAULT, d1, d2)
    alpha = np.linspace(-np.pi, np.pi, samples)
    values = np.polyval(k[::-1], np.tan(alpha / 2)) * np.cos(alpha / 2) ** 8
    roots = np.roots(k[::-1])
    real = roots[np.abs(roots.imag) < 1e-9].real
    return values, 2 * np.arctan(real)


def naive_map(n: int, stride: int) -> tuple[float, float]:
    """Wall and CPU seconds of a solve loop over every ``stride``-th grid point, extrapolated to n x n."""
    d1 = np.linspace(*MAP_RANGE[0], n)[::stride]
    d2 = np.linspace(*MAP_RANGE[1], n)[::stride]
    w0, c0 = time.perf_counter(), time.process_time()
    for b in d2:
        for a in d1:
            solve(DEFAULT, a, b).real_count  # noqa: B018
    factor = n * n / (len(d1) * len(d2))
    return (time.perf_counter() - w0) * factor, (time.process_time() - c0) * factor


def row(name: str, ours: tuple[float, float], base: tuple[float, float], base_name: str) -> None:
    print(f"{name:<34} {ours[0] * 1e3:>10.2f} {ours[1] * 1e3:>9.2f}   {base_name:<30} "
          f"{base[0] * 1e3:>10.2f} {base[1] * 1e3:>9.2f} {base[0] / ours[0]:>8.3g}x")


def main() -> None:
    quick = "--quick" in sys.argv
    repeat = 5 if quick else 30
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; medians of {repeat} runs")
    print(f"{'ours':<34} {'wall ms':>10} {'cpu ms':>9}   {'baseline':<30} {'wall ms':>10} {'cpu ms':>9}"
          f" {'ratio':>9}")
    fig2 = (0.314, 0.242)
    iso = tuple(float(d) for d in leg_lengths(preset("paper-aligned-0"), 0.3, -np.pi / 2))
    contour = measure(lambda: naive_contour(*fig2), max(3, repeat // 3))
    # The polylines of each curve are remembered per (geometry, d, leg): clear that cache before
    # every call so these rows measure the computation, not a lookup.
    def cold(fn: Callable[[], object]) -> Callable[[], object]:
        return lambda: (curves_module._polylines.cache_clear(), fn())

    row("constraint_curves (Fig. 2)", measure(cold(lambda: constraint_curves(DEFAULT, *fig2)), repeat),
        contour, "1000^2 grid contour")
    both = cold(lambda: (constraint_curve_polylines(DEFAULT, fig2[0], 0),
                         constraint_curve_polylines(DEFAULT, fig2[1], 1)))
    row("  curves only (2 polylines)", measure(both, repeat), contour, "1000^2 grid contour")
    both_app = cold(lambda: (constraint_curve_polylines(DEFAULT, fig2[0], 0, CURVE_SPACING),
                             constraint_curve_polylines(DEFAULT, fig2[1], 1, CURVE_SPACING)))
    row(f"  curves only, spacing {CURVE_SPACING} (app)", measure(both_app, repeat), contour,
        "1000^2 grid contour")
    given = solve(DEFAULT, *fig2)
    row("  solution given (as the app)", measure(cold(lambda: constraint_curves(DEFAULT, *fig2, given)),
                                                 repeat), contour, "1000^2 grid contour")
    aligned = preset("paper-aligned-0")
    row("constraint_curves (Fig. 6d, self-m.)",
        measure(cold(lambda: constraint_curves(aligned, *iso)), repeat), contour, "1000^2 grid contour")
    graph_base = measure(lambda: naive_graph(*fig2), repeat)
    row("polynomial_graph (Fig. 2)", measure(lambda: polynomial_graph(DEFAULT, *fig2), repeat),
        graph_base, "polyval 721 + numpy.roots")
    fold = tuple(float(d) for d in leg_lengths(DEFAULT, -1.489627944467053, 2.8370332841887844))
    fold_base = measure(lambda: naive_graph(*fold), repeat)
    row("polynomial_graph (fold: + solve)", measure(lambda: polynomial_graph(DEFAULT, *fold), repeat),
        fold_base, "polyval 721 + numpy.roots")
    given = solve(DEFAULT, *fold)
    row("  fold, solution given (as the app)",
        measure(lambda: polynomial_graph(DEFAULT, *fold, solution=given), repeat), fold_base,
        "polyval 721 + numpy.roots")
    n = 300
    ours = measure(lambda: real_count_map(DEFAULT, *MAP_RANGE, n), 1 if quick else 3)
    row(f"real_count_map {n}x{n}", ours, naive_map(n, 10), "solve loop 30x30, x100")


if __name__ == "__main__":
    main()
