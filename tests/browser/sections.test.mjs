// Designs of several sections: the backbone, the bars grouped by section, a region and a pad
// per section (two, three and a planar two-section design).
import { test } from "node:test";
import assert from "node:assert/strict";
import { join } from "node:path";
import { suite, shots, startServer, stopServer, openPage, state, waitFor, takeControl, planarTwoSection, drag } from "./lib.mjs";

suite();

/** The backbone's arcs of q as drawn: per view ("xz", "yz") and section (1-based), d and base and tip [mm]. */
async function drawnArcs(page) {
  return page.$$eval("#backbone path.arc.commanded", (els) => {
    const out = {};
    for (const el of els) {
      const view = el.closest("[data-view]").dataset.view;
      (out[view] ||= {})[el.dataset.section] = {
        name: el.dataset.name, d: el.getAttribute("d"),
        base: el.dataset.baseMm.split(" ").map(Number), mid: el.dataset.midMm.split(" ").map(Number), tip: el.dataset.tipMm.split(" ").map(Number),
      };
    }
    return out;
  });
}

/** The bar groups: section, heading and the tendons in each. */
async function barGroups(page) {
  return page.$$eval("#bars .bar-group", (els) => els.map((g) => ({
    section: g.dataset.section, heading: g.querySelector("h3").textContent,
    tendons: [...g.querySelectorAll("[data-tendon]")].map((e) => e.dataset.tendon),
  })));
}

const near = (a, b, tol = 1e-9) => Math.abs(a - b) <= tol;

test("a design of several sections: the backbone follows each section's pad, bars grouped by section, a region per section; q follows the pads (two, three and planar)", async () => {
  const { base, proc } = await startServer("minimax", undefined, { file: "two-section.toml" });
  const { page, errors } = await openPage(base);
  await page.waitForSelector('[data-tendon="d-se"]');
  await page.waitForSelector("#backbone path.arc.commanded", { state: "attached" });
  const hidden = await page.evaluate(() => ["shape-panel", "feasible-panel", "backbone-panel", "regions-panel", "control-panel"].map((id) => document.getElementById(id).hidden));
  assert.deepEqual(hidden, [true, true, false, false, false], "the sections' instruments instead of the one-section ones");
  // Bars: eight tendons in two groups, by the section where each ends.
  assert.deepEqual(await barGroups(page), [
    { section: "1", heading: "1 proximal", tendons: ["p-east", "p-north", "p-west", "p-south"] },
    { section: "2", heading: "2 distal", tendons: ["d-ne", "d-nw", "d-sw", "d-se"] },
  ]);
  assert.equal((await page.$$("[data-tendon]")).length, 8);
  // A region per section, with that section's curvature range.
  await page.waitForSelector("#feasible-2 path.region");
  assert.deepEqual(await page.$$eval("#section-regions svg", (els) => els.map((e) => [e.id, e.dataset.kRange])), [["feasible-1", "0 40"], ["feasible-2", "0 80"]]);
  // Straight at rest: the distal arc starts at the proximal tip, 60 mm up, and ends 100 mm up.
  let a = await drawnArcs(page);
  assert.deepEqual(Object.keys(a).sort(), ["xz", "yz"]);
  assert.deepEqual([a.xz["1"].name, a.xz["2"].name], ["proximal", "distal"]);
  assert.ok(near(a.xz["2"].base[2], a.xz["1"].tip[2], 1e-3) && a.xz["1"].tip[2] > 59 && a.xz["2"].tip[2] > 99, JSON.stringify(a.xz));
  // Observers command nothing.
  assert.equal(await page.$eval("#eps-auto-1", (e) => e.disabled), true);

  await takeControl(page);
  // Taking control sends nothing: the controller keeps holding its q.
  await new Promise((r) => setTimeout(r, 300));
  assert.equal((await state(base)).state, "holding", "nothing sent before a control moves");
  // A strain of our own for both sections (above what the filter would raise it to), so
  // the arcs' lengths stay put and only the curvatures move.
  for (const j of [1, 2]) {
    await page.uncheck(`#eps-auto-${j}`);
    await page.fill(`#eps-${j}`, "0.03");
  }
  const qSec = (s) => s.q && s.q.sections;
  await waitFor(async () => { const s = await state(base); return s.state === "running" && qSec(s).every((x) => near(x.eps, 0.03)); }, "eps 0.03 on both sections");
  await page.waitForFunction(() => window.__console.telemetry.q.sections.every((x) => Math.abs(x.eps - 0.03) < 1e-9));
  await new Promise((r) => setTimeout(r, 200));
  const rest = await drawnArcs(page);

  // The proximal pad, to the right: section 1 bends, the distal section's base moves with its tip.
  await drag(page, "#pad-1", 0.8, 0.5);
  const k1 = await page.evaluate(() => window.__console.sectionKappa);
  assert.ok(k1[0][0] > 10 && k1[0][0] <= 40 && k1[1][0] === 0 && k1[1][1] === 0, JSON.stringify(k1));
  await waitFor(async () => {
    const s = await state(base);
    return s.q_des.sections.every((x, j) => near(x.kappa[0], k1[j][0]) && near(x.kappa[1], k1[j][1])) &&
      qSec(s).every((x, j) => near(x.kappa[0], k1[j][0]) && near(x.kappa[1], k1[j][1]));
  }, "q_des and q at the pads' command");
  await page.waitForFunction((k) => window.__console.telemetry.q.sections[0].kappa[0] === k, k1[0][0]);
  await new Promise((r) => setTimeout(r, 200));
  const bent = await drawnArcs(page);
  assert.notEqual(bent.xz["1"].d, rest.xz["1"].d, "the proximal arc moved");
  assert.ok(bent.xz["1"].tip[0] < -5, `bending towards -x (kappa_x > 0): tip ${bent.xz["1"].tip}`);
  assert.notDeepEqual(bent.xz["2"].base, rest.xz["2"].base, "the distal base moved with the proximal tip");
  for (let c = 0; c < 3; c++) assert.ok(near(bent.xz["2"].base[c], bent.xz["1"].tip[c], 1e-3), "the distal section starts at the proximal tip");
  // The proximal arc's length is lb_1 (1 - eps) = 58.2 mm: its chord is shorter, by the arc's own formula.
  const th = k1[0][0] * 0.06 * 0.97, chord = ((2 / k1[0][0]) * Math.sin(th / 2)) * 1e3;
  assert.ok(near(Math.hypot(...bent.xz["1"].tip), chord, 0.01), `chord ${Math.hypot(...bent.xz["1"].tip)} mm, want ${chord}`);

  // The distal pad, upwards: only the distal arc changes.
  await drag(page, "#pad-2", 0.5, 0.2);
  const k2 = await page.evaluate(() => window.__console.sectionKappa);
  assert.ok(k2[1][1] > 10 && near(k2[0][0], k1[0][0]), JSON.stringify(k2));
  await waitFor(async () => {
    const s = await state(base);
    return qSec(s).every((x, j) => near(x.kappa[0], k2[j][0]) && near(x.kappa[1], k2[j][1]));
  }, "q at the distal pad's command");
  await page.waitForFunction((k) => window.__console.telemetry.q.sections[1].kappa[1] === k, k2[1][1]);
  await new Promise((r) => setTimeout(r, 200));
  const both = await drawnArcs(page);
  // In 3-D (the drawing's scale may shrink to keep a pose in view): the proximal arc stays,
  // the distal one moves about its fixed base.
  for (const p of ["base", "mid", "tip"]) assert.deepEqual(both.xz["1"][p], bent.xz["1"][p], `the proximal ${p} did not move`);
  assert.notDeepEqual(both.xz["2"].tip, bent.xz["2"].tip, "the distal tip moved");
  assert.notDeepEqual(both.xz["2"].mid, bent.xz["2"].mid, "the distal arc moved");
  assert.notEqual(both.yz["2"].d, bent.yz["2"].d, "the distal arc's drawing changed");
  assert.deepEqual(both.xz["2"].base, bent.xz["2"].base, "the distal base stays at the proximal tip");
  for (const p of ["base", "mid", "tip"]) assert.deepEqual(both.yz["2"][p], both.xz["2"][p], "one 3-D backbone in both views");
  // One scale for both views, and the mm bar at that scale.
  const sc = await page.$eval("#backbone svg", (svg) => ({ scale: Number(svg.dataset.scale), mm: Number(svg.querySelector(".scalebar").dataset.mm), px: Number(svg.querySelector(".scalebar").dataset.px) }));
  assert.ok(Math.abs(sc.px - (sc.mm * sc.scale) / 1000) < 0.01, JSON.stringify(sc));
  // The distal tendons at -y take the load of kappa_y > 0.
  await page.waitForFunction(() => Number(document.querySelector('[data-tendon="d-sw"]').dataset.tension) > 2);
  await page.setViewportSize({ width: 1400, height: 1320 });
  await page.evaluate(() => window.scrollTo(0, 0));
  await new Promise((r) => setTimeout(r, 300));
  // The book's figure (docs/src/figures/two-section.png) is this screenshot, copied by hand.
  await page.screenshot({ path: join(shots, "two-section.png") });
  assert.doesNotMatch(await page.$eval("main", (e) => e.innerText), /NaN|undefined/);
  // STOP still holds.
  await page.click("#stop");
  await waitFor(async () => (await state(base)).state === "holding", "holding after STOP");
  assert.deepEqual(errors, []);
  await page.close();
  await stopServer(proc);
  await threeSectionsAndPlanar();
});

/** Three sections: three bar groups, pads, arcs and regions; a planar design of two sections: sliders, arcs in x-z. */
async function threeSectionsAndPlanar() {
  {
    const { base, proc } = await startServer("minimax", undefined, { file: "three-section.toml" });
    const { page, errors } = await openPage(base);
    await page.waitForSelector('[data-tendon="d-330"]');
    await page.waitForSelector('#backbone path.arc.commanded[data-section="3"]', { state: "attached" });
    const g = await barGroups(page);
    assert.deepEqual(g.map((x) => [x.heading, x.tendons.length]), [["1 proximal", 4], ["2 middle", 4], ["3 distal", 4]]);
    assert.deepEqual(g[1].tendons, ["m-30", "m-120", "m-210", "m-300"]);
    assert.equal((await page.$$("#section-controls canvas.section-pad")).length, 3);
    const a = await drawnArcs(page);
    assert.deepEqual(Object.keys(a.xz), ["1", "2", "3"]);
    await page.waitForSelector("#feasible-3 path.region");
    // The keys move the selected section: 3, then shift + right.
    await takeControl(page);
    await page.keyboard.press("3");
    await page.keyboard.press("Shift+ArrowRight");
    await waitFor(async () => { const s = await state(base); return s.q_des.sections[2].kappa[0] === 10 && s.q_des.sections[0].kappa[0] === 0; }, "section 3 at kappa_x = 10");
    await page.screenshot({ path: join(shots, "three-section.png"), fullPage: true });
    assert.deepEqual(errors, []);
    await page.close();
    await stopServer(proc);
  }
  const { base } = await startServer("minimax", undefined, { file: "two-section.toml", edit: planarTwoSection });
  const { page, errors } = await openPage(base);
  await page.waitForSelector('#backbone path.arc.commanded[data-section="2"]', { state: "attached" });
  assert.equal(await page.$$eval("#section-controls input[type=range]", (els) => els.length), 2);
  await takeControl(page);
  await page.$eval("#kappa-1", (el) => { el.value = "20"; el.dispatchEvent(new Event("input", { bubbles: true })); });
  await waitFor(async () => { const s = await state(base); return s.q_des.sections[0].kappa === 20 && s.q_des.sections[1].kappa === 0; }, "planar section 1 at kappa = 20");
  await page.waitForFunction(() => window.__console.telemetry.q.sections[0].kappa === 20);
  await new Promise((r) => setTimeout(r, 200));
  const a = await drawnArcs(page);
  assert.ok(a.xz["1"].tip[0] < -5 && near(a.xz["1"].tip[1], 0, 1e-6), `planar: bends in x-z: ${a.xz["1"].tip}`);
  await page.waitForSelector("#feasible-1 path.region");
  assert.deepEqual(errors, []);
  await page.close();
}
