// The instruments: the tension bars (slack, their scale with and without max_tension), the
// shape drawn to scale, and the feasible region of the commanded direction.
import { test } from "node:test";
import assert from "node:assert/strict";
import { join } from "node:path";
import { suite, shots, TOKEN, startServer, openPage, state, waitFor, takeControl, setKappa, bars, barScale } from "./lib.mjs";

suite();

for (const [resolver, slack] of [["min-norm", "true"], ["minimax", "false"]]) {
  test(`${resolver} past kappa = 66.7 1/m: the extensor bar shows slack = ${slack}`, async () => {
    const { base } = await startServer(resolver);
    const { page, errors } = await openPage(base);
    await page.waitForSelector('[data-tendon="extensor"]');
    await takeControl(page);
    await setKappa(page, 90);
    try {
      await page.waitForFunction((want) => {
        const t = window.__console.telemetry;
        const el = document.querySelector('[data-tendon="extensor"]');
        return t && Math.abs(t.q_des.kappa - 90) < 1e-9 && t.state === "running" && el.dataset.slack === want &&
          Math.abs(t.counts_actual[2] - t.counts_cmd[2]) < 50;
      }, slack, { timeout: 20000 });
    } catch (e) {
      const t = await page.evaluate(() => window.__console.telemetry);
      throw new Error(`${e.message}; last telemetry: ${JSON.stringify(t)}`);
    }
    await page.screenshot({ path: join(shots, `slack-${resolver}.png`), fullPage: true });
    const b = await bars(page);
    assert.equal(b[0].slack, slack);
    assert.deepEqual(errors, []);
    await page.close();
  });
}

test("without controller.max_tension the bars' ceiling is the largest tension seen, shown on the scale", async () => {
  // "No ceiling" is spelled max_tension = "none", in TOML and JSON alike.
  const { base } = await startServer("minimax");
  const doc = await (await fetch(`${base}/api/config`)).json();
  doc.controller.max_tension = "none";
  const put = await fetch(`${base}/api/config`, { method: "PUT", headers: { "content-type": "application/json", authorization: `Bearer ${TOKEN}` }, body: JSON.stringify(doc) });
  assert.equal(put.status, 200, await put.text());
  assert.equal((await (await fetch(`${base}/api/config`)).json()).controller.max_tension, "none");
  const { page, errors } = await openPage(base);
  await page.waitForSelector('[data-tendon="flexor"]');
  await takeControl(page);
  await setKappa(page, 80);
  await page.waitForFunction(() => { const t = window.__console.telemetry; return t && Math.abs(t.q.kappa - 80) < 1e-9; });
  await new Promise((r) => setTimeout(r, 200));
  const sc = await barScale(page);
  const peak = await page.evaluate(() => window.__console.tensionPeak);
  assert.equal(sc.source, "peak");
  assert.ok(peak >= 8 - 1e-9, `peak ${peak}`);
  assert.equal(sc.ceiling, peak);
  assert.match(sc.label, /peak 8\.00 N/);
  const b = await bars(page);
  assert.ok(Math.abs(b[2].frac - b[2].tension / peak) < 0.01, `flexor drawn ${b[2].frac} of ${peak} N`);
  assert.ok(sc.ticks.some((x) => x.n === 2 && Math.abs(x.frac - 2 / peak) < 0.005), JSON.stringify(sc.ticks));
  assert.deepEqual(errors, []);
  await page.close();
});

/** The shape view's geometry in svg units: scale, scale bar, mount boxes, backbones' and tendon lines' points. */
async function shapeGeometry(page) {
  return page.$eval("#shape svg", (svg) => {
    const pts = (el) => el.getAttribute("d").replace(/^M/, "").split(/\s*L/).map((p) => p.trim().split(",").map(Number));
    const bar = svg.querySelector(".scalebar");
    return {
      scale: Number(svg.dataset.scale),
      bar: bar ? { mm: Number(bar.dataset.mm), px: Number(bar.dataset.px) } : null,
      mounts: [...svg.querySelectorAll("rect.mount")].map((r) => ["x", "y", "width", "height"].map((k) => Number(r.getAttribute(k)))),
      commanded: [...svg.querySelectorAll("path.backbone.commanded")].map(pts),
      tendons: [...svg.querySelectorAll("path.tendon-mark")].map((el) => ({ name: el.dataset.name, offMm: Number(el.dataset.offsetMm), pts: pts(el) })),
      epsLabel: (document.querySelector("#feasible text.axis-label.eps") || {}).textContent || "",
      text: document.body.innerText,
    };
  });
}

test("instruments: the shape is to scale with a mm bar, the mount at the base, tendons marked; eps axis labelled; no -0.000", async () => {
  const { base } = await startServer("minimax");
  const { page, errors } = await openPage(base);
  await page.waitForSelector('[data-tendon="flexor"]');
  await takeControl(page);
  for (const k of [0, 40, 100, -100]) {
    await setKappa(page, k);
    await page.waitForFunction((k) => { const t = window.__console.telemetry; return t && t.state === "running" && Math.abs(t.q.kappa - k) < 1e-9; }, k);
    await new Promise((r) => setTimeout(r, 150));
    // Telemetry and the drawing it produced, read together (no frame in between).
    const [g, t] = await Promise.all([shapeGeometry(page), page.evaluate(() => window.__console.telemetry)]);
    assert.ok(g.bar && Math.abs(g.bar.px - (g.bar.mm * g.scale) / 1000) < 0.01, `scale bar ${JSON.stringify(g.bar)} at ${g.scale} px/m`);
    assert.equal(g.mounts.length, 1);
    const [mx, my, mw, mh] = g.mounts[0];
    const arc = g.commanded[0];
    // The arc leaves the mount at the middle of its top edge and never enters it.
    assert.ok(Math.abs(arc[0][0] - (mx + mw / 2)) < 0.2 && Math.abs(arc[0][1] - my) < 0.2, `arc starts at the mount: ${arc[0]}`);
    const inside = arc.filter(([x, y]) => x > mx && x < mx + mw && y > my + 0.5 && y < my + mh);
    assert.deepEqual(inside, [], `kappa ${k}: the arc passes through the mount`);
    // To scale: the arc's length in px is L (1 - eps) times the scale.
    let len = 0;
    for (let i = 1; i < arc.length; i++) len += Math.hypot(arc[i][0] - arc[i - 1][0], arc[i][1] - arc[i - 1][1]);
    const want = 0.05 * (1 - t.q.eps) * g.scale;
    assert.ok(Math.abs(len - want) / want < 0.01, `kappa ${k}: arc ${len} px, want ${want}`);
    // The tendons, at their offsets (+1, 0, -1 mm) from the backbone at the base.
    assert.deepEqual(g.tendons.map((x) => [x.name, x.offMm]), [["extensor", 1], ["centre", 0], ["flexor", -1]]);
    for (const tn of g.tendons) assert.ok(Math.abs(tn.pts[0][0] - arc[0][0] - (tn.offMm / 1000) * g.scale) < 0.2, `${tn.name} at ${tn.pts[0][0]}`);
    assert.match(g.epsLabel, /eps/);
    assert.doesNotMatch(g.text, /-0\.0+(?![0-9]*[1-9])/, `kappa ${k}: "-0.000" on the page`);
    // The figure of the README and the book (docs/src/figures/console.png) is this screenshot, copied by hand.
    if (k === 40) await page.screenshot({ path: join(shots, "console-kappa40.png"), fullPage: true });
    if (k === 100) await page.screenshot({ path: join(shots, "shape-kappa100.png"), fullPage: true });
  }
  assert.deepEqual(errors, []);
  await page.close();
});

/** The region #feasible draws, mapped back to (kappa, eps) through its data attributes. */
async function drawnRegion(page) {
  return page.$eval("#feasible", (svg) => {
    const path = svg.querySelector("path.region");
    const [x0, y0, x1, y1] = svg.dataset.box.split(" ").map(Number);
    const [kmin, kmax] = svg.dataset.kRange.split(" ").map(Number);
    const epsTop = Number(svg.dataset.epsTop);
    const pts = path.getAttribute("d").replace(/^M|Z$/g, "").trim().split(/\s*L/).map((p) => p.trim().split(",").map(Number));
    const n = pts.length / 2;
    const k = ([x]) => kmin + ((x - x0) / (x1 - x0)) * (kmax - kmin);
    const e = ([, y]) => ((y1 - y) / (y1 - y0)) * epsTop;
    const top = pts.slice(0, n), bottom = pts.slice(n).reverse();
    return {
      angleDeg: svg.dataset.angleDeg === undefined ? null : Number(svg.dataset.angleDeg),
      epsTop, tolK: (0.06 / (x1 - x0)) * (kmax - kmin), tolE: (0.06 / (y1 - y0)) * epsTop,
      kappa: top.map(k), epsMax: top.map(e), epsMin: bottom.map(e), kappaLow: bottom.map(k),
    };
  });
}

/** The drawn region is `dir`'s entry of GET /api/feasibility (null = unbounded / not producible: the top). */
function assertRegionIs(drawn, feas, dir, label) {
  assert.equal(drawn.angleDeg, dir.angle_deg, `${label}: data-angle-deg`);
  assert.equal(drawn.kappa.length, feas.kappa.length, `${label}: one point per sampled magnitude`);
  const want = (v) => (typeof v === "number" ? Math.min(v, drawn.epsTop) : drawn.epsTop);
  for (let i = 0; i < feas.kappa.length; i++) {
    assert.ok(Math.abs(drawn.kappa[i] - feas.kappa[i]) <= drawn.tolK && Math.abs(drawn.kappaLow[i] - feas.kappa[i]) <= drawn.tolK, `${label}: kappa[${i}]`);
    assert.ok(Math.abs(drawn.epsMin[i] - want(dir.eps_min[i])) <= drawn.tolE, `${label}: eps_min[${i}] drawn ${drawn.epsMin[i]}, /api/feasibility ${dir.eps_min[i]}`);
    assert.ok(Math.abs(drawn.epsMax[i] - want(dir.eps_max[i])) <= drawn.tolE, `${label}: eps_max[${i}] drawn ${drawn.epsMax[i]}, /api/feasibility ${dir.eps_max[i]}`);
  }
}

/** Whether two directions' regions differ visibly on the plot (more than 2 tolerances somewhere). */
function regionsDiffer(drawn, a, b) {
  const v = (x) => (typeof x === "number" ? Math.min(x, drawn.epsTop) : drawn.epsTop);
  return a.eps_min.some((x, i) => Math.abs(v(x) - v(b.eps_min[i])) > 2 * drawn.tolE);
}

test("catheter: a command at 90 degrees (then 45) draws the feasible region of that direction", async () => {
  const { base } = await startServer("minimax", undefined, { file: "catheter.toml" });
  const feas = await (await fetch(`${base}/api/feasibility`)).json();
  const dirAt = (deg) => feas.directions.find((d) => Math.abs(d.angle_deg - deg) < 1e-6);
  const [d0, d45, d90] = [dirAt(0), dirAt(45), dirAt(90)];
  assert.ok(d0 && d45 && d90, JSON.stringify(feas.directions.map((d) => d.angle_deg)));
  const { page, errors } = await openPage(base);
  await page.waitForSelector('[data-tendon="south"]');
  assert.equal(await page.$eval("#kappa", (e) => e.tagName), "CANVAS", "spatial designs command with the pad");
  await takeControl(page);
  // The page's own controls: shift + arrow up, 10 1/m a press, to kappa = [0, 50].
  for (let i = 0; i < 5; i++) await page.keyboard.press("Shift+ArrowUp");
  await waitFor(async () => { const s = await state(base); return s.q_des && s.q_des.kappa[0] === 0 && s.q_des.kappa[1] === 50 && s.state === "running"; }, "kappa = [0, 50] at the server");
  await page.waitForFunction(() => { const k = window.__console.telemetry.q_des.kappa; return k[0] === 0 && k[1] === 50; });
  await page.waitForSelector('#feasible[data-angle-deg="90"]');
  assertRegionIs(await drawnRegion(page), feas, d90, "90 degrees");
  await page.screenshot({ path: join(shots, "catheter-90.png"), fullPage: true });

  for (let i = 0; i < 5; i++) await page.keyboard.press("Shift+ArrowRight");
  await page.waitForFunction(() => { const k = window.__console.telemetry.q_des.kappa; return k[0] === 50 && k[1] === 50; });
  await page.waitForSelector('#feasible[data-angle-deg="45"]');
  const drawn = await drawnRegion(page);
  assertRegionIs(drawn, feas, d45, "45 degrees");
  // The catheter's four tendons make 0 and 90 degrees alike, but not 0 and 45: a page that
  // drew direction 0 whatever the command would fail the boundary check just above.
  assert.ok(regionsDiffer(drawn, d45, d0), "the 45 and 0 degree regions differ on the plot");
  assert.deepEqual(errors, []);
  await page.close();
});
