// The feasible (kappa, eps) region (Fig. 10) with q_des, the filtered q and the measured q.
// On spatial designs the region is the one along the commanded direction: the nearest of
// the directions GET /api/feasibility samples.
//
// Test hooks on #feasible: data-angle-deg (spatial: the angle_deg of the direction drawn),
// data-k-range ("kmin kmax" [1/m]), data-eps-top (the top of the eps axis) and data-box
// ("left top right bottom" of the plot in the viewBox), with which the region's path
// (class "region": the upper boundary, then the lower one reversed) maps back to (kappa, eps).
//
// A design of several sections draws one such plot per section (drawSectionRegions): the
// region of GET /api/feasibility's `sections[j]` (section j alone, the sections beyond it
// straight) with that section's q_des, q and measured q. Each svg is #feasible-<j> (1-based)
// with the same hooks.

import * as F from "./fields.js";
import { fmt } from "./format.js";
import { sectionColour } from "./sections.js";

/** How a region is read: here the one-section response; SECTION_REGION reads one R_j. */
const ONE_REGION = {
  spatial: F.feasibility.spatial,
  kappa: F.feasibility.kappa,
  epsMin: F.feasibilityPlanar.epsMin,
  epsMax: F.feasibilityPlanar.epsMax,
  directions: F.feasibilitySpatial.directions,
  direction: F.feasibilitySpatial.direction,
};
const SECTION_REGION = F.feasibilitySections.region;

const W = 420, H = 260, ml = 56, mb = 30, mt = 10, mr = 12;

function angDiff(a, b) {
  let d = a - b;
  while (d > Math.PI) d -= 2 * Math.PI;
  while (d < -Math.PI) d += 2 * Math.PI;
  return d;
}

/** The sampled direction of `f` (spatial feasibility) nearest to the curvature k = [kx, ky]. */
export function nearestDirection(f, k, read = ONE_REGION) {
  const D = read;
  const dirs = D.directions(f);
  if (!dirs.length) return null;
  const ang = Math.atan2(k[1], k[0]);
  const rad = (d) => (D.direction.angleDeg(d) * Math.PI) / 180;
  let best = dirs[0];
  for (const d of dirs) if (Math.abs(angDiff(rad(d), ang)) < Math.abs(angDiff(rad(best), ang))) best = d;
  return best;
}

/**
 * Draw into the svg `el`: telemetry `t`, feasibility `f` (may be null), the design's
 * `maxCurvature`, `spatial`, and `eps`, the strain the controls would command now.
 */
export function drawFeasible(el, t, f, opts) {
  const T = F.telemetry;
  drawRegion(el, { qDes: T.qDes(t), q: T.q(t), measured: T.measuredQ(t) }, f, ONE_REGION, opts);
}

/**
 * A design of several sections: into #feasible-<j> (built by buildSectionRegions), section
 * j's region (`feas.sections[j]`) and its points from telemetry `t`. `sections`: sections.js;
 * `eps(j)`: the strain the controls would command for section j now.
 */
export function drawSectionRegions(t, feas, sections, { spatial, eps }) {
  const S = F.telemetrySections;
  const qDes = S.qDes(t), q = S.q(t), measured = S.measuredQ(t);
  const regions = feas ? F.feasibilitySections.sections(feas) : [];
  sections.forEach((s, j) => {
    const el = document.getElementById(`feasible-${j + 1}`);
    if (!el) return;
    const pts = { qDes: qDes && qDes[j], q: q && q[j], measured: measured && measured[j] };
    // A region for another design (the answer of before a reload) is not drawn.
    const f = regions.length === sections.length ? regions[j] : null;
    drawRegion(el, pts, f, { ...SECTION_REGION, spatial: () => spatial }, { maxCurvature: s.maxCurvature, spatial, eps: eps(j), epsFloor: 0.01 });
  });
}

/** One plot per section, each headed by its name in its colour, into #section-regions. */
export function buildSectionRegions(sections) {
  const root = document.getElementById("section-regions");
  root.innerHTML = "";
  sections.forEach((s, j) => {
    const fig = document.createElement("figure");
    fig.className = "region-plot";
    fig.dataset.section = String(j + 1);
    const cap = document.createElement("figcaption");
    cap.textContent = `${j + 1} ${s.name}`;
    cap.style.color = sectionColour(j); // CSSOM, allowed under the CSP (no style attribute)
    const svg = document.createElementNS("http://www.w3.org/2000/svg", "svg");
    svg.id = `feasible-${j + 1}`;
    svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
    svg.setAttribute("role", "img");
    svg.setAttribute("aria-label", `feasible kappa-eps region of section ${s.name}`);
    fig.append(cap, svg);
    root.append(fig);
  });
}

/** One region plot into `el`: the points `{qDes, q, measured}` (each may be null), `f` read with `read`. */
function drawRegion(el, { qDes, q, measured }, f, read, { maxCurvature: m, spatial, eps, epsFloor = 0.05 }) {
  let ks = [], lo = [], hi = [];
  let angleDeg = null;
  if (f && !read.spatial(f)) {
    ks = read.kappa(f);
    lo = read.epsMin(f);
    hi = read.epsMax(f);
  } else if (f) {
    // Spatial: the region along the commanded direction.
    const best = nearestDirection(f, qDes ? qDes.kappa : [1, 0], read);
    if (best) {
      ks = read.kappa(f);
      lo = read.direction.epsMin(best);
      hi = read.direction.epsMax(best);
      angleDeg = read.direction.angleDeg(best);
    }
  }
  const finite = (a) => a.filter((x) => typeof x === "number" && Number.isFinite(x));
  const epsTop = Math.max(epsFloor, ...finite(lo).map((x) => x * 1.6), (Number.isFinite(eps) ? eps : 0) * 1.4, ((qDes && qDes.eps) || 0) * 1.2);
  const kmin = spatial ? 0 : -m, kmax = m;
  const X = (k) => ml + ((k - kmin) / (kmax - kmin)) * (W - ml - mr);
  const Y = (e) => H - mb - (Math.min(e, epsTop) / epsTop) * (H - mb - mt);
  let s = "";
  if (ks.length) {
    const top = ks.map((k, i) => [X(k), Y(typeof hi[i] === "number" ? hi[i] : epsTop)]);
    const bot = ks.map((k, i) => [X(k), Y(typeof lo[i] === "number" ? lo[i] : epsTop)]).reverse();
    s += `<path class="region" d="M${top.concat(bot).map((p) => p.map((v) => v.toFixed(1)).join(",")).join(" L")} Z" fill="#dfe6ee" stroke="#9aa3ae"/>`;
  }
  s += `<line x1="${ml}" y1="${H - mb}" x2="${W - mr}" y2="${H - mb}" stroke="#555"/><line x1="${ml}" y1="${mt}" x2="${ml}" y2="${H - mb}" stroke="#555"/>`;
  for (const k of [kmin, (kmin + kmax) / 2, kmax]) {
    s += `<line x1="${X(k)}" y1="${H - mb}" x2="${X(k)}" y2="${H - mb + 4}" stroke="#555"/>`;
    s += `<text x="${X(k)}" y="${H - mb + 14}" font-size="10" text-anchor="middle">${fmt(k, 0)}</text>`;
  }
  s += `<text class="axis-label kappa" x="${(ml + W - mr) / 2}" y="${H - 2}" font-size="11" text-anchor="middle">${spatial ? "|kappa| along command" : "curvature kappa"} [1/m]</text>`;
  for (const e of [0, epsTop / 2, epsTop]) {
    s += `<line x1="${ml - 4}" y1="${Y(e)}" x2="${ml}" y2="${Y(e)}" stroke="#555"/>`;
    s += `<text x="${ml - 6}" y="${Y(e) + 3}" font-size="10" text-anchor="end">${fmt(e, 3)}</text>`;
  }
  const ym = (mt + H - mb) / 2;
  s += `<text class="axis-label eps" x="11" y="${ym}" font-size="11" text-anchor="middle" transform="rotate(-90 11 ${ym})">axial strain eps [-]</text>`;
  const pt = (qq) => (qq ? [X(spatial ? Math.hypot(qq.kappa[0], qq.kappa[1]) : qq.kappa[0]), Y(qq.eps)] : null);
  const a = pt(qDes), b = pt(q), c = pt(measured);
  if (a) s += `<circle cx="${a[0]}" cy="${a[1]}" r="6" fill="none" stroke="#111" stroke-width="2"/>`;
  if (b) s += `<circle cx="${b[0]}" cy="${b[1]}" r="4" fill="#2f7dd1"/>`;
  if (c) s += `<path d="M${c[0] - 5},${c[1] - 5} L${c[0] + 5},${c[1] + 5} M${c[0] - 5},${c[1] + 5} L${c[0] + 5},${c[1] - 5}" stroke="#c62828" stroke-width="2"/>`;
  el.innerHTML = s;
  if (angleDeg === null) delete el.dataset.angleDeg;
  else el.dataset.angleDeg = String(angleDeg);
  el.dataset.kRange = `${kmin} ${kmax}`;
  el.dataset.epsTop = String(epsTop);
  el.dataset.box = `${ml} ${mt} ${W - mr} ${H - mb}`;
}
