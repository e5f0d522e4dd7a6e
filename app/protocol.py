"""The websocket protocol (version 2): one pydantic model per message. See docs/protocol.md.

Client messages are validated strictly (numbers must be JSON numbers, finite, in range); a
:class:`ProtocolError` names the offending field the way the page names it (``d1``, ``a2[1]``) and
says the allowed range. Server messages are built by :mod:`app.views` and sent with
:func:`dump`, which leaves out the keys a frame does not carry (unchanged since the last frame).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError, model_validator
from pydantic_core import PydanticCustomError

VERSION = 2
COLORS = ("red", "green", "blue", "cyan", "magenta", "yellow", "black", "white")

# Accepted ranges (metres). Far narrower than the engine's: the lab is about mechanisms of
# laboratory size, and a value of 50 m is a typing mistake, not an experiment.
MAX_LENGTH = 10.0
LENGTH_RULE = f"a number in (0, {MAX_LENGTH:g}]"
COMPONENT_RULE = f"a number in [-{MAX_LENGTH:g}, {MAX_LENGTH:g}]"
GEOMETRY_VECTORS = ("a1", "a2", "b1", "b2")
DEGENERATE = 1e-12  # relative to the geometry's largest number: a joint this close to its origin is on it
DEGENERATE_LEG = "degenerate_leg"
# Slider ranges (min, max, step) the page offers; number fields accept the whole LIMITS range.
SLIDERS: dict[str, tuple[float, float, float]] = {
    "d1": (0.01, 0.8, 1e-4), "d2": (0.01, 0.8, 1e-4), "r": (0.01, 0.8, 1e-3),
    **{f"{v}[{i}]": (-0.3, 0.3, 1e-3) for v in GEOMETRY_VECTORS for i in range(3)},
}


def limits() -> dict[str, tuple[float, float]]:
    """Every numeric field of the page and its accepted range (d and r exclude 0)."""
    out = {"d1": (0.0, MAX_LENGTH), "d2": (0.0, MAX_LENGTH), "r": (0.0, MAX_LENGTH)}
    out |= {f"{v}[{i}]": (-MAX_LENGTH, MAX_LENGTH) for v in GEOMETRY_VECTORS for i in range(3)}
    return out


def _rule(field: str) -> str | None:
    if field in ("d1", "d2", "r") or field.endswith((".d1", ".d2")):
        return LENGTH_RULE
    if any(field.startswith(f"{v}[") for v in GEOMETRY_VECTORS):
        return COMPONENT_RULE
    return None


Length = Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0, le=MAX_LENGTH)]
Component = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-MAX_LENGTH, le=MAX_LENGTH)]
Vector = tuple[Component, Component, Component]
Label = Annotated[int, Field(strict=True, ge=0, le=7)]
Pair = tuple[float, float]  # a complex number [re, im], or a point [x, y]
# Points of the bulky views (polylines, samples): built from numpy without validation (see views),
# so a list, which serializes without a tuple check per point.
XY = Annotated[list[float], Field(min_length=2, max_length=2)]
Polyline = list[XY]


class Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class GeometryModel(Model):
    """The design parameters as on the wire: r, a1, a2 (frame XYZ), b1, b2 (frame UVW)."""

    r: Length
    a1: Vector
    a2: Vector
    b1: Vector
    b2: Vector

    @model_validator(mode="after")
    def _legs_move(self) -> GeometryModel:
        """A leg with both joints at the origins (a_i = b_i = 0) is r long in every pose: it
        constrains nothing, and the model behind the solver (Eq. (3)) has no answer for it."""
        scale = max(self.r, *(abs(c) for v in (self.a1, self.a2, self.b1, self.b2) for c in v))
        for i, (a, b) in enumerate(((self.a1, self.b1), (self.a2, self.b2)), start=1):
            if max(map(abs, (*a, *b))) <= DEGENERATE * scale:
                raise PydanticCustomError(
                    DEGENERATE_LEG, "a{i} and b{i} are both [0, 0, 0]: leg {i} would be r long in every "
                    "pose; move one of its joints off the origin", {"i": i})
        return self


# ---- client -> server ----------------------------------------------------------------------------


class Hello(Model):
    type: Literal["hello"] = "hello"
    version: Literal[2] = VERSION
    session: Annotated[str, Field(max_length=128)] | None = None


class SetLengths(Model):
    type: Literal["set_lengths"] = "set_lengths"
    d: tuple[Length, Length]


class SetGeometry(Model):
    type: Literal["set_geometry"] = "set_geometry"
    geometry: GeometryModel


class LoadPreset(Model):
    type: Literal["load_preset"] = "load_preset"
    preset: str
    point: str | None = None


class Select(Model):
    type: Literal["select"] = "select"
    label: Label


class ClearTrails(Model):
    type: Literal["clear_trails"] = "clear_trails"


class Reset(Model):
    type: Literal["reset"] = "reset"


ClientMessage = Hello | SetLengths | SetGeometry | LoadPreset | Select | ClearTrails | Reset
_CLIENT = TypeAdapter(Annotated[ClientMessage, Field(discriminator="type")])
CLIENT_TYPES = ("hello", "set_lengths", "set_geometry", "load_preset", "select", "clear_trails", "reset")


# ---- server -> client ----------------------------------------------------------------------------


class PointView(Model):
    name: str
    title: str
    d: Pair


class PresetView(Model):
    name: str
    title: str
    geometry: GeometryModel
    points: list[PointView]


class Welcome(Model):
    type: Literal["welcome"] = "welcome"
    session: str
    version: Literal[2] = VERSION
    presets: list[PresetView]
    limits: dict[str, Pair]
    sliders: dict[str, tuple[float, float, float]]
    viser_url: str


class Packed(Model):
    """Numbers packed for the wire (the bulky views: thousands of points per frame).

    ``data``: base64 of little-endian ``dtype`` values. ``"i2"``: int16 ``q``, the number is
    ``q * scale`` and ``q = -32768`` is a gap; ``"f4"``: float32 (``scale`` 1), NaN is a gap.
    A tenth of the bytes of JSON numbers, and no float formatting on either side.
    """

    dtype: Literal["i2", "f4"]
    scale: float
    data: str


class PackedLines(Model):
    """Polylines as two packed coordinate arrays, a gap (NaN) between consecutive polylines:
    exactly what a plotly ``scatter`` line trace draws."""

    x: Packed
    y: Packed


class SingularView(Model):
    curves: PackedLines  # float32: a diamond 1e-3 wide must survive zooming in
    cusps: list[XY]
    isolated_points: list[XY]


class StatusView(Model):
    kind: Literal["regular", "singular", "cusp", "self-motion"]
    text: str
    counts: str
    real_count: int


class SolutionView(Model):
    label: Label
    color: str
    alpha: Pair
    beta: Pair
    real: bool
    multiplicity: int


class ZeroView(Model):
    alpha: float
    multiplicity: int


class PolynomialView(Model):
    alpha: Packed
    value: Packed  # max |value| = 1
    zeros: list[ZeroView]
    identically_zero: bool = False  # a self-motion: Eq. (3) is 0 = 0, the graph says nothing


class CurvesView(Model):
    curve1: PackedLines
    curve2: PackedLines
    intersections: list[XY]
    shared: PackedLines


class PoseView(Model):
    label: int | None
    alpha: float
    beta: float
    assemblable: bool
    note: str


class TrailsView(Model):
    """Per label, the recent (alpha, beta) of that solution, oldest first."""

    alpha: list[Polyline]
    beta: list[Polyline]


class Frame(Model):
    """The state after a change; ``None`` fields are unchanged since the last frame (not sent)."""

    type: Literal["frame"] = "frame"
    seq: int
    d: Pair
    selected: int
    pose: PoseView
    geometry: GeometryModel | None = None
    singular: SingularView | None = None
    status: StatusView | None = None
    solutions: list[SolutionView] | None = None
    polynomial: PolynomialView | None = None
    curves: CurvesView | None = None
    trails: TrailsView | None = None


class Error(Model):
    type: Literal["error"] = "error"
    field: str
    message: str
    seq: int


ServerMessage = Welcome | Frame | Error


def dump(message: ServerMessage, fragments: Mapping[str, str] | None = None) -> str:
    """The JSON text of a server message, without the keys it does not carry.

    ``fragments``: keys of the message given as JSON text already (``model_dump_json`` of their
    view, made in the worker process that computed them), appended as they are.
    """
    text = message.model_dump_json(exclude_none=True)
    if not fragments:
        return text
    return text[:-1] + "".join(f',"{key}":{value}' for key, value in fragments.items()) + "}"


# ---- parsing and error messages ------------------------------------------------------------------


class ProtocolError(ValueError):
    """A message that cannot be applied: ``field`` names it, ``message`` says what is allowed."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field
        self.message = message


def parse_client(text: str | bytes) -> ClientMessage:
    """A validated client message, or :class:`ProtocolError`."""
    try:
        return _CLIENT.validate_json(text)
    except ValidationError as error:
        raise protocol_error(error, skip=1) from None


def protocol_error(error: ValidationError, skip: int = 0) -> ProtocolError:
    """The first problem of a validation error, worded for a person (``skip``: loc prefix)."""
    first = error.errors(include_url=False)[0]
    kind = first["type"]
    if kind == "json_invalid":
        return ProtocolError("message", "the message is not valid JSON")
    top = len(first["loc"]) <= skip  # the message itself, not one of its fields
    if kind in ("union_tag_not_found", "union_tag_invalid") or (top and kind in ("model_attributes_type",
                                                                                   "model_type")):
        return ProtocolError("type", f"type must be one of {', '.join(CLIENT_TYPES)}")
    return field_error(first["loc"][skip:], kind, first.get("input"), first["msg"])


def field_error(loc: Sequence[int | str], kind: str, value: Any, detail: str) -> ProtocolError:
    field = field_name(loc)
    if kind == DEGENERATE_LEG:  # "a1 and b1 are both ...": name the leg's fixed joint
        field = detail.split(" ", 1)[0]
        return ProtocolError(field, detail)
    if kind == "json_invalid":
        return ProtocolError("message", f"the message is not valid JSON ({detail})")
    if kind in ("model_attributes_type", "model_type", "dict_type") and field == "message":
        return ProtocolError("message", f"the message must be a JSON object (got {_shown(value)})")
    if kind == "missing" and len(loc) >= 2 and loc[-2] in GEOMETRY_VECTORS:  # a short vector
        field = str(loc[-2])
        return ProtocolError(field, f"{field} must be a list of 3 numbers, each {COMPONENT_RULE}")
    pair = [p for p in loc if p != "body"]
    if kind == "missing" and len(pair) >= 2 and isinstance(pair[-1], int) and (
            pair[:-1] == ["d"] or (len(pair) == 3 and pair[0] == "path")):  # a short [d1, d2]
        pair_name = "d" if pair[0] == "d" else f"path[{pair[1]}]"
        return ProtocolError(field, f"{field} is required: {pair_name} must be [d1, d2], two numbers in "
                                    f"(0, {MAX_LENGTH:g}]")
    if kind == "missing":
        return ProtocolError(field, f"{field} is required")
    if kind in ("model_attributes_type", "model_type", "dict_type") and field == "geometry":
        return ProtocolError(field, f"geometry must be an object {{r, a1, a2, b1, b2}} (got {_shown(value)})")
    rule = _rule(field)
    if rule is not None:
        return ProtocolError(field, f"{field} must be {rule} (got {_shown(value)})")
    if kind in ("too_short", "too_long", "tuple_type", "list_type") and field in GEOMETRY_VECTORS:
        return ProtocolError(field, f"{field} must be a list of 3 numbers (got {_shown(value)})")
    if kind in ("too_short", "too_long", "tuple_type", "list_type") and (
            field == "d" or (field.startswith("path[") and field.count("[") == 1)):
        return ProtocolError(field, f"{field} must be [d1, d2], two numbers in (0, {MAX_LENGTH:g}]")
    if kind == "extra_forbidden":
        return ProtocolError(field, f"{field} is not a field of this message")
    return ProtocolError(field, f"{field}: {detail[0].lower() + detail[1:]} (got {_shown(value)})")


def field_name(loc: Sequence[int | str]) -> str:
    """``("d", 0)`` -> ``d1``; ``("geometry", "a1", 2)`` -> ``a1[2]``; ``("path", 3, 1)`` -> ``path[3].d2``.

    ``body`` (FastAPI's prefix) and ``geometry`` (the page names the 13 numbers alone) are dropped.
    """
    parts = [p for p in loc if p not in ("body", "geometry")]
    if not parts:
        return "geometry" if "geometry" in loc else "message"
    head, rest = str(parts[0]), parts[1:]
    if head == "d" and rest and isinstance(rest[0], int):
        return f"d{rest[0] + 1}"
    if head == "path" and len(rest) >= 2:
        return f"path[{rest[0]}].d{int(rest[1]) + 1}"
    return head + "".join(f"[{p}]" for p in rest)


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."
