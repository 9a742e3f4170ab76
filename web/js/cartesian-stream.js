// The task-space mode's stream and clutch (cartesian.js): the message of each tick of
// controls.js's stream, the keys' and the stick's motion as deltas through the clutch, and
// the clutch itself, asked for by the page and shown as telemetry says. The target the
// deltas move follows telemetry's tip until something is commanded, and the server's target
// once the deltas sent are in.

import * as F from "./fields.js";
import { $, setText, setAttr } from "./dom.js";
import { state, setTipTarget, addTipDelta, takeTipPending, tipSent, resetTip, setClutchWant, setTipNote, nextSeq } from "./state.js";

/** Telemetry shows a clutch request within this long, or the page says it did not [ms]. */
const CLUTCH_WAIT_MS = 3000;
/** Telemetry shows the deltas sent by then (30 Hz telemetry and the wire) [ms]. */
const DELTA_SETTLE_MS = 300;

/** controller.motion_scale: the server's factor on a tip_delta [-]; null until the configuration is loaded. */
export function motionScale() {
  const m = state.config ? F.config.motionScale(state.config) : undefined;
  return typeof m === "number" && m > 0 ? m : null;
}

/** controller.max_tip_step: the largest scaled tip_delta [m]; null until the configuration is loaded. */
export function maxTipStep() {
  const m = state.config ? F.config.maxTipStep(state.config) : undefined;
  return typeof m === "number" && m > 0 ? m : null;
}

/** The server's task-space limits are known: until then the task-space inputs stay disabled (never a guess). */
export function limitsKnown() {
  return motionScale() !== null && maxTipStep() !== null;
}

/**
 * The stream and the clutch on `conn` (connection.js). Returns enter, follow, command,
 * nudge, clutchEngaged, clutch, toggleClutch and renderClutch.
 */
export function createStream(conn) {
  let lastDeltaAt = -Infinity;

  const op = () => state.role === "operator";
  const telemetryClutch = () => (state.telemetry && state.conn === "open" ? F.telemetry.clutch(state.telemetry) : undefined);

  /** Deltas may be sent: telemetry says engaged and this page has not asked for it out. */
  function clutchEngaged(now) {
    const w = state.clutchWant;
    if (w && !w.engaged && now - w.at < CLUTCH_WAIT_MS) return false;
    return telemetryClutch() === "engaged";
  }

  /** Start at `tip` (telemetry's; null: at the first telemetry), nothing to send. */
  function enter(tip) {
    resetTip(tip);
    lastDeltaAt = -Infinity;
  }

  /** Telemetry's tip and target [m] at `now`: the target follows them (see the top). */
  function follow(tip, target, now) {
    if (!state.touched) {
      // Nothing commanded yet (or since STOP): the target is where the tip is.
      if (tip) resetTip(tip);
    } else if (state.tipInput === "delta" && target && now - lastDeltaAt > DELTA_SETTLE_MS && state.tipPending.every((v) => v === 0)) {
      // The deltas are in: the target is the server's (motion_scale and clipping included).
      setTipTarget(target, false);
    }
  }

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

  /** Move the target by d [m] (keys, stick): a delta, if the clutch is engaged. True when it moved. */
  function nudge(d, now) {
    if (!op() || !state.tipTarget || !limitsKnown()) return false;
    if (!clutchEngaged(now)) {
      setTipNote("Clutch out: the keys and the gamepad move nothing. Engage it (C, or the clutch button) to move the tip.", now, "clutch");
      return false;
    }
    if (state.tipDirty || !state.touched) {
      // An absolute move not sent yet goes first, and so does the tip itself when nothing was
      // commanded yet (or since STOP): the server adds the delta to its target, which may be
      // an old one (an unreachable target the tip stopped short of); from here it is the tip.
      tipSent();
      conn.send({ type: "command", tip: [...state.tipTarget], seq: nextSeq() });
    }
    addTipDelta(d, motionScale());
    lastDeltaAt = now;
    return true;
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

  /** The clutch button and its line: telemetry's clutch, and a request on its way or lost. */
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

  return { enter, follow, command, nudge, clutchEngaged, clutch, toggleClutch, renderClutch };
}
