// The task-space (Cartesian) mode: the operator panel's controls (#tip-controls) and the
// Task space panel's views and readouts (#tip-panel). The tip's target in the base frame
// (z along the straight manipulator; x and y the axes of the tendon positions, so a
// positive kappa_x bends the tip toward -x), millimetres on the page and metres on the
// wire. The target is set on the top view (x-y: drag), in the side view (x-z: drag), with
// the depth slider (z) or typed; the keys and a gamepad move it by deltas, through the
// clutch. Both views draw the sampled reachable workspace (GET /api/workspace) faint, the
// points near the target's depth (top view) or its y (side view) darker, and the target,
// the commanded tip (telemetry's tip: the tip of q) and the measured tip (tip_measured).
// Planar designs: the tip moves in the x-z plane, y is 0 (the y controls are disabled).
//
// Safety rules, with controls.js's:
// - entering the mode (or taking control in it) sends nothing: until the operator moves
//   something the target follows telemetry's tip, so the first command starts from where
//   the tip is (after STOP, too);
// - a delta is sent only while telemetry says the clutch is engaged and this page has not
//   asked for it out: with the clutch out the keys and the stick move nothing;
// - the clutch shown is telemetry's: the button asks, telemetry answers.
//
// controls.js owns the lease and the stream (its SEND_HZ): each tick it asks command() for
// the message. An absolute target goes as {"tip"} every tick once moved (the stream holds
// the pose as the curvature stream does); the keys and the stick as {"tip_delta"}: the
// motion since the last tick (a zero delta keeps the stream alive while engaged).
//
// Test hooks: #tip-panel[data-seq] (the telemetry seq the readouts were drawn from); svg
// #tip-pad (data-view "xy") and #tip-side ("xz") with data-scale [px per mm] and
// data-origin ("px py" of the base frame's origin, viewBox units); in each
// path.workspace[data-points] (the points drawn, one subpath each), g.target,
// circle.tip-commanded and path.tip-measured with data-mm ("x y z"); #tip-distance[data-mm];
// #tip-reach (shown only while telemetry's clip has tip_unreachable); #clutch[data-clutch]
// (telemetry's clutch); #tip-note.

import * as F from "./fields.js";
import { $, setText } from "./dom.js";
import { fmt } from "./format.js";
import {
  state, setTipTarget, addTipDelta, takeTipPending, tipSent, resetTip, setClutchWant, setWorkspace, setTipNote,
  isSpatial, nextSeq,
} from "./state.js";
import { designSections } from "./sections.js";

/** A key press moves the tip this much [mm] (shift: SHIFT times as much). */
export const KEY_STEP_MM = 0.5;
export const KEY_SHIFT = 4;
const SHIFT = KEY_SHIFT;
/** The stick at full deflection moves the tip this fast [mm/s]. */
const STICK_MM_S = 10;
/** A note stays this long [ms]. */
const NOTE_MS = 5000;
/** Telemetry shows a clutch request within this long, or the page says it did not [ms]. */
const CLUTCH_WAIT_MS = 3000;
/** Telemetry shows the deltas sent by then (30 Hz telemetry and the wire) [ms]. */
const DELTA_SETTLE_MS = 300;
/** Points within this of the target's depth (top view) or y (side view) are drawn darker [mm]. */
const SLICE_MM = 4;
/** The views: VIEW x VIEW (viewBox units), MARGIN for the tick labels. */
const VIEW = 240, MARGIN = 24;

const COLOURS = { target: "#e08a00", commanded: "#2f7dd1", measured: "#c62828", workspace: "#9aa3ae", slice: "#4b5563" };

const mm = (p) => (p ? p.map((v) => v * 1e3) : null);
const mmText = (p) => (p ? `[${fmt(p[0] * 1e3, 2)}, ${fmt(p[1] * 1e3, 2)}, ${fmt(p[2] * 1e3, 2)}]` : "-");
const dist = (a, b) => (a && b ? Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]) : NaN);

function setAttr(el, k, v) {
  if (el.getAttribute(k) !== v) el.setAttribute(k, v);
}

/** A round step (1, 2 or 5 times a power of ten) near `x`. */
function niceStep(x) {
  const p = 10 ** Math.floor(Math.log10(x));
  const f = x / p;
  return (f < 1.5 ? 1 : f < 3.5 ? 2 : f < 7.5 ? 5 : 10) * p;
}

/** The workspace's points [m] (readVec3 each), [] before it is loaded for this configuration. */
function workspacePoints() {
  const w = state.workspace;
  if (!w || w.config !== state.config) return [];
  return F.workspace.points(w.data).map(F.readVec3).filter((p) => p !== null);
}

/** The manipulator's length at rest [m]: the sections' bending lengths, or the one section's. */
function designLength() {
  const secs = designSections(state.config);
  if (secs) return secs.reduce((a, s) => a + (Number.isFinite(s.bendingLength) ? s.bendingLength : 0), 0) || 0.1;
  const L = state.config ? F.config.bendingLength(state.config) : undefined;
  return typeof L === "number" && L > 0 ? L : 0.1;
}

/**
 * The views' geometry [mm]: the workspace's extent (the design's length before it is
 * loaded) with a margin, one scale s [px per mm] for both views.
 */
function geometry(points) {
  let R = 0, zmin = Infinity, zmax = -Infinity;
  for (const p of points) {
    R = Math.max(R, Math.abs(p[0]), Math.abs(p[1]));
    zmin = Math.min(zmin, p[2]);
    zmax = Math.max(zmax, p[2]);
  }
  R *= 1e3;
  zmin *= 1e3;
  zmax *= 1e3;
  if (!points.length) {
    const L = designLength() * 1e3;
    [R, zmin, zmax] = [0.8 * L, -0.3 * L, L];
  }
  zmax = Math.max(zmax, 0);
  zmin = Math.min(zmin, 0);
  const pad = 0.06 * Math.max(zmax - zmin, 10);
  R = Math.max(R * 1.08, 5);
  zmin -= pad;
  zmax += pad;
  const s = Math.min((VIEW - 2 * MARGIN) / (2 * R), (VIEW - 2 * MARGIN) / (zmax - zmin));
  return { s, R, zmin, zmax, zmid: (zmin + zmax) / 2 };
}

/** The view's pixel of a point p [mm]: "xy" the top view (y up), "xz" the side view (z up). */
function project(g, view, p) {
  const px = VIEW / 2 + p[0] * g.s;
  const py = view === "xy" ? VIEW / 2 - p[1] * g.s : VIEW / 2 - (p[2] - g.zmid) * g.s;
  return [px, py];
}

/** The two coordinates [mm] a pixel of the view stands for: (x, y) or (x, z). */
function unproject(g, view, px, py) {
  const x = (px - VIEW / 2) / g.s;
  return view === "xy" ? [x, (VIEW / 2 - py) / g.s] : [x, g.zmid + (VIEW / 2 - py) / g.s];
}

/** Inside the drawing area (a little beyond the margin). */
const inView = ([px, py]) => px >= 2 && px <= VIEW - 2 && py >= 2 && py <= VIEW - 2;
/** Clamped into the drawing area (a marker beyond it sits on its edge). */
const clampView = ([px, py]) => [Math.min(VIEW - 6, Math.max(6, px)), Math.min(VIEW - 6, Math.max(6, py))];

/** The path of points [m] (dots: a zero-length subpath each, round caps) and how many were drawn. */
function dotsPath(g, view, points) {
  let d = "", n = 0;
  for (const p of points) {
    const q = project(g, view, [p[0] * 1e3, p[1] * 1e3, p[2] * 1e3]);
    if (!inView(q)) continue;
    d += `M${q[0].toFixed(1)} ${q[1].toFixed(1)}h0.01`;
    n++;
  }
  return { d: d || "M0 0", n };
}

/** The static part of one view: frame, grid, axes and their labels, the base; then the layers the frames update. */
function viewSvg(g, view) {
  const [ox, oy] = project(g, view, [0, 0, 0]);
  const vName = view === "xy" ? "y" : "z";
  let s = `<rect x="0.5" y="0.5" width="${VIEW - 1}" height="${VIEW - 1}" fill="#fafbfc" stroke="#d9dde3"/>`;
  // Grid lines at round millimetres, the axes through the origin darker.
  const step = niceStep((VIEW - 2 * MARGIN) / g.s / 5);
  const lo = (v) => Math.ceil(v / step) * step;
  const hMin = (MARGIN - VIEW / 2) / g.s, hMax = (VIEW / 2 - MARGIN) / g.s;
  for (let x = lo(hMin); x <= hMax + 1e-9; x += step) {
    const px = (VIEW / 2 + x * g.s).toFixed(1);
    s += `<line x1="${px}" y1="${MARGIN}" x2="${px}" y2="${VIEW - MARGIN}" stroke="${Math.abs(x) < 1e-9 ? "#9aa3ae" : "#eceff3"}"/>`;
    s += `<text x="${px}" y="${VIEW - MARGIN + 11}" font-size="8.5" text-anchor="middle" fill="#6b7280">${fmt(x, 0)}</text>`;
  }
  const [vMin, vMax] = view === "xy" ? [hMin, hMax] : [g.zmid - (VIEW / 2 - MARGIN) / g.s, g.zmid + (VIEW / 2 - MARGIN) / g.s];
  for (let v = lo(vMin); v <= vMax + 1e-9; v += step) {
    const py = project(g, view, view === "xy" ? [0, v, 0] : [0, 0, v])[1].toFixed(1);
    s += `<line x1="${MARGIN}" y1="${py}" x2="${VIEW - MARGIN}" y2="${py}" stroke="${Math.abs(v) < 1e-9 ? "#9aa3ae" : "#eceff3"}"/>`;
    s += `<text x="${MARGIN - 3}" y="${(Number(py) + 3).toFixed(1)}" font-size="8.5" text-anchor="end" fill="#6b7280">${fmt(v, 0)}</text>`;
  }
  s += `<text x="${VIEW - 4}" y="${VIEW - 3}" font-size="9" text-anchor="end" fill="#374151">x [mm]</text>`;
  s += `<text x="4" y="12" font-size="9" fill="#374151">${vName} [mm]</text>`;
  if (view === "xz") {
    // The base: the manipulator leaves the mount at the origin along +z.
    s += `<rect class="mount" x="${(ox - 6).toFixed(1)}" y="${oy.toFixed(1)}" width="12" height="7" fill="#cfd5dc" stroke="#8a939e"/>`;
  } else {
    s += `<circle class="base" cx="${ox.toFixed(1)}" cy="${oy.toFixed(1)}" r="2.5" fill="none" stroke="#8a939e"/>`;
  }
  const { d, n } = dotsPath(g, view, workspacePoints());
  s += `<path class="workspace" data-points="${n}" d="${d}" fill="none" stroke="${COLOURS.workspace}" stroke-opacity="0.35" stroke-width="2.4" stroke-linecap="round"/>`;
  s += `<path class="workspace-slice" d="M0 0" fill="none" stroke="${COLOURS.slice}" stroke-opacity="0.55" stroke-width="2.4" stroke-linecap="round"/>`;
  s += `<line class="reach-link" x1="0" y1="0" x2="0" y2="0" stroke="${COLOURS.target}" stroke-width="1.2" stroke-dasharray="3 3" visibility="hidden"/>`;
  s += `<g class="target" data-mm="" visibility="hidden"><circle r="7" fill="none" stroke="${COLOURS.target}" stroke-width="2"/>` +
    `<path d="M-11 0h6M5 0h6M0 -11v6M0 5v6" stroke="${COLOURS.target}" stroke-width="1.5"/></g>`;
  s += `<circle class="tip-commanded" r="4.5" cx="0" cy="0" fill="${COLOURS.commanded}" fill-opacity="0.85" data-mm="" visibility="hidden"/>`;
  s += `<path class="tip-measured" d="M0 0" stroke="${COLOURS.measured}" stroke-width="2" fill="none" data-mm="" visibility="hidden"/>`;
  return s;
}

/**
 * Wire the task-space controls to `conn` (connection.js). Returns what controls.js calls:
 * build (the design changed), enter (the mode or the lease begins), enable, command (the
 * stream's tick), key, gamepad, clutch, serverNote; and render (telemetry) and frame (every
 * animation frame) for main.js.
 */
export function createCartesian(conn) {
  const views = { xy: $("tip-pad"), xz: $("tip-side") };
  const zRange = $("tip-z");
  let g = null; // geometry(): the views' scale and extent
  let built = null; // what the static views were drawn for: {ws, length}
  let fetching = null;
  let lastDeltaAt = -Infinity;
  let slices = { xy: "", xz: "" };
  let gamepadClutch = false; // button 0 held (the clutch out while held)
  let gamepadName = "";
  let formEdited = false; // the typed target's fields were edited and not sent

  const op = () => state.role === "operator";
  const motionScale = () => {
    const m = state.config ? F.config.motionScale(state.config) : undefined;
    return typeof m === "number" && m > 0 ? m : 1;
  };
  const maxTipStep = () => {
    const m = state.config ? F.config.maxTipStep(state.config) : undefined;
    return typeof m === "number" && m > 0 ? m : 0.005;
  };
  const telemetryClutch = () => (state.telemetry && state.conn === "open" ? F.telemetry.clutch(state.telemetry) : undefined);

  /** Deltas may be sent: telemetry says engaged and this page has not asked for it out. */
  function clutchEngaged(now) {
    const w = state.clutchWant;
    if (w && !w.engaged && now - w.at < CLUTCH_WAIT_MS) return false;
    return telemetryClutch() === "engaged";
  }

  // ---------- the workspace and the views ----------

  /** GET /api/workspace for the loaded configuration (once per configuration). */
  function ensureWorkspace() {
    if (!state.config || fetching || (state.workspace && state.workspace.config === state.config)) return;
    const config = state.config;
    setText($("tip-ws-msg"), "Sampling the workspace...");
    fetching = fetch("/api/workspace")
      .then(async (r) => {
        if (!r.ok) throw new Error(`HTTP ${r.status}`);
        const data = await r.json();
        if (state.config !== config) return;
        setWorkspace(data);
        setText($("tip-ws-msg"), `${F.workspace.points(data).length} sampled reachable tips (GET /api/workspace).`);
        rebuild();
      })
      .catch((e) => setText($("tip-ws-msg"), `The workspace could not be loaded (${e.message}): the views show no reachable tips.`))
      .finally(() => {
        fetching = null;
      });
  }

  /** Draw the static views again when the workspace or the design changed. */
  function rebuild() {
    const ws = state.workspace && state.workspace.config === state.config ? state.workspace : null;
    const key = { ws, length: designLength() };
    if (g && built && built.ws === key.ws && built.length === key.length) return;
    built = key;
    g = geometry(workspacePoints());
    for (const [view, svg] of Object.entries(views)) {
      svg.setAttribute("viewBox", `0 0 ${VIEW} ${VIEW}`);
      svg.innerHTML = viewSvg(g, view);
      svg.dataset.scale = g.s.toFixed(4);
      svg.dataset.origin = project(g, view, [0, 0, 0]).map((v) => v.toFixed(2)).join(" ");
    }
    slices = { xy: "", xz: "" };
    zRange.min = String(Math.floor(g.zmin));
    zRange.max = String(Math.ceil(g.zmax));
    sync();
  }

  /** The points near the target's depth (top view) and y (side view), darker. */
  function drawSlices() {
    const t = state.tipTarget;
    if (!g || !t) return;
    const pts = workspacePoints();
    for (const view of ["xy", "xz"]) {
      const c = view === "xy" ? 2 : 1;
      const key = `${Math.round(t[c] * 2e3)} ${pts.length}`;
      if (slices[view] === key) continue;
      slices[view] = key;
      const near = pts.filter((p) => Math.abs(p[c] - t[c]) * 1e3 <= SLICE_MM);
      setAttr(views[view].querySelector(".workspace-slice"), "d", dotsPath(g, view, near).d);
    }
  }

  /** Place a marker at p [m] (null: hide it). */
  function place(view, el, p) {
    if (!p) {
      setAttr(el, "visibility", "hidden");
      return null;
    }
    const raw = project(g, view, mm(p));
    const [px, py] = clampView(raw);
    setAttr(el, "visibility", "visible");
    setAttr(el, "data-mm", mm(p).map((v) => fmt(v, 3)).join(" "));
    setAttr(el, "data-clamped", String(px !== raw[0] || py !== raw[1]));
    if (el.tagName === "circle") {
      setAttr(el, "cx", px.toFixed(1));
      setAttr(el, "cy", py.toFixed(1));
    } else if (el.tagName === "g") {
      setAttr(el, "transform", `translate(${px.toFixed(1)} ${py.toFixed(1)})`);
    } else {
      const a = 4.5;
      setAttr(el, "d", `M${(px - a).toFixed(1)} ${(py - a).toFixed(1)}L${(px + a).toFixed(1)} ${(py + a).toFixed(1)}M${(px - a).toFixed(1)} ${(py + a).toFixed(1)}L${(px + a).toFixed(1)} ${(py - a).toFixed(1)}`);
    }
    return [px, py];
  }

  /** The markers: the page's target, telemetry's commanded and measured tips. */
  function drawMarkers() {
    if (!g) return;
    const t = state.telemetry;
    const tip = t ? F.telemetry.tip(t) : null, meas = t ? F.telemetry.tipMeasured(t) : null;
    const unreachable = t ? F.telemetry.clip(t).includes("tip_unreachable") : false;
    for (const [view, svg] of Object.entries(views)) {
      const a = place(view, svg.querySelector(".target"), state.tipTarget);
      const b = place(view, svg.querySelector(".tip-commanded"), tip);
      place(view, svg.querySelector(".tip-measured"), meas);
      // Out of reach: a dashed line from the nearest reachable tip to the target.
      const link = svg.querySelector(".reach-link");
      if (a && b && unreachable) {
        setAttr(link, "x1", b[0].toFixed(1));
        setAttr(link, "y1", b[1].toFixed(1));
        setAttr(link, "x2", a[0].toFixed(1));
        setAttr(link, "y2", a[1].toFixed(1));
        setAttr(link, "visibility", "visible");
      } else setAttr(link, "visibility", "hidden");
      svg.classList.toggle("inactive", !op());
    }
    drawSlices();
  }

  /** The controls show the target: the slider, the typed fields (unless being typed in), the markers. */
  function sync() {
    const t = state.tipTarget;
    if (t) {
      const z = t[2] * 1e3;
      if (Number(zRange.max) < z) zRange.max = String(Math.ceil(z));
      if (Number(zRange.min) > z) zRange.min = String(Math.floor(z));
      zRange.value = String(z);
      setText($("tip-z-out"), `${fmt(z, 2)} mm`);
      // Not while a target is being typed (the fields edited and not sent, or the form in use).
      const typing = formEdited || $("tip-form").contains(document.activeElement);
      if (!typing) {
        $("tip-x").value = fmt(t[0] * 1e3, 2);
        $("tip-y").value = fmt(t[1] * 1e3, 2);
        $("tip-zin").value = fmt(z, 2);
      }
    }
    setText($("tip-target"), mmText(t));
    drawMarkers();
  }

  // ---------- design, mode, lease ----------

  /** The design changed: the planar note, the y controls, the keys' text; the views again. */
  function build() {
    const planar = !isSpatial();
    $("tip-planar-note").hidden = !planar;
    $("tip-y").disabled = planar || !op();
    const step = `${fmt(KEY_STEP_MM, 1)} mm a press, shift ${fmt(KEY_STEP_MM * SHIFT, 1)} mm`;
    const scale = motionScale();
    setText($("tip-keys"), `Keys: ${planar ? "\u2190/\u2192 x" : "arrows x (\u2190/\u2192) and y (\u2191/\u2193)"}, PageUp/PageDown z (${step}` +
      `${scale !== 1 ? `, x motion_scale ${scale} on the server` : ""}; a step above max_tip_step = ${fmt(maxTipStep() * 1e3, 1)} mm is clipped), ` +
      `C the clutch, space STOP. Gamepad: left stick x${planar ? "" : "/y"}, right stick (vertical) z, ${fmt(STICK_MM_S, 0)} mm/s at full deflection; button A (0) held = clutch out. ` +
      `The clutch couples the keys and the gamepad (incremental motion); the views, the slider and a typed target are absolute and move the tip whatever the clutch.`);
    if (state.mode === "tip") {
      ensureWorkspace();
      rebuild();
    }
    enable(op());
  }

  /** Start at the tip, nothing to send (the mode begins, or the lease does in it). */
  function enter() {
    const t = state.telemetry;
    resetTip(t ? F.telemetry.tip(t) : null);
    lastDeltaAt = -Infinity;
    ensureWorkspace();
    rebuild();
    sync();
  }

  function enable(on) {
    for (const id of ["tip-z", "tip-x", "tip-zin", "tip-go", "clutch"]) $(id).disabled = !on;
    $("tip-y").disabled = !on || !isSpatial();
    drawMarkers();
  }

  // ---------- the stream ----------

  /** This tick's message, or null (nothing to send). */
  function command(now) {
    if (state.mode !== "tip" || !op() || !state.touched || !state.tipTarget) return null;
    if (state.tipDirty || state.tipInput === "tip") {
      tipSent();
      return { type: "command", tip: [...state.tipTarget], seq: nextSeq() };
    }
    if (!clutchEngaged(now)) {
      takeTipPending(); // the clutch is out: the motion is dropped, never sent later
      return null;
    }
    const d = takeTipPending();
    if (d.some((v) => v !== 0)) lastDeltaAt = now;
    return { type: "command", tip_delta: d, seq: nextSeq() };
  }

  /** Move the target by d [m] (keys, stick): a delta, if the clutch is engaged. */
  function nudge(d, now) {
    if (!op() || !state.tipTarget) return;
    if (!clutchEngaged(now)) {
      setTipNote("Clutch out: the keys and the gamepad move nothing. Engage it (C, or the clutch button) to move the tip.", now, "clutch");
      return;
    }
    formEdited = false;
    if (state.tipDirty || !state.touched) {
      // An absolute move not sent yet goes first, and so does the tip itself when nothing was
      // commanded yet (or since STOP): the server adds the delta to its target, which may be
      // an old one (an unreachable target the tip stopped short of); from here it is the tip.
      tipSent();
      conn.send({ type: "command", tip: [...state.tipTarget], seq: nextSeq() });
    }
    addTipDelta(d, motionScale());
    lastDeltaAt = now;
    sync();
  }

  /** Ask for the clutch in (engaged) or out; telemetry says when it is. */
  function clutch(engaged) {
    if (!op()) return;
    conn.send({ type: "clutch", engaged });
    setClutchWant(engaged, performance.now());
    renderClutch(performance.now());
  }

  /** The clutch button and C: the other way from what telemetry (or the request on its way) says. */
  function toggleClutch() {
    const w = state.clutchWant, c = telemetryClutch();
    if (w) clutch(!w.engaged);
    else if (c === "engaged" || c === "out") clutch(c === "out");
  }

  /** A key in task space: true when it was one of these (the page does nothing else with it). */
  function key(e) {
    const now = performance.now();
    if (e.key === "c" || e.key === "C") {
      if (!e.repeat && !e.ctrlKey && !e.metaKey && !e.altKey) toggleClutch();
      return true;
    }
    const s = ((e.shiftKey ? SHIFT : 1) * KEY_STEP_MM) / 1e3;
    const d = { ArrowRight: [s, 0, 0], ArrowLeft: [-s, 0, 0], ArrowUp: [0, s, 0], ArrowDown: [0, -s, 0], PageUp: [0, 0, s], PageDown: [0, 0, -s] }[e.key];
    if (!d) return false;
    if (d[1] && !isSpatial()) {
      setTipNote("A planar design: the tip moves in the x-z plane, y is fixed at 0.", now);
      return true;
    }
    nudge(d, now);
    return true;
  }

  /** One gamepad's state, every animation frame (dt [s]): the sticks as deltas, button 0 as the clutch. */
  function gamepad(gp, dt) {
    gamepadName = gp.id || "gamepad";
    const held = !!(gp.buttons[0] && gp.buttons[0].pressed);
    if (held !== gamepadClutch) {
      gamepadClutch = held;
      clutch(!held);
    }
    const dz = (v) => (Math.abs(v) < 0.15 ? 0 : v);
    const ax = dz(gp.axes[0] || 0), ay = dz(-(gp.axes[1] || 0)), az = dz(-(gp.axes[3] || 0));
    if (!ax && !ay && !az) return;
    const r = (STICK_MM_S / 1e3) * dt;
    nudge([ax * r, isSpatial() ? ay * r : 0, az * r], performance.now());
  }

  /** The server clipped a tip_delta to max_tip_step: a notice (not an alarm). */
  function serverNote(message) {
    setTipNote(`Server: ${message || "tip_delta clipped to controller.max_tip_step"}.`, performance.now());
  }

  // ---------- telemetry and frames ----------

  function renderClutch(now) {
    const c = telemetryClutch();
    const btn = $("clutch");
    const id = c === "engaged" || c === "out" ? c : "unknown";
    if (btn.dataset.clutch !== id) btn.dataset.clutch = id;
    setAttr(btn, "aria-checked", String(c === "engaged"));
    setText(btn.querySelector(".label"), c === "engaged" ? "clutch: engaged" : c === "out" ? "clutch: OUT" : "clutch: ?");
    const w = state.clutchWant;
    let text = c === "out" ? "Out: the keys and the gamepad move nothing; the target follows the tip." : c === "engaged" ? "Engaged: the keys and the gamepad move the tip." : "Not known (no live telemetry).";
    if (w && (c === (w.engaged ? "engaged" : "out"))) setClutchWant(null);
    else if (w && now - w.at < CLUTCH_WAIT_MS) text = `Asked for the clutch ${w.engaged ? "in" : "out"}; waiting for telemetry to show it.`;
    else if (w) {
      setClutchWant(null);
      setTipNote(`The clutch was asked ${w.engaged ? "in" : "out"}, but telemetry did not show it within ${CLUTCH_WAIT_MS / 1000} s.`, now);
    }
    setText($("clutch-state"), text);
  }

  /** The readouts and markers of telemetry `t` (call when it changes, in task-space mode). */
  function render(t) {
    const now = performance.now();
    const tip = F.telemetry.tip(t), target = F.telemetry.tipTarget(t), meas = F.telemetry.tipMeasured(t);
    $("tip-panel").dataset.seq = String(F.telemetry.seq(t));
    if (!state.touched) {
      // Nothing commanded yet (or since STOP): the target is where the tip is.
      if (tip) resetTip(tip);
    } else if (state.tipInput === "delta" && target && now - lastDeltaAt > DELTA_SETTLE_MS && state.tipPending.every((v) => v === 0)) {
      // The deltas are in: the target is the server's (motion_scale and clipping included).
      setTipTarget(target, false);
    }
    if (!g) rebuild();
    sync();
    setText($("tip-commanded"), mmText(tip));
    setText($("tip-measured"), mmText(meas));
    setText($("tip-server-target"), target ? mmText(target) : "none (not in task space)");
    const d = dist(meas, target);
    const dEl = $("tip-distance");
    setAttr(dEl, "data-mm", Number.isFinite(d) ? String(d * 1e3) : "");
    setText(dEl, Number.isFinite(d) ? `${fmt(d * 1e3, 3)} mm` : "- (no task-space target)");
    const clipped = F.telemetry.tipClipped(t);
    setText($("tip-clipped"), Number.isInteger(clipped) ? String(clipped) : "-");
    const reach = $("tip-reach");
    const out = F.telemetry.clip(t).includes("tip_unreachable");
    if (reach.hidden === out) reach.hidden = !out;
    setText(reach, out
      ? `Target out of reach: going to the nearest reachable tip, ${mmText(tip)} mm${Number.isFinite(dist(tip, target)) ? `, ${fmt(dist(tip, target) * 1e3, 1)} mm from the target` : ""}.`
      : "");
  }

  /** Every animation frame: the clutch, the note's lifetime, the gamepad line. */
  function frame(now) {
    renderClutch(now);
    const n = state.tipNote;
    const note = $("tip-note");
    // A note about the clutch being out goes once it is engaged again.
    const gone = n && n.kind === "clutch" && clutchEngaged(now);
    const show = !!n && now - n.at < NOTE_MS && !gone;
    if (note.hidden === show) note.hidden = !show;
    setText(note, show ? n.text : "");
    setText($("tip-gamepad"), gamepadName ? `Gamepad: ${gamepadName}${gamepadClutch ? " (A held: clutch out)" : ""}` : "Gamepad: none seen (press a button on one to use it).");
  }

  // ---------- events ----------

  function pointer(view, e) {
    if (!op() || !(e.buttons & 1) || !g || !state.tipTarget) return;
    const svg = views[view], r = svg.getBoundingClientRect();
    const px = ((e.clientX - r.left) * VIEW) / r.width, py = ((e.clientY - r.top) * VIEW) / r.height;
    const [a, b] = unproject(g, view, px, py).map((v) => v / 1e3);
    const t = state.tipTarget;
    formEdited = false;
    setTipTarget(view === "xy" ? [a, b, t[2]] : [a, t[1], b]);
    sync();
    e.preventDefault();
  }
  for (const view of ["xy", "xz"]) {
    const svg = views[view];
    svg.addEventListener("pointerdown", (e) => {
      if (op() && e.button === 0) svg.setPointerCapture(e.pointerId);
      pointer(view, e);
    });
    svg.addEventListener("pointermove", (e) => pointer(view, e));
  }
  zRange.addEventListener("input", () => {
    const t = state.tipTarget, z = Number(zRange.value);
    if (!op() || !t || !Number.isFinite(z)) return;
    formEdited = false;
    setTipTarget([t[0], t[1], z / 1e3]);
    sync();
  });
  $("tip-form").addEventListener("submit", (e) => {
    e.preventDefault();
    if (!op()) return;
    const read = (id) => ($(id).value.trim() === "" ? NaN : Number($(id).value));
    const p = [read("tip-x"), isSpatial() ? read("tip-y") : 0, read("tip-zin")];
    if (!p.every(Number.isFinite) || p.some((v) => Math.abs(v) > 1e4)) {
      setTipNote("Target not set: x, y and z must be numbers of millimetres (within 10 m).", performance.now());
      return;
    }
    formEdited = false;
    setTipTarget(p.map((v) => v / 1e3));
    if (document.activeElement && document.activeElement.blur) document.activeElement.blur();
    sync();
  });
  $("tip-form").addEventListener("input", () => {
    formEdited = true;
  });
  $("tip-form").addEventListener("keydown", (e) => {
    // Escape: the fields show the target again.
    if (e.key === "Escape") {
      formEdited = false;
      if (document.activeElement && document.activeElement.blur) document.activeElement.blur();
      sync();
    }
  });
  $("clutch").addEventListener("click", (e) => {
    e.preventDefault();
    toggleClutch();
  });

  return { build, enter, enable, command, key, gamepad, clutch, serverNote, render, frame, sync };
}
