"""The lab page in real Chromium against the real app: panels, links between them, and sessions."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from conftest import Lab

pytestmark = pytest.mark.browser

ARTIFACTS = Path(__file__).resolve().parents[2] / "artifacts"

PLOTS = ("p2", "p4", "p5", "p7", "p8")
# Data of every plot, as comparable JSON: what "this panel was redrawn with new content" means.
PLOT_DATA_JS = """() => Object.fromEntries(Object.entries(upslab.plots).map(
    ([name, gd]) => [name, JSON.stringify((gd.data || []).map((t) => [t.name, t.x, t.y]))]))"""


def wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


def trace(lab: Lab, plot: str, name: str) -> dict:
    return lab.page.evaluate(
        "([plot, name]) => { const t = upslab.plots[plot].data.find((t) => t.name === name);"
        " return t ? {x: Array.from(t.x || []), y: Array.from(t.y || [])} : null; }", [plot, name])


def set_number(lab: Lab, field: str, value: float | str) -> None:
    box = lab.page.locator(f"#num-{field}")
    box.fill(str(value))
    box.press("Enter")


def wait_d(lab: Lab, d1: float | None = None, d2: float | None = None, tol: float = 1e-9) -> dict:
    lab.page.wait_for_function(
        "([d1, d2, tol]) => { const d = upslab.state.d; return d &&"
        " (d1 === null || Math.abs(d[0] - d1) <= tol) && (d2 === null || Math.abs(d[1] - d2) <= tol); }",
        arg=[d1, d2, tol], timeout=15_000)
    lab.wait_rendered()
    return lab.state()


def square_at(lab: Lab, d: list[float]) -> None:
    """p2's magenta square shows ``d`` and sits on that point of the plot (to a pixel)."""
    square = lab.page.evaluate("upslab.square")
    assert square is not None, "p2 shows no square"
    assert square["d"] == [pytest.approx(d[0]), pytest.approx(d[1])]
    x, y = lab.page.evaluate("([a, b]) => upslab.toClient('p2', a, b)", d)
    assert math.hypot(square["x"] - x, square["y"] - y) <= 1.0, (square, x, y)


def choose_preset(lab: Lab, preset: str, point: str | None) -> None:
    lab.page.locator("#preset").select_option(value=json.dumps([preset, point], separators=(",", ":")))


def viser_shot(lab: Lab) -> bytes:
    return lab.page.locator("#viser-frame").screenshot()


def wait_viser_update(lab: Lab, frames_before: int, shot_before: bytes, name: str) -> None:
    """The 3D view got scene messages and (where the scene is not hidden) shows new pixels."""
    deadline = time.monotonic() + 10
    while lab.recorder.viser_frames <= frames_before:
        assert time.monotonic() < deadline, f"the 3D view received nothing after {name}"
        lab.page.wait_for_timeout(100)
    lab.page.wait_for_timeout(500)
    shot = viser_shot(lab)
    (ARTIFACTS / f"viser-before-{name}.png").write_bytes(shot_before)
    (ARTIFACTS / f"viser-after-{name}.png").write_bytes(shot)
    assert shot != shot_before, f"the 3D view looks the same after {name}"


def wait_viser_drawn(lab: Lab) -> None:
    lab.page.wait_for_function("() => upslab.viser.loaded", timeout=30_000)
    lab.page.frame_locator("#viser-frame").locator("canvas").first.wait_for(timeout=30_000)


# ---- the page -------------------------------------------------------------------------------------


def test_page_loads_with_every_panel_drawn(lab: Lab) -> None:
    page = lab.open()
    for plot in PLOTS:
        assert page.locator(f"#{plot}-plot .main-svg").count() >= 1, f"{plot} has no plot"
    state = lab.state()
    assert len(state["solutions"]) == 8
    assert trace(lab, "p2", "singular curves")["x"], "p2: no singular curves"
    square_at(lab, state["d"])
    assert len(trace(lab, "p4", "solutions")["x"]) == 8
    assert len(trace(lab, "p5", "solutions")["x"]) == 8
    assert trace(lab, "p7", "polynomial (3)")["x"]
    assert trace(lab, "p8", "curve (1)")["x"] and trace(lab, "p8", "curve (2)")["x"]
    # d1, d2 and the 13 design numbers r, a1, a2, b1, b2.
    assert page.locator("#fields input[type=range]").count() == 15
    assert page.locator("#fields input[type=text]").count() == 15
    assert page.locator("#choose button").count() == 8
    assert page.locator("#preset option").count() >= 3
    assert page.locator("#status-text").inner_text().strip() == state["status"]["text"]
    assert page.locator("#connection").inner_text() == "connected"
    # The page may add rendering settings (software WebGL: see viewer.js) after the view's URL.
    src = page.locator("#viser-frame").get_attribute("src")
    assert src.split("?")[0] == lab.page.evaluate("upslab.welcome.viser_url")
    wait_viser_drawn(lab)
    page.wait_for_timeout(1500)  # let the 3D view settle before the screenshot and the log check
    lab.screenshot("page-initial")
    lab.recorder.assert_clean()
    assert any("/ws" in url for url in lab.recorder.requests), "the websocket was not recorded"


def test_page_layout_on_a_projector_and_a_laptop(make_lab) -> None:
    for name, size in (("projector-1920x1080", {"width": 1920, "height": 1080}),
                       ("laptop-1366x768", {"width": 1366, "height": 768}),
                       ("tablet-900x1200", {"width": 900, "height": 1200})):
        lab = make_lab(viewport=size)
        lab.open()
        boxes = lab.page.evaluate("""() => [...document.querySelectorAll('.panel')].map((p) => {
            const r = p.getBoundingClientRect(); return {id: p.id, w: r.width, h: r.height, x: r.x}; })""")
        assert len(boxes) == 8
        for box in boxes:
            assert box["w"] >= 250 and box["h"] >= 250, f"{name}: panel {box['id']} is too small: {box}"
            assert box["x"] >= 0 and box["x"] + box["w"] <= size["width"] + 1, f"{name}: {box} overflows"
        lab.screenshot(f"page-{name}")
        lab.recorder.assert_clean()


# ---- moving d1 updates everything -----------------------------------------------------------------


def test_moving_d1_updates_every_panel_and_the_3d_pose(lab: Lab) -> None:
    page = lab.open()
    wait_viser_drawn(lab)
    page.wait_for_timeout(1000)
    before = lab.state()
    plots_before = page.evaluate(PLOT_DATA_JS)
    status_before = page.locator("#status-d").inner_text()
    shot_before = viser_shot(lab)
    frames_before = lab.recorder.viser_frames

    target = round(before["d"][0] + 0.012, 4)
    set_number(lab, "d1", target)
    after = wait_d(lab, target, before["d"][1])

    plots_after = page.evaluate(PLOT_DATA_JS)
    for plot in PLOTS[1:]:
        assert plots_after[plot] != plots_before[plot], f"{plot} did not change when d1 moved"
    square_at(lab, after["d"])  # p2: its curves stay, the square moves
    assert plots_after["p2"] == plots_before["p2"]
    assert after["pose"] != before["pose"], "the pose (p1) did not change"
    assert page.locator("#status-d").inner_text() != status_before
    assert float(page.locator("#slider-d1").input_value()) == pytest.approx(target, abs=1e-3)
    wait_viser_update(lab, frames_before, shot_before, "d1")

    # The slider moves d1 too.
    slider = page.locator("#slider-d1")
    slider.fill(str(round(target - 0.02, 4)))
    wait_d(lab, round(target - 0.02, 4), None, tol=2e-4)
    lab.screenshot("d1-moved")
    lab.recorder.assert_clean()


def test_a_burst_of_slider_inputs_ends_on_the_final_state(lab: Lab) -> None:
    """Slider floods collapse (never a backlog): 40 d1 inputs in one task, then 20 a2 y inputs, each
    superseding the last; the page ends with every panel drawn from the final values."""
    page = lab.open()
    wait_viser_drawn(lab)
    before = lab.state()
    sent_before = page.evaluate("upslab.connection.sent")
    burst = """([id, values]) => { const s = document.getElementById(id);
        for (const v of values) { s.value = String(v); s.dispatchEvent(new Event('input', {bubbles: true})); }
        return Number(s.value); }"""
    d1 = page.evaluate(burst, ["slider-d1", [round(before["d"][0] + 2e-4 * k, 4) for k in range(1, 41)]])
    after = wait_d(lab, d1, before["d"][1])
    # Leading edge plus one per animation frame: far fewer messages than inputs.
    assert page.evaluate("upslab.connection.sent") - sent_before < 10
    square_at(lab, [d1, before["d"][1]])
    assert page.evaluate("upslab.renderedSeq") >= after["seq"]

    y = before["geometry"]["a2"][1]
    a21 = page.evaluate(burst, ["slider-a21", [round(y + 1e-3 * k, 3) for k in range(1, 21)]])
    page.wait_for_function(
        "(v) => upslab.state.geometry.a2[1] === v && upslab.renderedSeq >= upslab.state.seq", arg=a21,
        timeout=15_000)
    state = lab.state()
    # The plots deferred during the geometry stream (p4 here) caught up: they show the final state.
    alpha = sorted(round(wrap(s["alpha"][0]), 6) for s in state["solutions"])
    drawn = trace(lab, "p4", "solutions")
    assert sorted(round(x, 6) for x in drawn["x"]) == alpha
    lab.recorder.assert_clean()


# Every drawing pass of the store: the state it started with and whether it ended with every panel
# drawn (renderedSeq reached that state's seq).
RECORD_PASSES_JS = """() => {
    const store = upslab.store, render = store._render.bind(store);
    window.__passes = [];
    store._render = async function () {
        const rec = { seq: store.state.seq, a21: store.state.geometry.a2[1], complete: null };
        window.__passes.push(rec);
        await render();
        rec.complete = store.renderedSeq >= rec.seq;
    };
}"""


def test_the_final_state_of_a_design_drag_is_drawn_in_full_by_its_first_pass(lab: Lab) -> None:
    """While a design slider streams geometries the heavy plots other than p2 draw less often; the
    final geometry (its frame answers the last message) is drawn in full at once, not after a
    deferral."""
    page = lab.open()
    wait_viser_drawn(lab)
    page.evaluate(RECORD_PASSES_JS)
    slider = page.locator("#slider-a21")
    box = slider.bounding_box()
    y = box["y"] + box["height"] / 2
    x0 = box["x"] + box["width"] / 2
    page.mouse.move(x0, y)
    page.mouse.down()
    for k in range(1, 41):  # one way, so the final value differs from every state drawn before
        page.mouse.move(x0 + 1.5 * k, y)
        page.wait_for_timeout(15)
    value = float(slider.input_value())
    page.wait_for_function(
        "(v) => upslab.state.geometry.a2[1] === v && upslab.renderedSeq >= upslab.state.seq", arg=value,
        timeout=15_000)
    page.wait_for_timeout(300)
    page.mouse.up()
    final_seq = lab.state()["seq"]
    passes = page.evaluate("window.__passes")
    first = next(p for p in passes if p["seq"] == final_seq)
    assert first["a21"] == value
    assert first["complete"], f"the final geometry's first pass left panels to draw later: {passes[-4:]}"
    lab.recorder.assert_clean()


def test_asking_for_the_state_on_hand_leaves_nothing_on_its_way(lab: Lab) -> None:
    """A slider that comes back to the state on hand may get no frame (the server does not send a
    socket a state it has); the page must not keep waiting for one (its plots would stay deferred)."""
    page = lab.open()
    before = lab.state()
    d1 = before["d"][0]
    there_and_back = """([v, back]) => { const s = document.getElementById('slider-d1');
        for (const x of [v, back]) {
            s.value = String(x);
            s.dispatchEvent(new Event('input', {bubbles: true}));
        } }"""
    page.evaluate(there_and_back, [round(d1 + 0.004, 4), d1])
    page.wait_for_function("() => !upslab.connection.awaiting('set_lengths')", timeout=10_000)
    lab.wait_rendered()
    page.wait_for_timeout(500)
    after = lab.state()
    assert after["d"][0] == pytest.approx(d1)
    assert not page.evaluate("upslab.connection.awaiting('set_lengths')")
    assert page.evaluate("upslab.renderedSeq") >= after["seq"]
    lab.recorder.assert_clean()


# ---- p2: the magenta square -------------------------------------------------------------------------


def square_client(lab: Lab) -> tuple[float, float]:
    d = lab.state()["d"]
    x, y = lab.page.evaluate("([a, b]) => upslab.toClient('p2', a, b)", d)
    return x, y


def pixel(lab: Lab) -> float:
    """One screen pixel of p2 in metres (input events land on whole or half pixels)."""
    return lab.page.evaluate("""() => {
        const xa = upslab.plots.p2._fullLayout.xaxis, ya = upslab.plots.p2._fullLayout.yaxis;
        return Math.max((xa.range[1] - xa.range[0]) / xa._length,
                        (ya.range[1] - ya.range[0]) / ya._length); }""")


def test_dragging_the_magenta_square_moves_d(lab: Lab) -> None:
    page = lab.open()
    before = lab.state()
    sent_before = page.evaluate("upslab.connection.sent")
    ranges_before = page.evaluate("[upslab.plots.p2.layout.xaxis.range, upslab.plots.p2.layout.yaxis.range]")
    sx, sy = square_client(lab)
    dx, dy = 70.0, 45.0
    expected = page.evaluate("([x, y]) => upslab.toData('p2', x, y)", [sx + dx, sy + dy])
    page.mouse.move(sx, sy)
    page.mouse.down()
    for i in range(1, 16):
        page.mouse.move(sx + dx * i / 15, sy + dy * i / 15)
        page.wait_for_timeout(20)
    page.mouse.up()
    after = wait_d(lab, expected["x"], expected["y"], tol=pixel(lab))
    assert after["d"][0] > before["d"][0] and after["d"][1] < before["d"][1]
    sent = page.evaluate("upslab.connection.sent") - sent_before
    assert sent >= 2, f"expected set_lengths during the drag, not only at the end (sent {sent})"
    square_at(lab, after["d"])
    # Plotly did not zoom instead: the axes are unchanged.
    ranges_after = page.evaluate("[upslab.plots.p2.layout.xaxis.range, upslab.plots.p2.layout.yaxis.range]")
    assert ranges_after == ranges_before
    lab.screenshot("p2-dragged")
    lab.recorder.assert_clean()


def test_the_square_follows_a_zoom_of_p2(lab: Lab) -> None:
    page = lab.open()
    d = lab.state()["d"]
    square_at(lab, d)
    before = page.evaluate("[upslab.square.x, upslab.square.y]")
    page.evaluate("([x, y]) => Plotly.relayout(upslab.plots.p2, {'xaxis.range': [x - 0.02, x + 0.06], "
                  "'yaxis.range': [y - 0.05, y + 0.01]})", d)
    page.wait_for_function("(before) => upslab.square && upslab.square.x !== before[0]", arg=before,
                           timeout=5_000)
    square_at(lab, d)
    lab.recorder.assert_clean()


def test_clicking_in_the_d_plane_jumps_there(lab: Lab) -> None:
    page = lab.open()
    sx, sy = square_client(lab)
    tx, ty = sx - 50.0, sy - 35.0
    expected = page.evaluate("([x, y]) => upslab.toData('p2', x, y)", [tx, ty])
    page.mouse.click(tx, ty)
    wait_d(lab, expected["x"], expected["y"], tol=pixel(lab))
    lab.recorder.assert_clean()


def test_dragging_the_square_by_touch(make_lab) -> None:
    lab = make_lab(has_touch=True)
    page = lab.open()
    sx, sy = square_client(lab)
    dx, dy = -40.0, 30.0
    expected = page.evaluate("([x, y]) => upslab.toData('p2', x, y)", [sx + dx, sy + dy])
    cdp = lab.context.new_cdp_session(page)
    cdp.send("Input.dispatchTouchEvent", {"type": "touchStart", "touchPoints": [{"x": sx, "y": sy}]})
    for i in range(1, 11):
        cdp.send("Input.dispatchTouchEvent",
                 {"type": "touchMove", "touchPoints": [{"x": sx + dx * i / 10, "y": sy + dy * i / 10}]})
        page.wait_for_timeout(20)
    cdp.send("Input.dispatchTouchEvent", {"type": "touchEnd", "touchPoints": []})
    wait_d(lab, expected["x"], expected["y"], tol=pixel(lab))
    lab.recorder.assert_clean()


# ---- p4 click selects in p5, p8 and p1 --------------------------------------------------------------


def pick_solution(lab: Lab, state: dict) -> dict:
    """A real solution, not the selected one, well apart from the others in p4 (clickable)."""
    points = {}
    for s in state["solutions"]:
        points[s["label"]] = lab.page.evaluate("([a, b]) => upslab.toClient('p4', a, b)",
                                               [wrap(s["alpha"][0]), s["alpha"][1]])
    best, best_gap = None, 0.0
    for s in state["solutions"]:
        if s["label"] == state["selected"] or not s["real"]:
            continue
        x, y = points[s["label"]]
        gap = min(math.hypot(x - u, y - v) for label, (u, v) in points.items() if label != s["label"])
        if gap > best_gap:
            best, best_gap = s, gap
    assert best is not None and best_gap > 12, "no well-separated real solution to click in p4"
    return {**best, "client": points[best["label"]]}


def test_clicking_a_solution_in_p4_selects_it_everywhere(lab: Lab) -> None:
    page = lab.open()
    wait_viser_drawn(lab)
    page.wait_for_timeout(1000)
    before = lab.state()
    target = pick_solution(lab, before)
    shot_before = viser_shot(lab)
    frames_before = lab.recorder.viser_frames
    x, y = target["client"]
    page.mouse.move(x, y)
    page.wait_for_timeout(100)
    page.mouse.click(x, y)
    page.wait_for_function("(label) => upslab.state.selected === label", arg=target["label"], timeout=10_000)
    lab.wait_rendered()
    after = lab.state()
    assert after["pose"]["label"] == target["label"]
    assert after["pose"]["alpha"] == pytest.approx(target["alpha"][0], abs=1e-6)
    assert after["pose"] != before["pose"]
    p4 = trace(lab, "p4", "selected")
    p5 = trace(lab, "p5", "selected")
    p8 = trace(lab, "p8", "selected")
    assert p4["x"] == [pytest.approx(wrap(target["alpha"][0]))]
    assert p5["x"] == [pytest.approx(wrap(target["beta"][0]))]
    assert p5["y"] == [pytest.approx(target["beta"][1])]
    assert p8["x"] == [pytest.approx(wrap(target["alpha"][0]))]
    assert p8["y"] == [pytest.approx(wrap(target["beta"][0]))]
    assert page.locator(f"#choose-{target['label']}").get_attribute("aria-pressed") == "true"
    wait_viser_update(lab, frames_before, shot_before, "select")
    lab.screenshot("p4-selected")
    lab.recorder.assert_clean()


def test_p6_chooser_selects_and_a_complex_pose_is_flagged(lab: Lab) -> None:
    page = lab.open()
    state = lab.state()
    complex_label = next(s["label"] for s in state["solutions"] if not s["real"])
    page.locator(f"#choose-{complex_label}").click()
    page.wait_for_function("(label) => upslab.state.selected === label", arg=complex_label)
    lab.wait_rendered()
    note = page.locator("#pose-note")
    assert note.is_visible()
    assert "not assemblable: complex solution, real parts shown" in note.inner_text()
    real_label = next(s["label"] for s in state["solutions"] if s["real"])
    page.locator(f"#choose-{real_label}").click()
    page.wait_for_function("(label) => upslab.state.selected === label", arg=real_label)
    lab.wait_rendered()
    assert not note.is_visible()
    lab.recorder.assert_clean()


# ---- presets and status -------------------------------------------------------------------------


def test_presets_show_the_right_status(lab: Lab) -> None:
    page = lab.open()
    presets = page.evaluate("upslab.welcome.presets")
    seen = {}
    for preset in presets:
        for point in preset["points"]:
            choose_preset(lab, preset["name"], point["name"])
            state = wait_d(lab, point["d"][0], point["d"][1], tol=1e-9)
            page.wait_for_function(
                "(g) => JSON.stringify(upslab.state.geometry) === JSON.stringify(g)", arg=preset["geometry"])
            lab.wait_rendered()
            state = lab.state()
            text = page.locator("#status-text").inner_text()
            assert text == state["status"]["text"]
            seen[(preset["name"], point["name"])] = (state["status"]["kind"], text)
            lab.screenshot(f"preset-{preset['name']}-{point['name']}")
    kind, text = seen[("paper-default", "fig2")]
    assert kind == "regular" and text.startswith("4 real, 4 complex"), text
    kind, text = seen[("paper-default", "cusp")]
    assert kind == "cusp" and "threefold" in text, text  # which colours: the tracker's labelling
    kind, text = seen[("paper-aligned-0", "isolated-singularity")]
    assert kind == "self-motion" and text.startswith("self-motion"), text
    # Reset: back to paper-default at its first point.
    page.locator("#reset").click()
    wait_d(lab, 0.314, 0.242)
    assert page.locator("#status-text").inner_text().startswith("4 real, 4 complex")
    lab.recorder.assert_clean()


# ---- errors ---------------------------------------------------------------------------------------


def test_invalid_numbers_show_an_error_and_keep_the_state(lab: Lab) -> None:
    page = lab.open()
    before = lab.state()
    error = page.locator("#status-error")

    set_number(lab, "r", "abc")  # not a number: caught in the page
    error.wait_for(state="visible")
    assert "r" in error.inner_text() and "not a number" in error.inner_text()
    assert page.locator("#num-r").get_attribute("aria-invalid") == "true"

    set_number(lab, "d1", "-5")  # a number the server refuses: its message names the field and range
    page.wait_for_function("() => upslab.error && !upslab.error.local"
                           " && document.querySelector('#status-error').textContent.includes('d1')",
                           timeout=10_000)
    assert page.locator("#num-d1").get_attribute("aria-invalid") == "true"
    page.wait_for_timeout(300)
    assert lab.state()["d"] == before["d"] and lab.state()["seq"] == before["seq"]
    assert page.locator("#status-text").inner_text() == before["status"]["text"]

    set_number(lab, "d1", round(before["d"][0] + 0.005, 4))  # a good value clears the error
    wait_d(lab, round(before["d"][0] + 0.005, 4), None)
    error.wait_for(state="hidden")
    lab.screenshot("error-cleared")
    lab.recorder.assert_clean()


# ---- trails and ranges ---------------------------------------------------------------------------


def test_trails_grow_and_clear(lab: Lab) -> None:
    page = lab.open()
    page.locator("#clear-trails").click()
    d1 = lab.state()["d"][0]
    for step in range(1, 6):
        set_number(lab, "d1", round(d1 + 0.002 * step, 4))
        wait_d(lab, round(d1 + 0.002 * step, 4), None)
    red = trace(lab, "p4", "red trail")
    assert len([x for x in red["x"] if x is not None]) >= 5
    assert len([x for x in trace(lab, "p5", "blue trail")["x"] if x is not None]) >= 5
    lab.screenshot("trails")
    page.locator("#clear-trails").click()
    page.wait_for_function("() => upslab.plots.p4.data.filter((t) => t.name.endsWith('trail'))"
                           ".every((t) => t.x.filter((v) => v !== null).length <= 1)", timeout=10_000)
    lab.recorder.assert_clean()


def test_imaginary_ranges_of_p4_and_p5(lab: Lab) -> None:
    page = lab.open()
    for variable, plot in (("alpha", "p4"), ("beta", "p5")):
        page.locator(f"#im-{variable}-min").fill("-3")
        page.locator(f"#im-{variable}-max").fill("3.5")
        page.locator(f"#im-{variable}-max").press("Enter")
        page.wait_for_function(f"() => JSON.stringify(upslab.plots.{plot}.layout.yaxis.range) === '[-3,3.5]'")
    page.locator("#im-alpha-min").fill("5")
    page.locator("#im-alpha-min").press("Enter")
    page.locator("#status-error").wait_for(state="visible")
    assert page.evaluate("JSON.stringify(upslab.plots.p4.layout.yaxis.range)") == "[-3,3.5]"
    lab.recorder.assert_clean()


# ---- sessions ------------------------------------------------------------------------------------


def test_two_browser_contexts_keep_independent_state(make_lab) -> None:
    alice, bob = make_lab(), make_lab()
    alice.open()
    bob.open()
    assert alice.page.evaluate("upslab.session") != bob.page.evaluate("upslab.session")
    assert alice.page.evaluate("upslab.welcome.viser_url") != bob.page.evaluate("upslab.welcome.viser_url")
    bob_before = bob.state()

    target = round(bob_before["d"][0] + 0.01, 4)
    set_number(alice, "d1", target)
    wait_d(alice, target, None)
    label = next(s["label"] for s in alice.state()["solutions"] if s["label"] != alice.state()["selected"])
    alice.page.locator(f"#choose-{label}").click()
    alice.page.wait_for_function("(label) => upslab.state.selected === label", arg=label)

    bob.page.wait_for_timeout(500)
    bob_after = bob.state()
    assert bob_after["d"] == bob_before["d"]
    assert bob_after["selected"] == bob_before["selected"]
    assert bob_after["seq"] == bob_before["seq"]
    alice.recorder.assert_clean()
    bob.recorder.assert_clean()


def test_reload_restores_the_students_state(lab: Lab) -> None:
    page = lab.open()
    session = page.evaluate("upslab.session")
    target = round(lab.state()["d"][1] - 0.01, 4)
    set_number(lab, "d2", target)
    wait_d(lab, None, target)
    label = next(s["label"] for s in lab.state()["solutions"] if s["label"] != lab.state()["selected"])
    page.locator(f"#choose-{label}").click()
    page.wait_for_function("(label) => upslab.state.selected === label", arg=label)
    page.reload()
    lab.wait_ready()
    state = lab.state()
    assert page.evaluate("upslab.session") == session
    assert state["d"][1] == pytest.approx(target)
    assert state["selected"] == label
    assert page.locator("#num-d2").input_value() == str(target)
    lab.recorder.assert_clean()


def test_the_3d_view_runs_in_a_process_of_its_own(lab: Lab) -> None:
    """The page and the 3D view share an origin but not a thread: the viser page's
    Document-Isolation-Policy gives it a process, so its scripts and WebGL frames leave the plots'
    thread alone (app/viser_bridge.py)."""
    page = lab.open()
    wait_viser_drawn(lab)
    assert page.evaluate("upslab.viser.isolated") is True
    viewer = next(f for f in page.frames if "/viser/s/" in f.url)
    assert viewer.evaluate("self.origin") == page.evaluate("self.origin")
    assert viewer.evaluate("crossOriginIsolated") is True
    # Half a second of work in the 3D view's thread: the page's timers keep running meanwhile.
    viewer.evaluate("setTimeout(() => { const t = performance.now(); "
                    "while (performance.now() - t < 500) {} }, 100)")
    longest = page.evaluate("""() => new Promise((done) => {
      let last = performance.now(), longest = 0, ticks = 0;
      const timer = setInterval(() => {
        const t = performance.now();
        longest = Math.max(longest, t - last);
        last = t;
        if (++ticks === 80) { clearInterval(timer); done(longest); }
      }, 10);
    })""")
    assert longest < 250, f"the page stalled {longest:.0f} ms while the 3D view was busy"
    lab.recorder.assert_clean()


def test_a_3d_view_in_the_pages_process_follows_too(lab_in_process: Lab) -> None:
    """Without the policy the 3D view shares the page's thread: the page yields to it once per
    update, steers its frames by the same messages, and it shows every change."""
    lab = lab_in_process
    page = lab.open()
    wait_viser_drawn(lab)
    page.wait_for_timeout(1000)
    assert page.evaluate("upslab.viser.isolated") is False
    viewer = next(f for f in page.frames if "/viser/s/" in f.url)
    assert viewer.evaluate("crossOriginIsolated") is False
    before = lab.state()
    shot_before = viser_shot(lab)
    frames_before = lab.recorder.viser_frames
    target = round(before["d"][0] + 0.012, 4)
    set_number(lab, "d1", target)
    wait_d(lab, target, before["d"][1])
    wait_viser_update(lab, frames_before, shot_before, "d1-in-process")
    lab.recorder.assert_clean()


def test_the_3d_view_after_moves_matches_a_fresh_one(lab: Lab) -> None:
    """However few frames the lean-frames script lets viser draw (one for poses alone, two when
    React commits too, e.g. a leg's rod length), the picture settles on the state: moved there
    step by step, it looks exactly as the same state drawn afresh after a reload."""
    page = lab.open()
    wait_viser_drawn(lab)
    start = lab.state()["d"]
    for k in range(1, 4):  # d2 moves change leg 2's rod length (props); d1 moves are poses alone
        set_number(lab, "d2", round(start[1] - 0.006 * k, 4))
        wait_d(lab, None, round(start[1] - 0.006 * k, 4))
        set_number(lab, "d1", round(start[0] + 0.004 * k, 4))
        wait_d(lab, round(start[0] + 0.004 * k, 4), None)
    page.wait_for_timeout(1500)
    moved = viser_shot(lab)
    page.reload()
    lab.wait_ready()
    wait_viser_drawn(lab)
    page.wait_for_function("() => upslab.viser.loaded", timeout=30_000)
    page.wait_for_timeout(2500)
    fresh = viser_shot(lab)
    (ARTIFACTS / "viser-moved.png").write_bytes(moved)
    (ARTIFACTS / "viser-fresh.png").write_bytes(fresh)
    assert moved == fresh, "the 3D view after the moves differs from a fresh view of that state"
    lab.recorder.assert_clean()


# ---- degenerate cases: multiple zeros (p7) and self-motion (p8) ------------------------------------


def test_p7_marks_double_and_triple_zeros(lab: Lab) -> None:
    """The drawing rule, fed a frame with a double and a triple real zero (the engine's numbers at the
    paper's singular points are only nearly multiple, so the frame is made up here)."""
    page = lab.open()
    page.evaluate("""() => {
        const s = upslab.state, alpha = [], value = [];
        for (let i = 0; i <= 200; i += 1) { const a = -Math.PI + i * Math.PI / 100;
            alpha.push(a); value.push((a - 1) ** 2 * (a + 1) ** 3 * a / 40); }
        const packed = (values) => ({dtype: "f4", scale: 1, data: btoa(String.fromCharCode(
            ...new Uint8Array(new Float32Array(values).buffer)))});  // docs/protocol.md, Packed
        upslab.store.applyFrame({type: "frame", seq: s.seq + 1000, d: s.d, selected: s.selected, pose: s.pose,
            polynomial: {alpha: packed(alpha), value: packed(value),
                         zeros: [{alpha: -1, multiplicity: 3}, {alpha: 0, multiplicity: 1},
                                 {alpha: 1, multiplicity: 2}]}});
    }""")
    lab.wait_rendered()
    zeros = page.evaluate("""() => { const t = upslab.plots.p7.data.find((t) => t.name === 'real zeros');
        return {x: t.x, text: t.text, symbol: t.marker.symbol, size: t.marker.size}; }""")
    assert zeros["x"] == [-1, 0, 1]
    assert zeros["text"] == ["x3", "", "x2"]
    assert len(set(zeros["symbol"])) == 3 and zeros["size"][0] > zeros["size"][2] > zeros["size"][1]
    assert page.locator("#p7-plot text", has_text="x3").count() == 1
    assert page.locator("#p7-plot text", has_text="x2").count() == 1
    lab.screenshot("p7-multiple-zeros")
    lab.recorder.assert_clean()


def test_self_motion_is_highlighted_in_p8(lab: Lab) -> None:
    page = lab.open()
    choose_preset(lab, "paper-aligned-0", "isolated-singularity")
    page.wait_for_function("() => upslab.state.status && upslab.state.status.kind === 'self-motion'",
                           timeout=20_000)
    lab.wait_rendered()
    state = lab.state()
    shared = page.evaluate("""() => {
        const t = upslab.plots.p8.data.find((t) => t.name.startsWith('shared'));
        return {n: Array.from(t.x).filter((v) => v !== null && !Number.isNaN(v)).length, width: t.line.width,
                dash: t.line.dash,
                visible: t.visible}; }""")
    assert state["curves"]["shared"]["x"]["data"], "the engine reports no shared component here"
    assert shared["n"] > 10 and shared["width"] >= 5
    assert shared["dash"] == "dash" and shared["visible"] is True
    present = {s["label"] for s in state["solutions"]}
    for label in range(8):
        assert page.locator(f"#choose-{label}").is_disabled() == (label not in present)
    assert "see p8" in page.locator("#status-text").inner_text()
    assert page.locator("#p7-plot text", has_text="self-motion").count() == 1
    lab.recorder.assert_clean()
