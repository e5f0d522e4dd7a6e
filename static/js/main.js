// Boot: one store, one socket, eight panels. Data flows one way:
// input -> message -> server -> frame -> store (merge) -> panels (once per animation frame).

import { Connection, socketUrl } from "./socket.js";
import { Store } from "./state.js";
import { clientToData, dataToClient } from "./plot.js";
import { createStatus } from "./panels/status.js";
import { createViewer } from "./panels/viewer.js";
import { createDPlane } from "./panels/dplane.js";
import { createControls } from "./panels/controls.js";
import { createComplexPlane } from "./panels/complex_plane.js";
import { createChooser } from "./panels/chooser.js";
import { createPolynomial } from "./panels/polynomial.js";
import { createConstraintPlane } from "./panels/constraint_plane.js";

const IMAG_RANGE = [-2, 2]; // rad; p6 changes it

function boot() {
  const $ = (selector) => document.querySelector(selector);
  const store = new Store();
  let controls = null;

  const connection = new Connection({
    url: socketUrl("/ws"),
    onWelcome: (welcome) => store.applyWelcome(welcome),
    onFrame: (frame) => store.applyFrame(frame),
    onError: (error) => {
      store.setError(error);
      controls?.markInvalid(error.field);
    },
    onState: (state) => store.setConnection(state),
  });

  const localError = (error) => store.setError({ ...error, local: true });
  const select = (label) => connection.send({ type: "select", label });
  const clearTrails = () => {
    store.clearTrails();
    connection.send({ type: "clear_trails" });
  };

  const status = createStatus($("#statusbar"));
  const viewer = createViewer($("#p1"));
  const dplane = createDPlane($("#p2-plot"), {
    sendLengths: (d) => connection.sendLatest({ type: "set_lengths", d }),
    sendLengthsNow: (d) => connection.sendLatestNow({ type: "set_lengths", d }),
  });
  controls = createControls($("#p3"), {
    send: (message) => connection.send(message),
    sendLatest: (message) => connection.sendLatest(message),
    sendLatestNow: (message) => connection.sendLatestNow(message),
    onLocalError: localError,
    onPresetLoaded: clearTrails, // a new start point: old trails would draw a jump across the plane
  });
  const alphaPlane = createComplexPlane($("#p4-plot"), { variable: "alpha", onSelect: select, imagRange: IMAG_RANGE });
  const betaPlane = createComplexPlane($("#p5-plot"), { variable: "beta", onSelect: select, imagRange: IMAG_RANGE });
  const chooser = createChooser($("#p6"), {
    onSelect: select,
    onRange: (variable, range) => (variable === "alpha" ? alphaPlane : betaPlane).setImagRange(range),
    onClearTrails: clearTrails,
    onLocalError: localError,
    initialRange: IMAG_RANGE,
  });
  const polynomial = createPolynomial($("#p7-plot"));
  const constraints = createConstraintPlane($("#p8-plot"), { onSelect: select });

  // While newer lengths or a newer geometry are on their way, the heavy plots other than p2 are
  // drawn less often; every plot draws in its own task (see state.js).
  store.superseded = () => connection.awaiting("set_lengths") || connection.awaiting("set_geometry");
  store.streamViews = () => viewer.streamFrames();
  store.settleViews = () => viewer.settleFrames();
  store.viewSharesThread = () => !viewer.hook.isolated;
  store.beforeDraw = () => connection.flushLatest();
  const deferrable = new Set([alphaPlane, betaPlane, polynomial, constraints]);
  for (const panel of [status, viewer, dplane, controls, alphaPlane, betaPlane, chooser, polynomial, constraints]) {
    store.addPanel(panel, { heavy: panel === dplane, deferrable: deferrable.has(panel) });
  }

  // A small, stable hook for the browser tests (and for curious students in the console).
  const plots = { p2: dplane.gd, p4: alphaPlane.gd, p5: betaPlane.gd, p7: polynomial.gd, p8: constraints.gd };
  window.upslab = {
    store,
    connection,
    plots,
    get state() { return store.state; },
    get lastFrame() { return store.lastFrame; },
    get framesReceived() { return store.framesReceived; },
    get renderedSeq() { return store.renderedSeq; },
    get welcome() { return store.welcome; },
    get session() { return connection.session; },
    get error() { return store.error; },
    get viser() { return viewer.hook; },
    /** p2's magenta square: {d, x, y} (its (d1, d2) and centre in client pixels), or null. */
    get square() { return dplane.square(); },
    /** Client coordinates of data point (x, y) in plot p2/p4/p5/p7/p8. */
    toClient: (panel, x, y) => dataToClient(plots[panel], x, y),
    /** Data coordinates under client point (x, y) of plot p2/p4/p5/p7/p8. */
    toData: (panel, x, y) => clientToData(plots[panel], x, y),
  };

  connection.connect();
}

if (!window.Plotly) {
  document.querySelector("#status-error").hidden = false;
  document.querySelector("#status-error").textContent = "Error: plotly.js did not load; the plots cannot be drawn.";
} else {
  boot();
}
