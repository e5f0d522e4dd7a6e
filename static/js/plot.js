// Shared Plotly plumbing: one config, one base layout, pi ticks and resize on container change.
// Every panel draws with Plotly.react only (it diffs; newPlot would rebuild the SVG each frame).

const Plotly = window.Plotly;

export const PI = Math.PI;

export const CONFIG = {
  displaylogo: false,
  responsive: false, // the ResizeObserver below follows the grid cell, not just the window
  scrollZoom: false,
  doubleClick: "reset",
  modeBarButtonsToRemove: ["select2d", "lasso2d", "autoScale2d", "toImage"],
};

const FONT = { family: "system-ui, -apple-system, 'Segoe UI', Roboto, 'DejaVu Sans', sans-serif", size: 13, color: "#1f2328" };

export function axis(title, extra = {}) {
  return {
    title: { text: title, font: { size: 14 }, standoff: 6 },
    // Fixed margins (below) instead of automargin: measuring the tick labels on every redraw costs
    // about a fifth of each Plotly.react, and the labels of these axes hardly change width.
    automargin: false,
    // Plotly's default ("hide past div") measures every tick label on every redraw to hide the
    // ones crossing the plot's edge; with fixed ranges and margins none does.
    ticklabeloverflow: "allow",
    gridcolor: "rgba(0,0,0,0.10)",
    zerolinecolor: "rgba(0,0,0,0.45)",
    linecolor: "#888",
    mirror: true,
    showline: true,
    ticks: "outside",
    ticklen: 4,
    ...extra,
  };
}

/** Ticks at multiples of pi/2 for angle axes. */
export const PI_TICKS = {
  tickmode: "array",
  tickvals: [-PI, -PI / 2, 0, PI / 2, PI],
  ticktext: ["−π", "−π/2", "0", "π/2", "π"],
};

export function baseLayout(extra = {}) {
  return {
    autosize: true,
    margin: { l: 64, r: 12, t: 10, b: 48 },
    font: FONT,
    paper_bgcolor: "#ffffff",
    plot_bgcolor: "#ffffff",
    showlegend: false,
    hovermode: "closest",
    hoverlabel: { font: { size: 13 } },
    dragmode: "zoom",
    uirevision: "keep", // keeps a student's zoom across updates
    ...extra,
  };
}

/** Wrap an angle (a real part) into [-pi, pi). */
export function wrap(angle) {
  const t = (((angle + PI) % (2 * PI)) + 2 * PI) % (2 * PI);
  return t - PI;
}

/** Draw (or redraw) a figure; resolves when Plotly is done. */
export function draw(gd, data, layout) {
  return Plotly.react(gd, data, layout, CONFIG);
}

/** Resize the plot whenever its container changes size (grid reflow, projector, window). */
export function followSize(gd) {
  let pending = false;
  const observer = new ResizeObserver(() => {
    if (pending) return;
    pending = true;
    requestAnimationFrame(() => {
      pending = false;
      if (gd._fullLayout && gd.offsetWidth > 0 && gd.offsetHeight > 0) Plotly.Plots.resize(gd);
    });
  });
  observer.observe(gd);
  return observer;
}

/** Page (client) coordinates of a data point of a cartesian plot: used by the drag code and by tests. */
export function dataToClient(gd, x, y) {
  const xa = gd._fullLayout.xaxis;
  const ya = gd._fullLayout.yaxis;
  const rect = gd.getBoundingClientRect();
  return [rect.left + xa._offset + xa.l2p(x), rect.top + ya._offset + ya.l2p(y)];
}

/** Data coordinates under a client point, and whether it lies inside the plot area. */
export function clientToData(gd, clientX, clientY) {
  const xa = gd._fullLayout.xaxis;
  const ya = gd._fullLayout.yaxis;
  const rect = gd.getBoundingClientRect();
  const px = clientX - rect.left - xa._offset;
  const py = clientY - rect.top - ya._offset;
  const inside = px >= 0 && px <= xa._length && py >= 0 && py <= ya._length;
  return { x: xa.p2l(px), y: ya.p2l(py), inside };
}

/** Call onSelect(label) when a point carrying an integer label in customdata is clicked.
 *  Bound once, after the first draw (gd.on exists only once Plotly owns the div). */
export function bindLabelClicks(gd, onSelect) {
  if (gd.dataset.labelClicks || !gd.on) return;
  gd.dataset.labelClicks = "1";
  gd.on("plotly_click", (event) => {
    const point = event?.points?.find((p) => Number.isInteger(p.customdata));
    if (point) onSelect(point.customdata);
  });
}
