// The tendon tension bars: one row per tendon, in the configuration's order; on a design of
// several sections, grouped by the section where each tendon ends.

import * as F from "./fields.js";
import { $, setText } from "./dom.js";
import { fmt, niceStep } from "./format.js";

/** The bar rows in tendon order (config order), whatever groups hold them. */
let rows = [];

/**
 * One bar per tendon name. `groups` (designs of several sections): `[{name, colour,
 * tendons: [i, ...]}]`, base first; each is a .bar-group (data-section, 1-based) headed by
 * its name, holding the bars of the tendons that end in that section.
 */
export function buildBars(names, groups = null) {
  const root = $("bars");
  root.innerHTML = "";
  rows = names.map((name, i) => barRow(name, i));
  if (!groups) {
    root.append(...rows);
  } else {
    groups.forEach((g, j) => {
      const box = document.createElement("div");
      box.className = "bar-group";
      box.dataset.section = String(j + 1);
      const h = document.createElement("h3");
      h.textContent = `${j + 1} ${g.name}`;
      h.style.borderColor = g.colour; // CSSOM, allowed under the CSP
      box.append(h, ...g.tendons.filter((i) => i < rows.length).map((i) => rows[i]));
      root.append(box);
    });
  }
  drawnScale = "";
}

/** The row of tendon `i`, `name`. */
function barRow(name, i) {
  const row = document.createElement("div");
  row.className = "bar";
  row.dataset.tendon = name;
  row.dataset.index = String(i);
  row.dataset.tension = "0";
  row.dataset.slack = "false";
  // The detail line's numbers sit in fields of a fixed width (style.css), so the line wraps
  // (or not) by the panel's width alone: a line that grew with its digits (counts cmd 0 at
  // rest, 12259 once the tendons move) wrapped to two lines, the bars grew, and the panels
  // below them (the Task space views) moved under the operator's pointer.
  row.innerHTML =
    `<span class="name"></span><div class="track"><div class="fill"></div><span class="tag"></span></div>` +
    `<span class="value">-</span><span class="detail">` +
    `<span class="group">y <span class="num y">-</span> mm</span> ` +
    `<span class="group">counts cmd <span class="num cmd">-</span> act <span class="num act">-</span></span> ` +
    `<span class="group">measured <span class="num mt">-</span> N</span></span>`;
  row.querySelector(".name").textContent = name;
  return row;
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
    setText(row.querySelector(".num.y"), fmt(y * 1e3, 3));
    setText(row.querySelector(".num.cmd"), String(cc));
    setText(row.querySelector(".num.act"), String(ca));
    setText(row.querySelector(".num.mt"), fmt(mt, 2));
  }
  $("resolver").textContent = config ? `resolver: ${F.config.resolver(config)}` : "";
}
