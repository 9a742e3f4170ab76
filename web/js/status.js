// The header and notices: connection, controller state banner, loop timing, faults, the
// operator message, the lease notice, staleness and the configuration note. Everything
// but the banner is derived from the state each frame (renderNotices).

import * as F from "./fields.js";
import { $, setText } from "./dom.js";
import { fmt } from "./format.js";
import { state, setConn as setConnState, currentError, isStale } from "./state.js";
import { operatorMessage, staleText, commandErrorText, ERROR_TTL_MS } from "./messages.js";

/** The panels that show telemetry: greyed (class "stale") while it is stale. */
const INSTRUMENTS = ["tensions-panel", "shape-panel", "feasible-panel", "backbone-panel", "regions-panel", "plant-panel", "tip-panel"];

export function setBanner(s) {
  const el = $("state");
  el.dataset.state = s;
  el.textContent = s;
}

/** "connecting", "open" or "closed"; anything but open shows "disconnected" on the banner. */
export function setConn(c) {
  setConnState(c);
  const el = $("conn");
  el.dataset.conn = c;
  el.textContent = c === "open" ? "connected" : c === "closed" ? "disconnected, reconnecting" : "connecting";
  if (c !== "open") setBanner("disconnected");
}

/** The banner, the loop pill and the fault notice for telemetry `t`. */
export function renderStatus(t) {
  const T = F.telemetry;
  // The controller's last state is not its state now when the connection is down.
  setBanner(state.conn === "open" ? T.state(t) : "disconnected");
  $("loop").textContent = `loop ${T.loopRateHz(t) ?? "-"} Hz, jitter p99 ${fmt(T.loopJitterP99Us(t), 0)} us, overruns ${T.loopOverruns(t) ?? "-"}`;
  const faults = T.faults(t);
  const name = T.fault.name, node = T.fault.node;
  const fEl = $("faults");
  fEl.hidden = faults.length === 0;
  fEl.textContent = faults.length ? `Fault: ${faults.map((f) => name(f) + (node(f) ? ` (node ${node(f)})` : "")).join("; ")}` : "";
  fEl.dataset.faults = faults.map((f) => name(f)).join(",");
}

/** Everything derived from the state: call every frame (`now`: performance.now()). */
export function renderNotices(now) {
  const error = currentError(now, ERROR_TTL_MS);
  const ctl = state.telemetry && state.conn === "open" ? F.telemetry.state(state.telemetry) : null;
  const m = operatorMessage({
    conn: state.conn, role: state.role, ctl, error, touched: state.touched,
    tokenStop: state.tokenStopEpoch === state.epoch && state.epoch > 0,
  });
  const op = $("op-msg");
  setText(op, m.text);
  if (op.dataset.msg !== m.id) op.dataset.msg = m.id;

  // The lease notice: lease_held (with Take over) and lease_lost, while they apply.
  const lease = $("lease");
  const code = error && (error.code === "lease_held" || error.code === "lease_lost") ? error.code : "";
  lease.hidden = !code;
  if ((lease.dataset.code || "") !== code) {
    if (code) lease.dataset.code = code;
    else delete lease.dataset.code;
  }
  setText($("lease-text"), code ? m.text : "");
  $("take-over").hidden = code !== "lease_held";

  // Who holds control, from the latest telemetry on a live connection; the handover to
  // ROS 2 is offered only where the configuration accepts ROS 2 commands.
  const holder = state.telemetry && state.conn === "open" ? F.telemetry.lease(state.telemetry) : undefined;
  const mine = state.role === "operator";
  setText($("lease-holder"), `control: ${holder === undefined ? "-" : holder === "ros2" ? "ROS 2" : holder === "console" ? (mine ? "this console" : "a console") : "nobody"}`);
  $("lease-holder").dataset.lease = holder || "none";
  const cfg = state.config;
  $("handover").hidden = !(cfg && F.config.ros2Enabled(cfg) && F.config.ros2Commands(cfg));
  if (holder === "ros2" && !mine && !code) {
    lease.hidden = false;
    setText($("lease-text"), "ROS 2 holds control (a console handed it over).");
    $("take-over").hidden = false;
  }
  $("take-over").textContent = holder === "ros2" ? "Take back from ROS 2" : "Take over";

  // A command the loop could not take: while the latest telemetry, on a live connection, says so.
  const ce = state.conn === "open" && state.telemetry ? F.telemetry.commandError(state.telemetry) : null;
  const ceEl = $("command-error");
  ceEl.hidden = !ce;
  setText(ceEl, commandErrorText(ce));

  // STOP: for everyone, while connected.
  $("stop").disabled = state.conn !== "open";

  // Staleness: grey the instruments and say since when.
  const stale = isStale(now);
  for (const id of INSTRUMENTS) $(id).classList.toggle("stale", stale);
  const note = $("stale-note");
  note.hidden = !stale;
  if (stale) setText(note, staleText(state.lastTelemetryWall, Date.now()));

  // The configuration note belongs to the configuration it was about.
  const cn = state.configNote;
  setText($("config-msg"), cn && cn.config === state.config ? cn.text : "");
}
