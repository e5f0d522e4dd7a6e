"""The design parameters of a 2UPS/U mechanism and the paper's named presets.

Frames follow the paper (section 2.1): a_i in the fixed frame XYZ, b_i in the mobile frame UVW,
the mobile frame R = Rz(beta) Ry(alpha) with its origin at r * R e_z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Vector3 = tuple[float, float, float]

# Lengths beyond this are rejected: the lab is about mechanisms of laboratory size (metres),
# and far larger values only hide typing mistakes.
MAX_LENGTH = 1e3


class GeometryError(ValueError):
    """A design parameter is out of its allowed range; ``field`` names it."""

    def __init__(self, field: str, rule: str, value: object) -> None:
        super().__init__(f"{field}: {rule} (got {value!r})")
        self.field = field
        self.rule = rule
        self.value = value

    def __reduce__(self) -> tuple[object, ...]:
        # Rebuilt from its three parts (the default would pass only the message): it crosses from
        # the worker processes to the server with its field and rule.
        return (type(self), (self.field, self.rule, self.value))


def _finite(field: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise GeometryError(field, "must be a number", value)
    number = float(value)
    if not math.isfinite(number):
        raise GeometryError(field, "must be finite", value)
    if abs(number) > MAX_LENGTH:
        raise GeometryError(field, f"must lie in [-{MAX_LENGTH:g}, {MAX_LENGTH:g}]", value)
    return number


def _vector(field: str, value: object) -> Vector3:
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise GeometryError(field, "must be a list of 3 numbers", value)
    x, y, z = (_finite(f"{field}[{i}]", v) for i, v in enumerate(value))
    return (x, y, z)


@dataclass(frozen=True, slots=True)
class Geometry:
    """A validated, hashable set of design parameters (lengths in metres).

    >>> Geometry(r=0.3, a1=(0.1, 0.1, 0), a2=(0.1, -0.1, 0.03), b1=(0.03, 0.03, 0),
    ...          b2=(0.03, -0.03, 0)).r
    0.3
    """

    r: float
    a1: Vector3
    a2: Vector3
    b1: Vector3
    b2: Vector3

    def __post_init__(self) -> None:
        r = _finite("r", self.r)
        if r <= 0:
            raise GeometryError("r", f"must be > 0 and <= {MAX_LENGTH:g}", self.r)
        object.__setattr__(self, "r", r)
        for name in ("a1", "a2", "b1", "b2"):
            object.__setattr__(self, name, _vector(name, getattr(self, name)))

    @property
    def legs(self) -> tuple[tuple[Vector3, Vector3], tuple[Vector3, Vector3]]:
        """((a1, b1), (a2, b2))."""
        return ((self.a1, self.b1), (self.a2, self.b2))

    @property
    def scale(self) -> float:
        """A length typical of the mechanism: used to make tolerances relative."""
        return max(self.r, *(math.hypot(*v) for v in (self.a1, self.a2, self.b1, self.b2)))

    def to_dict(self) -> dict[str, object]:
        return {"r": self.r, "a1": list(self.a1), "a2": list(self.a2),
                "b1": list(self.b1), "b2": list(self.b2)}

    @classmethod
    def from_dict(cls, data: object) -> Geometry:
        """Build from a JSON-like mapping, rejecting missing and unknown fields by name."""
        if not isinstance(data, dict):
            raise GeometryError("geometry", "must be an object with r, a1, a2, b1, b2", data)
        fields = ("r", "a1", "a2", "b1", "b2")
        for name in fields:
            if name not in data:
                raise GeometryError(name, "is required", None)
        extra = sorted(set(data) - set(fields))
        if extra:
            raise GeometryError(extra[0], "is not a geometry field (r, a1, a2, b1, b2)", data[extra[0]])
        return cls(**{name: data[name] for name in fields})

    def replace(self, **changes: object) -> Geometry:
        return Geometry.from_dict({**self.to_dict(), **changes})


def _aligned(a2y: float) -> Geometry:
    # Section 4.2: A1 on the X axis, A2 at height a2y above it.
    return Geometry(r=0.3, a1=(-0.1, 0.0, 0.0), a2=(0.15, a2y, 0.0),
                    b1=(-0.03, 0.03, -0.1), b2=(0.03, 0.03, 0.0))


PRESETS: dict[str, Geometry] = {
    # Section 4.1: the simulator's default, a fairly regular mechanism.
    "paper-default": Geometry(r=0.3, a1=(0.1, 0.1, 0.0), a2=(0.1, -0.1, 0.03),
                              b1=(0.03, 0.03, 0.0), b2=(0.03, -0.03, 0.0)),
    "paper-aligned-0.01": _aligned(0.01),
    "paper-aligned-0.001": _aligned(0.001),
    "paper-aligned-0": _aligned(0.0),
}


def preset(name: str) -> Geometry:
    """The named geometry of the paper; ``GeometryError`` lists the names otherwise."""
    try:
        return PRESETS[name]
    except KeyError:
        raise GeometryError("geometry", f"unknown preset; choose one of {', '.join(PRESETS)}",
                            name) from None
