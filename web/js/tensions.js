// The tendon tension bars: one row per tendon, in the configuration's order.

import * as F from "./fields.js";
import { $ } from "./dom.js";
import { fmt } from "./format.js";

/** One bar per tendon name. */
export function buildBars(names) {
  const root = $("bars");
  root.innerHTML = "";
  for (const name of names) {
    const row = document.createElement("div");
    row.className = "bar";
    row.dataset.tendon = name;
    row.dataset.tension = "0";
    row.dataset.slack = "false";
    row.innerHTML =
      `<span class="name"></span><div class="track"><div class="fill"></div><span class="tag"></span></div>` +
      `<span class="value">-</span><span class="detail"></span>`;
    row.querySelector(".name").textContent = name;
    root.append(row);
  }
}

/** Draw telemetry `t`: bar lengths relative to the design's max_tension (`config` may be null). */
export function renderBars(t, config) {
  const T = F.telemetry;
  const tensions = T.tensions(t);
  const max = (config && F.config.maxTension(config)) || Math.max(1, ...tensions.map(Math.abs));
  const slack = T.measuredSlack(t);
  const ys = T.displacements(t), cmd = T.countsCmd(t), act = T.countsActual(t), mts = T.measuredTensions(t);
  const rows = $("bars").children;
  for (let i = 0; i < rows.length; i++) {
    const row = rows[i], tau = tensions[i];
    if (typeof tau !== "number") continue;
    const frac = Math.min(1, Math.abs(tau) / max);
    row.dataset.tension = String(tau);
    row.dataset.slack = String(!!slack[i]);
    row.dataset.negative = String(tau < 0);
    row.dataset.level = tau > max ? "over" : tau >= 0.9 * max ? "near" : "ok";
    row.querySelector(".fill").style.width = `${(frac * 100).toFixed(3)}%`;
    row.querySelector(".value").textContent = `${tau.toFixed(2)} N`;
    row.querySelector(".tag").textContent = slack[i] ? "SLACK" : tau < 0 ? "NEGATIVE" : "";
    const y = i < ys.length ? ys[i] : NaN;
    const cc = i < cmd.length ? cmd[i] : "-", ca = i < act.length ? act[i] : "-";
    const mt = i < mts.length ? mts[i] : NaN;
    row.querySelector(".detail").textContent =
      `y ${fmt(y * 1e3, 3)} mm  counts cmd ${cc} act ${ca}  measured ${fmt(mt, 2)} N`;
  }
  $("resolver").textContent = config ? `resolver: ${F.config.resolver(config)}` : "";
}
