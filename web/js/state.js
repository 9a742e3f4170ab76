// The console's one state object, and the only functions that change it.
// Other modules read `state` freely; they change it through the functions below.

import * as F from "./fields.js";

export const state = {
  /** The WebSocket is open. */
  connected: false,
  /** "connecting", "open" or "closed". */
  conn: "connecting",
  /** Connections opened so far: what belongs to one connection carries its epoch. */
  epoch: 0,
  /** The operator token this page holds (typed into a token field; never stored). */
  token: "",
  /** What this page last asked the server for: `{kind: "auth" | "stop", epoch}` or null. */
  action: null,
  /** The last server error: `{code, message, action, role, epoch, at}` or null. */
  error: null,
  /** The epoch in which this page's token stop was honoured (0: none). */
  tokenStopEpoch: 0,
  /** The configuration panel's note: `{text, config}`, shown while `config` is current. */
  configNote: null,
  /** The largest |tension| seen since the design loaded [N] (the bars' ceiling without max_tension). */
  tensionPeak: 0,
  /** Wall-clock time of the latest telemetry [ms since the epoch]. */
  lastTelemetryWall: 0,
  /** "observer" or "operator": this page holds the operator lease. */
  role: "observer",
  /** The latest hello message. */
  hello: null,
  /** GET /api/config and GET /api/feasibility. */
  config: null,
  /** GET /api/config/keys: every key's unit, values and default (fields.js configKeys). */
  configKeys: null,
  feas: null,
  /** The latest telemetry message, as the server sent it. */
  telemetry: null,
  lastTelemetryAt: 0,
  /** Telemetry (or the design) changed since the last render. */
  dirty: false,
  /** The operator moved a control since taking control (nothing is sent before). */
  touched: false,
  /** The commanded curvature [1/m], [kx, ky] (ky = 0 on planar designs). */
  kappa: [0, 0],
  /**
   * Designs of several sections: each section's commanded curvature [1/m], [kx, ky] (ky = 0
   * on planar designs), base first; empty on one-section designs.
   */
  sectionKappa: [],
  /** The section (0-based) the keys and the gamepad move on a design of several sections. */
  selected: 0,
  /** The last command's sequence number. */
  seq: 0,
  /** Reconnection attempts since the last open connection. */
  retry: 0,
  /** Render times of the last frames [ms]. */
  frames: [],
  /**
   * The recording as GET or POST /api/recording last answered (`{state, path, error, ...}`)
   * and when [performance.now() ms], or null: the path and the error detail, which
   * telemetry does not carry.
   */
  recording: null,
  recordingAt: 0,
  /** A request to /api/recording is on its way. */
  recordingBusy: false,
  /** The recording panel's note: `{text, error, state, at}`, shown while the recording's state is `state`. */
  recordingNote: null,
  /** The feedback switch's GET and PUT of /api/config are on their way. */
  feedbackBusy: false,
  /**
   * The feedback mode the server took from this page and when [performance.now() ms]:
   * `{mode, at}` until telemetry shows it, else null.
   */
  feedbackWant: null,
  /** The feedback switch's note: `{text, error, mode, at}`, shown while telemetry's feedback is `mode`. */
  feedbackNote: null,
  /** What the operator commands: "curvature" (q, the pads and sliders) or "tip" (task space). */
  mode: "curvature",
  /**
   * Task space: the tip target this page commands, [x, y, z] [m] in the base frame (y = 0 on
   * planar designs), or null until telemetry gives the tip it starts at.
   */
  tipTarget: null,
  /**
   * What the task-space stream sends: "tip" (the absolute target: pad, side view, slider,
   * typed) or "delta" (keys and gamepad: tip_delta, through the clutch).
   */
  tipInput: "tip",
  /** The absolute target moved since the stream last sent it. */
  tipDirty: false,
  /** Keys' and the gamepad's motion not sent yet, [dx, dy, dz] [m] before motion_scale. */
  tipPending: [0, 0, 0],
  /** The clutch this page asked for: `{engaged, at}` until telemetry shows it, else null. */
  clutchWant: null,
  /** GET /api/workspace (fields.js workspace) and the configuration it was sampled for: `{data, config}`, or null. */
  workspace: null,
  /** The task-space note (a clipped tip_delta, a key with the clutch out): `{text, at, kind}`, or null. */
  tipNote: null,
};

// ---------- updates ----------

export function setConnected(open) {
  state.connected = open;
  if (open) {
    state.retry = 0;
    state.epoch++;
  }
}

/** "connecting", "open" or "closed". */
export function setConn(c) {
  state.conn = c;
}

export function setToken(t) {
  state.token = t || "";
}

/** This page asks for `kind` ("auth" or "stop"): earlier errors no longer apply. */
export function noteAction(kind) {
  state.action = { kind, epoch: state.epoch };
  state.error = null;
}

/** The server refused something with `code`. */
export function setError(code, message, now) {
  const a = state.action && state.action.epoch === state.epoch ? state.action.kind : null;
  state.error = { code, message, action: a, role: state.role, epoch: state.epoch, at: now };
}

/** The error that still applies now: same connection, same role, not expired. */
export function currentError(now, ttl) {
  const e = state.error;
  if (!e || e.epoch !== state.epoch || e.role !== state.role) return null;
  if (ttl[e.code] !== undefined && now - e.at > ttl[e.code]) return null;
  return e;
}

export function setTokenStopped() {
  state.tokenStopEpoch = state.epoch;
}

/** The configuration panel's note, for the configuration loaded now. */
export function setConfigNote(text) {
  state.configNote = { text, config: state.config };
}

/** The delay before the next reconnection attempt [ms] (0.5 s doubling, at most 5 s). */
export function nextRetryDelay() {
  return Math.min(5000, 500 * 2 ** state.retry++);
}

/** Set the role; returns the previous one. */
export function setRole(role) {
  const was = state.role;
  state.role = role;
  return was;
}

export function setHello(m) {
  state.hello = m;
}

export function setConfig(c) {
  state.config = c;
  state.tensionPeak = 0;
}

export function setConfigKeys(k) {
  state.configKeys = k;
}

export function setFeasibility(f) {
  state.feas = f;
}

export function setTelemetry(m, now, wall) {
  state.telemetry = m;
  state.lastTelemetryAt = now;
  state.lastTelemetryWall = wall;
  for (const t of F.telemetry.tensions(m)) if (typeof t === "number" && Math.abs(t) > state.tensionPeak) state.tensionPeak = Math.abs(t);
  state.dirty = true;
}

export function markDirty() {
  state.dirty = true;
}

/** True (and cleared) when a render is due. */
export function takeDirty() {
  const d = state.dirty;
  state.dirty = false;
  return d;
}

export function setTouched(t) {
  state.touched = t;
  if (t) clearStoppedError();
}

/** A token stop's note goes once the operator commands again. */
function clearStoppedError() {
  if (state.error && state.error.code === "stopped") state.error = null;
}

/** Set the commanded curvature, clipped to max_curvature; planar designs keep ky = 0. */
export function setKappa([x, y], touched = true) {
  const m = maxCurvature();
  const n = Math.hypot(x, y);
  if (n > m) {
    x *= m / n;
    y *= m / n;
  }
  state.kappa = [x, isSpatial() ? y : 0];
  if (touched) setTouched(true);
}

/** Start the controls at q (the current commanded pose). */
export function setKappaFromQ(q) {
  state.kappa = [q.kappa[0], q.kappa[1]];
}

/** A design of `k` sections (0 or 1: none): every section straight, the proximal one selected. */
export function resetSections(k) {
  state.sectionKappa = k >= 2 ? Array.from({ length: k }, () => [0, 0]) : [];
  state.selected = 0;
}

/**
 * Set section j's commanded curvature, clipped to `max` (its max_curvature); planar designs
 * keep ky = 0. `touched`: the operator moved it (commands may be sent).
 */
export function setSectionKappa(j, [x, y], max, touched = true) {
  if (j < 0 || j >= state.sectionKappa.length || !Number.isFinite(x) || !Number.isFinite(y)) return;
  const n = Math.hypot(x, y);
  if (n > max) {
    x *= max / n;
    y *= max / n;
  }
  state.sectionKappa[j] = [x, isSpatial() ? y : 0];
  state.selected = j;
  if (touched) setTouched(true);
}

/** Start the section controls at `qs` (the current q, section by section). */
export function setSectionsFromQ(qs) {
  if (!qs || qs.length !== state.sectionKappa.length) return;
  state.sectionKappa = qs.map((q) => [q.kappa[0], q.kappa[1]]);
}

/** The section the keys and the gamepad move. */
export function selectSection(j) {
  if (j >= 0 && j < state.sectionKappa.length) state.selected = j;
}

/** "curvature" or "tip": what the operator commands. */
export function setMode(m) {
  state.mode = m === "tip" ? "tip" : "curvature";
}

/**
 * Set the task-space target [m] (null: none yet); planar designs keep y = 0. `touched`: the
 * operator moved it (commands may be sent); an absolute target takes over from the keys'
 * deltas not sent yet.
 */
export function setTipTarget(p, touched = true) {
  if (p !== null && !(Array.isArray(p) && p.length === 3 && p.every(Number.isFinite))) return;
  state.tipTarget = p ? [p[0], isSpatial() ? p[1] : 0, p[2]] : null;
  if (touched) {
    state.tipInput = "tip";
    state.tipDirty = true;
    state.tipPending = [0, 0, 0];
    setTouched(true);
  }
}

/** Keys or stick moved the tip by `d` [m] (before motion_scale): a delta to send; planar: dy = 0. */
export function addTipDelta(d, scale) {
  const dd = [d[0], isSpatial() ? d[1] : 0, d[2]];
  state.tipPending = state.tipPending.map((v, i) => v + dd[i]);
  // The target as the server will make it (telemetry corrects it once the deltas are in).
  if (state.tipTarget) state.tipTarget = state.tipTarget.map((v, i) => v + dd[i] * scale);
  state.tipInput = "delta";
  setTouched(true);
}

/** The deltas not sent yet (cleared). */
export function takeTipPending() {
  const d = state.tipPending;
  state.tipPending = [0, 0, 0];
  return d;
}

/** The stream sent the absolute target. */
export function tipSent() {
  state.tipDirty = false;
}

/** Start task space at `tip` (telemetry's; null: at the first telemetry), nothing to send. */
export function resetTip(tip) {
  state.tipTarget = tip ? [tip[0], isSpatial() ? tip[1] : 0, tip[2]] : null;
  state.tipInput = "tip";
  state.tipDirty = false;
  state.tipPending = [0, 0, 0];
}

/** The clutch this page asked for (null: nothing awaited). */
export function setClutchWant(engaged, now) {
  state.clutchWant = engaged === null ? null : { engaged, at: now };
}

export function setWorkspace(data) {
  state.workspace = data ? { data, config: state.config } : null;
}

/** The task-space note; `kind` "clutch": it goes once the clutch is engaged again. */
export function setTipNote(text, now, kind = "") {
  state.tipNote = text ? { text, at: now, kind } : null;
}

export function nextSeq() {
  return ++state.seq;
}

/** Record one render time; returns the statistics every 30 frames, else null. */
export function recordFrame(dt) {
  const fr = state.frames;
  fr.push(dt);
  if (fr.length > 600) fr.shift();
  if (fr.length % 30 !== 0) return null;
  const f = [...fr].sort((x, y) => x - y);
  const p = (q) => f[Math.min(f.length - 1, Math.floor(q * f.length))];
  return { n: f.length, p50_ms: p(0.5), p99_ms: p(0.99), max_ms: f[f.length - 1] };
}

/** GET or POST /api/recording answered `status` (at `now`, performance.now()). */
export function setRecording(status, now) {
  state.recording = status;
  state.recordingAt = now;
}

export function setRecordingBusy(b) {
  state.recordingBusy = b;
}

/** The recording panel's note, about the recording state `recState` (after the request). */
export function setRecordingNote(text, error, recState, now) {
  state.recordingNote = { text, error, state: recState, at: now };
}

export function setFeedbackBusy(b) {
  state.feedbackBusy = b;
}

/**
 * The server took feedback = `mode` at `now` (null: nothing awaited); `saved`: what its
 * answer said about a restart (http.js's savedText).
 */
export function setFeedbackWant(mode, now, saved = "") {
  state.feedbackWant = mode ? { mode, at: now, saved } : null;
}

/** The feedback switch's note, about telemetry's feedback mode `mode`. */
export function setFeedbackNote(text, error, mode, now) {
  state.feedbackNote = { text, error, mode, at: now };
}

/**
 * The server took a configuration with controller.feedback = `mode`: the loaded
 * configuration says so too (the form shows its own copy; see plant.js).
 */
export function setConfigFeedback(mode) {
  if (state.config) F.setFeedback(state.config, mode);
}

// ---------- derived ----------

/**
 * The telemetry is stale: the connection is down, or nothing arrived for 1 s (30 periods
 * at the default 30 Hz, 5 at 5 Hz).
 */
export function isStale(now) {
  if (!state.telemetry) return false;
  const hz = state.hello ? F.hello.telemetryHz(state.hello) : 0;
  const limit = Math.max(1000, hz > 0 ? 5000 / hz : 1000);
  return state.conn !== "open" || now - state.lastTelemetryAt > limit;
}

/** The bars' ceiling [N]: controller.max_tension, else the largest tension seen (at least 1 N). */
export function tensionCeiling() {
  const m = state.config ? F.config.maxTension(state.config) : null;
  if (typeof m === "number" && m > 0) return { value: m, source: "max_tension" };
  return { value: Math.max(1, state.tensionPeak), source: "peak" };
}

/** A spatial design: tendon positions are [x, y]. */
export function isSpatial() {
  const t = state.config ? F.config.tendons(state.config)[0] : undefined;
  return !!(t && Array.isArray(F.config.tendon.position(t)));
}

export function maxCurvature() {
  return state.config ? F.config.maxCurvature(state.config) : 100;
}

export function tendonNames() {
  if (state.config) return F.config.tendons(state.config).map((t) => F.config.tendon.name(t));
  return state.hello ? F.hello.tendons(state.hello) : [];
}
