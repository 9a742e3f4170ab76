// The console's one state object, and the only functions that change it.
// Other modules read `state` freely; they change it through the functions below.

import * as F from "./fields.js";

export const state = {
  /** The WebSocket is open. */
  connected: false,
  /** "observer" or "operator": this page holds the operator lease. */
  role: "observer",
  /** The latest hello message. */
  hello: null,
  /** GET /api/config and GET /api/feasibility. */
  config: null,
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
  /** The last command's sequence number. */
  seq: 0,
  /** Reconnection attempts since the last open connection. */
  retry: 0,
  /** Render times of the last frames [ms]. */
  frames: [],
};

// ---------- updates ----------

export function setConnected(open) {
  state.connected = open;
  if (open) state.retry = 0;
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
}

export function setFeasibility(f) {
  state.feas = f;
}

export function setTelemetry(m, now) {
  state.telemetry = m;
  state.lastTelemetryAt = now;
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
  if (touched) state.touched = true;
}

/** Start the controls at q (the current commanded pose). */
export function setKappaFromQ(q) {
  state.kappa = [q.kappa[0], q.kappa[1]];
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

// ---------- derived ----------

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
