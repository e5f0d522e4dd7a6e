// The one websocket of this tab (docs/protocol.md, version 2).
//
// - hello carries the session id kept in sessionStorage, so a reload or a reconnect restores the
//   student's state (sessionStorage is per tab: two tabs are two students).
// - sendLatest() is latest-wins: an isolated change goes out at once (waiting for the next
//   animation frame would add up to 16 ms to every slider step); a flood of set_lengths/set_geometry
//   collapses to the newest message of each type, flushed once per animation frame and held back
//   while the socket is still busy sending; the server collapses again on its side.
// - Reconnects with backoff; pending latest-wins messages survive and go out after the welcome.
// - Behind a load balancer (deploy/nginx.conf) a reconnect may land on another instance, which does
//   not know this session: its welcome carries a new id. The client then re-sends its last state
//   (geometry, d, selection: kept from the frames, also in sessionStorage for a reload) and holds
//   back the new session's default frames until the restored state arrives, so nothing jumps.
//   Only the trails start afresh.

const PROTOCOL_VERSION = 2;
const SESSION_KEY = "upslab.session";
const LAST_KEY = "upslab.last";
const BUSY_BYTES = 64 * 1024;
const RESTORE_TIMEOUT_MS = 5000; // show whatever the server sends if the restore never completes

export class Connection {
  constructor({ url, onWelcome, onFrame, onError, onState }) {
    this.url = url;
    this.onWelcome = onWelcome;
    this.onFrame = onFrame;
    this.onError = onError;
    this.onState = onState;
    this.ws = null;
    this.ready = false;       // welcome received on the current socket
    this.pending = new Map(); // type -> newest message (latest-wins)
    this.queue = [];          // ordered one-off messages (select, clear_trails, ...)
    this.retry = 0;
    this._flushScheduled = false;
    this.sent = 0;
    this.asked = null;        // the session id the current socket's hello asked for
    this.last = this._loadLast(); // {geometry, d, selected} of the newest frame
    this.restoring = null;    // {d, selected, until}: the state re-sent to a new session
    this.restores = 0;        // how many times a lost session was restored (tests, the console)
    this.asking = new Map();  // type -> the newest latest-wins message written, until its frame comes
  }

  /** A change of this type was sent whose frame has not come yet: the state on hand is superseded. */
  awaiting(type) {
    return this.asking.has(type);
  }

  get session() {
    try { return sessionStorage.getItem(SESSION_KEY); } catch { return null; }
  }

  set session(id) {
    try { sessionStorage.setItem(SESSION_KEY, id); } catch { /* storage disabled: no restore */ }
  }

  connect() {
    this.onState?.(this.retry ? "reconnecting" : "connecting");
    const ws = new WebSocket(this.url);
    this.ws = ws;
    this.ready = false;
    ws.addEventListener("open", () => {
      this.asked = this.session;
      ws.send(JSON.stringify({ type: "hello", version: PROTOCOL_VERSION, session: this.asked }));
    });
    ws.addEventListener("message", (event) => this._receive(event.data));
    ws.addEventListener("close", () => {
      if (this.ws !== ws) return;
      this.ready = false;
      this.retry += 1;
      this.onState?.("disconnected");
      const delay = Math.min(5000, 250 * 2 ** Math.min(this.retry, 5));
      setTimeout(() => this.connect(), delay);
    });
  }

  /** Send now (or right after the welcome): ordered, never collapsed. */
  send(message) {
    // A new preset or a reset replaces the state: unsent slider moves would undo it.
    if (message.type === "load_preset" || message.type === "reset") this.pending.clear();
    this.queue.push(message);
    this._flush();
  }

  /** Send the newest message of this type; older unsent ones of the same type are dropped. */
  sendLatest(message) {
    this.pending.delete(message.type); // re-insert: Map order = order of the latest edits
    this.pending.set(message.type, message);
    if (this._flushScheduled) return; // one went out in this frame: the next frame sends the newest
    this._flush();
    this._scheduleFlush();
  }

  /** Send the latest-wins messages waiting for the next animation frame now (the page is about
   *  to spend that frame drawing: a pointer move must not wait for it). */
  flushLatest() {
    if (this.pending.size) this._flush();
  }

  /** Send a latest-wins message at once (the final position when a drag ends). */
  sendLatestNow(message) {
    this.pending.delete(message.type);
    this.pending.set(message.type, message);
    this._flush(true);
  }

  _receive(text) {
    let message;
    try {
      message = JSON.parse(text);
    } catch {
      this.onError?.({ field: "", message: "the server sent a message that is not JSON", local: true });
      return;
    }
    if (message.type === "welcome") {
      const lost = Boolean(this.asked) && message.session !== this.asked;
      this.session = message.session;
      this.ready = true;
      this.retry = 0;
      if (lost) this._restore();
      this.asking.clear(); // a new socket: what the old one asked is answered by its first frame
      this.onState?.("connected");
      this.onWelcome?.(message);
      this._flush(true);
    } else if (message.type === "frame") {
      if (this._holdBack(message)) return; // not remembered either: the restore target stays
      this._answered(message);
      this._remember(message);
      this.onFrame?.(message);
    } else if (message.type === "error") {
      this.restoring = null;
      this.asking.clear(); // refused: no frame will answer it
      this.onError?.(message);
    }
  }

  /** The server did not know our session (another instance, or a restart): re-send the last state. */
  _restore() {
    const last = this.last;
    if (!last || !Array.isArray(last.d)) return;
    const restore = [];
    if (last.geometry && !this.pending.has("set_geometry")) restore.push({ type: "set_geometry", geometry: last.geometry });
    if (!this.pending.has("set_lengths")) restore.push({ type: "set_lengths", d: last.d });
    if (Number.isInteger(last.selected)) restore.push({ type: "select", label: last.selected });
    this.queue.unshift(...restore);
    this.restoring = { d: last.d, selected: last.selected, until: Date.now() + RESTORE_TIMEOUT_MS };
    this.restores += 1;
  }

  /** While restoring, frames of the new session's default state are not shown. */
  _holdBack(frame) {
    const target = this.restoring;
    if (!target) return false;
    const same = (a, b) => Math.abs(a - b) <= 1e-9 * Math.max(1, Math.abs(a));
    const arrived = Array.isArray(frame.d) && same(frame.d[0], target.d[0]) && same(frame.d[1], target.d[1])
      && (!Number.isInteger(target.selected) || frame.selected === target.selected);
    if (arrived || Date.now() > target.until || this.pending.size || this.queue.length) {
      this.restoring = null;
      return false;
    }
    return true;
  }

  _remember(frame) {
    const last = { ...(this.last ?? {}), d: frame.d, selected: frame.selected };
    if (frame.geometry) last.geometry = frame.geometry;
    this.last = last;
    try { sessionStorage.setItem(LAST_KEY, JSON.stringify(last)); } catch { /* storage disabled */ }
  }

  _loadLast() {
    try { return JSON.parse(sessionStorage.getItem(LAST_KEY)) || null; } catch { return null; }
  }

  _scheduleFlush() {
    if (this._flushScheduled) return;
    this._flushScheduled = true;
    requestAnimationFrame(() => {
      this._flushScheduled = false;
      this._flush();
    });
  }

  _flush(force = false) {
    const ws = this.ws;
    if (!ws || !this.ready || ws.readyState !== WebSocket.OPEN) return;
    while (this.queue.length) this._write(this.queue.shift());
    if (!this.pending.size) return;
    if (!force && ws.bufferedAmount > BUSY_BYTES) { this._scheduleFlush(); return; }
    const messages = [...this.pending.values()];
    this.pending.clear();
    for (const message of messages) this._write(message);
  }

  _write(message) {
    this.ws.send(JSON.stringify(message));
    this.sent += 1;
    if (message.type === "set_lengths" || message.type === "set_geometry") {
      // Asking for the state on hand (the slider came back) may get no frame at all: the server
      // does not send a socket the state it has already sent it. Nothing is then on its way.
      if (this._onHand(message)) {
        this.asking.delete(message.type);
      } else {
        this.asking.set(message.type, message);
      }
    } else if (message.type === "load_preset" || message.type === "reset") {
      this.asking.clear(); // a new state: whatever was asked before is superseded by it
    }
  }

  /** The newest frame's state already is what this set_lengths / set_geometry asks for. */
  _onHand(message) {
    const last = this.last;
    if (!last) return false;
    if (message.type === "set_lengths") return sameNumbers(last.d, message.d);
    return Boolean(last.geometry) && sameNumbers(flatGeometry(last.geometry), flatGeometry(message.geometry));
  }

  /** The frame answers the newest set_lengths / set_geometry when it carries what they asked. */
  _answered(frame) {
    const lengths = this.asking.get("set_lengths");
    if (lengths && sameNumbers(frame.d, lengths.d)) this.asking.delete("set_lengths");
    const geometry = this.asking.get("set_geometry");
    if (geometry && frame.geometry && sameNumbers(flatGeometry(frame.geometry), flatGeometry(geometry.geometry))) {
      this.asking.delete("set_geometry");
    }
  }
}

/** The websocket URL of ``path`` relative to the page (a leading "/" too: "/ws" is the page's ws),
 * so the lab works under a sub-path (a page at /upslab/ opens /upslab/ws). */
export function socketUrl(path = "ws") {
  const url = new URL(path.replace(/^\/+/, ""), location.href);
  url.protocol = url.protocol === "https:" ? "wss:" : "ws:";
  url.hash = "";
  url.search = "";
  return url.href;
}

function flatGeometry(g) {
  return [g.r, ...(g.a1 ?? []), ...(g.a2 ?? []), ...(g.b1 ?? []), ...(g.b2 ?? [])];
}

function sameNumbers(a, b) {
  return Array.isArray(a) && Array.isArray(b) && a.length === b.length && a.every((x, i) => x === b[i]);
}
