// The shape panel: the commanded and measured arcs, to scale, and q as text.

import * as F from "./fields.js";
import { $ } from "./dom.js";
import { qs } from "./format.js";

// A constant-curvature arc of length lb (1 - eps) bending towards -kappa (the sign
// convention: a tensioned tendon at d < 0 gives kappa > 0 and the section bends towards it).
function arcPoints(k, eps, L, axis) {
  const s = L * (1 - (eps || 0)), pts = [];
  const kk = Math.abs(k) < 1e-9 ? 1e-9 : k;
  for (let i = 0; i <= 40; i++) {
    const u = (s * i) / 40;
    pts.push([(-(1 - Math.cos(kk * u)) / kk) * axis, Math.sin(kk * u) / kk]);
  }
  return pts;
}

/** Draw telemetry `t` for the design `config` (may be null); `spatial`: two projections. */
export function drawShape(t, config, spatial) {
  const L = config ? F.config.bendingLength(config) : 0.05;
  const views = spatial ? [["x", 0], ["y", 1]] : [["d", 0]];
  // Fixed scale (the section's length fills 55 % of the height) so shapes compare at a glance;
  // the base sits low but leaves room for arcs that curl past 180 degrees.
  const W = 420, H = 250, scale = (0.55 * H) / L;
  const q = F.telemetry.q(t), measured = F.telemetry.measuredQ(t);
  let svg = `<svg viewBox="0 0 ${W} ${H}" xmlns="http://www.w3.org/2000/svg">`;
  views.forEach(([label, c], vi) => {
    const cx = (W / views.length) * (vi + 0.5), base = H - 75;
    svg += `<rect x="${cx - 6}" y="${base}" width="12" height="22" fill="#cfd5dc"/>`;
    svg += `<line x1="${cx - 60}" y1="${base}" x2="${cx + 60}" y2="${base}" stroke="#999"/>`;
    svg += `<text x="${cx - 60}" y="${H - 2}" font-size="11" fill="#666">${views.length > 1 ? label + "-z projection" : "bend plane"}, ${(L * 1e3).toFixed(0)} mm section</text>`;
    const draw = (qq, dash, color) => {
      if (!qq) return;
      const pts = arcPoints(qq.kappa[c], qq.eps, L, 1);
      const d = pts.map(([x, y], i) => `${i ? "L" : "M"}${(cx + x * scale).toFixed(1)},${(base - y * scale).toFixed(1)}`).join(" ");
      svg += `<path d="${d}" fill="none" stroke="${color}" stroke-width="${dash ? 2 : 4}" ${dash ? 'stroke-dasharray="6 4"' : ""} stroke-linecap="round"/>`;
    };
    draw(q, false, "#2f7dd1");
    draw(measured, true, "#c62828");
  });
  svg += `</svg>`;
  $("shape").innerHTML = svg;
  const qd = F.telemetry.qDes(t);
  $("qtext").textContent = `q_des ${qs(qd)}   q ${qs(q)}${F.telemetry.clipped(t) ? " (clipped)" : ""}   measured ${qs(measured)}`;
}
