// The client's copy of one student's state: frames are deltas (docs/protocol.md), merged here.
// Panels never read the socket: they get the merged state and the set of keys that changed,
// at most once per animation frame, however many frames arrived in between.
//
// Rendering keeps up with a drag by drawing only what the student will still see:
// - a state already superseded by new lengths on their way (the square moved again; their frame
//   comes within milliseconds) is not drawn, so the newest state never waits behind it: the
//   final state of a drag is drawn as soon as it arrives;
// - while a design slider streams geometries, the panels added as ``deferrable`` (the heavy plots
//   other than p2) draw at most every DEFER_MS; p2's curves follow every frame. When the stream
//   stops, everything is drawn.

import { PI, wrap } from "./plot.js";

export const TRAIL_LENGTH = 300; // points kept per label and per variable
const HOLD_MS = 100;  // a superseded state waits at most this long after the last drawing
const DEFER_MS = 200; // deferrable panels during a geometry stream

export class Store {
  constructor() {
    this.welcome = null;
    this.state = {};          // merged frames
    this.lastFrame = null;    // the last frame as received
    this.framesReceived = 0;
    this.error = null;        // {field, message, seq} from the server, or a local input error
    this.connection = "connecting";
    this.renderedSeq = -1;    // seq of the last state all panels finished drawing
    this.trails = { alpha: new Map(), beta: new Map() };
    this.trailsVersion = 0;
    this._changed = new Set();
    this._panels = [];        // {panel, deferrable, pending: keys changed since it last drew}
    this._scheduled = false;
    this._timer = 0;
    this._lastDrawn = -Infinity;    // when panels last drew
    this._lastDeferred = -Infinity; // when the deferrable panels last drew
    // Set by main.js from the connection: is a newer d on its way; is a geometry stream on.
    this.superseded = () => false;
    this.streaming = () => false;
  }

  addPanel(panel, { deferrable = false } = {}) {
    this._panels.push({ panel, deferrable, pending: new Set() });
  }

  applyWelcome(welcome) {
    this.welcome = welcome;
    this._changed.add("welcome");
    this._schedule();
  }

  applyFrame(frame) {
    this.lastFrame = frame;
    this.framesReceived += 1;
    for (const [key, value] of Object.entries(frame)) {
      if (key === "type") continue;
      this.state[key] = value;
      this._changed.add(key);
    }
    // The server keeps the trails too (a reload restores them) and sends them when they change;
    // without them, the client grows its own from the solutions.
    if (frame.trails) this._adoptTrails(frame.trails);
    else if (frame.solutions) this._extendTrails(frame.solutions);
    if (this.error && (this.error.local || frame.seq > (this.error.seq ?? -1))) this.setError(null);
    this._schedule();
  }

  /** An error replaces nothing: the last good state stays drawn; the status line shows it. */
  setError(error) {
    this.error = error;
    this._changed.add("error");
    this._schedule();
  }

  setConnection(connection) {
    this.connection = connection;
    this._changed.add("connection");
    this._schedule();
  }

  clearTrails() {
    this.trails.alpha.clear();
    this.trails.beta.clear();
    this.trailsVersion += 1;
    this._changed.add("trails");
    this._schedule();
  }

  /** Trail of one label as x/y arrays, broken where it wraps across +-pi. */
  trail(variable, label) {
    const points = this.trails[variable].get(label) ?? [];
    const x = [];
    const y = [];
    let previous = null;
    for (const point of points) {
      if (point === null) { x.push(null); y.push(null); previous = null; continue; }
      if (previous && Math.abs(point[0] - previous[0]) > PI) { x.push(null); y.push(null); }
      x.push(point[0]);
      y.push(point[1]);
      previous = point;
    }
    return { x, y };
  }

  /** Force every panel to redraw from the merged state (after a resize of inputs, say). */
  touch(key) {
    this._changed.add(key);
    this._schedule();
  }

  _adoptTrails(trails) {
    for (const variable of ["alpha", "beta"]) {
      const byLabel = this.trails[variable];
      byLabel.clear();
      (trails[variable] ?? []).forEach((points, label) => {
        byLabel.set(label, points.slice(-TRAIL_LENGTH).map(([re, im]) => [wrap(re), im]));
      });
    }
    this.trailsVersion += 1;
    this._changed.add("trails");
  }

  _extendTrails(solutions) {
    let grew = false;
    for (const solution of solutions) {
      for (const variable of ["alpha", "beta"]) {
        const [re, im] = solution[variable];
        const point = [wrap(re), im];
        let list = this.trails[variable].get(solution.label);
        if (!list) { list = []; this.trails[variable].set(solution.label, list); }
        const last = list[list.length - 1];
        if (last && last[0] === point[0] && last[1] === point[1]) continue; // e.g. a select frame
        list.push(point);
        if (list.length > TRAIL_LENGTH) list.splice(0, list.length - TRAIL_LENGTH);
        grew = true;
      }
    }
    if (grew) {
      this.trailsVersion += 1;
      this._changed.add("trails");
    }
  }

  _schedule() {
    if (this._scheduled) return;
    this._scheduled = true;
    requestAnimationFrame(() => this._render());
  }

  /** Draw again after ``ms`` (what was held back or deferred), unless a frame comes first. */
  _later(ms) {
    if (this._timer) return;
    this._timer = setTimeout(() => { this._timer = 0; this._schedule(); }, ms);
  }

  async _render() {
    this._scheduled = false;
    const now = performance.now();
    if (this.superseded() && now - this._lastDrawn < HOLD_MS) {
      this._later(HOLD_MS); // its successor normally comes first; if not, draw what there is
      return;
    }
    const changed = this._changed;
    this._changed = new Set();
    const defer = this.streaming() && now - this._lastDeferred < DEFER_MS;
    const seq = this.state.seq ?? -1;
    const drawing = [];
    let deferred = false;
    for (const entry of this._panels) {
      for (const key of changed) entry.pending.add(key);
      if (!entry.pending.size) continue;
      if (defer && entry.deferrable) { deferred = true; continue; }
      const keys = entry.pending;
      entry.pending = new Set();
      try {
        drawing.push(entry.panel.update(this.state, keys, this));
      } catch (error) {
        console.error("panel update failed", error); // one broken panel must not blank the others
      }
    }
    this._lastDrawn = now;
    if (!defer) this._lastDeferred = now;
    if (deferred) this._later(DEFER_MS);
    await Promise.allSettled(drawing);
    if (!deferred && seq > this.renderedSeq) this.renderedSeq = seq;
  }
}
