// The client's copy of one student's state: frames are deltas (docs/protocol.md), merged here.
// Panels never read the socket: they get the merged state and the set of keys that changed,
// at most once per animation frame, however many frames arrived in between.
//
// Rendering keeps up with a drag by drawing only what the student will still see, and the page
// stays responsive while it draws (one Plotly.react is 10-20 ms in software rendering):
// - a state that answers the newest message sent (an isolated change, the final state of a drag)
//   is drawn at once, in the next task (its plots take several frames' time: waiting for an
//   animation frame first was pure delay), the plots first, yielding once after the first plot so
//   that its 3D scene message (the server flushes it right behind the frame) is taken in; its 3D
//   pose is then drawn in the animation frame that paints the plots, so both reach the screen
//   together (holding the 3D frame back until the plots were painted cost two frames more);
//   input waiting for the frame is sent before it draws;
// - a superseded state (a newer d or geometry was sent and its frame is on its way) draws the
//   plots one per task, so a pointer move, the next frame or the 3D view gets in between; when a
//   newer frame has arrived meanwhile, the pass stops and the next one draws the newest state.
//   The plots added as ``deferrable`` draw at most every DEFER_MS then (longer when they take more
//   than a third of it), the least recently drawn first; p2 follows every frame (a design
//   slider's curves), the 3D view draws less often.

import { PI, wrap } from "./plot.js";

export const TRAIL_LENGTH = 300; // points kept per label and per variable
const DEFER_MS = 200;  // deferrable panels while the state on hand is superseded: at least this
const DEFER_SHARE = 3; // apart, and so that they take at most a third of the main thread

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
    // {panel, heavy, deferrable, pending: keys changed since it last drew, drawnAt, cost: ms}
    this._panels = [];
    this._scheduled = false;
    this._timer = 0;
    this._timerDue = 0;
    this._pass = 0;           // the current drawing pass (a newer one ends an older one)
    // Set by main.js from the connection: is a newer state on its way (a newer d or geometry was
    // sent and its frame has not come yet).
    this.superseded = () => false;
    // Set by main.js: a drag streams states: the 3D view draws less often / a final state: its
    // 3D frame draws at once.
    this.streamViews = () => {};
    this.settleViews = () => {};
    // Set by main.js: does the 3D view run on this page's thread (a browser without per-document
    // process isolation)? Then the newest state yields to it once (see _render).
    this.viewSharesThread = () => true;
    this.beforeDraw = () => {};  // set by main.js: send the input waiting for this frame first
  }

  /** ``heavy``: a plot (drawn in its own task); ``deferrable``: drawn at most every DEFER_MS while
   *  the state is superseded (implies heavy). */
  addPanel(panel, { heavy = false, deferrable = false } = {}) {
    this._panels.push({ panel, heavy: heavy || deferrable, deferrable, pending: new Set(), drawnAt: -Infinity,
                        cost: 0 });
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
    // The newest state (the end of a drag, an isolated change): its 3D frame is not spaced out.
    if (this.superseded()) {
      this._schedule();
    } else {
      this.settleViews();
      this._scheduleNow();
    }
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

  /** Draw in the next task rather than the next animation frame: for the newest state, whose
   *  plots take several frames' time anyway (the wait for the animation frame, up to 17 ms, was
   *  pure delay). A pass already scheduled draws it too. */
  _scheduleNow() {
    if (this._scheduled) return;
    this._scheduled = true;
    nextTask().then(() => this._render());
  }

  /** Draw again after ``ms`` (what was deferred), unless a frame comes first. */
  _later(ms) {
    const due = performance.now() + ms;
    if (this._timer && this._timerDue <= due) return;
    clearTimeout(this._timer);
    this._timerDue = due;
    this._timer = setTimeout(() => { this._timer = 0; this._schedule(); }, ms);
  }

  /** One drawing pass over the panels with pending changes; resolves when they are drawn (then
   *  ``renderedSeq`` is this state's seq) or when a newer frame or pass took over. */
  async _render() {
    this._scheduled = false;
    this.beforeDraw();
    const pass = ++this._pass;
    const changed = this._changed;
    this._changed = new Set();
    for (const entry of this._panels) for (const key of changed) entry.pending.add(key);
    const seq = this.state.seq ?? -1;
    let superseded = this.superseded();
    if (superseded) this.streamViews();
    // The plots that follow every frame (p2), then the deferrable plots, the least recently drawn
    // first (one a stopped pass did not reach comes first in the next). The cheap panels come
    // first while a drag streams (a stopped pass still updates them), otherwise last: the first
    // Plotly.react then does not lay out their changes too.
    const rank = (entry) => (entry.deferrable ? 2 : entry.heavy ? 1 : superseded ? 0 : 3);
    const order = [...this._panels].sort((a, b) => (rank(a) - rank(b))
      || (a.deferrable && b.deferrable && a.drawnAt !== b.drawnAt ? a.drawnAt - b.drawnAt : 0));
    const drawing = [];
    let deferred = 0;     // ms until the first deferred plot may draw
    let drew = false;     // a plot was drawn in this pass
    let yielded = false;  // this pass let other tasks in once
    // On a slow machine the plots take longer: they are then deferred longer too.
    const cost = this._panels.reduce((sum, entry) => sum + (entry.deferrable ? entry.cost : 0), 0);
    const spacing = Math.max(DEFER_MS, DEFER_SHARE * cost);
    const held = (entry) => {
      const wait = superseded && entry.deferrable ? spacing - (performance.now() - entry.drawnAt) : 0;
      if (wait > 0) deferred = deferred ? Math.min(deferred, wait) : wait;
      return wait > 0;
    };
    for (const entry of order) {
      if (!entry.pending.size || held(entry)) continue;
      // A superseded state yields between two plots (its successor, a pointer move, the 3D view get
      // in). The newest state yields only when input is waiting, and once, after its first plot,
      // if the 3D view shares this thread (its scene message is taken in then, so it draws in the
      // animation frame that paints the plots rather than one later). A yield lets the browser
      // paint what is drawn so far: a paint more per update.
      if (entry.heavy && drew && (superseded || inputPending() || (!yielded && this.viewSharesThread()))) {
        yielded = true;
        await nextTask();
        if (pass !== this._pass || (this.state.seq ?? -1) !== seq) return; // the next pass draws the newest
        superseded = this.superseded();
        if (held(entry)) continue;
      }
      const keys = entry.pending;
      entry.pending = new Set();
      try {
        const start = performance.now();
        const result = entry.panel.update(this.state, keys, this);
        if (entry.heavy && result) {
          drew = true;
          entry.drawnAt = performance.now();
          const took = entry.drawnAt - start;
          entry.cost = entry.cost ? 0.8 * entry.cost + 0.2 * took : took; // a running average
        }
        drawing.push(result);
      } catch (error) {
        console.error("panel update failed", error); // one broken panel must not blank the others
      }
    }
    if (deferred) this._later(deferred);
    await Promise.allSettled(drawing);
    if (pass !== this._pass) return;
    if (!this._panels.some((entry) => entry.pending.size) && seq > this.renderedSeq) this.renderedSeq = seq;
  }
}

/** Input events (pointer moves too) wait for the main thread. */
function inputPending() {
  return Boolean(navigator.scheduling?.isInputPending?.({ includeContinuous: true }));
}

/** Resolve in a new task (a MessageChannel message: no timer clamping), after what is queued. */
function nextTask() {
  return new Promise((resolve) => {
    const channel = new MessageChannel();
    channel.port1.onmessage = () => { channel.port1.close(); resolve(); };
    channel.port2.postMessage(null);
  });
}
