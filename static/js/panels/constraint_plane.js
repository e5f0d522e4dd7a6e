// p8: the real (alpha, beta) plane: curve (1) red, curve (2) blue; the real solutions are their
// intersections, drawn in their labels' colours, the selected one in the orange square. A component
// shared by both curves (self-motion, section 4.2) is drawn thick, dashed and purple.

import { CURVE1, CURVE2, OUTLINE, PLANE_BG, SELECTED, SHARED, hexOf, nameOf, outlineWidth } from "../colors.js";
import { PI, PI_TICKS, axis, baseLayout, bindLabelClicks, draw, followSize, wrap } from "../plot.js";
import { hasPoints, unpackLines } from "../packed.js";

const NO_CURVES = { curve1: null, curve2: null, intersections: [], shared: null };

export function createConstraintPlane(container, { onSelect }) {
  const gd = container;
  followSize(gd);
  let cached = { curves: null, traces: null };
  let drawn = false;

  function curveTraces(curves) {
    if (cached.curves === curves) return cached.traces; // same object: let Plotly skip the diff
    const shared = hasPoints(curves.shared);
    const points = curves.intersections ?? [];
    const traces = [
      { type: "scatter", mode: "lines", name: "curve (1)", ...unpackLines(curves.curve1),
        line: { color: CURVE1, width: 2 }, hoverinfo: "skip", showlegend: true },
      { type: "scatter", mode: "lines", name: "curve (2)", ...unpackLines(curves.curve2),
        line: { color: CURVE2, width: 2 }, hoverinfo: "skip", showlegend: true },
      { type: "scatter", mode: "lines", name: "shared (self-motion)", ...unpackLines(curves.shared),
        line: { color: SHARED, width: 7, dash: "dash" }, opacity: 0.9, hoverinfo: "skip",
        showlegend: shared, visible: shared ? true : "legendonly" },
      { type: "scatter", mode: "markers", name: "intersections",
        x: points.map((p) => p[0]), y: points.map((p) => p[1]),
        marker: { symbol: "circle-open", size: 15, color: OUTLINE, line: { width: 1.5 } },
        hoverinfo: "skip", showlegend: false },
    ];
    cached = { curves, traces };
    return traces;
  }

  return {
    gd,
    update(state, changed) {
      if (drawn && !(changed.has("curves") || changed.has("solutions") || changed.has("selected"))) return undefined;
      drawn = true;
      const real = (state.solutions ?? []).filter((s) => s.real);
      const at = (s) => [wrap(s.alpha[0]), wrap(s.beta[0])];
      const selected = real.find((s) => s.label === state.selected);
      const traces = [
        ...curveTraces(state.curves ?? NO_CURVES),
        {
          type: "scatter", mode: "markers", name: "real solutions",
          x: real.map((s) => at(s)[0]), y: real.map((s) => at(s)[1]),
          customdata: real.map((s) => s.label),
          text: real.map((s) => nameOf(s)),
          marker: {
            size: 12, color: real.map((s) => hexOf(s)),
            line: { color: OUTLINE, width: real.map((s) => outlineWidth(s)) },
          },
          hovertemplate: "%{text}<br>α = %{x:.4f} rad<br>β = %{y:.4f} rad<extra></extra>",
          showlegend: false, cliponaxis: false,
        },
        {
          type: "scatter", mode: "markers", name: "selected",
          x: selected ? [at(selected)[0]] : [], y: selected ? [at(selected)[1]] : [],
          marker: { symbol: "square-open", size: 24, color: SELECTED, line: { color: SELECTED, width: 3 } },
          hoverinfo: "skip", showlegend: false, cliponaxis: false,
        },
      ];
      const layout = baseLayout({
        plot_bgcolor: PLANE_BG,
        showlegend: true,
        legend: { orientation: "h", x: 0, y: 1.0, yanchor: "bottom", font: { size: 12 }, bgcolor: "rgba(255,255,255,0)" },
        xaxis: axis("α (rad)", { range: [-PI, PI], autorange: false, ...PI_TICKS, zeroline: false }),
        yaxis: axis("β (rad)", { range: [-PI, PI], autorange: false, ...PI_TICKS, zeroline: false }),
      });
      return draw(gd, traces, layout).then(() => bindLabelClicks(gd, onSelect));
    },
  };
}
