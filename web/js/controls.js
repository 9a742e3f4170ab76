// The operator panel: the token and the lease, the curvature slider (planar) or pad
// (spatial), the axial strain, stop and reset, keys and gamepad, and the command stream.
// A design of several sections has a pad (or slider) and a strain per section instead
// (section-pads.js), commanded in the sections form at the same cadence, under the same rules.
// The mode switch "curvature | tip (Cartesian)" trades them for the task-space controls
// (cartesian.js): tip targets and tip deltas on the same stream, under the same rules.
//
// Safety rules this panel keeps:
// - nothing is sent that could move the catheter unless this page holds the operator lease
//   and the operator has touched a control since taking it;
// - on taking control the controls start at the catheter's current commanded q, so the
//   steady command stream holds the pose instead of jumping;
// - switching the mode sends nothing by itself: the task-space target starts at the tip,
//   the curvature controls at the current q, and nothing is sent until a control moves;
// - losing the lease or the connection disables every control at once;
// - STOP (in the header) is everyone's: the operator's plain stop, or for anyone else a
//   stop with the token (asked for when the page holds none).
//
// The panel never writes its message: messages.js derives it from the state every frame.

import * as F from "./fields.js";
import { $ } from "./dom.js";
import { fmt } from "./format.js";
import {
  state, setRole, setTouched, setKappa, setKappaFromQ, nextSeq, isSpatial, maxCurvature, setToken, noteAction,
  setError, setTokenStopped, resetSections, setMode, markDirty,
} from "./state.js";
import { designSections } from "./sections.js";
import { plantQs } from "./plant.js";
import { createSectionPads, drawPad as drawPadOn, INACTIVE } from "./section-pads.js";
import { createCartesian, KEY_STEP_MM, KEY_SHIFT } from "./cartesian.js";

/** Commands per second while operator: well inside command_timeout_ms; the server holds if these stop. */
const SEND_HZ = 20;

/**
 * Wire the panel to `conn` (connection.js). Returns what the rest of the page calls:
 * role changes, the lease and error notices, design changes, the gamepad poll and the
 * strain the controls command now.
 */
export function createControls(conn) {
  const kappaRange = $("kappa"); // the planar slider; spatial designs hand the id #kappa to the pad
  const pad = $("pad");
  const eps = $("eps"), epsAuto = $("eps-auto");
  const pads = createSectionPads();
  const cart = createCartesian(conn);
  let sendTimer = null;
  let multiDesign = false;

  function role(r) {
    const was = setRole(r);
    $("role").textContent = r;
    const op = r === "operator";
    for (const id of ["eps", "eps-auto", "reset", "release"]) $(id).disabled = !op;
    $("handover").disabled = !op;
    kappaRange.disabled = !op;
    eps.disabled = !op || epsAuto.checked;
    pads.enable(op);
    cart.enable(op);
    if (op && was !== "operator") {
      // Start the controls at the current pose: no jump on taking control.
      if (state.mode === "tip") cart.enter();
      else startCurvature();
      setTouched(false);
      sync();
      startSending();
    }
    if (!op) stopSending();
  }

  /**
   * Start the curvature controls at the current commanded pose. That is q less the
   * feedback's correction (q itself without feedback): sent back as a command, q would add
   * the correction to the target a second time.
   */
  function startCurvature() {
    const target = state.telemetry ? plantQs(state.telemetry).target : null;
    if (pads.active) {
      pads.startAt(target);
    } else {
      const q = target && target.length === 1 ? target[0] : null;
      if (q) {
        setKappaFromQ(q);
        if (!epsAuto.checked) eps.value = q.eps;
      }
    }
  }

  /** The mode switch: "curvature" or "tip". Nothing is sent until a control moves. */
  function switchMode(m) {
    if (m === state.mode) return;
    setMode(m);
    if (state.mode === "tip") cart.enter();
    else startCurvature();
    setTouched(false);
    layout();
    sync();
    pads.sync();
    markDirty();
  }

  /** Which controls show: the mode's, and of the curvature ones the design's. */
  function layout() {
    const sp = isSpatial(), multi = multiDesign, tip = state.mode === "tip";
    const show = (id, on) => {
      if ($(id).hidden === on) $(id).hidden = !on;
    };
    show("kappa-row", !tip && !sp && !multi);
    show("pad-row", !tip && sp && !multi);
    show("eps-row", !tip && !multi);
    show("section-controls", !tip && multi);
    show("tip-controls", tip);
    show("tip-panel", tip);
    const main = document.querySelector("main");
    if (main.classList.contains("tip") !== tip) main.classList.toggle("tip", tip);
    $("mode-curvature").setAttribute("aria-checked", String(!tip));
    $("mode-tip").setAttribute("aria-checked", String(tip));
    $("control-panel").dataset.mode = state.mode;
    const k = pads.count;
    $("keys-hint").textContent = tip
      ? `keys: ${sp ? "arrows x/y" : "\u2190/\u2192 x"}, PageUp/PageDown z (${KEY_STEP_MM} mm a press, shift ${KEY_STEP_MM * KEY_SHIFT} mm), C clutch, space = stop; gamepad left stick${sp ? "" : " (x)"}, right stick z, A held = clutch out`
      : multi
        ? `keys: 1-${k} select a section, ${sp ? "arrows" : "\u2190/\u2192"} its curvature, shift = faster, space = stop; gamepad left stick, shoulder buttons select`
        : "keys: \u2190/\u2192 (\u2191/\u2193) curvature, shift = faster, space = stop; gamepad left stick";
  }

  // ---------- commands ----------
  function autoEps() {
    // Eq. (36): eps_min(max_curvature), from the design's feasible region.
    const f = state.feas, c = state.config;
    const def = f ? F.feasibility.defaultEps(f) : undefined;
    if (typeof def === "number" && c && F.config.axialStrain(c) === "auto") return def;
    if (f && !F.feasibility.spatial(f)) {
      const lo = F.feasibilityPlanar.epsMin(f);
      if (lo.length) return Math.max(...lo.filter((x) => typeof x === "number"));
    }
    return typeof def === "number" ? def : 0.1;
  }

  function currentEps() {
    if (epsAuto.checked) return autoEps();
    // An emptied box is no strain (Number("") would be 0): nothing is sent until it is one.
    return eps.value.trim() === "" ? NaN : Number(eps.value);
  }

  function commandNow() {
    if (state.role !== "operator" || !state.touched) return;
    if (state.mode === "tip") {
      const m = cart.command(performance.now());
      if (m) conn.send(m);
      return;
    }
    if (pads.active) {
      // Exactly one entry per section, base first.
      const sections = pads.command();
      if (sections) conn.send({ type: "command", sections, seq: nextSeq() });
      return;
    }
    const e = currentEps();
    if (!Number.isFinite(e)) return;
    const kappa = isSpatial() ? [state.kappa[0], state.kappa[1]] : state.kappa[0];
    conn.send({ type: "command", kappa, eps: e, seq: nextSeq() });
  }

  function startSending() {
    stopSending();
    sendTimer = setInterval(commandNow, 1000 / SEND_HZ);
  }

  function stopSending() {
    if (sendTimer) clearInterval(sendTimer);
    sendTimer = null;
  }

  function move(k) {
    setKappa(k);
    sync();
  }

  /** Keys and stick: the curvature by (dx, dy) [1/m]; on several sections, the selected one's. */
  function nudge(dx, dy) {
    if (pads.active) pads.nudge(dx, dy);
    else move([state.kappa[0] + dx, state.kappa[1] + (isSpatial() ? dy : 0)]);
  }

  function sync() {
    const m = maxCurvature();
    kappaRange.min = -m;
    kappaRange.max = m;
    if (!isSpatial()) kappaRange.value = state.kappa[0];
    $("kappa-out").textContent = fmt(state.kappa[0], 1);
    $("pad-out").textContent = `[${fmt(state.kappa[0], 1)}, ${fmt(state.kappa[1], 1)}] 1/m`;
    drawPad();
  }

  // ---------- the 2-D pad (spatial designs) ----------
  function drawPad() {
    drawPadOn(pad, state.kappa, maxCurvature(), state.role === "operator" ? "#2f7dd1" : INACTIVE);
  }


  function padEvent(e) {
    if (state.role !== "operator" || !(e.buttons & 1)) return;
    const r = pad.getBoundingClientRect(), m = maxCurvature();
    const x = ((e.clientX - r.left) / r.width - 0.5) * 2 * m * (pad.width / (pad.width - 8));
    const y = -((e.clientY - r.top) / r.height - 0.5) * 2 * m * (pad.height / (pad.height - 8));
    move([x, y]);
  }

  // Gamepad: the left stick is a curvature *rate*, so letting go holds the pose.
  const shoulders = {};
  function pollGamepad(dt) {
    if (state.role !== "operator" || !navigator.getGamepads) return;
    for (const gp of navigator.getGamepads()) {
      if (!gp) continue;
      if (state.mode === "tip") {
        // Task space: the sticks move the tip (tip deltas), button 0 is the clutch.
        cart.gamepad(gp, dt);
        if (gp.buttons[1] && gp.buttons[1].pressed) $("stop").click();
        break;
      }
      const dz = (v) => (Math.abs(v) < 0.15 ? 0 : v);
      const ax = dz(gp.axes[0] || 0), ay = dz(-(gp.axes[1] || 0));
      if (ax || ay) {
        const rate = pads.active ? pads.selectedMax() : maxCurvature(); // full stick: full range in one second
        nudge(ax * rate * dt, ay * rate * dt);
      }
      // Several sections: the shoulder buttons select the previous or next section.
      const edge = (i) => gp.buttons[i] && gp.buttons[i].pressed && !shoulders[i];
      if (pads.active && edge(4)) pads.select(Math.max(0, state.selected - 1));
      if (pads.active && edge(5)) pads.select(Math.min(pads.count - 1, state.selected + 1));
      for (const i of [4, 5]) shoulders[i] = !!(gp.buttons[i] && gp.buttons[i].pressed);
      if (gp.buttons[1] && gp.buttons[1].pressed) $("stop").click();
      break;
    }
  }

  // ---------- the lease ----------
  function granted() {
    role("operator");
  }

  function refused() {
    // The error that follows says why (bad_token, lease_held, ...).
    role("observer");
  }

  function leaseLost(msg) {
    role("observer");
    setError("lease_lost", msg, performance.now());
  }

  function authenticate(takeOver) {
    setToken($("token").value);
    noteAction("auth");
    conn.authenticate(state.token, takeOver);
  }

  // ---------- STOP ----------
  function stop() {
    if (state.role === "operator") {
      noteAction("stop");
      conn.stop(null);
      setTouched(false);
      return;
    }
    const token = state.token || $("token").value;
    if (!token) {
      $("stop-ask").hidden = false;
      $("stop-token").focus();
      return;
    }
    setToken(token);
    noteAction("stop");
    conn.stop(token);
  }

  function serverError(code, message) {
    if (code === "tip_delta_clipped") {
      // A master device's glitch, clipped and said: a notice in the task-space panel, not an alarm.
      cart.serverNote(message);
      return;
    }
    if (code === "bad_token" && state.action && state.action.kind === "stop") {
      // The token this page held is wrong: ask again at the next STOP.
      setToken("");
      $("token").value = "";
    }
    if (code === "stopped" && state.role === "operator") {
      // Someone with the token stopped: acknowledge, and send nothing until a control moves.
      setTouched(false);
      conn.stop(null);
    }
    setError(code, message, performance.now());
  }

  /**
   * The design changed: the slider (planar) or the pad (spatial) takes the id #kappa; a
   * design of several sections gets a pad (or slider) and a strain per section instead.
   */
  function designChanged() {
    const sp = isSpatial();
    const secs = designSections(state.config);
    const multi = !!secs;
    resetSections(multi ? secs.length : 0);
    pads.build(secs);
    multiDesign = multi;
    kappaRange.id = sp ? "kappa-range" : "kappa";
    pad.id = sp ? "kappa" : "pad";
    layout();
    cart.build();
    sync();
  }

  // ---------- events ----------
  kappaRange.addEventListener("input", (e) => move([Number(e.target.value), 0]));
  eps.addEventListener("input", () => setTouched(true));
  epsAuto.addEventListener("change", (e) => {
    eps.disabled = e.target.checked || state.role !== "operator";
    setTouched(true);
  });
  $("take-control").addEventListener("click", () => {
    if (conn.connected) authenticate(false);
  });
  $("take-over").addEventListener("click", () => {
    if (confirm("Take control from the current operator? They will be told and lose control immediately.")) {
      authenticate(true);
    }
  });
  $("release").addEventListener("click", () => conn.release());
  $("handover").addEventListener("click", () => {
    if (confirm("Hand control to ROS 2? Its command topics will drive the catheter; take it back with Take over.")) {
      noteAction("handover");
      conn.handover();
    }
  });
  $("stop").addEventListener("click", stop);
  $("stop-ask").addEventListener("submit", (e) => {
    e.preventDefault();
    const t = $("stop-token").value;
    if (!t) return;
    $("stop-ask").hidden = true;
    $("stop-token").value = "";
    if (!$("token").value) $("token").value = t;
    setToken(t);
    stop();
  });
  $("stop-cancel").addEventListener("click", () => {
    $("stop-ask").hidden = true;
  });
  $("reset").addEventListener("click", () => conn.send({ type: "reset" }));
  $("sensor-drop").addEventListener("click", () => conn.send({ type: "drop_sensor" }));
  $("mode-curvature").addEventListener("click", () => switchMode("curvature"));
  $("mode-tip").addEventListener("click", () => switchMode("tip"));
  pad.addEventListener("pointerdown", padEvent);
  pad.addEventListener("pointermove", padEvent);
  document.addEventListener("keydown", (e) => {
    if (state.role !== "operator" || (e.target.tagName === "INPUT" && e.target.type !== "range")) return;
    if (state.mode === "tip") {
      if (e.key === " ") {
        $("stop").click();
        e.preventDefault();
      } else if (cart.key(e)) e.preventDefault();
      return;
    }
    const step = e.shiftKey ? 10 : 1;
    let dx = 0, dy = 0;
    if (e.key === "ArrowRight") dx = step;
    else if (e.key === "ArrowLeft") dx = -step;
    else if (e.key === "ArrowUp" && isSpatial()) dy = step;
    else if (e.key === "ArrowDown" && isSpatial()) dy = -step;
    else if (e.key === " ") {
      $("stop").click();
      e.preventDefault();
      return;
    } else if (pads.active && /^[1-9]$/.test(e.key) && Number(e.key) <= pads.count) {
      pads.select(Number(e.key) - 1);
      e.preventDefault();
      return;
    } else return;
    e.preventDefault();
    nudge(dx, dy);
  });

  return {
    role,
    granted,
    refused,
    leaseLost,
    serverError,
    stopped: () => setTokenStopped(),
    designChanged,
    sync,
    pollGamepad,
    currentEps,
    /** Section j's strain as the controls would command it now (NaN: the server's default). */
    sectionEps: (j) => pads.eps(j),
    /** Task space: telemetry `t`'s readouts and markers (in tip mode), and every frame's part. */
    renderTip: (t) => {
      if (state.mode === "tip") cart.render(t);
    },
    tipFrame: (now) => {
      if (state.mode === "tip") cart.frame(now);
    },
  };
}
