"""Kinematics results -> protocol view models (what the panels draw), and the status line in words.

Nothing here solves anything: it reorders (by tracker label), rounds for the wire and words.
The bulky views (curves, samples) are built with ``model_construct``: their numbers come from numpy
arrays of known shape, and validating 4,000 points per frame would cost more than computing them
(tests validate whole frames against the models).
The bulky views (p8's curves, p7's samples, p2's singular curves) travel packed (``packed``:
int16 or float32, base64; see ``protocol.Packed``); solutions and cusps keep full precision as JSON
numbers (they are read as numbers, not only drawn).
"""

from __future__ import annotations

import binascii
import functools
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.protocol import (
    COLORS,
    CurvesView,
    GeometryModel,
    Packed,
    PackedLines,
    PointView,
    PolynomialView,
    PoseView,
    PresetView,
    SingularView,
    SolutionView,
    StatusView,
    TrailsView,
    ZeroView,
)
from kinematics import ForwardSolution, Geometry
from kinematics.curves import ConstraintCurves
from kinematics.geometry import PRESETS
from kinematics.graph import PolynomialGraph
from kinematics.singular import SingularLocus
from kinematics.tracking import IM_INFINITY, TrackedSample

CArray = NDArray[np.complex128]
DIGITS = 7
CURVE_SPACING = 0.02  # rad between samples of p8's curves: about a pixel
POLYNOMIAL_SAMPLES = 361  # p7 over [-pi, pi]: a sample per 1 degree
# Where the straight line from (0.314, 0.242) through the paper's (0.284, 0.198) crosses the singular
# curve (bisection on the real count, to 1e-16).
ORDINARY_SINGULARITY = (0.2836896037475391, 0.19754475216305736)
CUSP = (0.31591065790334627, 0.28757530485669797)  # singular_locus(paper-default), to 1e-9
ISOLATED_SINGULARITY = (0.24041630560342614, 0.32449961479175904)  # paper-aligned-0, beta = -pi/2
# Solutions closer than NEAR (radians, max-norm over complex alpha and beta) are worded as almost
# coinciding: near a cusp three roots split like the cube root of the distance, so 1e-9 from the
# exact cusp they are still 4e-3 apart. Closer than COINCIDE they coincide as far as float64 can
# tell (the solver's own merge rule is stricter still: a few ulps of d off a fold, it keeps a
# double root apart by 1e-7).
NEAR = 1e-2
COINCIDE = 1e-5
_PRESET_TITLES = {
    "paper-default": "Section 4.1: the simulator's default geometry",
    "paper-aligned-0.01": "Section 4.2: A1 on axis X, a2y = 0.01 (Fig. 5b)",
    "paper-aligned-0.001": "Section 4.2: a2y = 0.001, smaller diamonds (Fig. 5c)",
    "paper-aligned-0": "Section 4.2: A1 and A2 on axis X, isolated singularities (Fig. 5d)",
}
_ALIGNED_POINTS = (
    ("gamma-start", "Fig. 6b: start of trajectory gamma, d2 = 0.3", (0.24042, 0.3)),
    ("gamma-near", "Fig. 6c: d2 = 0.324, close to the isolated singularity", (0.24042, 0.324)),
)
#: The paper's example points per preset; the first one is where a preset starts.
PRESET_POINTS: dict[str, tuple[tuple[str, str, tuple[float, float]], ...]] = {
    "paper-default": (
        ("fig2", "Fig. 2: a regular point, 4 real and 4 complex solutions", (0.314, 0.242)),
        # The paper rounds these; the lab uses the points themselves so their status is exact.
        ("ordinary-singularity", "Fig. 3: the ordinary singularity (two solutions coalesce)",
         ORDINARY_SINGULARITY),
        ("cusp", "Fig. 4: the cusp (three solutions coalesce)", CUSP),
    ),
    "paper-aligned-0.01": _ALIGNED_POINTS,
    "paper-aligned-0.001": _ALIGNED_POINTS,
    "paper-aligned-0": (
        *_ALIGNED_POINTS,
        ("isolated-singularity", "Fig. 6d: the isolated singularity (self-motion)", ISOLATED_SINGULARITY),
    ),
}
_FOLD = {2: "twofold", 3: "threefold", 4: "fourfold", 5: "fivefold", 6: "sixfold", 7: "sevenfold",
         8: "eightfold"}
COMPLEX_NOTE = ("complex solution: the mechanism cannot be assembled here; "
                "the pose drawn uses the real parts of alpha and beta")


# ---- presets and geometry ------------------------------------------------------------------------


def preset_views() -> list[PresetView]:
    return [
        PresetView(name=name, title=_PRESET_TITLES.get(name, name), geometry=geometry_model(geometry),
                   points=[PointView(name=n, title=t, d=d) for n, t, d in PRESET_POINTS.get(name, ())])
        for name, geometry in PRESETS.items()
    ]


def preset_point(preset: str, point: str | None) -> tuple[float, float] | None:
    """The named example point (the preset's first one when ``point`` is None); None if unknown."""
    points = PRESET_POINTS.get(preset, ())
    if point is None:
        return points[0][2] if points else None
    return next((d for name, _, d in points if name == point), None)


def point_names(preset: str) -> list[str]:
    return [name for name, _, _ in PRESET_POINTS.get(preset, ())]


def geometry_model(geometry: Geometry) -> GeometryModel:
    return GeometryModel(r=geometry.r, a1=geometry.a1, a2=geometry.a2, b1=geometry.b1, b2=geometry.b2)


def geometry_of(model: GeometryModel) -> Geometry:
    """``GeometryError`` (naming the field) if the engine refuses what the wire allowed."""
    return Geometry.from_dict(model.model_dump())


# ---- solutions in label order --------------------------------------------------------------------


@dataclass(frozen=True)
class Labelled:
    """The solutions of one point, indexed by tracker label (entry k has label ``labels[k]``)."""

    labels: tuple[int, ...]
    alpha: NDArray[np.complex128]
    beta: NDArray[np.complex128]
    real: NDArray[np.bool_]
    multiplicity: NDArray[np.int_]
    at_infinity: NDArray[np.bool_]

    def index(self, label: int) -> int | None:
        return self.labels.index(label) if label in self.labels else None


def labelled(solution: ForwardSolution, labels: Sequence[int] | None = None) -> Labelled:
    """``labels[i]`` is the tracker label of ``solution``'s i-th entry (default: 0, 1, ...)."""
    n = len(solution.alpha)
    labels = tuple(int(x) for x in (labels if labels is not None else range(n)))
    at_infinity = solution.at_infinity if solution.at_infinity is not None else np.zeros(n, dtype=bool)
    return Labelled(labels, solution.alpha, solution.beta, solution.real, solution.multiplicity,
                    at_infinity)


def tracked(sample: TrackedSample, solution: ForwardSolution) -> Labelled:
    """The tracker's sample (index = label); roots at infinity as ``solution`` flags them."""
    n = len(sample.alpha)
    flagged = solution.at_infinity is not None and bool(solution.at_infinity.any())
    at_infinity = np.abs(sample.alpha.imag) > IM_INFINITY if flagged else np.zeros(n, dtype=bool)
    return Labelled(tuple(range(n)), sample.alpha, sample.beta, sample.real, sample.multiplicity, at_infinity)


def solution_views(solutions: Labelled) -> list[SolutionView]:
    # From Python numbers (``tolist``): numpy scalars one by one cost more than the validation.
    views = [
        SolutionView(label=label, color=COLORS[label], alpha=(a.real, a.imag), beta=(b.real, b.imag),
                     real=real, multiplicity=m)
        for label, a, b, real, m in zip(solutions.labels, solutions.alpha.tolist(), solutions.beta.tolist(),
                                        solutions.real.tolist(), solutions.multiplicity.tolist(), strict=True)
    ]
    return sorted(views, key=lambda v: v.label)


# ---- the status line -----------------------------------------------------------------------------


def counts_text(solutions: Labelled, self_motion: bool = False) -> str:
    """"4 real, 4 complex solutions" (counted with multiplicity; roots at infinity apart)."""
    infinite = int(solutions.at_infinity.sum())
    real = int(solutions.real.sum())
    complex_ = len(solutions.labels) - real - infinite
    text = f"{real} real, {complex_} complex solution{'' if complex_ == 1 else 's'}"
    if infinite:
        text += f", {infinite} at infinity"
    if self_motion:
        text += " besides the continuum"
    return text


def status_view(solution: ForwardSolution, solutions: Labelled) -> StatusView:
    counts = counts_text(solutions, solution.status == "self-motion")
    real_count = int(solutions.real.sum())
    if solution.status == "self-motion":
        motion = solution.self_motion.description if solution.self_motion else "a curve of solutions"
        text = (f"self-motion: infinitely many solutions with {motion}: "
                "the discrete views p4, p5, p7 are incomplete; see p8")
        return StatusView(kind="self-motion", text=text, counts=counts, real_count=real_count)
    groups = coincident_groups(solution, solutions)
    if not groups:
        return StatusView(kind="regular", text=counts, counts=counts, real_count=real_count)
    largest = max(len(labels) for labels, _ in groups)
    kind = "cusp" if largest == 3 else "singular"
    phrases = []
    for labels, spread in sorted(groups, key=lambda g: (-len(g[0]), g[0])):
        fold = _FOLD.get(len(labels), f"{len(labels)}-fold")
        names = _names([COLORS[label] for label in labels])
        phrases.append(f"{names} coincide ({fold})" if spread == 0.0
                       else f"{names} almost coincide ({fold}, {spread:.1e} rad apart)")
    return StatusView(kind=kind, text=f"{kind}: " + "; ".join(phrases), counts=counts, real_count=real_count)


def coincident_groups(solution: ForwardSolution, solutions: Labelled) -> list[tuple[list[int], float]]:
    """(labels, spread) of each multiple or nearly multiple solution: single-linkage groups of
    solutions closer than ``NEAR``; spread 0 where they coincide: ``solve`` or the tracker counts
    them as one solution, or they are within ``COINCIDE``."""
    n = len(solutions.labels)
    if n < 2:
        return []
    distance = _distance(solutions.alpha, solutions.beta, solutions.alpha, solutions.beta)
    close = np.triu(distance < NEAR, 1).nonzero()  # the pairs (i < j) closer than NEAR
    if not len(close[0]):
        return []  # the usual case: eight distinct solutions
    owner = list(range(n))
    for i, j in zip(*(index.tolist() for index in close), strict=True):  # i increasing, as before
        if owner[i] != owner[j]:
            old, new = owner[j], owner[i]
            owner = [new if o == old else o for o in owner]
    # The multiplicity ``solve`` gives the entry nearest to each labelled solution.
    nearest = _distance(solutions.alpha, solutions.beta, solution.alpha, solution.beta).argmin(axis=1)
    solved = solution.multiplicity[nearest] if len(solution.alpha) else np.ones(n, dtype=int)
    groups = []
    for root in sorted(set(owner)):
        members = [k for k in range(n) if owner[k] == root]
        if len(members) < 2:
            continue
        spread = float(distance[np.ix_(members, members)].max())
        exact = bool((solved[members] == len(members)).all() or
                     (solutions.multiplicity[members] == len(members)).all() or spread <= COINCIDE)
        spread = 0.0 if exact else spread
        groups.append((sorted(solutions.labels[k] for k in members), spread))
    return groups


def _distance(alpha: CArray, beta: CArray, other_alpha: CArray, other_beta: CArray) -> NDArray[np.float64]:
    """Max-norm distances (real parts on the circle), shape (len(alpha), len(other_alpha))."""
    with np.errstate(invalid="ignore"):
        return np.maximum(_wrapped(alpha[:, None] - other_alpha[None, :]),
                          _wrapped(beta[:, None] - other_beta[None, :]))


def _wrapped(difference: NDArray[np.complex128]) -> NDArray[np.float64]:
    real = np.abs((difference.real + np.pi) % (2 * np.pi) - np.pi)
    return np.maximum(real, np.abs(difference.imag))


def _names(colors: Sequence[str]) -> str:
    return colors[0] if len(colors) == 1 else ", ".join(colors[:-1]) + " and " + colors[-1]


# ---- the pose of p1 ------------------------------------------------------------------------------


def pose_view(solutions: Labelled, selected: int, fallback: tuple[float, float] | None = None) -> PoseView:
    """The selected solution (real parts if complex), or the first one if it does not exist."""
    index = solutions.index(selected)
    if index is None and solutions.labels:
        index = 0
    if index is None:
        alpha, beta = fallback if fallback is not None else (0.0, 0.0)
        note = "no isolated solution: the pose drawn is a point of the self-motion (see p8)"
        return PoseView(label=None, alpha=alpha, beta=beta, assemblable=fallback is not None, note=note)
    alpha, beta = complex(solutions.alpha[index]), complex(solutions.beta[index])
    assemblable = bool(solutions.real[index])
    finite = math.isfinite(alpha.real) and math.isfinite(beta.real)
    note = "" if assemblable else COMPLEX_NOTE
    if index != solutions.index(selected):
        shown = COLORS[solutions.labels[index]]
        note = f"solution {COLORS[selected]} does not exist here; showing {shown}. {note}"
    return PoseView(label=solutions.labels[index], alpha=alpha.real if finite else 0.0,
                    beta=beta.real if finite else 0.0, assemblable=assemblable and finite, note=note.strip())


# ---- the other panels ----------------------------------------------------------------------------


def singular_view(locus: SingularLocus) -> SingularView:
    """p2 from ``kinematics.singular.singular_locus``: float32 curves (a diamond 1e-3 wide, zoomed in,
    needs ~1e-7), cusps and isolated points in full precision."""
    return SingularView.model_construct(curves=packed_lines(locus.curves, "f4"),
                                        cusps=points(locus.cusps, None),
                                        isolated_points=points(locus.isolated_points, None))


def curves_view(curves: ConstraintCurves) -> CurvesView:
    """p8 from ``kinematics.curves.constraint_curves`` (a point per ~0.02 rad, about a pixel of p8),
    int16 to ~1e-4 rad: the wire costs more than the computation, a frame is mostly these curves."""
    return CurvesView.model_construct(curve1=packed_lines(curves.curve1), curve2=packed_lines(curves.curve2),
                                      intersections=points(curves.intersections, None),
                                      shared=packed_lines(curves.shared))


def polynomial_view(graph: PolynomialGraph) -> PolynomialView:
    """p7: samples of the bounded form of Eq. (3) (max |value| = 1), its real zeros with multiplicity."""
    alpha, value = _packed_rows(np.vstack([graph.alpha, graph.value]).astype(float), [])  # one pass
    return PolynomialView.model_construct(
        alpha=alpha, value=value,
        zeros=[ZeroView(alpha=float(a), multiplicity=int(m)) for a, m in graph.zeros],
        identically_zero=bool(graph.identically_zero))


def trails_view(alpha: NDArray[np.complex128], beta: NDArray[np.complex128]) -> TrailsView:
    """``alpha``, ``beta``: (samples, 8) in label order, oldest first; NaN where a label was absent."""
    def per_label(values: NDArray[np.complex128]) -> list[list[list[float]]]:
        rounded = np.round(values, DIGITS).T  # (labels, samples): one numpy pass, then lists
        kept = np.isfinite(rounded).tolist()
        return [[[re, im] for re, im, keep in zip(res, ims, keeps, strict=True) if keep]
                for res, ims, keeps in zip(rounded.real.tolist(), rounded.imag.tolist(), kept, strict=True)]
    return TrailsView.model_construct(alpha=per_label(alpha), beta=per_label(beta))


_INT16_GAP = -32768
_INT16_TOP = 32767
_GAP_COLUMN = np.zeros((2, 1))  # between two polylines in packed_lines' (2, M) layout (see there)


def packed(values: Any, dtype: str = "i2") -> Packed:
    """``values`` (NaN for gaps) as ``protocol.Packed``: int16 on a grid of max |value| / 32767
    (1e-4 for angles in [-pi, pi]), or float32."""
    array = np.asarray(values, dtype=float).ravel()
    if dtype == "f4":
        return Packed(dtype="f4", scale=1.0, data=_base64(array.astype("<f4")))
    return _packed_rows(array[None, :], [])[0]


def _packed_rows(rows: NDArray[np.float64], gaps: list[int]) -> list[Packed]:
    """``packed(row)`` (int16) of each row of ``rows`` (K, M) whose columns ``gaps`` are gaps (they
    hold 0.0), all rows in one set of numpy calls: on a frame's few thousand numbers numpy's
    per-call cost, not the arithmetic, is what counts. Element for element the operations of
    ``_packed_general`` (a zero does not change a max of magnitudes), so the same bytes.

    (Built validated: checking a literal, a float and a str costs less than ``model_construct``.)
    """
    top = np.abs(rows).max(axis=1, initial=0.0).tolist()
    if not all(map(math.isfinite, top)):  # NaN or infinite values among them: gaps too
        rows = rows.copy()
        rows[:, gaps] = np.nan
        return [_packed_general(row) for row in rows]
    scales = [value / _INT16_TOP if value > 0 else 1.0 for value in top]
    quantized = np.divide(rows, np.array(scales)[:, None])
    ints = np.rint(quantized, out=quantized).astype("<i2")
    if gaps:
        ints[:, gaps] = _INT16_GAP
    return [Packed(dtype="i2", scale=scale, data=_base64(row))
            for scale, row in zip(scales, ints, strict=True)]


def _packed_general(array: NDArray[np.float64]) -> Packed:
    """``packed`` of a 1-D array with values that are not finite (gaps)."""
    finite = np.isfinite(array)
    top = float(np.abs(array[finite]).max()) if finite.any() else 0.0
    scale = top / _INT16_TOP if top > 0 else 1.0
    quantized = np.full(array.shape, _INT16_GAP, dtype="<i2")
    quantized[finite] = np.rint(array[finite] / scale)
    return Packed(dtype="i2", scale=scale, data=_base64(quantized))


def packed_lines(lines: Iterable[Any], dtype: str = "i2") -> PackedLines:
    """Polylines ((M, 2) arrays) joined with a NaN gap between them, packed per coordinate."""
    joined: list[NDArray[np.float64]] = []
    gaps: list[int] = []  # the gap columns (0.0 until packed)
    size = 0
    for line in lines:
        if joined:
            joined.append(_GAP_COLUMN)
            gaps.append(size)
            size += 1
        joined.append(np.asarray(line, dtype=float).reshape(-1, 2).T)
        size += joined[-1].shape[1]
    if not joined:
        return _no_lines(dtype)
    # (2, M) in C order, each coordinate contiguous (concatenate would keep the columns' F order)
    xy = np.concatenate(joined, axis=1, out=np.empty((2, size)))
    if dtype == "f4":
        xy[:, gaps] = np.nan
        return PackedLines(x=packed(xy[0], dtype), y=packed(xy[1], dtype))
    x, y = _packed_rows(xy, gaps)
    return PackedLines(x=x, y=y)


@functools.cache
def _no_lines(dtype: str) -> PackedLines:
    """``packed_lines(())``: most frames have no shared curve; packed once (the models are frozen)."""
    empty = np.empty(0)
    return PackedLines(x=packed(empty, dtype), y=packed(empty, dtype))


def _base64(array: NDArray[Any]) -> str:
    """Straight from the array's buffer where it is contiguous (``tobytes`` would copy it first)."""
    data = array if array.flags.c_contiguous else array.tobytes()
    return binascii.b2a_base64(data, newline=False).decode("ascii")


def points(values: Any, digits: int | None = DIGITS) -> list[list[float]]:
    array = np.asarray(values, dtype=float).reshape(-1, 2)
    return (np.round(array, digits) if digits is not None else array).tolist()

