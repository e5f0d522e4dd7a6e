"""The mechanism scene on a real viser server: node transforms must be the paper's kinematics."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import numpy as np
import pytest
import viser
import viser.transforms as vtf

from app.scene import (
    LEG_NODES,
    MOBILE,
    STATUS_LABEL,
    MechanismScene,
    build_spec,
    node_states,
    pose,
    rotation,
)
from kinematics import solve
from kinematics.geometry import PRESETS, Geometry

GEOMETRY = PRESETS["paper-default"]
POSES = [(0.0, 0.0), (0.3, -0.7), (-1.1, 2.4), (math.pi / 2, math.pi)]


@pytest.fixture(scope="module")
def server() -> Iterator[viser.ViserServer]:
    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


@pytest.fixture
def scene(server: viser.ViserServer) -> Iterator[MechanismScene]:
    mech = MechanismScene(server.scene, server.atomic)
    yield mech
    mech.close()


def world(mech: MechanismScene, name: str) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of a node in the fixed frame, composing its parents' transforms."""
    rot, pos = np.eye(3), np.zeros(3)
    parts = name.strip("/").split("/")
    for k in range(1, len(parts) + 1):
        handle = mech.nodes["/" + "/".join(parts[:k])]
        local = vtf.SO3(np.asarray(handle.wxyz)).as_matrix()
        pos = pos + rot @ np.asarray(handle.position)
        rot = rot @ local
    return rot, pos


@pytest.mark.parametrize(("alpha", "beta"), POSES)
def test_node_transforms_follow_the_pose(scene: MechanismScene, alpha: float, beta: float) -> None:
    scene.show(GEOMETRY, alpha, beta, True)
    expected = pose(GEOMETRY, alpha, beta)
    r_mobile, _ = world(scene, MOBILE)
    np.testing.assert_allclose(r_mobile, rotation(alpha, beta), atol=1e-12)
    np.testing.assert_allclose(rotation(alpha, beta) @ rotation(alpha, beta).T, np.eye(3), atol=1e-12)
    _, uvw_origin = world(scene, f"{MOBILE}/uvw")
    np.testing.assert_allclose(uvw_origin, GEOMETRY.r * rotation(alpha, beta)[:, 2], atol=1e-9)
    for i, (housing, rod) in enumerate(LEG_NODES):
        a, b = expected.a[i], expected.b[i]
        _, joint = world(scene, f"{MOBILE}/sjoint{i + 1}")
        np.testing.assert_allclose(joint, b, atol=1e-9)  # the spherical joint rides on B_i
        # The housing starts at A_i, the rod ends at B_i, both along the leg A_i -> B_i.
        np.testing.assert_allclose(scene.nodes[housing].position, a, atol=1e-9)
        np.testing.assert_allclose(scene.nodes[rod].position, b, atol=1e-9)
        u = (b - a) / np.linalg.norm(b - a)
        r_housing, _ = world(scene, housing)
        r_rod, _ = world(scene, rod)
        np.testing.assert_allclose(r_housing[:, 2], u, atol=1e-9)
        np.testing.assert_allclose(r_rod[:, 2], -u, atol=1e-9)
        housing_len = scene.nodes[housing].scale[2]
        rod_len = scene.nodes[rod].scale[2]
        assert housing_len + rod_len >= np.linalg.norm(b - a) - 1e-12  # telescoped, no gap


def test_the_leg_telescopes(scene: MechanismScene) -> None:
    """Inner rod slides: the overlap changes with the leg length, the parts do not grow."""
    overlaps, sizes = [], set()
    for alpha in (-0.6, -0.3, 0.0):  # leg 1 longer than its rod: no clipping
        scene.show(GEOMETRY, alpha, 0.3, True)
        housing, rod = (scene.nodes[n] for n in LEG_NODES[0])
        d = np.linalg.norm(np.asarray(rod.position) - np.asarray(housing.position))
        overlaps.append(housing.scale[2] + rod.scale[2] - d)
        sizes.add((round(housing.scale[2], 12), round(rod.scale[2], 12)))
    assert len(sizes) == 1
    assert max(overlaps) - min(overlaps) > 0.01


def test_a_leg_of_unchanged_length_keeps_its_scale_exactly() -> None:
    """d1 moves, d2 stays: leg 2's rod (shorter than its full size here, so sized by d2) keeps the
    very same scale though each solved pose puts B_2 a float's noise elsewhere. A scale change is
    the costly kind of scene update (a React commit and a frame more in the 3D view)."""
    d2 = 0.242
    scales = set()
    for d1 in (0.300, 0.3003, 0.3011, 0.3020, 0.3105):
        answer = solve(GEOMETRY, d1, d2)
        k = int(np.flatnonzero(answer.real)[0])
        states = node_states(GEOMETRY, answer.alpha[k].real, answer.beta[k].real, True)
        _, rod = LEG_NODES[1]
        assert states[rod].scale[2] < 0.6 * 0.4476  # sized by d2, not by the leg's full reach
        scales.add(states[rod].scale)
    assert len(scales) == 1, scales


def test_complex_solution_is_drawn_as_not_assemblable(scene: MechanismScene) -> None:
    scene.show(GEOMETRY, 0.2, 0.4, True)
    ok = {n: (tuple(scene.nodes[n].color), scene.nodes[n].opacity) for pair in LEG_NODES for n in pair}
    assert not scene.nodes[STATUS_LABEL].visible
    scene.show(GEOMETRY, 0.2, 0.4, False)
    label = scene.nodes[STATUS_LABEL]
    assert isinstance(label, viser.LabelHandle)
    assert label.visible and label.text == "not assemblable: complex solution, real parts shown"
    for i, (housing, rod) in enumerate(LEG_NODES):
        for name in (housing, rod):
            handle = scene.nodes[name]
            assert (tuple(handle.color), handle.opacity) != ok[name]
            r, g, b = handle.color
            assert r > 200 and g < 130 and b < 130  # red
            assert handle.opacity is not None and handle.opacity < 1
        expected = pose(GEOMETRY, 0.2, 0.4)
        d = np.linalg.norm(expected.b[i] - expected.a[i])
        np.testing.assert_allclose(scene.nodes[housing].position, expected.a[i], atol=1e-9)
        np.testing.assert_allclose(scene.nodes[rod].position, expected.b[i], atol=1e-9)
        gap = d - scene.nodes[housing].scale[2] - scene.nodes[rod].scale[2]
        assert gap > 0.1 * d  # the leg visibly does not close
    scene.show(GEOMETRY, 0.2, 0.4, True)
    assert not scene.nodes[STATUS_LABEL].visible
    assert all(scene.nodes[n].opacity is None for pair in LEG_NODES for n in pair)


def test_updates_reuse_nodes_and_geometry_changes_rebuild_only_what_changed(
    scene: MechanismScene,
) -> None:
    scene.show(GEOMETRY, 0.1, 0.1, True)
    before = dict(scene.nodes)
    scene.show(GEOMETRY, 0.5, -0.2, False)
    assert all(scene.nodes[n] is h for n, h in before.items())  # same nodes, new poses
    moved = GEOMETRY.replace(b1=[0.05, 0.03, 0.0])  # geometry.scale unchanged
    scene.show(moved, 0.5, -0.2, False)
    assert scene.nodes[f"{MOBILE}/plate"] is not before[f"{MOBILE}/plate"]
    assert scene.nodes[f"{MOBILE}/arm1"] is not before[f"{MOBILE}/arm1"]
    assert scene.nodes["/upslab/fixed/plate"] is before["/upslab/fixed/plate"]
    assert scene.nodes[LEG_NODES[0][0]] is before[LEG_NODES[0][0]]
    np.testing.assert_allclose(scene.nodes[LEG_NODES[0][1]].position, pose(moved, 0.5, -0.2).b[0],
                               atol=1e-9)
    replaced = [h for n, h in before.items() if scene.nodes[n] is not h]
    assert replaced and all(h._impl.removed for h in replaced)
    assert set(scene.nodes) == set(build_spec(moved))


def test_remove_then_show_again(scene: MechanismScene) -> None:
    scene.show(GEOMETRY, 0.0, 0.0, True)
    handles = list(scene.nodes.values())
    scene.remove()
    assert not scene.nodes and all(h._impl.removed for h in handles)
    scene.show(GEOMETRY, 0.3, 0.3, True)
    assert set(scene.nodes) == set(build_spec(GEOMETRY))
    scene.close()
    scene.show(GEOMETRY, 0.3, 0.3, True)  # ignored once closed
    assert scene.closed and not scene.nodes


def test_update_is_fast(scene: MechanismScene) -> None:
    scene.show(GEOMETRY, 0.0, 0.0, True)
    times = []
    for k in range(200):
        start = time.perf_counter()
        scene.show(GEOMETRY, 0.002 * k, -0.003 * k, k % 40 != 0)
        times.append(time.perf_counter() - start)
    assert float(np.median(times)) < 5e-3


def test_node_states_is_pure_and_complete() -> None:
    geometry = Geometry(r=0.5, a1=(0.2, 0.0, 0.0), a2=(-0.1, 0.2, 0.1), b1=(0.1, 0.0, -0.05),
                        b2=(0.0, 0.1, 0.0))
    first = node_states(geometry, 0.4, -0.3, True)
    assert first == node_states(geometry, 0.4, -0.3, True)
    assert list(first) == list(build_spec(geometry))


@pytest.mark.parametrize("bad", [complex(0.1, 0.2), float("nan"), "0.1"])
def test_angles_must_be_real_numbers(bad: object) -> None:
    with pytest.raises((TypeError, ValueError)):
        node_states(GEOMETRY, bad, 0.0, True)  # type: ignore[arg-type]


def test_each_update_goes_out_at_once(server: viser.ViserServer) -> None:
    """The update is flushed after its atomic block: viser would otherwise hold a message that
    comes after a quiet spell for one send window (1/60 s), and the page would draw the pose a
    frame after its plots."""
    events: list[str] = []

    class Atomic:
        def __enter__(self) -> None:
            events.append("atomic")

        def __exit__(self, *exc: object) -> None:
            events.append("end")

    mech = MechanismScene(server.scene, Atomic, lambda: events.append("flush"))
    try:
        mech.show(GEOMETRY, 0.1, 0.2, True)
        mech.show(GEOMETRY, 0.3, 0.2, True)
        assert events == ["atomic", "end", "flush"] * 2
        mech.close()
        mech.show(GEOMETRY, 0.5, 0.2, True)  # closed: nothing is sent, nothing to flush
        assert events == ["atomic", "end", "flush"] * 2
    finally:
        mech.close()
