// The plant and the outer loop: the simulated plant's true shape (telemetry's measured.q)
// against the commanded one and its error per section, the shape sensor's badge and
// counts, the feedback's correction of q, and the feedback switch.
//
// "Commanded" is the operator's q as the filter passed it: telemetry's q less q_correction
// (q is what the model drives to, the correction included; without feedback the two are
// the same). The error is measured minus commanded: |delta kappa| [1/m] (the norm of the
// curvature's difference, both components on spatial designs) and delta eps.
//
// The switch sends GET /api/config, sets controller.feedback, and PUTs the document back
// with the Bearer token the page holds; it is for the operator only (the server took the
// token on this connection). What it shows comes from telemetry alone: the mode is "on"
// only once telemetry says "integral", and a change the server took is "waiting for
// telemetry" until telemetry shows it.
//
// Test hooks: #plant-panel[data-seq] the telemetry seq the readouts were drawn from;
// #plant-error tr[data-section (1-based)][data-dkappa][data-deps]; #correction
// .corr[data-section][data-kx][data-ky][data-eps]; #sensor-badge[data-sensor];
// #feedback-switch[data-mode][aria-checked]; #feedback-msg[data-kind].

import * as F from "./fields.js";
import { $, setText, setData } from "./dom.js";
import { fmt } from "./format.js";
import { putConfig, savedText } from "./http.js";
import { sensorBadge, feedbackStatus } from "./messages.js";
import { state, isStale, setFeedbackBusy, setFeedbackWant, setFeedbackNote, setConfigFeedback } from "./state.js";

/** A change the server took shows in telemetry within this long, or the page says it did not [ms]. */
const CONFIRM_MS = 10000;
/** A note stays this long after its request even if telemetry has not caught up yet [ms]. */
const NOTE_GRACE_MS = 2000;

// ---------- the numbers (no DOM) ----------

/**
 * The commanded q per section: `q` (readQs form, one per section) less `correction` (the
 * same form, or null: q itself). Null when q is.
 */
export function targetQs(q, correction) {
  if (!q) return null;
  if (!correction || correction.length !== q.length) return q;
  return q.map((qi, j) => {
    const c = correction[j];
    const e = typeof qi.eps === "number" && typeof c.eps === "number" ? qi.eps - c.eps : qi.eps;
    return { kappa: [qi.kappa[0] - c.kappa[0], qi.kappa[1] - c.kappa[1]], eps: e, spatial: qi.spatial };
  });
}

/** Per section `{dKappa, dEps}`: |kappa_measured - kappa_cmd| [1/m], eps_measured - eps_cmd; null without both. */
export function plantErrors(target, measured) {
  if (!target || !measured || target.length !== measured.length) return null;
  return target.map((c, j) => {
    const m = measured[j];
    return { dKappa: Math.hypot(m.kappa[0] - c.kappa[0], m.kappa[1] - c.kappa[1]), dEps: m.eps - c.eps };
  });
}

/**
 * Telemetry `t`'s shapes, each one q per section (base first) or null: q (what the model
 * drives to), the commanded target, measured (the plant), the correction, and the sensor's
 * last sample while it is live; the errors of plantErrors.
 */
export function plantQs(t) {
  const one = (q) => (q ? [q] : null);
  const multi = F.telemetrySections.q(t);
  const q = multi || one(F.telemetry.q(t));
  const measured = multi ? F.telemetrySections.measuredQ(t) : one(F.telemetry.measuredQ(t));
  const correction = F.telemetry.qCorrection(t);
  const target = targetQs(q, correction);
  const sensor = F.telemetry.sensorState(t) === "live" ? F.telemetry.sensorQ(t) : null;
  return { q, target, measured, correction, sensor, errors: plantErrors(target, measured) };
}

// ---------- drawing ----------

const kText = (q, d = 1) => (q ? (q.spatial ? `[${fmt(q.kappa[0], d)}, ${fmt(q.kappa[1], d)}]` : fmt(q.kappa[0], d)) : "-");
const signed = (x, d) => {
  const s = fmt(x, d);
  return s !== "-" && !s.startsWith("-") && Number(s) !== 0 ? `+${s}` : s;
};

/**
 * The readouts of telemetry `t` (call when it changes): the error per section (`names`,
 * base first), the correction while feedback is on, the sensor's counts.
 */
export function renderPlant(t, names) {
  const P = plantQs(t);
  const panel = $("plant-panel");
  setData(panel, "seq", String(F.telemetry.seq(t)));
  const body = $("plant-error").querySelector("tbody");
  const rows = (P.target || []).map((c, j) => {
    const m = P.measured && P.measured[j], e = P.errors && P.errors[j];
    const name = names[j] || `section ${j + 1}`;
    return { j, name, c, m, e };
  });
  // One row per section, rebuilt only when the count changes.
  if (body.children.length !== rows.length) {
    body.innerHTML = "";
    for (const r of rows) {
      const tr = document.createElement("tr");
      tr.dataset.section = String(r.j + 1);
      tr.innerHTML = `<th></th><td class="k-cmd"></td><td class="k-meas"></td><td class="dk"></td><td class="de"></td>`;
      body.append(tr);
    }
  }
  rows.forEach((r, i) => {
    const tr = body.children[i];
    setData(tr, "dkappa", r.e ? String(r.e.dKappa) : "");
    setData(tr, "deps", r.e ? String(r.e.dEps) : "");
    setText(tr.children[0], r.name);
    setText(tr.children[1], kText(r.c));
    setText(tr.children[2], kText(r.m));
    setText(tr.children[3], r.e ? fmt(r.e.dKappa, 2) : "-");
    setText(tr.children[4], r.e ? signed(r.e.dEps, 5) : "-");
  });
  setText($("plant-empty"), rows.length ? "" : "No q in telemetry yet.");

  // The correction, while telemetry's feedback is on and carries one.
  const corr = $("correction");
  const on = F.telemetry.feedback(t) === "integral" && !!P.correction;
  if (corr.hidden === on) corr.hidden = !on;
  if (on) {
    const list = corr.querySelector(".corr-list");
    if (list.children.length !== P.correction.length) {
      list.innerHTML = "";
      P.correction.forEach((_, j) => {
        const d = document.createElement("div");
        d.className = "corr";
        d.dataset.section = String(j + 1);
        list.append(d);
      });
    }
    P.correction.forEach((c, j) => {
      const d = list.children[j];
      setData(d, "kx", String(c.kappa[0]));
      setData(d, "ky", String(c.kappa[1]));
      setData(d, "eps", String(c.eps));
      const k = c.spatial ? `[${signed(c.kappa[0], 2)}, ${signed(c.kappa[1], 2)}]` : signed(c.kappa[0], 2);
      setText(d, `${names[j] || `section ${j + 1}`}: kappa ${k} 1/m, eps ${signed(c.eps, 5)}`);
    });
  }

  // The sensor's gate.
  const acc = F.telemetry.sensorAccepted(t), rej = F.telemetry.sensorRejected(t);
  const src = F.telemetry.sensorSource(t), addr = F.telemetry.sensorAddress(t);
  const from = typeof addr === "string" ? `; a tracker session from ${addr} is open` : "";
  setText($("sensor-counts"), Number.isInteger(acc)
    ? `samples accepted ${acc}, rejected ${Number.isInteger(rej) ? rej : "-"}${src ? `; last from the ${src} sensor` : ""}${from}`
    : "");
  // The correction at its limit: the sensor asks for more than feedback may correct.
  const limit = $("sensor-limit");
  const atLimit = F.telemetry.sensorAtLimit(t) === true && F.telemetry.feedback(t) === "integral";
  if (limit.hidden !== !atLimit) limit.hidden = !atLimit;
  // The operator may drop a tracker session.
  const drop = $("sensor-drop");
  const canDrop = typeof addr === "string" && state.role === "operator";
  if (drop.hidden !== !canDrop) drop.hidden = !canDrop;
}

// ---------- the switch ----------

/** Telemetry's feedback mode while it is current: the string, undefined (not sent), null (no live telemetry). */
function liveMode(now) {
  const t = state.telemetry;
  if (!t) return null;
  const m = F.telemetry.feedback(t);
  if (typeof m !== "string") return undefined;
  return state.conn === "open" && !isStale(now) ? m : null;
}

/** Why the switch cannot be used now, or "" when it can. */
function disabledReason(mode, now) {
  if (mode === undefined) return "This server does not report a feedback mode.";
  if (mode === null) return "No live telemetry: the feedback mode is not known.";
  if (state.role !== "operator" || !state.token) {
    return "Take control with the operator token first: the switch sets controller.feedback with PUT /api/config, which needs the token.";
  }
  if (state.feedbackBusy) return "Asking the server...";
  const w = state.feedbackWant;
  if (w && now - w.at < CONFIRM_MS) return "Waiting for telemetry to show the change.";
  return "";
}

function note(text, error, mode) {
  setFeedbackNote(text, error, mode, performance.now());
}

/** GET /api/config, controller.feedback = `want`, PUT it with the token; `known`: the mode telemetry showed. */
async function change(want, known) {
  const token = state.token;
  setFeedbackBusy(true);
  try {
    const g = await fetch("/api/config");
    if (!g.ok) {
      note(`Feedback not changed: GET /api/config answered HTTP ${g.status}.`, true, known);
      return;
    }
    const doc = await g.json();
    F.setFeedback(doc, want);
    const { r, j } = await putConfig(token, JSON.stringify(doc));
    if (!r.ok) {
      const why = F.httpError.error(j) || "no reason given";
      const issues = F.configError.issues(j).map((is) => `${F.configError.issue.path(is)}: ${F.configError.issue.message(is)}`);
      const hint = r.status === 401 ? " Check the operator token above." : "";
      note(`Feedback not changed (HTTP ${r.status}): ${why}${issues.length ? ` (${issues.join("; ")})` : ""}.${hint}`, true, known);
      return;
    }
    // The server took it: the loaded configuration and its form say so too.
    setConfigFeedback(want);
    const input = document.querySelector('#config-form input[name="controller.feedback"]');
    if (input) input.value = want;
    setFeedbackWant(want, performance.now(), savedText(j));
    state.feedbackNote = null;
  } catch (e) {
    note(`Feedback not changed: the server did not answer (${e.message}).`, true, known);
  } finally {
    setFeedbackBusy(false);
  }
}

/** Wire the switch (once, at start). */
export function createFeedbackSwitch() {
  $("feedback-switch").addEventListener("click", (e) => {
    e.preventDefault();
    const now = performance.now();
    const mode = liveMode(now);
    if (disabledReason(mode, now)) return;
    change(mode === "integral" ? "off" : "integral", mode);
  });
}

/** The badge, the switch and its messages, from the state: call every frame (`now`: performance.now()). */
export function renderFeedback(now) {
  const t = state.telemetry;
  const mode = liveMode(now);
  const sensorState = t ? F.telemetry.sensorState(t) : undefined;

  // The sensor's badge.
  const sensor = t && typeof sensorState === "string" ? { state: sensorState, source: F.telemetry.sensorSource(t) } : null;
  const b = sensorBadge(sensor, { stale: !!sensor && mode === null, feedback: mode });
  const badge = $("sensor-badge");
  setData(badge, "sensor", t ? b.id : "absent");
  setText(badge, t ? b.text : "sensor: -");

  // The switch shows telemetry's mode; it is on only when telemetry says "integral".
  const sw = $("feedback-switch");
  const checked = String(mode === "integral");
  if (sw.getAttribute("aria-checked") !== checked) sw.setAttribute("aria-checked", checked);
  setData(sw, "mode", typeof mode === "string" ? mode : mode === undefined ? "absent" : "unknown");
  const why = t ? disabledReason(mode, now) : "No telemetry yet.";
  if (sw.disabled !== !!why) sw.disabled = !!why;
  const title = why || (mode === "integral" ? "Turn the feedback off (PUT /api/config, controller.feedback = \"off\")" : "Turn integral feedback on (PUT /api/config, controller.feedback = \"integral\")");
  if (sw.title !== title) sw.title = title;
  setText(sw.querySelector(".label"), mode === "integral" ? "feedback: integral" : mode === "off" ? "feedback: off" : "feedback: ?");
  const st = t ? feedbackStatus(mode, sensorState) : { id: "none", text: "" };
  setText($("feedback-state"), st.text);
  setData($("feedback-state"), "status", st.id);

  // A change the server took: confirmed once telemetry shows it.
  const w = state.feedbackWant;
  let pending = "";
  if (w && mode === w.mode) {
    const said = w.mode === "integral" ? "Feedback on: telemetry shows integral" : "Feedback off: telemetry shows off";
    setFeedbackNote(w.saved ? `${said}; ${w.saved}.` : `${said}.`, false, w.mode, now);
    setFeedbackWant(null);
  } else if (w) {
    const said = typeof mode === "string" ? `still shows "${mode}"` : "has not shown it";
    pending = now - w.at < CONFIRM_MS
      ? `The server took feedback = "${w.mode}"; waiting for telemetry to show it.`
      : `The server took feedback = "${w.mode}", but telemetry ${said} after ${Math.round((now - w.at) / 1000)} s.`;
  }

  // The message: a pending change, else the server's answer while the mode it is about lasts, else why not.
  const n = state.feedbackNote;
  const current = n && (n.mode === mode || now - n.at < NOTE_GRACE_MS) ? n : null;
  const msg = $("feedback-msg");
  let text = "", kind = "hint";
  if (state.feedbackBusy) [text, kind] = ["Asking the server...", "pending"];
  else if (pending) [text, kind] = [pending, now - w.at < CONFIRM_MS ? "pending" : "error"];
  else if (current) [text, kind] = [current.text, current.error ? "error" : "ok"];
  else if (t && state.role !== "operator" && mode !== undefined) text = "Take control with the operator token to switch the feedback.";
  setText(msg, text);
  setData(msg, "kind", kind);
}
