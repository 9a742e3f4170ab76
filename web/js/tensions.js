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
  drawnScale = "";
}

/** A round step (1, 2 or 5 times a power of ten) near `x`. */
function niceStep(x) {
  const p = 10 ** Math.floor(Math.log10(x));
  const f = x / p;
  return (f < 1.5 ? 1 : f < 3.5 ? 2 : f < 7.5 ? 5 : 10) * p;
}

let drawnScale = "";

/** The scale under the bars: ticks in N from 0 to the ceiling, and the ceiling itself. */
function renderScale(ceiling) {
  const key = `${ceiling.value} ${ceiling.source}`;
  if (key === drawnScale) return;
  drawnScale = key;
  const axis = $("bar-scale").querySelector(".axis");
  axis.innerHTML = "";
  const step = niceStep(ceiling.value / 5);
  const ticks = [];
  for (let v = 0; v <= ceiling.value * (1 + 1e-9); v += step) ticks.push(Number(v.toPrecision(12)));
  for (const v of ticks) {
    const t = document.createElement("span");
    t.className = "tick";
    t.dataset.n = String(v);
    t.style.left = `${((v / ceiling.value) * 100).toFixed(3)}%`;
    t.textContent = fmt(v, step < 1 ? 1 : 0);
    axis.append(t);
  }
  const c = document.createElement("span");
  c.className = "tick ceiling";
  c.dataset.n = String(ceiling.value);
  c.style.left = "100%";
  axis.append(c);
  $("bars").dataset.ceiling = String(ceiling.value);
  $("bars").dataset.ceilingSource = ceiling.source;
  $("ceiling").textContent = ceiling.source === "max_tension" ? `max ${fmt(ceiling.value, 0)} N` : `peak ${fmt(ceiling.value, 2)} N`;
  $("ceiling").title = ceiling.source === "max_tension"
    ? "the bars end at controller.max_tension"
    : "no controller.max_tension: the bars end at the largest tension seen";
}

/**
 * Draw telemetry `t`: bar lengths relative to `ceiling` (`{value, source}` from state.js:
 * controller.max_tension, or the largest tension seen); `config` may be null.
 */
export function renderBars(t, config, ceiling) {
  const T = F.telemetry;
  const tensions = T.tensions(t);
  const max = ceiling.value;
  renderScale(ceiling);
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
    row.dataset.level = tau > max ? "over" : ceiling.source === "max_tension" && tau >= 0.9 * max ? "near" : "ok";
    row.querySelector(".fill").style.width = `${(frac * 100).toFixed(3)}%`;
    row.querySelector(".value").textContent = `${fmt(tau, 2)} N`;
    row.querySelector(".tag").textContent = slack[i] ? "SLACK" : tau < 0 ? "NEGATIVE" : "";
    const y = i < ys.length ? ys[i] : NaN;
    const cc = i < cmd.length ? cmd[i] : "-", ca = i < act.length ? act[i] : "-";
    const mt = i < mts.length ? mts[i] : NaN;
    row.querySelector(".detail").textContent =
      `y ${fmt(y * 1e3, 3)} mm  counts cmd ${cc} act ${ca}  measured ${fmt(mt, 2)} N`;
  }
  $("resolver").textContent = config ? `resolver: ${F.config.resolver(config)}` : "";
}
