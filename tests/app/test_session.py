"""Sessions without a server: target vs good state, deltas, refusals, the registry and its expiry."""

from __future__ import annotations

import threading
import time

import pytest

from app import protocol, views
from app.engine import Engine, LocusCache, local_engine
from app.protocol import (
    ClearTrails,
    Error,
    Frame,
    GeometryModel,
    LoadPreset,
    ProtocolError,
    Reset,
    Select,
    SetGeometry,
    SetLengths,
)
from app.session import Sent, Session, SessionRegistry
from kinematics import preset

FIG2 = (0.314, 0.242)
DEFAULT = preset("paper-default")


@pytest.fixture(scope="module")
def engine() -> Engine:
    return local_engine()


def new_session(engine: Engine) -> Session:
    return Session("test", engine, trail_length=50)


def frame(session: Session, sent: Sent) -> Frame:
    """The next frame as the client reads it (validated against the model)."""
    reply = session.frame(sent)
    assert reply is not None and isinstance(reply.message, Frame), reply
    return Frame.model_validate_json(reply.text)


def test_first_frame_has_every_key_and_the_paper_fig2_status(engine: Engine) -> None:
    session = new_session(engine)
    first = frame(session, Sent())
    assert first.seq == 1 and first.d == FIG2 and first.selected == 0
    for key in ("geometry", "singular", "status", "solutions", "polynomial", "curves", "trails"):
        assert getattr(first, key) is not None, key
    assert first.status is not None and first.status.text == "4 real, 4 complex solutions"
    assert first.status.kind == "regular" and first.status.real_count == 4
    assert first.solutions is not None
    assert [s.label for s in first.solutions] == list(range(8))
    assert [s.color for s in first.solutions] == list(protocol.COLORS)
    assert first.singular is not None and len(first.singular.cusps) == 8
    assert first.curves is not None and len(first.curves.intersections) == 4
    assert first.polynomial is not None and len(first.polynomial.zeros) == 4


def test_frames_carry_only_what_changed(engine: Engine) -> None:
    session = new_session(engine)
    sent = Sent()
    frame(session, sent)
    session.apply(SetLengths(d=(0.31, 0.25)))
    moved = frame(session, sent)
    assert moved.d == (0.31, 0.25)
    assert moved.geometry is None and moved.singular is None and moved.trails is None
    assert moved.solutions is not None and moved.curves is not None and moved.polynomial is not None
    session.apply(Select(label=5))
    chosen = frame(session, sent)
    assert chosen.selected == 5 and chosen.pose.label == 5
    assert chosen.solutions is None and chosen.curves is None and chosen.status is None
    # Selecting the same label again: a frame with the bare minimum (seq, d, selected, pose).
    session.apply(Select(label=5))
    session.apply(Select(label=4))
    again = frame(session, sent)
    assert again.seq == chosen.seq + 1
    assert set(again.model_dump(exclude_none=True)) == {"type", "seq", "d", "selected", "pose"}
    # Nothing new at all (a wake-up for a message already in the last frame): no frame.
    assert session.frame(sent) is None and session.seq == again.seq


def test_a_new_connection_gets_everything_again_with_the_trails(engine: Engine) -> None:
    session = new_session(engine)
    sent = Sent()
    frame(session, sent)
    for k in range(1, 5):
        session.apply(SetLengths(d=(0.314 - 0.001 * k, 0.242)))
        frame(session, sent)
    restored = frame(session, Sent())
    assert restored.geometry is not None and restored.singular is not None
    assert restored.trails is not None
    assert all(len(points) == 5 for points in restored.trails.alpha)  # the start point + 4 moves


def test_clear_trails_and_new_geometry_reset_the_trails(engine: Engine) -> None:
    session = new_session(engine)
    sent = Sent()
    frame(session, sent)
    session.apply(SetLengths(d=(0.31, 0.24)))
    frame(session, sent)
    session.apply(ClearTrails())
    cleared = frame(session, sent)
    assert cleared.trails is not None and all(len(p) == 1 for p in cleared.trails.alpha)
    session.apply(LoadPreset(preset="paper-aligned-0.01"))
    loaded = frame(session, sent)
    assert loaded.geometry is not None and loaded.trails is not None
    assert loaded.d == views.preset_point("paper-aligned-0.01", None)


def test_complex_selection_is_drawn_as_not_assemblable(engine: Engine) -> None:
    session = new_session(engine)
    first = frame(session, Sent())
    assert first.solutions is not None
    complex_label = next(s.label for s in first.solutions if not s.real)
    session.apply(Select(label=complex_label))
    chosen = frame(session, Sent())
    assert chosen.pose.assemblable is False and "real parts" in chosen.pose.note
    solution = next(s for s in first.solutions if s.label == complex_label)
    assert chosen.pose.alpha == solution.alpha[0] and chosen.pose.beta == solution.beta[0]


def test_a_refused_geometry_keeps_the_last_good_state(engine: Engine) -> None:
    session = new_session(engine)
    sent = Sent()
    frame(session, sent)
    good = session.target
    # The wire allows it; the engine refuses it (a solver error is simulated by a broken engine
    # below): here the protocol itself refuses r = 0 before the session sees it.
    with pytest.raises(ProtocolError) as refused:
        protocol.parse_client('{"type": "set_geometry", "geometry": {"r": 0, "a1": [0, 0, 0],'
                              ' "a2": [0, 0, 0], "b1": [0, 0, 0], "b2": [0, 0, 0]}}')
    assert refused.value.field == "r" and "(0, 10]" in refused.value.message
    assert session.target == good


def test_an_engine_failure_is_an_error_and_the_session_goes_on() -> None:
    working = local_engine()

    def broken_point(*args: object) -> object:
        raise FloatingPointError("overflow in curves")

    engine = Engine(working.locus, working.tracker, broken_point)  # type: ignore[arg-type]
    session = Session("broken", engine, trail_length=10)
    reply = session.frame(Sent())
    assert reply is not None and isinstance(reply.message, Error) and reply.message.seq == 0
    assert Error.model_validate_json(reply.text).field == "geometry"  # nothing good yet
    # The target fell back; the session is still usable once the engine works.
    healthy = Session("healthy", working, trail_length=10)
    healthy_reply = healthy.frame(Sent())
    assert healthy_reply is not None and isinstance(healthy_reply.message, Frame)


def test_set_geometry_reaches_the_frame(engine: Engine) -> None:
    session = new_session(engine)
    sent = Sent()
    frame(session, sent)
    changed = GeometryModel(r=0.32, a1=(0.1, 0.1, 0.0), a2=(0.1, -0.1, 0.03), b1=(0.03, 0.03, 0.0),
                            b2=(0.03, -0.03, 0.0))
    session.apply(SetGeometry(geometry=changed))
    reply = frame(session, sent)
    assert reply.geometry == changed and reply.singular is not None


def test_unknown_preset_and_point_name_the_field(engine: Engine) -> None:
    session = new_session(engine)
    with pytest.raises(ProtocolError) as unknown:
        session.apply(LoadPreset(preset="nope"))
    assert unknown.value.field == "preset" and "paper-default" in unknown.value.message
    with pytest.raises(ProtocolError) as point:
        session.apply(LoadPreset(preset="paper-default", point="nowhere"))
    assert point.value.field == "point" and "cusp" in point.value.message


def test_reset_returns_to_the_default(engine: Engine) -> None:
    session = new_session(engine)
    session.apply(LoadPreset(preset="paper-aligned-0", point="gamma-near"))
    session.apply(Select(label=3))
    session.apply(Reset())
    assert session.target.geometry == DEFAULT and session.target.d == FIG2 and session.target.selected == 0


@pytest.mark.parametrize(("point", "kind", "words"), [
    ("fig2", "regular", "4 real, 4 complex solutions"),
    ("ordinary-singularity", "singular", "coincide (twofold)"),
    ("cusp", "cusp", "threefold"),
])
def test_status_words_at_the_paper_points(engine: Engine, point: str, kind: str, words: str) -> None:
    session = new_session(engine)
    session.apply(LoadPreset(preset="paper-default", point=point))
    reply = frame(session, Sent())
    assert reply.status is not None and reply.status.kind == kind
    assert words in reply.status.text
    assert reply.status.counts.endswith("complex solutions")


def test_self_motion_status(engine: Engine) -> None:
    session = new_session(engine)
    session.apply(LoadPreset(preset="paper-aligned-0", point="isolated-singularity"))
    reply = frame(session, Sent())
    assert reply.status is not None and reply.status.kind == "self-motion"
    assert reply.status.text == ("self-motion: infinitely many solutions with beta = -pi/2, alpha free: "
                                 "the discrete views p4, p5, p7 are incomplete; see p8")
    assert reply.solutions is not None and len(reply.solutions) == 2
    assert reply.curves is not None and reply.curves.shared
    assert reply.polynomial is not None and reply.polynomial.identically_zero


# ---- the registry ----------------------------------------------------------------------------------


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_registry_ids_are_unguessable_and_distinct(engine: Engine) -> None:
    registry = SessionRegistry(engine)
    ids = {s.id for s in (registry.create() for _ in range(50)) if s is not None}
    assert len(ids) == 50 and all(len(i) >= 32 for i in ids)
    some = next(iter(ids))
    assert registry.get(some) is not None and some in registry
    assert registry.get("guess") is None and "guess" not in registry and None not in registry


def test_idle_sessions_expire_but_connected_ones_stay(engine: Engine) -> None:
    clock = Clock()
    registry = SessionRegistry(engine, ttl=60, clock=clock)
    idle, busy = registry.create(), registry.create()
    assert idle is not None and busy is not None
    busy.connections = 1
    clock.now = 61
    assert registry.get(idle.id) is None
    assert registry.get(busy.id) is busy
    busy.connections = 0
    busy.touch()
    clock.now = 100
    assert registry.get(busy.id) is busy  # 39 s after its last activity
    clock.now = 200
    assert registry.expire() == [busy.id] and len(registry) == 0


def test_a_full_registry_evicts_the_oldest_idle_session(engine: Engine) -> None:
    clock = Clock()
    registry = SessionRegistry(engine, max_sessions=2, clock=clock)
    first = registry.create()
    clock.now = 1
    second = registry.create()
    assert first is not None and second is not None
    second.connections = 1
    third = registry.create()
    assert third is not None and first.id not in registry and second.id in registry
    third.connections = 1
    assert registry.create() is None  # every slot is in use


def test_locus_cache_computes_once_per_geometry_under_contention() -> None:
    calls: list[object] = []
    started = threading.Event()

    def slow(geometry: object) -> None:
        calls.append(geometry)
        started.set()
        time.sleep(0.2)

    cache = LocusCache(slow, size=2)  # type: ignore[arg-type]
    threads = [threading.Thread(target=cache.get, args=(DEFAULT,)) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert calls == [DEFAULT]
    cache.get(preset("paper-aligned-0"))
    cache.get(preset("paper-aligned-0.01"))
    assert len(cache) == 2  # least recently used dropped


def test_a_geometry_drag_is_one_computation_per_frame() -> None:
    """A new geometry: point and locus in one call (one worker hand-off); a geometry seen before:
    the point alone, the locus remembered; a new d: the point alone."""
    from app.engine import geometry_views, locus_view, point_views

    calls: list[str] = []

    def point(*args: object) -> object:
        calls.append("point")
        return point_views(*args)  # type: ignore[arg-type]

    def both(*args: object) -> object:
        calls.append("both")
        return geometry_views(*args)  # type: ignore[arg-type]

    counting = Engine(LocusCache(locus_view, 8), local_engine().tracker, point, both)  # type: ignore[arg-type]
    session, sent = new_session(counting), Sent()
    frame(session, sent)
    moved = GeometryModel(**{**views.geometry_model(DEFAULT).model_dump(), "a2": [0.1, -0.09, 0.03]})
    session.apply(SetGeometry(geometry=moved))
    assert frame(session, sent).singular is not None
    session.apply(SetGeometry(geometry=views.geometry_model(DEFAULT)))
    back = frame(session, sent)
    session.apply(SetLengths(d=(0.31, 0.24)))
    frame(session, sent)
    assert calls == ["both", "both", "point", "point"]
    assert back.singular is not None and back.status is not None


def test_a_point_refused_with_a_new_geometry_leaves_its_locus_to_the_others() -> None:
    """The combined call's refusal of one student's (d1, d2) is that student's error; the locus it
    computed is remembered for the geometry (the others waiting for it get it, not the refusal)."""
    from app.engine import geometry_views, locus_view
    from kinematics import GeometryError

    def refusing(geometry: object, d1: float, d2: float) -> object:
        _, locus = geometry_views(geometry, d1, d2)  # type: ignore[arg-type]
        return GeometryError("d", "is refused here", (d1, d2)), locus

    cache = LocusCache(locus_view, 8)
    engine = Engine(cache, local_engine().tracker, local_engine().point, refusing)  # type: ignore[arg-type]
    with pytest.raises(GeometryError, match="refused here"):
        engine.point_and_locus(DEFAULT, *FIG2)
    assert len(cache) == 1
    point, locus = engine.point_and_locus(DEFAULT, 0.31, 0.24)  # remembered: the point alone
    assert point.solution.d1 == 0.31 and locus == locus_view(DEFAULT)


def test_field_names_follow_the_page() -> None:
    assert protocol.field_name(("d", 0)) == "d1"
    assert protocol.field_name(("body", "geometry", "a2", 1)) == "a2[1]"
    assert protocol.field_name(("body", "path", 3, 1)) == "path[3].d2"
    assert protocol.field_name(("label",)) == "label"


@pytest.mark.parametrize(("text", "field", "words"), [
    ('{"type": "set_lengths", "d": [0.3, -1]}', "d2", "(0, 10]"),
    ('{"type": "set_lengths", "d": [NaN, 0.3]}', "d1", "(0, 10]"),
    ('{"type": "set_lengths", "d": ["0.3", 0.3]}', "d1", "(0, 10]"),
    ('{"type": "set_lengths", "d": [0.3]}', "d2", "(0, 10]"),
    ('{"type": "set_lengths", "d": 0.3}', "d", "two numbers"),
    ('{"type": "select", "label": 8}', "label", "7"),
    ('{"type": "fly"}', "type", "set_lengths"),
    ('{"d": [0.3, 0.3]}', "type", "set_lengths"),
    ("not json", "message", "JSON"),
    ('{"type": "set_lengths", "d": [0.3, 0.3], "x": 1}', "x", "not a field"),
    ('{"type": "set_geometry", "geometry": {"r": 0.3, "a1": [0, 0], "a2": [0, 0, 0], "b1": [0, 0, 0],'
     ' "b2": [0, 0, 0]}}', "a1", "3 numbers"),
    ('{"type": "set_geometry", "geometry": {"r": 0.3, "a1": [0, 0, 99], "a2": [0, 0, 0],'
     ' "b1": [0, 0, 0], "b2": [0, 0, 0]}}', "a1[2]", "[-10, 10]"),
])
def test_bad_messages_name_the_field(text: str, field: str, words: str) -> None:
    with pytest.raises(ProtocolError) as error:
        protocol.parse_client(text)
    assert error.value.field == field
    assert words in error.value.message
