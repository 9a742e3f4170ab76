// The feasible (kappa, eps) region (Fig. 10) with q_des, the filtered q and the measured q.
// On spatial designs the region is the one along the commanded direction: the nearest of
// the directions GET /api/feasibility samples.
//
// Test hooks on #feasible: data-angle-deg (spatial: the angle_deg of the direction drawn),
// data-k-range ("kmin kmax" [1/m]), data-eps-top (the top of the eps axis) and data-box
// ("left top right bottom" of the plot in the viewBox), with which the region's path
// (class "region": the upper boundary, then the lower one reversed) maps back to (kappa, eps).

import * as F from "./fields.js";
import { fmt } from "./format.js";

const W = 420, H = 260, ml = 56, mb = 30, mt = 10, mr = 12;

function angDiff(a, b) {
  let d = a - b;
  while (d > Math.PI) d -= 2 * Math.PI;
  while (d < -Math.PI) d += 2 * Math.PI;
  return d;
}

/** The sampled direction of `f` (spatial feasibility) nearest to the curvature k = [kx, ky]. */
export function nearestDirection(f, k) {
  const D = F.feasibilitySpatial;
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
export function drawFeasible(el, t, f, { maxCurvature: m, spatial, eps }) {
  const T = F.telemetry;
  const qDes = T.qDes(t), q = T.q(t), measured = T.measuredQ(t);
  let ks = [], lo = [], hi = [];
  let angleDeg = null;
  if (f && !F.feasibility.spatial(f)) {
    ks = F.feasibility.kappa(f);
    lo = F.feasibilityPlanar.epsMin(f);
    hi = F.feasibilityPlanar.epsMax(f);
  } else if (f) {
    // Spatial: the region along the commanded direction.
    const best = nearestDirection(f, qDes ? qDes.kappa : [1, 0]);
    if (best) {
      ks = F.feasibility.kappa(f);
      lo = F.feasibilitySpatial.direction.epsMin(best);
      hi = F.feasibilitySpatial.direction.epsMax(best);
      angleDeg = F.feasibilitySpatial.direction.angleDeg(best);
    }
  }
  const finite = (a) => a.filter((x) => typeof x === "number" && Number.isFinite(x));
  const epsTop = Math.max(0.05, ...finite(lo).map((x) => x * 1.6), (Number.isFinite(eps) ? eps : 0) * 1.4, ((qDes && qDes.eps) || 0) * 1.2);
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
