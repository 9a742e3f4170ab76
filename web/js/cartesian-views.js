// The task-space mode's two views (cartesian.js): the top view (x-y, svg #tip-pad) and the
// side view (x-z, #tip-side) of the base frame, to scale, one scale for both. Each draws the
// sampled reachable workspace (GET /api/workspace) faint, the points near the target's depth
// (top view) or its y (side view) darker, and the target, the commanded tip (telemetry's tip:
// the tip of q) and the measured tip (tip_measured). Millimetres on the page, metres in the
// state and on the wire. Their test hooks are listed in cartesian.js.

import * as F from "./fields.js";
import { $, setText, setAttr } from "./dom.js";
import { fmt, niceStep } from "./format.js";
import { state, setWorkspace } from "./state.js";
import { designSections } from "./sections.js";

/** Points within this of the target's depth (top view) or y (side view) are drawn darker [mm]. */
const SLICE_MM = 4;
/** The views: VIEW x VIEW (viewBox units), MARGIN for the tick labels. */
const VIEW = 240, MARGIN = 24;

const COLOURS = { target: "#e08a00", commanded: "#2f7dd1", measured: "#c62828", workspace: "#9aa3ae", slice: "#4b5563" };

const mm = (p) => (p ? p.map((v) => v * 1e3) : null);
export const mmText = (p) => (p ? `[${fmt(p[0] * 1e3, 2)}, ${fmt(p[1] * 1e3, 2)}, ${fmt(p[2] * 1e3, 2)}]` : "-");
export const dist = (a, b) => (a && b ? Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]) : NaN);

/** The workspace's points [m] (readVec3 each), [] before it is loaded for this configuration. */
function workspacePoints() {
  const w = state.workspace;
  if (!w || w.config !== state.config) return [];
  return F.workspace.points(w.data).map(F.readVec3).filter((p) => p !== null);
}

/** The manipulator's length at rest [m]: the sections' bending lengths, or the one section's. */
function designLength() {
  const secs = designSections(state.config);
  if (secs) return secs.reduce((a, s) => a + (Number.isFinite(s.bendingLength) ? s.bendingLength : 0), 0) || 0.1;
  const L = state.config ? F.config.bendingLength(state.config) : undefined;
  return typeof L === "number" && L > 0 ? L : 0.1;
}

/**
 * The views' geometry [mm]: the workspace's extent (the design's length before it is
 * loaded) with a margin, one scale s [px per mm] for both views.
 */
function geometry(points) {
  let R = 0, zmin = Infinity, zmax = -Infinity;
  for (const p of points) {
    R = Math.max(R, Math.abs(p[0]), Math.abs(p[1]));
    zmin = Math.min(zmin, p[2]);
    zmax = Math.max(zmax, p[2]);
  }
  R *= 1e3;
  zmin *= 1e3;
  zmax *= 1e3;
  if (!points.length) {
    const L = designLength() * 1e3;
    [R, zmin, zmax] = [0.8 * L, -0.3 * L, L];
  }
  zmax = Math.max(zmax, 0);
  zmin = Math.min(zmin, 0);
  const pad = 0.06 * Math.max(zmax - zmin, 10);
  R = Math.max(R * 1.08, 5);
  zmin -= pad;
  zmax += pad;
  const s = Math.min((VIEW - 2 * MARGIN) / (2 * R), (VIEW - 2 * MARGIN) / (zmax - zmin));
  return { s, R, zmin, zmax, zmid: (zmin + zmax) / 2 };
}

/** The view's pixel of a point p [mm]: "xy" the top view (y up), "xz" the side view (z up). */
function project(g, view, p) {
  const px = VIEW / 2 + p[0] * g.s;
  const py = view === "xy" ? VIEW / 2 - p[1] * g.s : VIEW / 2 - (p[2] - g.zmid) * g.s;
  return [px, py];
}

/** The two coordinates [mm] a pixel of the view stands for: (x, y) or (x, z). */
function unproject(g, view, px, py) {
  const x = (px - VIEW / 2) / g.s;
  return view === "xy" ? [x, (VIEW / 2 - py) / g.s] : [x, g.zmid + (VIEW / 2 - py) / g.s];
}

/** Inside the drawing area (a little beyond the margin). */
const inView = ([px, py]) => px >= 2 && px <= VIEW - 2 && py >= 2 && py <= VIEW - 2;
/** Clamped into the drawing area (a marker beyond it sits on its edge). */
const clampView = ([px, py]) => [Math.min(VIEW - 6, Math.max(6, px)), Math.min(VIEW - 6, Math.max(6, py))];

/** The path of points [m] (dots: a zero-length subpath each, round caps) and how many were drawn. */
function dotsPath(g, view, points) {
  let d = "", n = 0;
  for (const p of points) {
    const q = project(g, view, [p[0] * 1e3, p[1] * 1e3, p[2] * 1e3]);
    if (!inView(q)) continue;
    d += `M${q[0].toFixed(1)} ${q[1].toFixed(1)}h0.01`;
    n++;
  }
  return { d: d || "M0 0", n };
}

/** The static part of one view: frame, grid, axes and their labels, the base; then the layers the frames update. */
function viewSvg(g, view) {
  const [ox, oy] = project(g, view, [0, 0, 0]);
  const vName = view === "xy" ? "y" : "z";
  let s = `<rect x="0.5" y="0.5" width="${VIEW - 1}" height="${VIEW - 1}" fill="#fafbfc" stroke="#d9dde3"/>`;
  // Grid lines at round millimetres, the axes through the origin darker.
  const step = niceStep((VIEW - 2 * MARGIN) / g.s / 5);
  const lo = (v) => Math.ceil(v / step) * step;
  const hMin = (MARGIN - VIEW / 2) / g.s, hMax = (VIEW / 2 - MARGIN) / g.s;
  for (let x = lo(hMin); x <= hMax + 1e-9; x += step) {
    const px = (VIEW / 2 + x * g.s).toFixed(1);
    s += `<line x1="${px}" y1="${MARGIN}" x2="${px}" y2="${VIEW - MARGIN}" stroke="${Math.abs(x) < 1e-9 ? "#9aa3ae" : "#eceff3"}"/>`;
    s += `<text x="${px}" y="${VIEW - MARGIN + 11}" font-size="8.5" text-anchor="middle" fill="#6b7280">${fmt(x, 0)}</text>`;
  }
  const [vMin, vMax] = view === "xy" ? [hMin, hMax] : [g.zmid - (VIEW / 2 - MARGIN) / g.s, g.zmid + (VIEW / 2 - MARGIN) / g.s];
  for (let v = lo(vMin); v <= vMax + 1e-9; v += step) {
    const py = project(g, view, view === "xy" ? [0, v, 0] : [0, 0, v])[1].toFixed(1);
    s += `<line x1="${MARGIN}" y1="${py}" x2="${VIEW - MARGIN}" y2="${py}" stroke="${Math.abs(v) < 1e-9 ? "#9aa3ae" : "#eceff3"}"/>`;
    s += `<text x="${MARGIN - 3}" y="${(Number(py) + 3).toFixed(1)}" font-size="8.5" text-anchor="end" fill="#6b7280">${fmt(v, 0)}</text>`;
  }
  s += `<text x="${VIEW - 4}" y="${VIEW - 3}" font-size="9" text-anchor="end" fill="#374151">x [mm]</text>`;
  s += `<text x="4" y="12" font-size="9" fill="#374151">${vName} [mm]</text>`;
  if (view === "xz") {
    // The base: the manipulator leaves the mount at the origin along +z.
    s += `<rect class="mount" x="${(ox - 6).toFixed(1)}" y="${oy.toFixed(1)}" width="12" height="7" fill="#cfd5dc" stroke="#8a939e"/>`;
  } else {
    s += `<circle class="base" cx="${ox.toFixed(1)}" cy="${oy.toFixed(1)}" r="2.5" fill="none" stroke="#8a939e"/>`;
  }
  const { d, n } = dotsPath(g, view, workspacePoints());
  s += `<path class="workspace" data-points="${n}" d="${d}" fill="none" stroke="${COLOURS.workspace}" stroke-opacity="0.35" stroke-width="2.4" stroke-linecap="round"/>`;
  s += `<path class="workspace-slice" d="M0 0" fill="none" stroke="${COLOURS.slice}" stroke-opacity="0.55" stroke-width="2.4" stroke-linecap="round"/>`;
  s += `<line class="reach-link" x1="0" y1="0" x2="0" y2="0" stroke="${COLOURS.target}" stroke-width="1.2" stroke-dasharray="3 3" visibility="hidden"/>`;
  s += `<g class="target" data-mm="" visibility="hidden"><circle r="7" fill="none" stroke="${COLOURS.target}" stroke-width="2"/>` +
    `<path d="M-11 0h6M5 0h6M0 -11v6M0 5v6" stroke="${COLOURS.target}" stroke-width="1.5"/></g>`;
  s += `<circle class="tip-commanded" r="4.5" cx="0" cy="0" fill="${COLOURS.commanded}" fill-opacity="0.85" data-mm="" visibility="hidden"/>`;
  s += `<path class="tip-measured" d="M0 0" stroke="${COLOURS.measured}" stroke-width="2" fill="none" data-mm="" visibility="hidden"/>`;
  return s;
}

/**
 * The views of `views` ({xy, xz}: the two svgs). `onBuilt(g)` runs each time they are drawn
 * anew (g: geometry(); g.zmin and g.zmax [mm], the depth's range). Returns ensureWorkspace,
 * rebuild, drawMarkers, ready (drawn at least once) and pointAt (the two coordinates [m] a
 * pointer event stands for in a view).
 */
export function createViews(views, onBuilt) {
  let g = null; // geometry(): the views' scale and extent
  let built = null; // what the static views were drawn for: {ws, length}
  let fetching = null;
  let slices = { xy: "", xz: "" };

  const op = () => state.role === "operator";

  /** GET /api/workspace for the loaded configuration (once per configuration). */
  function ensureWorkspace() {
    if (!state.config || fetching || (state.workspace && state.workspace.config === state.config)) return;
    const config = state.config;
    setText($("tip-ws-msg"), "Sampling the workspace...");
    fetching = fetch("/api/workspace")
      .then(async (r) => {
        if (!r.ok) throw new Error(`HTTP ${r.status}`);
        const data = await r.json();
        if (state.config !== config) return;
        setWorkspace(data);
        setText($("tip-ws-msg"), `${F.workspace.points(data).length} sampled reachable tips (GET /api/workspace).`);
        rebuild();
      })
      .catch((e) => setText($("tip-ws-msg"), `The workspace could not be loaded (${e.message}): the views show no reachable tips.`))
      .finally(() => {
        fetching = null;
      });
  }

  /** Draw the static views again when the workspace or the design changed. */
  function rebuild() {
    const ws = state.workspace && state.workspace.config === state.config ? state.workspace : null;
    const key = { ws, length: designLength() };
    if (g && built && built.ws === key.ws && built.length === key.length) return;
    built = key;
    g = geometry(workspacePoints());
    for (const [view, svg] of Object.entries(views)) {
      svg.setAttribute("viewBox", `0 0 ${VIEW} ${VIEW}`);
      svg.innerHTML = viewSvg(g, view);
      svg.dataset.scale = g.s.toFixed(4);
      svg.dataset.origin = project(g, view, [0, 0, 0]).map((v) => v.toFixed(2)).join(" ");
    }
    slices = { xy: "", xz: "" };
    onBuilt(g);
  }

  /** The points near the target's depth (top view) and y (side view), darker. */
  function drawSlices() {
    const t = state.tipTarget;
    if (!g || !t) return;
    const pts = workspacePoints();
    for (const view of ["xy", "xz"]) {
      const c = view === "xy" ? 2 : 1;
      const key = `${Math.round(t[c] * 2e3)} ${pts.length}`;
      if (slices[view] === key) continue;
      slices[view] = key;
      const near = pts.filter((p) => Math.abs(p[c] - t[c]) * 1e3 <= SLICE_MM);
      setAttr(views[view].querySelector(".workspace-slice"), "d", dotsPath(g, view, near).d);
    }
  }

  /** Place a marker at p [m] (null: hide it). */
  function place(view, el, p) {
    if (!p) {
      setAttr(el, "visibility", "hidden");
      return null;
    }
    const raw = project(g, view, mm(p));
    const [px, py] = clampView(raw);
    setAttr(el, "visibility", "visible");
    setAttr(el, "data-mm", mm(p).map((v) => fmt(v, 3)).join(" "));
    setAttr(el, "data-clamped", String(px !== raw[0] || py !== raw[1]));
    if (el.tagName === "circle") {
      setAttr(el, "cx", px.toFixed(1));
      setAttr(el, "cy", py.toFixed(1));
    } else if (el.tagName === "g") {
      setAttr(el, "transform", `translate(${px.toFixed(1)} ${py.toFixed(1)})`);
    } else {
      const a = 4.5;
      setAttr(el, "d", `M${(px - a).toFixed(1)} ${(py - a).toFixed(1)}L${(px + a).toFixed(1)} ${(py + a).toFixed(1)}M${(px - a).toFixed(1)} ${(py + a).toFixed(1)}L${(px + a).toFixed(1)} ${(py - a).toFixed(1)}`);
    }
    return [px, py];
  }

  /** The markers: the page's target, telemetry's commanded and measured tips. */
  function drawMarkers() {
    if (!g) return;
    const t = state.telemetry;
    const tip = t ? F.telemetry.tip(t) : null, meas = t ? F.telemetry.tipMeasured(t) : null;
    const unreachable = t ? F.telemetry.clip(t).includes("tip_unreachable") : false;
    for (const [view, svg] of Object.entries(views)) {
      const a = place(view, svg.querySelector(".target"), state.tipTarget);
      const b = place(view, svg.querySelector(".tip-commanded"), tip);
      place(view, svg.querySelector(".tip-measured"), meas);
      // Out of reach: a dashed line from the nearest reachable tip to the target.
      const link = svg.querySelector(".reach-link");
      if (a && b && unreachable) {
        setAttr(link, "x1", b[0].toFixed(1));
        setAttr(link, "y1", b[1].toFixed(1));
        setAttr(link, "x2", a[0].toFixed(1));
        setAttr(link, "y2", a[1].toFixed(1));
        setAttr(link, "visibility", "visible");
      } else setAttr(link, "visibility", "hidden");
      svg.classList.toggle("inactive", !op());
    }
    drawSlices();
  }

  /** The two coordinates [m] the pointer event `e` stands for in `view`: (x, y) or (x, z). */
  function pointAt(view, e) {
    const svg = views[view], r = svg.getBoundingClientRect();
    const px = ((e.clientX - r.left) * VIEW) / r.width, py = ((e.clientY - r.top) * VIEW) / r.height;
    return unproject(g, view, px, py).map((v) => v / 1e3);
  }

  return { ensureWorkspace, rebuild, drawMarkers, ready: () => g !== null, pointAt };
}
