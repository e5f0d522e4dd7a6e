// p2: the (d1, d2) plane: singular curves (blue), cusps and isolated singular points, and the
// magenta square at the current (d1, d2), which the student drags (mouse, pen or touch) or moves
// by clicking. While dragging, set_lengths goes out at most once per animation frame; the final
// position is always sent on release.
//
// The square is an element over the plot, not a trace: a new (d1, d2) moves it without a
// Plotly.react of p2, which would redraw the singular curves too (10-14 ms of every update on a
// software renderer). Every draw of the plot (new curves, zoom, pan, resize) places it again.

import { OUTLINE, SINGULAR, SQUARE } from "../colors.js";
import { axis, baseLayout, clientToData, dataToClient, draw, followSize } from "../plot.js";
import { unpackLines } from "../packed.js";

const GRAB_PX = { mouse: 14, pen: 16, touch: 26 }; // how close to the square a press grabs it
const CLICK_PX = 5;                                // a press that moves less than this is a click

export function createDPlane(container, { sendLengths, sendLengthsNow }) {
  const gd = container;
  followSize(gd);
  let singularTraces = emptySingular();
  let limits = null;
  let view = null;       // the fitted axis ranges [[x0, x1], [y0, y1]]
  let serverD = null;
  let localD = null;     // the square follows the pointer locally while dragging
  let drag = null;       // {pointerId}
  let press = null;      // {pointerId, x, y} for click-to-jump
  let sendFrame = 0;

  function layout() {
    const range = (i, key) => view?.[i] ?? (limits?.[key] ? [limits[key][0], limits[key][1]] : undefined);
    const x = range(0, "d1");
    const y = range(1, "d2");
    return baseLayout({
      xaxis: axis("d1 (m)", { range: x, autorange: !x }),
      yaxis: axis("d2 (m)", { range: y, autorange: !y }),
    });
  }

  // Frame the singular curves (and the square) rather than the whole slider range, but move the
  // frame only when the curves have moved a lot: a geometry drag must not make the axes twitch.
  function refit(singular) {
    const next = fitView(singular, serverD, limits);
    if (!next) return;
    if (!view || differs(view, next)) view = next;
  }

  function redraw() {
    const drawn = draw(gd, singularTraces, layout());
    placeSquare();
    if (!gd.dataset.squareFollows && gd.on) {
      gd.dataset.squareFollows = "1";
      gd.on("plotly_afterplot", placeSquare); // zoom, pan, autoscale, resize
    }
    return drawn;
  }

  // The square stays where the student can see it and where the sliders can go.
  function clamp(value, key) {
    const shown = gd._fullLayout?.[key === "d1" ? "xaxis" : "yaxis"]?.range;
    const range = limits?.[key];
    let lo = Math.max(shown?.[0] ?? -Infinity, range?.[0] ?? -Infinity);
    let hi = Math.min(shown?.[1] ?? Infinity, range?.[1] ?? Infinity);
    if (lo > hi) { lo = range[0]; hi = range[1]; }
    return Math.min(hi, Math.max(lo, value));
  }

  function pointerD(event) {
    const { x, y, inside } = clientToData(gd, event.clientX, event.clientY);
    return { d: [clamp(x, "d1"), clamp(y, "d2")], inside };
  }

  function nearSquare(event) {
    const d = localD ?? serverD;
    if (!d || !gd._fullLayout?.xaxis) return false;
    const [sx, sy] = dataToClient(gd, d[0], d[1]);
    const reach = GRAB_PX[event.pointerType] ?? GRAB_PX.mouse;
    return Math.hypot(event.clientX - sx, event.clientY - sy) <= reach;
  }

  const square = document.createElement("div");
  square.className = "d-square";
  square.dataset.testid = "d-square";
  square.title = "the current (d1, d2): drag me";
  square.style.background = SQUARE;
  square.style.borderColor = OUTLINE;
  square.hidden = true;
  gd.appendChild(square);
  let squareAt = null; // the (d1, d2) the square shows

  /** The square at the local (dragged) or the server's (d1, d2), on the plot's current axes. */
  function placeSquare() {
    const d = localD ?? serverD;
    const xa = gd._fullLayout?.xaxis;
    const ya = gd._fullLayout?.yaxis;
    if (!d || !xa?._length || !ya?._length) return;
    square.style.left = `${xa._offset + xa.l2p(d[0])}px`;
    square.style.top = `${ya._offset + ya.l2p(d[1])}px`;
    square.hidden = false;
    squareAt = d;
  }

  // While dragging, the square moves once per animation frame, and the new lengths go out at once
  // (latest-wins: at most one per animation frame, see socket.js), so the page knows before its
  // next frame that the state it holds is superseded.
  function scheduleSend() {
    if (localD) sendLengths(localD);
    if (sendFrame) return;
    sendFrame = requestAnimationFrame(() => {
      sendFrame = 0;
      placeSquare();
    });
  }

  // Capture phase on the plot div: we see the press before Plotly's zoom/pan handlers do, and
  // swallow it only when it grabs the square (preventDefault also stops the compatibility mouse
  // events Plotly listens to).
  gd.addEventListener("pointerdown", (event) => {
    if (event.pointerType === "mouse" && event.button !== 0) return;
    if (nearSquare(event)) {
      drag = { pointerId: event.pointerId };
      gd.setPointerCapture?.(event.pointerId);
      event.preventDefault();
      event.stopPropagation();
      gd.classList.add("dragging");
      return;
    }
    press = { pointerId: event.pointerId, x: event.clientX, y: event.clientY };
  }, true);

  gd.addEventListener("pointermove", (event) => {
    if (!drag || event.pointerId !== drag.pointerId) return;
    event.preventDefault();
    event.stopPropagation();
    localD = pointerD(event).d;
    scheduleSend();
  }, true);

  const finish = (event) => {
    if (drag && event.pointerId === drag.pointerId) {
      event.preventDefault();
      event.stopPropagation();
      if (event.type !== "pointercancel") localD = pointerD(event).d;
      if (sendFrame) { cancelAnimationFrame(sendFrame); sendFrame = 0; }
      drag = null;
      gd.classList.remove("dragging");
      gd.releasePointerCapture?.(event.pointerId);
      if (localD) sendLengthsNow(localD); // the final state always goes out
      placeSquare();
      return;
    }
    if (press && event.pointerId === press.pointerId && event.type === "pointerup") {
      const moved = Math.hypot(event.clientX - press.x, event.clientY - press.y);
      const { d, inside } = pointerD(event);
      if (moved < CLICK_PX && inside) {
        localD = d;
        sendLengthsNow(d);
        placeSquare();
      }
    }
    press = null;
  };
  // On window: Plotly covers the page with its own drag layer while a press lasts, so the release
  // of a plain click may land outside the plot div.
  window.addEventListener("pointerup", finish, true);
  window.addEventListener("pointercancel", finish, true);

  // Touch events are separate from pointer events: keep Plotly's touch pan/zoom off the square.
  for (const type of ["touchstart", "touchmove", "touchend"]) {
    gd.addEventListener(type, (event) => {
      if (drag) { event.stopPropagation(); event.preventDefault(); }
    }, { capture: true, passive: false });
  }

  return {
    gd,
    /** Where the square is: its (d1, d2) and its centre in page (client) pixels (for the tests). */
    square() {
      if (square.hidden || !squareAt) return null;
      const box = square.getBoundingClientRect();
      return { d: squareAt, x: box.left + box.width / 2, y: box.top + box.height / 2 };
    },
    update(state, changed, store) {
      let dirty = false;
      if (changed.has("welcome") && store.welcome) {
        // The square stays within the slider ranges; they frame the plane until curves arrive.
        limits = store.welcome.sliders ?? store.welcome.limits ?? null;
        dirty = true;
      }
      if (changed.has("d") && state.d) serverD = state.d;
      if (changed.has("singular") && state.singular) {
        singularTraces = buildSingular(state.singular);
        refit(state.singular);
        dirty = true;
      }
      if (changed.has("d") && state.d && !drag) {
        localD = null; // the server's answer replaces the optimistic square (a drag keeps its own)
        if (!dirty) placeSquare();
      }
      return dirty ? redraw() : undefined;
    },
  };
}

function fitView(singular, d, limits) {
  const xs = [];
  const ys = [];
  const curves = unpackLines(singular.curves);
  for (let i = 0; i < curves.x.length; i += 1) {
    if (!Number.isNaN(curves.x[i])) { xs.push(curves.x[i]); ys.push(curves.y[i]); }
  }
  for (const [x, y] of [...(singular.cusps ?? []), ...(singular.isolated_points ?? [])]) { xs.push(x); ys.push(y); }
  if (!xs.length) return null;
  if (d) { xs.push(d[0]); ys.push(d[1]); }
  const span = (values, key) => {
    let lo = Infinity;
    let hi = -Infinity;
    for (const v of values) { if (v < lo) lo = v; if (v > hi) hi = v; }
    const pad = Math.max(0.15 * (hi - lo), 0.02);
    lo -= pad;
    hi += pad;
    const bound = limits?.[key];
    if (bound) { lo = Math.max(lo, bound[0]); hi = Math.min(hi, bound[1]); }
    return [lo, hi];
  };
  return [span(xs, "d1"), span(ys, "d2")];
}

function differs(a, b) {
  return [0, 1].some((i) => {
    const width = a[i][1] - a[i][0];
    return Math.abs(a[i][0] - b[i][0]) > 0.25 * width || Math.abs(a[i][1] - b[i][1]) > 0.25 * width;
  });
}

function emptySingular() {
  return buildSingular({ curves: null, cusps: [], isolated_points: [] });
}

function buildSingular(singular) {
  const curves = unpackLines(singular.curves);
  const cusps = singular.cusps ?? [];
  const isolated = singular.isolated_points ?? [];
  return [
    {
      type: "scatter", mode: "lines", name: "singular curves", ...curves,
      line: { color: SINGULAR, width: 2 }, hoverinfo: "skip",
    },
    {
      type: "scatter", mode: "markers", name: "cusps",
      x: cusps.map((p) => p[0]), y: cusps.map((p) => p[1]),
      marker: { symbol: "triangle-up", size: 8, color: SINGULAR, line: { color: "#0b2a66", width: 1 } },
      hovertemplate: "cusp<br>d1 = %{x:.5f} m<br>d2 = %{y:.5f} m<extra></extra>",
    },
    {
      type: "scatter", mode: "markers", name: "isolated singular points",
      x: isolated.map((p) => p[0]), y: isolated.map((p) => p[1]),
      marker: { symbol: "x", size: 11, color: SINGULAR, line: { color: "#0b2a66", width: 1 } },
      hovertemplate: "isolated singular point<br>d1 = %{x:.5f} m<br>d2 = %{y:.5f} m<extra></extra>",
    },
  ];
}
