// The header and notices: connection, controller state banner, loop timing, faults.

import * as F from "./fields.js";
import { $ } from "./dom.js";
import { fmt } from "./format.js";

export function setBanner(s) {
  const el = $("state");
  el.dataset.state = s;
  el.textContent = s;
}

/** "connecting", "open" or "closed"; anything but open shows "disconnected" on the banner. */
export function setConn(c) {
  const el = $("conn");
  el.dataset.conn = c;
  el.textContent = c === "open" ? "connected" : c === "closed" ? "disconnected, reconnecting" : "connecting";
  if (c !== "open") setBanner("disconnected");
}

/** The banner, the loop pill and the fault notice for telemetry `t`. */
export function renderStatus(t) {
  const T = F.telemetry;
  setBanner(T.state(t));
  $("loop").textContent = `loop ${T.loopRateHz(t) ?? "-"} Hz, jitter p99 ${fmt(T.loopJitterP99Us(t), 0)} us, overruns ${T.loopOverruns(t) ?? "-"}`;
  const faults = T.faults(t);
  const name = T.fault.name, node = T.fault.node;
  const fEl = $("faults");
  fEl.hidden = faults.length === 0;
  fEl.textContent = faults.length ? `Fault: ${faults.map((f) => name(f) + (node(f) ? ` (node ${node(f)})` : "")).join("; ")}` : "";
  fEl.dataset.faults = faults.map((f) => name(f)).join(",");
}
