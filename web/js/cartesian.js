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
//
// The modules, by job: this one wires the mode to controls.js and draws the Task space
// panel's readouts; cartesian-views.js the two views (geometry, drawing, the workspace);
// cartesian-input.js the keys, the gamepad, a drag, the slider, the typed target and the
// clutch button; cartesian-stream.js each tick's message, the deltas and the clutch.

import * as F from "./fields.js";
import { $, setText, setAttr } from "./dom.js";
import { fmt } from "./format.js";
import { state, setTipNote, isSpatial } from "./state.js";
import { createViews, mmText, dist } from "./cartesian-views.js";
import { createStream, motionScale, maxTipStep, limitsKnown } from "./cartesian-stream.js";
import { createInput, KEY_STEP_MM, KEY_SHIFT, STICK_MM_S } from "./cartesian-input.js";

export { KEY_STEP_MM, KEY_SHIFT };

/** A note stays this long [ms]. */
const NOTE_MS = 5000;

/**
 * Wire the task-space controls to `conn` (connection.js). Returns what controls.js calls:
 * build (the design changed), enter (the mode or the lease begins), enable, command (the
 * stream's tick), key, gamepad, clutch, serverNote; and render (telemetry) and frame (every
 * animation frame) for main.js.
 */
export function createCartesian(conn) {
  const svgs = { xy: $("tip-pad"), xz: $("tip-side") };
  const views = createViews(svgs, (g) => input.built(g));
  const stream = createStream(conn);
  const input = createInput(svgs, views, stream);
  const { sync } = input;

  const op = () => state.role === "operator";

  // ---------- design, mode, lease ----------

  /** The design changed: the planar note, the y controls, the keys' text; the views again. */
  function build() {
    const planar = !isSpatial();
    $("tip-planar-note").hidden = !planar;
    $("tip-y").disabled = planar || !op();
    const step = `${fmt(KEY_STEP_MM, 1)} mm a press, shift ${fmt(KEY_STEP_MM * KEY_SHIFT, 1)} mm`;
    const scale = motionScale(), maxStep = maxTipStep();
    const clipped = maxStep === null ? "max_tip_step not known yet" : `a step above max_tip_step = ${fmt(maxStep * 1e3, 1)} mm is clipped`;
    setText($("tip-keys"), `Keys: ${planar ? "\u2190/\u2192 x" : "arrows x (\u2190/\u2192) and y (\u2191/\u2193)"}, PageUp/PageDown z (${step}` +
      `${scale !== null && scale !== 1 ? `, x motion_scale ${scale} on the server` : ""}; ${clipped}), ` +
      `C the clutch, space STOP. Gamepad: left stick x${planar ? "" : "/y"}, right stick (vertical) z, ${fmt(STICK_MM_S, 0)} mm/s at full deflection; button A (0) held = clutch out. ` +
      `The clutch couples the keys and the gamepad (incremental motion); the views, the slider and a typed target are absolute and move the tip whatever the clutch.`);
    if (state.mode === "tip") {
      views.ensureWorkspace();
      views.rebuild();
    }
    enable(op());
  }

  /** Start at the tip, nothing to send (the mode begins, or the lease does in it). */
  function enter() {
    const t = state.telemetry;
    stream.enter(t ? F.telemetry.tip(t) : null);
    views.ensureWorkspace();
    views.rebuild();
    sync();
  }

  /** The inputs on (`on`: this page operates) once the server's task-space limits are known. */
  function enable(on) {
    on = on && limitsKnown();
    for (const id of ["tip-z", "tip-x", "tip-zin", "tip-go", "clutch"]) $(id).disabled = !on;
    $("tip-y").disabled = !on || !isSpatial();
    views.drawMarkers();
  }

  /** The server clipped a tip_delta to max_tip_step: a notice (not an alarm). */
  function serverNote(message) {
    setTipNote(`Server: ${message || "tip_delta clipped to controller.max_tip_step"}.`, performance.now());
  }

  // ---------- telemetry and frames ----------

  /** The readouts and markers of telemetry `t` (call when it changes, in task-space mode). */
  function render(t) {
    const now = performance.now();
    const tip = F.telemetry.tip(t), target = F.telemetry.tipTarget(t), meas = F.telemetry.tipMeasured(t);
    $("tip-panel").dataset.seq = String(F.telemetry.seq(t));
    stream.follow(tip, target, now);
    if (!views.ready()) views.rebuild();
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
    stream.renderClutch(now);
    const n = state.tipNote;
    const note = $("tip-note");
    // A note about the clutch being out goes once it is engaged again.
    const gone = n && n.kind === "clutch" && stream.clutchEngaged(now);
    const show = !!n && now - n.at < NOTE_MS && !gone;
    if (note.hidden === show) note.hidden = !show;
    setText(note, show ? n.text : "");
    input.renderGamepad();
  }

  return { build, enter, enable, command: stream.command, key: input.key, gamepad: input.gamepad, clutch: stream.clutch, serverNote, render, frame, sync };
}
