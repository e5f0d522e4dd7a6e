// p7: the graph of polynomial (3) in its bounded form P(tan(alpha/2)) cos^8(alpha/2) over
// [-pi, pi]: the real solutions are its zeros. Double and triple zeros get their own marker and a
// "x2" / "x3" label, so a tangent crossing (Fig. 3b) or a triple zero (Fig. 4b) reads as such.

import { OUTLINE, hexOf } from "../colors.js";
import { PI, PI_TICKS, axis, baseLayout, draw, followSize, wrap } from "../plot.js";
import { unpack } from "../packed.js";

const SYMBOLS = { 1: "circle", 2: "diamond", 3: "star" };
const SIZES = { 1: 12, 2: 17, 3: 21 };

export function createPolynomial(container) {
  const gd = container;
  followSize(gd);

  function zeroColor(alpha, solutions) {
    // The zero's colour is that of the real solution with this alpha (the tracker's label).
    let best = null;
    let bestGap = 1e-3;
    for (const s of solutions ?? []) {
      if (!s.real) continue;
      const gap = Math.abs(wrap(s.alpha[0] - alpha));
      if (gap < bestGap) { best = s; bestGap = gap; }
    }
    return best ? hexOf(best) : "#777777";
  }

  let drawn = false;

  return {
    gd,
    update(state, changed) {
      if (drawn && !(changed.has("polynomial") || changed.has("solutions") || changed.has("status"))) return undefined;
      drawn = true;
      const poly = state.polynomial ?? { alpha: null, value: null, zeros: [] };
      const zeros = poly.zeros ?? [];
      const mult = (z) => Math.max(1, z.multiplicity ?? 1);
      const traces = [
        {
          type: "scatter", mode: "lines", name: "polynomial (3)", x: unpack(poly.alpha), y: unpack(poly.value),
          line: { color: "#2b2d33", width: 2 },
          hovertemplate: "α = %{x:.4f} rad<br>value = %{y:.4g}<extra></extra>",
        },
        {
          type: "scatter", mode: "markers+text", name: "real zeros",
          x: zeros.map((z) => z.alpha), y: zeros.map(() => 0),
          text: zeros.map((z) => (mult(z) > 1 ? `x${mult(z)}` : "")),
          // Plotly removes a point's text element when its text is empty and does not make it again
          // for a later text at the same index: keying the points by their multiplicity too gives a
          // zero that becomes double or triple a new point, with its label.
          ids: zeros.map((z, i) => `${i}x${mult(z)}`),
          textposition: "top center",
          textfont: { size: 15, color: "#1f2328" },
          marker: {
            symbol: zeros.map((z) => SYMBOLS[mult(z)] ?? "star-diamond"),
            size: zeros.map((z) => SIZES[mult(z)] ?? 22),
            color: zeros.map((z) => zeroColor(z.alpha, state.solutions)),
            line: { color: OUTLINE, width: 1.5 },
          },
          hovertemplate: zeros.map((z) => `zero, multiplicity ${mult(z)}<br>α = %{x:.5f} rad<extra></extra>`),
          cliponaxis: false,
        },
      ];
      const layout = baseLayout({
        margin: { l: 68, r: 12, t: 10, b: 48 },
        xaxis: axis("α (rad)", { range: [-PI, PI], autorange: false, ...PI_TICKS }),
        // The server scales the values to max |value| = 1, so the tick labels keep their width: a
        // fixed margin, not automargin (which measures them and may draw the plot twice).
        yaxis: axis("P(tan(α/2))·cos⁸(α/2)", {
          zerolinewidth: 2, zerolinecolor: "#333", exponentformat: "power",
        }),
        annotations: note(state) ? [{
          text: note(state), showarrow: false, xref: "paper", yref: "paper", x: 0.5, y: 0.92,
          font: { color: "#7b1fa2", size: 14 }, bgcolor: "rgba(255,255,255,0.85)",
        }] : [],
      });
      return draw(gd, traces, layout);
    },
  };
}

/** Why this view says little: no data, or a self-motion (section 4.2: p7 is incomplete there). */
function note(state) {
  if (!state.polynomial) return "no polynomial in this frame";
  if (state.status?.kind === "self-motion") return "self-motion: the zeros do not show the continuum of solutions; see p8";
  return "";
}
