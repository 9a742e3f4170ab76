// A design of several sections, as the console draws and commands it: each section's name,
// bending length and curvature limit, and which tendons end in it. Derived from
// GET /api/config alone (through fields.js); no DOM.

import * as F from "./fields.js";

/** Distinct colours, base first (the pads, arcs, bar groups and regions share them). */
export const SECTION_COLOURS = ["#2f7dd1", "#1f8a4c", "#b45309", "#7c3aed"];

export const sectionColour = (j) => SECTION_COLOURS[j % SECTION_COLOURS.length];

/**
 * The sections of `config` (base first) when it has several, else null:
 * `[{index, name, bendingLength, maxCurvature, tendons: [i, ...]}]`, `tendons` the indices
 * (in config order) of the tendons that end at that section's tip.
 */
export function designSections(config) {
  if (!config) return null;
  const S = F.configSections;
  const list = S.sections(config);
  if (list.length < 2) return null;
  const fallbackMax = S.maxCurvature(config);
  const sections = list.map((s, j) => {
    const name = S.section.name(s);
    const max = S.section.maxCurvature(s);
    return {
      index: j,
      // The server's default name for a section without one.
      name: typeof name === "string" && name ? name : `section ${j + 1}`,
      bendingLength: S.section.bendingLength(s),
      maxCurvature: typeof max === "number" && max > 0 ? max : fallbackMax,
      tendons: [],
    };
  });
  S.tendons(config).forEach((t, i) => sections[endSection(t, sections.length) - 1].tendons.push(i));
  return sections;
}

/** The 1-based section where tendon `t` ends: its `section`, else the last (as the server reads it). */
export function endSection(t, k) {
  const s = F.configSections.tendonSection(t);
  return Number.isInteger(s) ? Math.min(Math.max(s, 1), k) : k;
}

/** A tendon's cross-section position as [x, y] [m] (planar: [d, 0]). */
export function tendonXY(t) {
  const p = F.configSections.tendonPosition(t);
  return Array.isArray(p) ? [p[0], p[1]] : [typeof p === "number" ? p : 0, 0];
}
