// The imperfect plant, the shape sensor and the feedback switch.
import { test } from "node:test";
import assert from "node:assert/strict";
import { join } from "node:path";
import { suite, shots, startServer, stopServer, openPage, state, waitFor, takeControl, setKappa, fix } from "./lib.mjs";

suite();

/**
 * The plant panel and the shape drawn from one telemetry message, read in one page turn
 * once the panel shows that message (data-seq): the telemetry itself, each error row, each
 * correction row, the sensor's badge and counts, the switch, and each arc's drawn tip.
 */
async function plantView(page) {
  const h = await page.waitForFunction(() => {
    const t = window.__console.telemetry;
    const panel = document.querySelector("#plant-panel");
    if (!t || panel.dataset.seq !== String(t.seq)) return false;
    const tips = (cls) => [...document.querySelectorAll(`#shape path.backbone.${cls}`)].map((el) => el.dataset.tipMm.split(" ").map(Number));
    const sw = document.querySelector("#feedback-switch");
    return {
      t,
      rows: [...document.querySelectorAll("#plant-error tbody tr")].map((tr) => ({
        section: tr.dataset.section, dKappa: Number(tr.dataset.dkappa), dEps: Number(tr.dataset.deps),
        cells: [...tr.children].map((c) => c.textContent),
      })),
      correction: document.querySelector("#correction").hidden ? null : [...document.querySelectorAll("#correction .corr")].map((d) => ({
        kx: Number(d.dataset.kx), ky: Number(d.dataset.ky), eps: Number(d.dataset.eps), text: d.textContent,
      })),
      badge: { id: document.querySelector("#sensor-badge").dataset.sensor, text: document.querySelector("#sensor-badge").textContent },
      counts: document.querySelector("#sensor-counts").textContent,
      sw: { mode: sw.dataset.mode, checked: sw.getAttribute("aria-checked"), disabled: sw.disabled, title: sw.title, label: sw.textContent },
      state: document.querySelector("#feedback-state").textContent,
      msg: { kind: document.querySelector("#feedback-msg").dataset.kind, text: document.querySelector("#feedback-msg").textContent },
      tips: { commanded: tips("commanded"), measured: tips("measured"), sensor: tips("sensor") },
      key: [...document.querySelectorAll("#shape .shape-key text")].map((e) => e.dataset.key),
    };
  }, null, { timeout: 15000 });
  return h.jsonValue();
}

/** The tip [mm] of a one-section arc of curvature component k [1/m], strain eps and length L [m], as shape.js draws it. */
function arcTipMm(k, eps, L) {
  const s = L * (1 - eps);
  if (Math.abs(k) < 1e-9) return [0, s * 1e3];
  return [(-(1 - Math.cos(k * s)) / k) * 1e3, (Math.sin(k * s) / k) * 1e3];
}

/** Telemetry's commanded q (q less q_correction), measured q and the error, for a one-section spatial design. */
function plantOf(t) {
  const c = t.q_correction;
  const cmd = { kappa: t.q.kappa.map((k, i) => k - (c ? c.kappa[i] : 0)), eps: t.q.eps - (c ? c.eps : 0) };
  const m = t.measured.q;
  return { cmd, m, dKappa: Math.hypot(m.kappa[0] - cmd.kappa[0], m.kappa[1] - cmd.kappa[1]), dEps: m.eps - cmd.eps };
}

/** The readouts of `v` (plantView) agree with its telemetry, and the arcs are drawn from it. */
function assertPlantView(v, L, label) {
  const p = plantOf(v.t);
  assert.equal(v.rows.length, 1, `${label}: one row on a one-section design`);
  const r = v.rows[0];
  assert.ok(Math.abs(r.dKappa - p.dKappa) < 1e-9, `${label}: |dkappa| shown ${r.dKappa}, telemetry ${p.dKappa}`);
  assert.ok(Math.abs(r.dEps - p.dEps) < 1e-12, `${label}: deps shown ${r.dEps}, telemetry ${p.dEps}`);
  assert.equal(r.cells[3], fix(p.dKappa, 2), `${label}: the |dkappa| text`);
  assert.equal(r.cells[4].replace(/^\+/, ""), fix(p.dEps, 5), `${label}: the deps text`);
  assert.equal(r.cells[1], `[${fix(p.cmd.kappa[0], 1)}, ${fix(p.cmd.kappa[1], 1)}]`, `${label}: commanded kappa`);
  assert.equal(r.cells[2], `[${fix(p.m.kappa[0], 1)}, ${fix(p.m.kappa[1], 1)}]`, `${label}: measured kappa`);
  // The arcs, in both projections (x-z, y-z), at the tips of the commanded and measured q.
  for (const [cls, q] of [["commanded", p.cmd], ["measured", p.m]]) {
    assert.equal(v.tips[cls].length, 2, `${label}: a ${cls} arc in each projection`);
    v.tips[cls].forEach((tip, c) => {
      const want = arcTipMm(q.kappa[c], q.eps, L);
      assert.ok(Math.abs(tip[0] - want[0]) < 2e-3 && Math.abs(tip[1] - want[1]) < 2e-3, `${label}: ${cls} tip in view ${c}: drawn ${tip}, want ${want}`);
    });
  }
  assert.ok(v.key.includes("commanded") && v.key.includes("measured"), `${label}: the key names commanded and measured: ${v.key}`);
  // The sensor's counts, and its faint arc while it is live.
  assert.ok(v.counts.startsWith(`samples accepted ${v.t.sensor.accepted}, rejected ${v.t.sensor.rejected}`), `${label}: ${v.counts} vs ${JSON.stringify(v.t.sensor)}`);
  if (v.t.sensor.state === "live") {
    assert.equal(v.tips.sensor.length, 2, `${label}: the sensor's arc while live`);
    assert.ok(v.key.includes("sensor"), `${label}: the key names the sensor`);
    const s = v.t.sensor.q;
    v.tips.sensor.forEach((tip, c) => {
      const want = arcTipMm(s.kappa[c], s.eps, L);
      assert.ok(Math.abs(tip[0] - want[0]) < 2e-3 && Math.abs(tip[1] - want[1]) < 2e-3, `${label}: sensor tip in view ${c}`);
    });
  } else assert.equal(v.tips.sensor.length, 0, `${label}: no sensor arc while ${v.t.sensor.state}`);
  // Nothing says "on" unless telemetry says "integral".
  assert.equal(v.sw.checked, String(v.t.feedback === "integral"), `${label}: the switch follows telemetry`);
  assert.equal(v.sw.mode, v.t.feedback);
  assert.equal(v.correction !== null, v.t.feedback === "integral", `${label}: the correction readout only with feedback on`);
  if (v.correction) {
    assert.equal(v.correction.length, 1);
    const c = v.t.q_correction;
    assert.deepEqual([v.correction[0].kx, v.correction[0].ky, v.correction[0].eps], [c.kappa[0], c.kappa[1], c.eps], `${label}: the correction shown is telemetry's`);
    assert.match(v.correction[0].text, /^section: kappa \[[+-]?\d+\.\d\d, [+-]?\d+\.\d\d\] 1\/m, eps [+-]?\d\.\d{5}$/);
  }
}

/**
 * A watcher in the page: from now on, each animation frame, whether the switch or its
 * messages claim feedback on while the telemetry says otherwise. Read with
 * `window.__feedbackClaims`.
 */
async function watchFeedbackClaims(page) {
  await page.evaluate(() => {
    window.__feedbackClaims = [];
    const check = () => {
      const t = window.__console.telemetry;
      const sw = document.querySelector("#feedback-switch");
      const said = `${sw.textContent} | ${document.querySelector("#feedback-state").textContent} | ${document.querySelector("#feedback-msg").textContent}`;
      const claims = sw.getAttribute("aria-checked") === "true" || /feedback: integral|Feedback on|Feedback integral/.test(said);
      if (claims && t.feedback !== "integral") window.__feedbackClaims.push(`${t.feedback}: ${said}`);
      if (window.__feedbackClaims.length < 100) requestAnimationFrame(check);
    };
    requestAnimationFrame(check);
  });
}

test("the imperfect plant: catheter-bench draws the measured shape and its error beside the commanded one, the sensor live; the feedback switch turns integral feedback on (the error shrinks) and off; the default design is unchanged", async () => {
  const { base, proc } = await startServer("minimax", undefined, { file: "catheter-bench.toml" });
  const L = 0.07;
  const { page, errors } = await openPage(base);
  await page.waitForSelector('[data-tendon="south"]');
  // An observer: the mode, the live sensor; the switch disabled, saying why.
  await page.waitForFunction(() => document.querySelector("#feedback-switch").dataset.mode === "off" && document.querySelector("#sensor-badge").dataset.sensor === "live");
  let v = await plantView(page);
  assert.equal(v.badge.text, "sensor: live (simulated)");
  assert.equal(v.t.sensor.source, "simulated");
  assert.ok(v.sw.disabled && /Take control with the operator token/.test(v.sw.title), JSON.stringify(v.sw));
  assert.equal(v.t.feedback, "off");
  assert.equal(v.t.q_correction, null);
  assertPlantView(v, L, "observer at rest");

  await takeControl(page);
  await page.waitForSelector("#feedback-switch:not([disabled])");
  // A bend of kappa = [30, 0] with the page's own keys (shift + right: 10 1/m a press).
  for (let i = 0; i < 3; i++) await page.keyboard.press("Shift+ArrowRight");
  await waitFor(async () => { const s = await state(base); return s.q_des.kappa[0] === 30 && s.q_des.kappa[1] === 0 && s.state === "running"; }, "kappa = [30, 0] at the server");
  // The conduit's friction leaves the plant short of the command: the error settles, not to zero.
  let last = null, steady = 0;
  await waitFor(async () => {
    const s = await state(base);
    const e = plantOf(s).dKappa;
    steady = last !== null && s.measured.q.kappa[0] > 15 && Math.abs(e - last) < 1e-6 ? steady + 1 : 0;
    last = e;
    return steady >= 5;
  }, "the plant at rest after the bend", 30000);
  v = await plantView(page);
  assertPlantView(v, L, "feedback off, bent");
  const before = v.rows[0].dKappa;
  assert.ok(before > 0.3, `friction leaves an error: |dkappa| ${before} 1/m`);
  assert.ok(Math.hypot(v.tips.measured[0][0] - v.tips.commanded[0][0], v.tips.measured[0][1] - v.tips.commanded[0][1]) > 0.2, "the measured arc is visibly not the commanded one");
  console.log(`catheter-bench, kappa [30, 0], feedback off: |dkappa| ${before.toFixed(3)} 1/m, deps ${v.rows[0].dEps.toExponential(2)}`);

  // The server refuses (here a 409 put in its mouth): its reason shown, the mode unchanged.
  await page.route("**/api/config", (route) => route.request().method() === "PUT"
    ? route.fulfill({ status: 409, contentType: "application/json", body: JSON.stringify({ error: "test: cannot apply now" }) })
    : route.continue());
  await page.click("#feedback-switch");
  await page.waitForFunction(() => document.querySelector("#feedback-msg").dataset.kind === "error");
  assert.equal(await page.$eval("#feedback-msg", (e) => e.textContent), "Feedback not changed (HTTP 409): test: cannot apply now.");
  assert.equal((await state(base)).feedback, "off");
  assert.equal(await page.$eval("#feedback-switch", (e) => e.getAttribute("aria-checked")), "false");
  await page.unroute("**/api/config");

  // On: the switch PUTs controller.feedback = "integral"; nothing says on before telemetry does.
  await watchFeedbackClaims(page);
  await page.click("#feedback-switch");
  await waitFor(async () => (await state(base)).feedback === "integral", "telemetry's feedback integral", 20000);
  assert.equal((await (await fetch(`${base}/api/config`)).json()).controller.feedback, "integral");
  await page.waitForFunction(() => document.querySelector("#feedback-switch").getAttribute("aria-checked") === "true", null, { timeout: 10000 });
  await page.waitForFunction(() => /^Feedback on: telemetry shows integral/.test(document.querySelector("#feedback-msg").textContent));
  assert.deepEqual(await page.evaluate(() => window.__feedbackClaims), [], "claimed on before telemetry said integral");
  assert.equal(await page.$eval('#config-form input[name="controller.feedback"]', (e) => e.value), "integral", "the form shows the change");
  v = await plantView(page);
  assertPlantView(v, L, "feedback on");
  assert.ok(v.correction, "the correction readout shows");
  assert.match(v.state, /Feedback integral: q is corrected from the shape sensor/);
  // The error shrinks (the sensor's noise, 0.5 1/m, keeps it from zero): some readout within a
  // generous deadline below half the friction's.
  const shrunk = await page.waitForFunction((b) => {
    const tr = document.querySelector("#plant-error tbody tr");
    const t = window.__console.telemetry;
    return document.querySelector("#plant-panel").dataset.seq === String(t.seq) && Number(tr.dataset.dkappa) < b / 2 ? Number(tr.dataset.dkappa) : false;
  }, before, { timeout: 30000, polling: 50 }).then((h) => h.jsonValue(), () => null);
  assert.ok(shrunk !== null, `the error never fell below half of ${before} 1/m with feedback on`);
  // And it stays smaller on average: the readout sampled over four seconds (each sample
  // checked against the telemetry it was drawn from).
  const samples = [];
  for (let i = 0; i < 40; i++) {
    const s = await plantView(page);
    assert.ok(Math.abs(s.rows[0].dKappa - plantOf(s.t).dKappa) < 1e-9, "the readout is its telemetry's");
    samples.push(s.rows[0].dKappa);
    await new Promise((r) => setTimeout(r, 100));
  }
  const mean = samples.reduce((a, b) => a + b, 0) / samples.length;
  console.log(`catheter-bench, feedback integral: |dkappa| down to ${shrunk.toFixed(3)} 1/m, mean ${mean.toFixed(3)} 1/m over the next 4 s (min ${Math.min(...samples).toFixed(3)}, max ${Math.max(...samples).toFixed(3)})`);
  assert.ok(mean < 0.8 * before, `with feedback on the mean error ${mean} 1/m is not below 0.8 x ${before}`);
  v = await plantView(page);
  assertPlantView(v, L, "feedback on, later");
  // The book's figure (docs/src/figures/plant-feedback.png) is this screenshot, copied by hand.
  await page.setViewportSize({ width: 1400, height: 1180 });
  await page.evaluate(() => window.scrollTo(0, 0));
  await new Promise((r) => setTimeout(r, 300));
  await page.screenshot({ path: join(shots, "plant-feedback.png") });

  // Off again: telemetry says off, the correction readout goes, q is the command again.
  await page.click("#feedback-switch");
  await waitFor(async () => (await state(base)).feedback === "off", "telemetry's feedback off", 20000);
  await page.waitForFunction(() => document.querySelector("#feedback-switch").getAttribute("aria-checked") === "false" && document.querySelector("#correction").hidden, null, { timeout: 10000 });
  await page.waitForFunction(() => /^Feedback off: telemetry shows off/.test(document.querySelector("#feedback-msg").textContent));
  v = await plantView(page);
  assertPlantView(v, L, "feedback off again");
  assert.equal(v.t.q_correction, null);
  assert.deepEqual(v.t.q.kappa, [30, 0], "without the correction q is the command");
  assert.doesNotMatch(await page.$eval("main", (e) => e.innerText), /NaN|undefined|-0\.0+(?![0-9]*[1-9])/);
  // The one expected network error: the 409 the test put in.
  assert.deepEqual(errors.filter((e) => !/status of 409/.test(e)), []);
  await page.close();
  await stopServer(proc);

  // The default design (no [simulation]): the plant is the model; nothing breaks.
  const def = await startServer("minimax", undefined, { file: "default.toml" });
  const d = await openPage(def.base);
  await d.page.waitForSelector("[data-tendon]");
  await d.page.waitForFunction(() => window.__console.telemetry && document.querySelector("#feedback-switch").dataset.mode === "off");
  await takeControl(d.page);
  // The default design is planar (the Fig. 11 section): the slider.
  await setKappa(d.page, 30);
  await waitFor(async () => { const s = await state(def.base); return s.q.kappa === 30 && s.state === "running"; }, "kappa 30 on the default design");
  // The encoders' counts leave a few 1e-4 1/m.
  await waitFor(async () => Math.abs((await state(def.base)).measured.q.kappa - 30) < 0.01, "the default plant at the command", 20000);
  // The readout, from the telemetry it was drawn from, until the plant is at the command there too.
  const read = () => d.page.evaluate(() => {
    const t = window.__console.telemetry;
    if (document.querySelector("#plant-panel").dataset.seq !== String(t.seq)) return null;
    const tr = document.querySelector("#plant-error tbody tr");
    return { t, dk: Number(tr.dataset.dkappa), cells: [...tr.children].map((c) => c.textContent), badge: document.querySelector("#sensor-badge").textContent, correction: !document.querySelector("#correction").hidden };
  });
  let dv = null;
  await waitFor(async () => {
    const r = await read();
    if (!r) return false;
    dv = r;
    assert.ok(Math.abs(r.dk - Math.abs(r.t.measured.q.kappa - r.t.q.kappa)) < 1e-9, `the readout is telemetry's: ${r.dk}, ${JSON.stringify(r.t)}`);
    return r.dk < 0.005;
  }, "the default plant at the command in the page", 20000).catch((e) => { throw new Error(`${e.message}; last telemetry: ${JSON.stringify(dv && dv.t)}`); });
  assert.equal(dv.cells[3], "0.00");
  assert.equal(dv.correction, false);
  const badges = { none: "sensor: none", live: `sensor: live (${dv.t.sensor.source})`, silent: "sensor: silent" };
  assert.equal(dv.badge, badges[dv.t.sensor.state], JSON.stringify(dv.t.sensor));
  assert.doesNotMatch(await d.page.$eval("main", (e) => e.innerText), /NaN|undefined/);
  assert.deepEqual(d.errors, []);
  await d.page.close();
});
