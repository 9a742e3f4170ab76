// The operator's controls for a design of several sections: per section (base first) a 2-D
// curvature pad (planar: a slider) bounded by that section's max_curvature, and a strain
// (a number, or "auto": the section's default_eps from GET /api/feasibility). controls.js
// owns the lease, the command stream, STOP, keys and gamepad; it asks this module for the
// sections-form command and forwards key and stick moves to the selected section.
//
// Ids: #pad-<j> (a canvas, spatial) or #kappa-<j> (a range, planar), #eps-<j>, #eps-auto-<j>
// (j 1-based), each section's box .section-ctl[data-section] (class "selected": the one the
// keys and the stick move).

import * as F from "./fields.js";
import { $ } from "./dom.js";
import { fmt } from "./format.js";
import { state, setSectionKappa, setSectionsFromQ, selectSection, setTouched, isSpatial } from "./state.js";
import { sectionColour } from "./sections.js";

const PAD = 170; // pad size [px]

/** Pad colour when the controls are not the operator's. */
export const INACTIVE = "#9aa3ae";

/** A curvature pad: its circle of radius `m` [1/m], its axes, and a dot at `k` in `colour`. */
export function drawPad(pad, k, m, colour) {
  const g = pad.getContext("2d"), w = pad.width, h = pad.height;
  g.clearRect(0, 0, w, h);
  g.strokeStyle = "#ccd";
  g.beginPath();
  g.arc(w / 2, h / 2, w / 2 - 4, 0, 2 * Math.PI);
  g.stroke();
  g.beginPath();
  g.moveTo(w / 2, 4);
  g.lineTo(w / 2, h - 4);
  g.moveTo(4, h / 2);
  g.lineTo(w - 4, h / 2);
  g.stroke();
  const px = w / 2 + (k[0] / m) * (w / 2 - 4), py = h / 2 - (k[1] / m) * (h / 2 - 4);
  g.fillStyle = colour;
  g.beginPath();
  g.arc(px, py, 7, 0, 2 * Math.PI);
  g.fill();
}

export function createSectionPads() {
  let sections = []; // sections.js, [] on one-section designs
  let boxes = []; // per section: { box, pad, range, out, eps, auto }

  /** The feasibility region of section j (GET /api/feasibility's sections[j]), or null. */
  function region(j) {
    const list = state.feas ? F.feasibilitySections.sections(state.feas) : [];
    return list.length === sections.length ? list[j] : null;
  }

  /** Section j's strain when "auto": its default_eps (the model's strain for a command without one), or NaN. */
  function autoEps(j) {
    const r = region(j);
    const d = r ? F.feasibilitySections.region.defaultEps(r) : undefined;
    return typeof d === "number" && Number.isFinite(d) ? d : NaN;
  }

  /** The strain the controls command for section j now; NaN: none (the command leaves it to the server). */
  function eps(j) {
    const b = boxes[j];
    if (!b) return NaN;
    if (b.auto.checked) return autoEps(j);
    // An emptied box is no strain (Number("") would be 0), so no command is formed.
    return b.eps.value.trim() === "" ? NaN : Number(b.eps.value);
  }

  /** Build the controls for `secs` (sections.js), or remove them (null: one section). */
  function build(secs) {
    sections = secs || [];
    const root = $("section-controls");
    root.innerHTML = "";
    const spatial = isSpatial();
    boxes = sections.map((s, j) => {
      const n = j + 1;
      const box = document.createElement("div");
      box.className = "section-ctl";
      box.dataset.section = String(n);
      box.style.borderColor = sectionColour(j); // CSSOM, allowed under the CSP
      const h = document.createElement("h3");
      h.textContent = `${n} ${s.name}`;
      h.style.color = sectionColour(j);
      const lim = document.createElement("span");
      lim.className = "muted";
      lim.textContent = ` |kappa| <= ${fmt(s.maxCurvature, 0)} 1/m`;
      h.append(lim);
      box.append(h);
      let pad = null, range = null;
      if (spatial) {
        pad = document.createElement("canvas");
        pad.id = `pad-${n}`;
        pad.className = "section-pad";
        pad.width = PAD;
        pad.height = PAD;
        pad.setAttribute("aria-label", `curvature pad of section ${s.name}`);
        pad.addEventListener("pointerdown", (e) => padEvent(j, e));
        pad.addEventListener("pointermove", (e) => padEvent(j, e));
        box.append(pad);
      } else {
        range = document.createElement("input");
        range.type = "range";
        range.id = `kappa-${n}`;
        range.min = String(-s.maxCurvature);
        range.max = String(s.maxCurvature);
        range.step = "0.5";
        range.value = "0";
        range.setAttribute("aria-label", `curvature of section ${s.name}`);
        range.addEventListener("input", () => move(j, [Number(range.value), 0]));
        box.append(range);
      }
      const out = document.createElement("output");
      out.className = "mono";
      box.append(out);
      const row = document.createElement("div");
      row.className = "row";
      const lbl = document.createElement("label");
      lbl.htmlFor = `eps-${n}`;
      lbl.textContent = "strain eps";
      const epsIn = document.createElement("input");
      epsIn.type = "number";
      epsIn.id = `eps-${n}`;
      epsIn.step = "0.0005";
      epsIn.min = "0";
      epsIn.max = "0.99";
      const def = autoEps(j);
      epsIn.value = Number.isFinite(def) ? String(def) : "";
      epsIn.addEventListener("input", () => setTouched(true));
      const autoLbl = document.createElement("label");
      autoLbl.className = "inline";
      const auto = document.createElement("input");
      auto.type = "checkbox";
      auto.id = `eps-auto-${n}`;
      auto.checked = true;
      auto.addEventListener("change", () => {
        epsIn.disabled = auto.checked || state.role !== "operator";
        setTouched(true);
      });
      autoLbl.append(auto, " auto");
      row.append(lbl, epsIn, autoLbl);
      box.append(row);
      box.addEventListener("pointerdown", () => {
        selectSection(j);
        sync();
      });
      $("section-controls").append(box);
      return { box, pad, range, out, eps: epsIn, auto };
    });
    enable(state.role === "operator");
    sync();
  }

  /** Enable the controls for the operator only. */
  function enable(op) {
    for (const b of boxes) {
      if (b.range) b.range.disabled = !op;
      b.auto.disabled = !op;
      b.eps.disabled = !op || b.auto.checked;
    }
    sync();
  }

  /** Start at the current q (no jump on taking control): curvature and, where not auto, strain. */
  function startAt(qs) {
    if (!qs || qs.length !== boxes.length) return;
    if (!qs.every((q) => Number.isFinite(q.kappa[0]) && Number.isFinite(q.kappa[1]))) return;
    setSectionsFromQ(qs);
    qs.forEach((q, j) => {
      if (!boxes[j].auto.checked && Number.isFinite(q.eps)) boxes[j].eps.value = String(q.eps);
    });
    sync();
  }

  function move(j, k) {
    setSectionKappa(j, k, sections[j].maxCurvature);
    sync();
  }

  /** Keys and stick: move the selected section by (dx, dy) [1/m]. */
  function nudge(dx, dy) {
    const j = state.selected;
    const k = state.sectionKappa[j];
    if (!k) return;
    move(j, [k[0] + dx, k[1] + (isSpatial() ? dy : 0)]);
  }

  /** The selected section's curvature limit [1/m] (the stick's full-range rate). */
  const selectedMax = () => (sections[state.selected] ? sections[state.selected].maxCurvature : 0);

  /**
   * The command's `sections` (one entry per section, base first), or null when it cannot
   * be formed (no design of several sections, or a value that is not a finite number).
   */
  function command() {
    if (!sections.length || state.sectionKappa.length !== sections.length) return null;
    const spatial = isSpatial();
    const out = [];
    for (let j = 0; j < sections.length; j++) {
      const [x, y] = state.sectionKappa[j];
      if (!Number.isFinite(x) || !Number.isFinite(y)) return null;
      const entry = { kappa: spatial ? [x, y] : x };
      const e = eps(j);
      if (Number.isFinite(e)) entry.eps = e;
      else if (!boxes[j].auto.checked) return null; // a strain typed that is not a number
      out.push(entry);
    }
    return out;
  }

  function sync() {
    const op = state.role === "operator";
    boxes.forEach((b, j) => {
      const k = state.sectionKappa[j] || [0, 0], m = sections[j].maxCurvature;
      b.box.classList.toggle("selected", j === state.selected);
      b.out.textContent = isSpatial() ? `[${fmt(k[0], 1)}, ${fmt(k[1], 1)}] 1/m` : `${fmt(k[0], 1)} 1/m`;
      if (b.range) b.range.value = String(k[0]);
      if (b.pad) drawPad(b.pad, k, m, op ? sectionColour(j) : INACTIVE);
    });
  }


  function padEvent(j, e) {
    if (state.role !== "operator" || !(e.buttons & 1)) return;
    const pad = boxes[j].pad, r = pad.getBoundingClientRect(), m = sections[j].maxCurvature;
    const x = ((e.clientX - r.left) / r.width - 0.5) * 2 * m * (pad.width / (pad.width - 8));
    const y = -((e.clientY - r.top) / r.height - 0.5) * 2 * m * (pad.height / (pad.height - 8));
    move(j, [x, y]);
  }

  return {
    build,
    enable,
    startAt,
    nudge,
    command,
    eps,
    sync,
    selectedMax,
    /** A design of several sections is being controlled. */
    get active() {
      return sections.length > 0;
    },
    get count() {
      return sections.length;
    },
    select(j) {
      selectSection(j);
      sync();
    },
  };
}
