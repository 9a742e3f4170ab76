// The task-space mode's input (cartesian.js): the keys, a gamepad, a drag in either view, the
// depth slider, the typed target and the clutch button; and the controls showing the target.
// The drag, the slider and a typed target are absolute (they set the target, whatever the
// clutch); the keys and the stick move it by deltas, through the clutch (cartesian-stream.js).

import { $, setText } from "./dom.js";
import { fmt } from "./format.js";
import { state, setTipTarget, setTipNote, isSpatial } from "./state.js";
import { mmText } from "./cartesian-views.js";

/** A key press moves the tip this much [mm] (shift: KEY_SHIFT times as much). */
export const KEY_STEP_MM = 0.5;
export const KEY_SHIFT = 4;
/** The stick at full deflection moves the tip this fast [mm/s]. */
export const STICK_MM_S = 10;

/**
 * The input on the views `svgs` ({xy, xz}), drawn by `views` (cartesian-views.js), moving
 * the target through `stream` (cartesian-stream.js). Returns sync (the controls and the
 * markers show the target), built (the views were drawn anew: the slider's range), key,
 * gamepad and renderGamepad (its line, every frame).
 */
export function createInput(svgs, views, stream) {
  const zRange = $("tip-z");
  let gamepadClutch = false; // button 0 held (the clutch out while held)
  let gamepadName = "";
  let formEdited = false; // the typed target's fields were edited and not sent

  const op = () => state.role === "operator";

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
    views.drawMarkers();
  }

  /** The views were drawn anew for geometry `g`: the slider spans their depth. */
  function built(g) {
    zRange.min = String(Math.floor(g.zmin));
    zRange.max = String(Math.ceil(g.zmax));
    sync();
  }

  /** Move the target by d [m] (keys, stick): a delta, if the clutch is engaged. */
  function nudge(d, now) {
    if (!stream.nudge(d, now)) return;
    formEdited = false;
    sync();
  }

  /** A key in task space: true when it was one of these (the page does nothing else with it). */
  function key(e) {
    const now = performance.now();
    if (e.key === "c" || e.key === "C") {
      if (!e.repeat && !e.ctrlKey && !e.metaKey && !e.altKey) stream.toggleClutch();
      return true;
    }
    const s = ((e.shiftKey ? KEY_SHIFT : 1) * KEY_STEP_MM) / 1e3;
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
      stream.clutch(!held);
    }
    const dz = (v) => (Math.abs(v) < 0.15 ? 0 : v);
    const ax = dz(gp.axes[0] || 0), ay = dz(-(gp.axes[1] || 0)), az = dz(-(gp.axes[3] || 0));
    if (!ax && !ay && !az) return;
    const r = (STICK_MM_S / 1e3) * dt;
    nudge([ax * r, isSpatial() ? ay * r : 0, az * r], performance.now());
  }

  /** The gamepad's line: the one last seen, and whether its button A holds the clutch out. */
  function renderGamepad() {
    setText($("tip-gamepad"), gamepadName ? `Gamepad: ${gamepadName}${gamepadClutch ? " (A held: clutch out)" : ""}` : "Gamepad: none seen (press a button on one to use it).");
  }

  // ---------- events ----------

  function pointer(view, e) {
    if (!op() || !(e.buttons & 1) || !views.ready() || !state.tipTarget) return;
    const [a, b] = views.pointAt(view, e);
    const t = state.tipTarget;
    formEdited = false;
    setTipTarget(view === "xy" ? [a, b, t[2]] : [a, t[1], b]);
    sync();
    e.preventDefault();
  }
  for (const view of ["xy", "xz"]) {
    const svg = svgs[view];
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
    stream.toggleClutch();
  });

  return { sync, built, key, gamepad, renderGamepad };
}
