"""Forward-kinematics benchmark: the naive per-point loop against ``solve`` and ``solve_batch``.

Run ``python benchmarks/bench_forward.py`` (``--quick`` for a shorter run, ``--no-memory`` to skip
the 1,000,000-point memory measurement). Everything is timed in this one run, on preset
"paper-default", in rounds that take turns (naive, batch, single solves), so that every figure sees
the machine in the same state: the table gives the median over the rounds and, in parentheses,
the best round; wall-clock (``time.perf_counter``) and process CPU time, since a shared machine's
load changes both by up to 2x within seconds.

* naive: per point, in a Python loop, k0..k8 (``model.characteristic_coefficients``),
  ``numpy.roots``, then t_beta from the Bezout linear equation for each root (vectorized over the
  point's roots). No polishing, no classification. Timed on a subsample of the grid.
* single: ``solve(geometry, d1, d2)``, polishing and classification included.
* batch: ``solve_batch`` on a 200 x 200 grid of (d1, d2) in [0.2, 0.4] x [0.15, 0.35].
* memory: ``solve_batch`` on 1000 x 1000 points in a subprocess: peak traced allocations
  (tracemalloc) and peak resident set size.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from kinematics import forward, model, preset, solve, solve_batch

GEOMETRY = preset("paper-default")
D1_RANGE, D2_RANGE = (0.2, 0.4), (0.15, 0.35)


def grid(n: int) -> tuple[np.ndarray, np.ndarray]:
    d1, d2 = np.meshgrid(np.linspace(*D1_RANGE, n), np.linspace(*D2_RANGE, n))
    return d1.ravel(), d2.ravel()


def naive_point(d1: float, d2: float) -> tuple[np.ndarray, np.ndarray]:
    """Roots of Eq. (3) by numpy.roots, beta by back-substitution: the straightforward loop body."""
    forms = model.trig_forms(GEOMETRY)
    k = model.characteristic_coefficients(GEOMETRY, d1, d2)
    alpha = 2 * np.arctan(np.roots(k[::-1]))
    p = forward.quadratics_in_beta(forms[0], d1, alpha)
    q = forward.quadratics_in_beta(forms[1], d2, alpha)
    x, y, _ = forward.bezout_rows(p, q)
    return alpha, forward.angle_from_homogeneous(x, y)


def _naive_round(points: list[tuple[float, float]]) -> tuple[float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    for d1, d2 in points:
        naive_point(d1, d2)
    return (time.perf_counter() - wall) / len(points), (time.process_time() - cpu) / len(points)


def _single_round(points: list[tuple[float, float]]) -> tuple[float, float, float]:
    walls, cpus = [], []
    for point in points:
        wall, cpu = time.perf_counter(), time.process_time()
        solve(GEOMETRY, *point)
        cpus.append(time.process_time() - cpu)
        walls.append(time.perf_counter() - wall)
    walls.sort()
    return statistics.median(walls), statistics.median(cpus), walls[int(0.95 * (len(walls) - 1))]


def _batch_round(d1: np.ndarray, d2: np.ndarray) -> tuple[float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    solve_batch(GEOMETRY, d1, d2)
    return time.perf_counter() - wall, time.process_time() - cpu


def bench(rounds: int, naive_points: int, single_calls: int) -> dict[str, list[tuple[float, ...]]]:
    """Rounds of every measurement in turn, so that all see the machine in the same state."""
    d1, d2 = grid(200)
    rng = np.random.default_rng(0)
    pick = rng.choice(d1.size, naive_points * rounds, replace=False)
    naive = list(zip(d1[pick].tolist(), d2[pick].tolist(), strict=True))
    random_points = list(zip(rng.uniform(*D1_RANGE, 300).tolist(), rng.uniform(*D2_RANGE, 300).tolist(),
                             strict=True))
    fig2 = [(0.314, 0.242)] * single_calls
    # Warm-up: the first thousand calls after other work run slower.
    _naive_round(naive[:50])
    _single_round(random_points * 3)
    solve_batch(GEOMETRY, d1[:2000], d2[:2000])
    out: dict[str, list[tuple[float, ...]]] = {"naive": [], "batch": [], "fig2": [], "random": []}
    for r in range(rounds):
        out["naive"].append(_naive_round(naive[r * naive_points : (r + 1) * naive_points]))
        out["batch"].append(_batch_round(d1, d2))
        out["fig2"].append(_single_round(fig2))
        out["random"].append(_single_round(random_points))
    return out


def batch_details() -> dict[str, float]:
    d1, d2 = grid(200)
    batch = solve_batch(GEOMETRY, d1, d2)
    result = {"points": d1.size, "max_residual": float(batch.residual[~batch.self_motion].max())}
    stats = forward.batch_solutions(GEOMETRY, d1, d2, 1e-10)["stats"]
    result.update({f"rows_{key}": value for key, value in stats.items()})
    return result


_MEMORY_SCRIPT = """
import json, resource, sys, time, tracemalloc
sys.path.insert(0, {root!r})
import numpy as np
from kinematics import preset, solve_batch
d1, d2 = np.meshgrid(np.linspace(0.2, 0.4, 1000), np.linspace(0.15, 0.35, 1000))
d1, d2 = d1.ravel(), d2.ravel()
geometry = preset("paper-default")
solve_batch(geometry, d1[:100], d2[:100])
tracemalloc.start()
start = time.perf_counter()
batch = solve_batch(geometry, d1, d2)
seconds = time.perf_counter() - start
current, peak = tracemalloc.get_traced_memory()
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
print(json.dumps({{"points": d1.size, "seconds": seconds, "traced_peak": peak, "max_rss": rss,
                  "max_residual": float(batch.residual[~batch.self_motion].max())}}))
"""


def bench_memory() -> dict[str, float]:
    root = str(Path(__file__).resolve().parents[1])
    out = subprocess.run([sys.executable, "-c", _MEMORY_SCRIPT.format(root=root)], check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer rounds")
    parser.add_argument("--no-memory", action="store_true", help="skip the 1M-point memory run")
    args = parser.parse_args()
    rounds, naive_points, single_calls = (2, 300, 500) if args.quick else (7, 300, 1000)

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"numpy {np.__version__}, {os.cpu_count()} cores, load average {load:.2f} at start")
    runs = bench(rounds, naive_points, single_calls)
    details = batch_details()
    memory = None if args.no_memory else bench_memory()

    def median(key: str, which: int) -> float:
        return statistics.median(run[which] for run in runs[key])

    def best(key: str, which: int) -> float:
        return min(run[which] for run in runs[key])

    points = details["points"]
    rows = []
    for label, which in (("wall", 0), ("CPU", 1)):
        naive = median("naive", which)
        rows += [
            (f"per point, batch 200x200 ({label}, us)", naive * 1e6, median("batch", which) / points * 1e6,
             best("naive", which) * 1e6, best("batch", which) / points * 1e6),
            (f"single solve, fig. 2 point ({label}, us)", naive * 1e6, median("fig2", which) * 1e6,
             best("naive", which) * 1e6, best("fig2", which) * 1e6),
            (f"single solve, random pts ({label}, us)", naive * 1e6, median("random", which) * 1e6,
             best("naive", which) * 1e6, best("random", which) * 1e6),
        ]
    throughput = points / median("batch", 0)
    print(f"\n{'median of the rounds (best round)':42s} {'naive':>14s} {'ours':>14s} {'ratio':>7s}")
    for name, naive, ours, naive_best, ours_best in rows:
        print(f"{name:42s} {naive:6.1f} ({naive_best:5.1f}) {ours:6.1f} ({ours_best:5.1f}) "
              f"{naive / ours:6.1f}x")
    print(f"{'throughput, batch 200x200 (wall, points/s)':42s} {1 / median('naive', 0):14,.0f} "
          f"{throughput:14,.0f} {throughput * median('naive', 0):6.1f}x")
    print(f"{'single solve, p95 per call (wall, us)':42s} fig. 2 point {median('fig2', 2) * 1e6:6.1f}, "
          f"random points {median('random', 2) * 1e6:6.1f} (median of the rounds' p95)")
    print(f"\n{rounds} rounds, each: naive loop on {naive_points} grid points, one solve_batch of "
          f"{points} points, {single_calls} solves of the fig. 2 point (per-call median), 300 solves of "
          "random points (per-call median); after a warm-up")
    print(f"batch: max residual {details['max_residual']:.2e}; rows solved warm "
          f"{details['rows_warm']}, certified {details['rows_certified']}, rescued "
          f"{details['rows_rescued']}, cold (eigenvalues) {details['rows_cold']}, polished "
          f"{details['rows_polished']}")
    if memory is not None:
        print(f"memory, solve_batch on {memory['points']:,} points: traced peak "
              f"{memory['traced_peak'] / 2**20:.0f} MiB, max RSS {memory['max_rss'] / 2**20:.0f} MiB "
              f"(limit 1024 MiB); {memory['points'] / memory['seconds']:,.0f} points/s under "
              f"tracemalloc; max residual {memory['max_residual']:.2e}")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"load average {load:.2f} at end")


if __name__ == "__main__":
    main()
