"""Benchmark: ``singular_locus`` against a naive fixed-grid contour of det J.

Run ``python benchmarks/bench_singular.py``. The naive baseline evaluates det J on a fixed
1500 x 1500 grid of [-pi, pi]^2 (``model.det_jacobian``), contours it by marching squares into
unconnected segments (linear interpolation on the cell edges), maps the points through
``model.leg_lengths`` and estimates cusps where the naive cusp scalar r_1 x grad(det J) (row 1 of J
only) changes sign along a segment. Accuracy is measured against the Newton-refined cusps. Last,
the median time per frame of a classroom drag (a2[1] from -0.12 to -0.08, a new geometry each frame).
"""

from __future__ import annotations

import dataclasses
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from kinematics import model, preset
from kinematics.singular import DetField, cusp_residual, refine_cusps, singular_locus

NAIVE_GRID = 1500
MATCH = 1e-3  # a naive cusp estimate farther than this (in d) from every refined cusp is false
# A student dragging a design parameter: a2[1] from -0.12 to -0.08, a new geometry per frame.
DRAG = np.linspace(-0.12, -0.08, 101)
DRAG_TARGET = 5e-3


def relative_det(geometry, points: np.ndarray) -> np.ndarray:
    """|det J| / |J|_F^2 (at most 1/2) at (alpha, beta) points."""
    j = model.jacobian(geometry, points[:, 0], points[:, 1])
    det = j[:, 0, 0] * j[:, 1, 1] - j[:, 0, 1] * j[:, 1, 0]
    return np.abs(det) / np.einsum("nij,nij->n", j, j)


def marching_squares(x: np.ndarray, y: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Unconnected zero-crossing segments of a grid function, shape (S, 2, 2) of (x, y) ends."""
    v00, v10 = values[:-1, :-1], values[1:, :-1]
    v11, v01 = values[1:, 1:], values[:-1, 1:]
    h, k = x[1] - x[0], y[1] - y[0]
    xi, yj = np.meshgrid(x[:-1], y[:-1], indexing="ij")
    with np.errstate(divide="ignore", invalid="ignore"):
        crossings = [  # bottom, right, top, left: (mask, x, y)
            ((v00 > 0) != (v10 > 0), xi + h * v00 / (v00 - v10), yj),
            ((v10 > 0) != (v11 > 0), xi + h, yj + k * v10 / (v10 - v11)),
            ((v01 > 0) != (v11 > 0), xi + h * v01 / (v01 - v11), yj + k),
            ((v00 > 0) != (v01 > 0), xi, yj + k * v00 / (v00 - v01)),
        ]
    mask = np.stack([c[0] for c in crossings], axis=-1)
    pts = np.stack([np.stack([c[1], c[2]], axis=-1) for c in crossings], axis=-2)
    count = mask.sum(axis=-1)
    two = count == 2
    order = np.argsort(~mask[two], axis=-1, kind="stable")[:, :2]
    segments = [np.take_along_axis(pts[two], order[:, :, None], axis=1)]
    four = count == 4
    if four.any():
        centre = (v00 + v10 + v11 + v01)[four] > 0
        same = centre == (v00[four] > 0)
        p = pts[four]
        first = np.where(same[:, None, None], p[:, [0, 1]], p[:, [3, 0]])
        second = np.where(same[:, None, None], p[:, [2, 3]], p[:, [1, 2]])
        segments += [first, second]
    return np.concatenate(segments)


def naive(geometry) -> dict[str, np.ndarray]:
    axis = np.linspace(-np.pi, np.pi, NAIVE_GRID)
    a, b = np.meshgrid(axis, axis, indexing="ij")
    values = model.det_jacobian(geometry, a, b)
    segments = marching_squares(axis, axis, values)
    ends = segments.reshape(-1, 2)
    d1, d2 = model.leg_lengths(geometry, ends[:, 0], ends[:, 1])
    # The naive cusp scalar: row 1 of J crossed with grad det J (finite differences).
    step = 1e-6
    j = model.jacobian(geometry, ends[:, 0], ends[:, 1])
    grad_a = (model.det_jacobian(geometry, ends[:, 0] + step, ends[:, 1])
              - model.det_jacobian(geometry, ends[:, 0] - step, ends[:, 1])) / (2 * step)
    grad_b = (model.det_jacobian(geometry, ends[:, 0], ends[:, 1] + step)
              - model.det_jacobian(geometry, ends[:, 0], ends[:, 1] - step)) / (2 * step)
    scalar = (j[:, 0, 0] * grad_b - j[:, 0, 1] * grad_a).reshape(-1, 2)
    change = np.flatnonzero(np.sign(scalar[:, 0]) != np.sign(scalar[:, 1]))
    w = scalar[change, 0] / (scalar[change, 0] - scalar[change, 1])
    seg = segments[change]
    estimate = seg[:, 0] + w[:, None] * (seg[:, 1] - seg[:, 0])
    e1, e2 = model.leg_lengths(geometry, estimate[:, 0], estimate[:, 1])
    images = np.stack([e1, e2], axis=-1)
    keep: list[int] = []
    for k, point in enumerate(images):  # adjacent segments report the same sign change: merge them
        if all(np.hypot(*(point - images[u])) > MATCH for u in keep):
            keep.append(k)
    return {"points": ends, "image": np.stack([d1, d2], axis=-1), "cusps": images[keep],
            "cusp_configurations": estimate[keep]}


def timed(function, repeat: int) -> tuple[float, object]:
    times, result = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return statistics.median(times), result


def drag_median(geometry) -> float:
    """Median time of ``singular_locus`` per frame of the a2[1] drag (each frame a new geometry)."""
    times = []
    for y in DRAG:
        frame = dataclasses.replace(geometry, a2=(geometry.a2[0], float(y), geometry.a2[2]))
        start = time.perf_counter()
        singular_locus(frame)
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    geometry = preset("paper-default")
    singular_locus(geometry)  # warm up caches (trig forms)
    fast_time, locus = timed(lambda: singular_locus(geometry), 31)
    drag_time = drag_median(geometry)
    naive_time, base = timed(lambda: naive(geometry), 3)
    # Reference cusps, independent of singular_locus: Newton on the cusp system from the naive
    # estimates, keeping those that converge nearby (the false estimates do not).
    det = DetField(geometry)
    seeds = base["cusp_configurations"]
    polished, converged = refine_cusps(det, seeds)
    near = converged & (np.abs(polished - seeds).max(axis=1) < 1e-2)
    refined = det.lengths(polished[near, 0], polished[near, 1])
    points = np.vstack(locus.configuration_curves)

    def cusp_errors(estimates: np.ndarray) -> tuple[float, int, int]:
        if not len(estimates):
            return float("nan"), 0, 0
        distance = np.hypot(*(estimates[:, None, :] - refined[None, :, :]).transpose(2, 0, 1))
        matched = distance.min(axis=1) <= MATCH
        found = len(set(np.argmin(distance[matched], axis=1).tolist())) if matched.any() else 0
        worst = float(distance.min(axis=0).max())
        return worst, found, int((~matched).sum())

    fast_cusp = cusp_errors(refined)
    naive_cusp = cusp_errors(base["cusps"])
    rows = [
        ("median time [ms]", f"{fast_time * 1e3:.1f}", f"{naive_time * 1e3:.1f}"),
        ("curve points", f"{len(points)}", f"{len(base['points'])}"),
        ("max |det J|/|J|_F^2 on curve points", f"{relative_det(geometry, points).max():.1e}",
         f"{relative_det(geometry, base['points']).max():.1e}"),
        (f"cusps found / {len(refined)} (reference)", f"{fast_cusp[1]}", f"{naive_cusp[1]}"),
        ("false cusps (leg at extreme length)", f"{fast_cusp[2]}", f"{naive_cusp[2]}"),
        ("max distance refined cusp -> estimate", f"{fast_cusp[0]:.1e}", f"{naive_cusp[0]:.1e}"),
        ("cusp system residual (true cusps)",
         f"{cusp_residual(geometry, locus.cusp_configurations).max():.1e}",
         f"{np.sort(cusp_residual(geometry, seeds))[:len(refined)].max():.1e}"),
    ]
    width = max(len(r[0]) for r in rows)
    print(f"singular locus of paper-default: singular_locus vs naive {NAIVE_GRID}x{NAIVE_GRID} contour")
    print(f"{'':{width}}  {'singular_locus':>16}  {'naive grid':>12}")
    for name, fast, slow in rows:
        print(f"{name:{width}}  {fast:>16}  {slow:>12}")
    print(f"speed-up: {naive_time / fast_time:.0f}x (target: singular_locus <= 100 ms: "
          f"{'met' if fast_time <= 0.1 else 'NOT met'})")
    verdict = "met" if drag_time <= DRAG_TARGET else "NOT met"
    print(f"a2[1] drag {DRAG[0]:g} .. {DRAG[-1]:g} ({len(DRAG)} geometries): median {drag_time * 1e3:.1f} ms "
          f"per frame (target on a quiet machine <= {DRAG_TARGET * 1e3:.0f} ms: {verdict}; "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)")


if __name__ == "__main__":
    main()
