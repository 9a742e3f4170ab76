// The shape panel: the commanded and measured arcs (and the shape sensor's last sample,
// faint, while it is live), to scale, with a key; and q as text. Commanded is the
// operator's q (telemetry's q less the feedback's correction, plant.js); measured is the
// plant's true shape.
//
// The section leaves the mount (the rigid shaft, drawn below the base to the tendons'
// width) upwards; the tendons run as thin lines at their offsets from the backbone, to
// scale, and a cross-section inset names them. A scale bar gives millimetres. Test hooks
// on the svg: data-scale [px per m]; on the scale bar data-mm and data-px; the mount has
// class "mount"; each tendon's line class "tendon-mark" with data-name and data-offset-mm;
// the arcs path.backbone.commanded, .measured and .sensor, each with data-view (0: x or the
// bend plane, 1: y) and data-tip-mm ("h z", the tip in the view [mm] from the base); the key
// g.shape-key with a text[data-key] per entry.

import * as F from "./fields.js";
import { $, esc } from "./dom.js";
import { fmt, qs, barMm } from "./format.js";
import { plantQs } from "./plant.js";

// A constant-curvature arc of length lb (1 - eps) bending towards -kappa (the sign
// convention: a tensioned tendon at d < 0 gives kappa > 0 and the section bends towards it).
// `off`: a line parallel to the backbone at this offset [m] (a tendon).
function arcPoints(k, eps, L, off = 0) {
  const s = L * (1 - (eps || 0)), pts = [];
  const kk = Math.abs(k) < 1e-9 ? 1e-9 : k;
  for (let i = 0; i <= 60; i++) {
    const a = (kk * s * i) / 60;
    pts.push([-(1 - Math.cos(a)) / kk + off * Math.cos(a), Math.sin(a) / kk + off * Math.sin(a)]);
  }
  return pts;
}

/** Draw telemetry `t` for the design `config` (may be null); `spatial`: two projections. */
export function drawShape(t, config, spatial) {
  const L = config ? F.config.bendingLength(config) : 0.05;
  const tendons = config ? F.config.tendons(config) : [];
  const views = spatial ? [["x", 0], ["y", 1]] : [["bend plane", 0]];
  // One view per projection, stacked: each VW wide and VH tall.
  const VW = 440, VH = 430, W = VW, H = VH * views.length, top = 16, bottom = 48;
  // Fixed scale so shapes compare at a glance: the straight section and the mount below it
  // fill the height; any arc up to a full turn stays within its view (|x| <= 0.73 L).
  const scale = Math.min((VH - top - bottom) / (1.3 * L), (VW / 2 - 14) / (0.75 * L));
  const mountH = 0.3 * L * scale;
  let base = 0;
  const offsets = (c) => tendons.map((tn) => {
    const p = F.config.tendon.position(tn);
    return Array.isArray(p) ? p[c] : c === 0 ? p : 0;
  });
  const maxOff = Math.max(0.0005, ...tendons.map((tn) => {
    const p = F.config.tendon.position(tn);
    return Array.isArray(p) ? Math.hypot(p[0], p[1]) : Math.abs(p);
  }));
  const hw = Math.max(4, maxOff * 1.6 * scale);
  const q = F.telemetry.q(t), measured = F.telemetry.measuredQ(t);
  const P = plantQs(t);
  const commanded = P.target ? P.target[0] : null, sensor = P.sensor ? P.sensor[0] : null;
  const path = (pts, cx) => pts.map(([x, y], i) => `${i ? "L" : "M"}${(cx + x * scale).toFixed(1)},${(base - y * scale).toFixed(1)}`).join(" ");
  let svg = `<svg viewBox="0 0 ${W} ${H}" xmlns="http://www.w3.org/2000/svg" data-scale="${scale.toFixed(3)}">`;
  views.forEach(([label, c], vi) => {
    const cx = W / 2, y0 = VH * vi;
    base = y0 + top + L * scale;
    // The mount: the rigid shaft the section leaves, with the tendons running down it.
    svg += `<rect class="mount" x="${(cx - hw).toFixed(1)}" y="${base.toFixed(1)}" width="${(2 * hw).toFixed(1)}" height="${mountH.toFixed(1)}" fill="#cfd5dc" stroke="#8a939e"/>`;
    svg += `<line class="mount" x1="${(cx - hw - 10).toFixed(1)}" y1="${(base + mountH).toFixed(1)}" x2="${(cx + hw + 10).toFixed(1)}" y2="${(base + mountH).toFixed(1)}" stroke="#8a939e" stroke-width="3"/>`;
    const offs = offsets(c);
    tendons.forEach((tn, i) => {
      const x = (cx + offs[i] * scale).toFixed(1);
      svg += `<line x1="${x}" y1="${base.toFixed(1)}" x2="${x}" y2="${(base + mountH).toFixed(1)}" stroke="#6b7280" stroke-width="1"/>`;
    });
    svg += `<text x="${(cx + hw + 6).toFixed(1)}" y="${(base + mountH / 2 + 4).toFixed(1)}" font-size="11" fill="#6b7280">mount</text>`;
    svg += `<text x="8" y="${y0 + VH - 6}" font-size="12" fill="#444">${views.length > 1 ? label + "-z projection" : label}, ${fmt(L * 1e3, 0)} mm section</text>`;
    // The tendons along the commanded arc, to scale.
    if (q) {
      tendons.forEach((tn, i) => {
        const name = F.config.tendon.name(tn);
        svg += `<path class="tendon-mark" data-name="${esc(name)}" data-offset-mm="${fmt(offs[i] * 1e3, 3)}" d="${path(arcPoints(q.kappa[c], q.eps, L, offs[i]), cx)}" fill="none" stroke="#4b5563" stroke-width="1.3"/>`;
      });
    }
    const draw = (qq, cls) => {
      if (!qq) return;
      const st = STYLE[cls];
      const pts = arcPoints(qq.kappa[c], qq.eps, L);
      const [x, y] = pts[pts.length - 1];
      svg += `<path class="backbone ${cls}" data-view="${vi}" data-tip-mm="${fmt(x * 1e3, 3)} ${fmt(y * 1e3, 3)}" d="${path(pts, cx)}" fill="none" ${st.attrs} stroke-linecap="round"/>`;
      if (cls === "commanded") {
        svg += `<circle class="tip" cx="${(cx + x * scale).toFixed(1)}" cy="${(base - y * scale).toFixed(1)}" r="4" fill="${st.colour}"/>`;
      }
    };
    draw(sensor, "sensor");
    draw(commanded, "commanded");
    draw(measured, "measured");
  });
  svg += shapeKey(12, top + 12, !!sensor);
  // The millimetre scale bar, bottom right.
  const mm = barMm(scale), px = mm * 1e-3 * scale, x1 = W - 14, x0 = x1 - px, y = H - 26;
  svg += `<g class="scalebar" data-mm="${mm}" data-px="${px.toFixed(3)}" stroke="#333" stroke-width="1.5">` +
    `<line x1="${x0.toFixed(1)}" y1="${y}" x2="${x1.toFixed(1)}" y2="${y}"/>` +
    `<line x1="${x0.toFixed(1)}" y1="${y - 5}" x2="${x0.toFixed(1)}" y2="${y + 5}"/><line x1="${x1.toFixed(1)}" y1="${y - 5}" x2="${x1.toFixed(1)}" y2="${y + 5}"/></g>`;
  svg += `<text x="${((x0 + x1) / 2).toFixed(1)}" y="${y + 18}" font-size="12" text-anchor="middle" fill="#333">${mm} mm</text>`;
  // The cross-section inset: where the tendons are, enlarged, with their names.
  if (tendons.length) {
    const R = 34, icx = W - 14 - R - 40, icy = top + R + 6, k = (R * 0.75) / maxOff;
    svg += `<g class="section-inset"><circle cx="${icx}" cy="${icy}" r="${R}" fill="#f3f5f7" stroke="#9aa3ae"/>`;
    tendons.forEach((tn, i) => {
      const p = F.config.tendon.position(tn);
      const [px2, py2] = Array.isArray(p) ? [p[0], p[1]] : [p, 0];
      const dx = icx + px2 * k, dy = icy - py2 * k;
      svg += `<circle cx="${dx.toFixed(1)}" cy="${dy.toFixed(1)}" r="3.5" fill="#374151"/>`;
      const below = !Array.isArray(p) && i % 2 === 1;
      const ty = Array.isArray(p) ? dy + (py2 >= 0 ? -7 : 15) : below ? dy + 16 : dy - 8;
      svg += `<text x="${dx.toFixed(1)}" y="${ty.toFixed(1)}" font-size="10" text-anchor="middle" fill="#374151">${esc(F.config.tendon.name(tn))}</text>`;
    });
    svg += `<text x="${icx}" y="${icy + R + 14}" font-size="10" text-anchor="middle" fill="#6b7280">tendons, ${fmt(maxOff * 1e3, 1)} mm from axis</text></g>`;
  }
  svg += `</svg>`;
  $("shape").innerHTML = svg;
  const qd = F.telemetry.qDes(t);
  const corr = P.correction ? `   correction ${qs(P.correction[0])}   commanded ${qs(commanded)}` : "";
  $("qtext").textContent = `q_des ${qs(qd)}   q ${qs(q)}${F.telemetry.clipped(t) ? " (clipped)" : ""}${corr}   measured ${qs(measured)}${sensor ? `   sensor ${qs(sensor)}` : ""}`;
}

/** How each arc is drawn: commanded solid blue, measured dashed red, the sensor faint dotted green. */
export const STYLE = {
  commanded: { colour: "#2f7dd1", attrs: 'stroke="#2f7dd1" stroke-width="2.5" stroke-opacity="0.8"' },
  measured: { colour: "#c62828", attrs: 'stroke="#c62828" stroke-width="2" stroke-dasharray="6 4"' },
  sensor: { colour: "#1f8a4c", attrs: 'stroke="#1f8a4c" stroke-width="4" stroke-opacity="0.35" stroke-dasharray="1 5"' },
};

/** The key at (x, y): commanded, measured and (while it is drawn) the sensor. */
function shapeKey(x, y, withSensor) {
  const entries = [["commanded", "commanded"], ["measured", "measured (plant)"]];
  if (withSensor) entries.push(["sensor", "sensor (last sample)"]);
  let s = `<g class="shape-key">`;
  entries.forEach(([cls, label], i) => {
    const yy = y + 16 * i;
    s += `<line x1="${x}" y1="${yy - 4}" x2="${x + 26}" y2="${yy - 4}" fill="none" ${STYLE[cls].attrs}/>`;
    s += `<text data-key="${cls}" x="${x + 32}" y="${yy}" font-size="11" fill="#333">${label}</text>`;
  });
  return s + `</g>`;
}
