// The backbone of a design of several sections: k chained constant-curvature arcs, in 3-D,
// drawn as two orthographic views side by side (front: x-z, side: y-z) at one shared
// scale (the design's, shrunk only when a pose would leave the views), with a millimetre
// bar, each section in its colour with its name, the tendons
// along the backbone up to the tip of the section where each ends, and a cross-section
// inset naming them.
//
// Forward kinematics (chained arcs): section j, with curvature (kx, ky) and strain eps,
// is an arc of length lb_j (1 - eps) in the plane of direction atan2(ky, kx) of its base
// frame, bending towards -(kx, ky) (shape.js's convention: a tensioned tendon at d < 0
// gives kappa > 0 and the section bends towards it) by the angle |kappa| lb_j (1 - eps).
// Its tip frame is the next section's base frame. Planar designs: kappa = [k, 0], the x-z plane.
//
// Test hooks on the svg: data-scale [px per m]; the scale bar as in shape.js (data-mm,
// data-px); per view (data-view "xz" or "yz") each section's arc of q as
// path.arc.commanded[data-section (1-based)][data-name][data-base-mm][data-mid-mm][data-tip-mm]
// ("x y z" of its base, middle and tip [mm], the same in both views) and of measured.q as
// path.arc.measured, and of the shape sensor's last sample (faint, while it is live) as
// path.arc.sensor; each tendon as path.tendon-mark[data-name][data-section] ending
// in circle.tendon-end. The arcs of "commanded" are the operator's q: telemetry's q less
// the feedback's correction (plant.js); the tendons run along q, what the model drives to.

import * as F from "./fields.js";
import { $, esc } from "./dom.js";
import { fmt, qs, barMm } from "./format.js";
import { sectionColour, tendonXY } from "./sections.js";
import { plantQs } from "./plant.js";
import { STYLE } from "./shape.js";

// ---------- forward kinematics ----------

const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
const scaleV = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
/** R v, R given by its columns (the frame's axes in the world). */
const apply = (R, v) => add(add(scaleV(R[0], v[0]), scaleV(R[1], v[1])), scaleV(R[2], v[2]));
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];

/** v rotated about the unit axis a by th (Rodrigues). */
function rotate(v, a, th) {
  const c = Math.cos(th), s = Math.sin(th);
  return add(add(scaleV(v, c), scaleV(cross(a, v), s)), scaleV(a, dot(a, v) * (1 - c)));
}

const IDENTITY = [[1, 0, 0], [0, 1, 0], [0, 0, 1]];
const SAMPLES = 40;

/**
 * One section's arc from the base frame (p, R): `{frames: [{p, R}] (SAMPLES + 1, base to
 * tip)}`. k = [kx, ky] [1/m], s its drawn length [m].
 */
function arcFrames(p, R, k, s) {
  const n = Math.hypot(k[0], k[1]);
  const frames = [];
  for (let i = 0; i <= SAMPLES; i++) {
    const si = (s * i) / SAMPLES;
    if (n < 1e-9) {
      frames.push({ p: add(p, scaleV(R[2], si)), R });
      continue;
    }
    // In the base frame: towards b = -(kx, ky)/|k|, rotating about a = z x b.
    const b = [-k[0] / n, -k[1] / n, 0], a = [-b[1], b[0], 0], th = n * si;
    const local = add(scaleV(b, (1 - Math.cos(th)) / n), [0, 0, Math.sin(th) / n]);
    const aw = apply(R, a); // the axis in the world
    frames.push({ p: add(p, apply(R, local)), R: R.map((col) => rotate(col, aw, th)) });
  }
  return frames;
}

/**
 * The chained backbone of `qs` (one `{kappa: [kx, ky], eps}` per section, base first) with
 * the bending lengths `lengths` [m]: per section its frames, base to tip. Null when some
 * value is not a finite number (nothing is drawn rather than NaN).
 */
export function chain(qs, lengths) {
  if (!qs || qs.length !== lengths.length) return null;
  let p = [0, 0, 0], R = IDENTITY;
  const out = [];
  for (let j = 0; j < qs.length; j++) {
    const q = qs[j], L = lengths[j];
    const e = q.eps === undefined || q.eps === null ? 0 : q.eps;
    if (![q.kappa[0], q.kappa[1], e, L].every(Number.isFinite)) return null;
    const frames = arcFrames(p, R, q.kappa, L * (1 - e));
    out.push(frames);
    ({ p, R } = frames[frames.length - 1]);
  }
  return out;
}

// ---------- drawing ----------

const mm3 = (p) => p.map((v) => fmt(v * 1e3, 3)).join(" ");

// Layout: two views VW x VH side by side, then the inset column.
const VW = 330, VH = 380, TOP = 24, BOTTOM = 44, INSET_W = 170;
const VIEWS = [
  { id: "xz", label: "front (x-z)", axis: 0, h: "x" },
  { id: "yz", label: "side (y-z)", axis: 1, h: "y" },
];

/**
 * Draw telemetry `t` (sections form) for the design `sections` (sections.js) and
 * `config` into #backbone, and q section by section as text into #backbone-text.
 */
export function drawBackbone(t, config, sections) {
  const S = F.telemetrySections;
  const q = S.q(t), measured = S.measuredQ(t), qDes = S.qDes(t);
  const lengths = sections.map((s) => s.bendingLength);
  const total = lengths.reduce((a, b) => a + (Number.isFinite(b) ? b : 0), 0) || 0.1;
  const tendons = F.configSections.tendons(config);
  const P = plantQs(t);
  const solved = chain(q, lengths), meas = chain(measured, lengths);
  const commanded = chain(P.target, lengths), sensed = chain(P.sensor, lengths);
  // The scale is the design's, so poses compare at a glance: the straight backbone fills
  // the height above the base, 0.7 of its length to either side, 0.2 below (the mount).
  // Only a pose that leaves that box shrinks it, so nothing drawn is ever cut off.
  let hMax = 0.7 * total, zTop = 1.0 * total, zBot = -0.2 * total;
  for (const fr of [solved, commanded, meas, sensed]) {
    for (const f of fr ? fr.flat() : []) {
      hMax = Math.max(hMax, Math.abs(f.p[0]) * 1.04, Math.abs(f.p[1]) * 1.04);
      zTop = Math.max(zTop, f.p[2] + 0.02 * total);
      zBot = Math.min(zBot, f.p[2] - 0.04 * total);
    }
  }
  const scale = Math.min((VW / 2 - 10) / hMax, (VH - TOP - BOTTOM) / (zTop - zBot));
  const W = 2 * VW + INSET_W, H = VH;
  const baseY = TOP + zTop * scale;

  let svg = `<svg viewBox="0 0 ${W} ${H}" xmlns="http://www.w3.org/2000/svg" data-scale="${scale.toFixed(3)}">`;
  VIEWS.forEach((v, vi) => {
    const x0 = VW * vi, cx = x0 + VW / 2;
    const X = (p) => (cx + p[v.axis] * scale).toFixed(1), Y = (p) => (baseY - p[2] * scale).toFixed(1);
    const path = (pts) => pts.map((p, i) => `${i ? "L" : "M"}${X(p)},${Y(p)}`).join(" ");
    svg += `<clipPath id="clip-${v.id}"><rect x="${x0}" y="0" width="${VW}" height="${VH - BOTTOM + 14}"/></clipPath>`;
    svg += `<g data-view="${v.id}" clip-path="url(#clip-${v.id})">`;
    if (vi > 0) svg += `<line x1="${x0}" y1="4" x2="${x0}" y2="${VH - 4}" stroke="#e5e7eb"/>`;
    // The mount: the rigid shaft below the base, and the base plane.
    const hw = Math.max(4, 0.003 * scale), mh = 0.12 * total * scale;
    svg += `<rect class="mount" x="${(cx - hw).toFixed(1)}" y="${baseY.toFixed(1)}" width="${(2 * hw).toFixed(1)}" height="${mh.toFixed(1)}" fill="#cfd5dc" stroke="#8a939e"/>`;
    svg += `<line x1="${(cx - hw - 10).toFixed(1)}" y1="${(baseY + mh).toFixed(1)}" x2="${(cx + hw + 10).toFixed(1)}" y2="${(baseY + mh).toFixed(1)}" stroke="#8a939e" stroke-width="3"/>`;
    // The tendons, to scale, along the solved backbone to the tip of the section where each ends.
    if (solved) {
      tendons.forEach((tn, i) => {
        const j = sections.findIndex((s) => s.tendons.includes(i));
        if (j < 0) return;
        const d = [...tendonXY(tn), 0];
        const pts = solved.slice(0, j + 1).flat().map((f) => add(f.p, apply(f.R, d)));
        const end = pts[pts.length - 1];
        const name = esc(F.configSections.tendonName(tn));
        svg += `<path class="tendon-mark" data-name="${name}" data-section="${j + 1}" d="${path(pts)}" fill="none" stroke="${sectionColour(j)}" stroke-opacity="0.55" stroke-width="1"/>`;
        svg += `<circle class="tendon-end" data-name="${name}" cx="${X(end)}" cy="${Y(end)}" r="2" fill="${sectionColour(j)}"/>`;
      });
    }
    // The arcs of q (solid, the section's colour, a dot at each tip) and of measured.q (dashed red).
    const series = (frames, cls) => {
      if (!frames) return;
      frames.forEach((fr, j) => {
        const pts = fr.map((f) => f.p), tip = pts[pts.length - 1];
        const s = sections[j];
        const mid = pts[Math.floor(pts.length / 2)];
        const attrs = `data-section="${j + 1}" data-name="${esc(s.name)}" data-base-mm="${mm3(pts[0])}" data-mid-mm="${mm3(mid)}" data-tip-mm="${mm3(tip)}"`;
        if (cls === "commanded") {
          svg += `<path class="arc commanded" ${attrs} d="${path(pts)}" fill="none" stroke="${sectionColour(j)}" stroke-width="3" stroke-linecap="round"/>`;
          svg += `<circle class="joint" cx="${X(tip)}" cy="${Y(tip)}" r="3.5" fill="${sectionColour(j)}"/>`;
          // The name beside the middle of the arc, on the outer side of the view.
          const right = mid[v.axis] >= 0;
          svg += `<text class="arc-name" x="${(Number(X(mid)) + (right ? 9 : -9)).toFixed(1)}" y="${Y(mid)}" font-size="11" fill="${sectionColour(j)}" text-anchor="${right ? "start" : "end"}">${esc(s.name)}</text>`;
        } else if (cls === "measured") {
          svg += `<path class="arc measured" ${attrs} d="${path(pts)}" fill="none" stroke="#c62828" stroke-width="1.6" stroke-dasharray="5 4"/>`;
        } else {
          svg += `<path class="arc sensor" ${attrs} d="${path(pts)}" fill="none" ${STYLE.sensor.attrs}/>`;
        }
      });
    };
    series(sensed, "sensor");
    series(commanded, "commanded");
    series(meas, "measured");
    svg += `</g>`;
    svg += `<text x="${x0 + 8}" y="16" font-size="12" fill="#444">${v.label}</text>`;
    svg += `<text x="${x0 + VW - 8}" y="${(baseY + 14).toFixed(1)}" font-size="11" text-anchor="end" fill="#6b7280">${v.h} &#8594;</text>`;
    if (!solved) svg += `<text x="${cx}" y="${(baseY - 40).toFixed(1)}" font-size="12" text-anchor="middle" fill="#6b7280">no q to draw</text>`;
  });

  // The millimetre scale bar, bottom left, shared by both views.
  const mm = barMm(scale), px = mm * 1e-3 * scale, bx0 = 14, bx1 = bx0 + px, by = H - 22;
  svg += `<g class="scalebar" data-mm="${mm}" data-px="${px.toFixed(3)}" stroke="#333" stroke-width="1.5">` +
    `<line x1="${bx0}" y1="${by}" x2="${bx1.toFixed(1)}" y2="${by}"/>` +
    `<line x1="${bx0}" y1="${by - 5}" x2="${bx0}" y2="${by + 5}"/><line x1="${bx1.toFixed(1)}" y1="${by - 5}" x2="${bx1.toFixed(1)}" y2="${by + 5}"/></g>`;
  svg += `<text x="${(bx1 + 8).toFixed(1)}" y="${by + 4}" font-size="12" fill="#333">${mm} mm (both views)</text>`;

  svg += inset(2 * VW, tendons, sections, !!sensed);
  svg += `</svg>`;
  $("backbone").innerHTML = svg;

  // q as text, section by section.
  const lines = sections.map((s, j) => {
    const corr = P.correction ? `   correction ${qs(P.correction[j])}` : "";
    const sens = P.sensor ? `   sensor ${qs(P.sensor[j])}` : "";
    return `${s.name}: q_des ${qs(qDes && qDes[j])}   q ${qs(q && q[j])}${corr}   measured ${qs(measured && measured[j])}${sens}`;
  });
  $("backbone-text").textContent = lines.join("\n") + (F.telemetry.clipped(t) ? "\n(clipped: the filter changed q_des into q)" : "");
}

/**
 * The key and cross-section inset at x0: commanded (each section's colour, name and
 * length), measured, the sensor (while it is drawn); the tendons by name.
 */
function inset(x0, tendons, sections, withSensor) {
  let s = `<g class="section-key"><text data-key="commanded" x="${x0 + 8}" y="14" font-size="11" fill="#333">commanded:</text>`;
  sections.forEach((sec, j) => {
    const y = 30 + 18 * j;
    s += `<line x1="${x0 + 8}" y1="${y - 4}" x2="${x0 + 26}" y2="${y - 4}" stroke="${sectionColour(j)}" stroke-width="3"/>`;
    s += `<text x="${x0 + 32}" y="${y}" font-size="11" fill="#333">${j + 1} ${esc(sec.name)}, ${fmt(sec.bendingLength * 1e3, 0)} mm</text>`;
  });
  let ky = 30 + 18 * sections.length;
  s += `<line x1="${x0 + 8}" y1="${ky - 4}" x2="${x0 + 26}" y2="${ky - 4}" stroke="#c62828" stroke-width="1.6" stroke-dasharray="5 4"/>`;
  s += `<text data-key="measured" x="${x0 + 32}" y="${ky}" font-size="11" fill="#333">measured (plant)</text>`;
  if (withSensor) {
    ky += 18;
    s += `<line x1="${x0 + 8}" y1="${ky - 4}" x2="${x0 + 26}" y2="${ky - 4}" ${STYLE.sensor.attrs}/>`;
    s += `<text data-key="sensor" x="${x0 + 32}" y="${ky}" font-size="11" fill="#333">sensor (last sample)</text>`;
  }
  s += `</g>`;
  if (!tendons.length) return s;
  const maxOff = Math.max(0.0005, ...tendons.map((t) => Math.hypot(...tendonXY(t))));
  const planar = tendons.every((t) => tendonXY(t)[1] === 0);
  // Below the key's place for the sensor's line, drawn or not: the inset does not move.
  const R = 48, icx = x0 + INSET_W / 2, icy = 30 + 18 * (sections.length + 1) + 24 + R, k = (R * 0.62) / maxOff;
  s += `<g class="section-inset"><circle cx="${icx}" cy="${icy}" r="${R}" fill="#f3f5f7" stroke="#9aa3ae"/>`;
  tendons.forEach((tn, i) => {
    const j = sections.findIndex((sec) => sec.tendons.includes(i));
    const [x, y] = tendonXY(tn), dx = icx + x * k, dy = icy - y * k;
    // Names outside the circle along each tendon's direction; planar designs (all on the
    // x axis) alternately above and below.
    const r = Math.hypot(x, y);
    const [lx, ly] = planar || r === 0 ? [dx, dy + (i % 2 ? 14 : -8)] : [icx + (x / r) * (R + 12), icy - (y / r) * (R + 12)];
    s += `<circle cx="${dx.toFixed(1)}" cy="${dy.toFixed(1)}" r="3" fill="${sectionColour(Math.max(0, j))}"/>`;
    s += `<text x="${lx.toFixed(1)}" y="${(ly + 3).toFixed(1)}" font-size="8.5" text-anchor="middle" fill="#374151">${esc(F.configSections.tendonName(tn))}</text>`;
  });
  s += `<text x="${icx}" y="${icy + R + 26}" font-size="10" text-anchor="middle" fill="#6b7280">tendons (cross-section),</text>`;
  s += `<text x="${icx}" y="${icy + R + 38}" font-size="10" text-anchor="middle" fill="#6b7280">coloured by where they end</text></g>`;
  return s;
}
