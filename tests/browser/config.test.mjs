// The configuration form: a save with server.persist_config is written to the file; each
// field is described and ranged by GET /api/config/keys.
import { test } from "node:test";
import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import { suite, startServer, stopServer, openPage, takeControl } from "./lib.mjs";

suite();

test("with server.persist_config, a save from the form is written to the file and the page says so", async () => {
  const persist = (t) => t.replace(/^max_clients = .*$/m, (l) => `${l}\npersist_config = true`);
  const { base, proc } = await startServer("minimax", undefined, { edit: persist });
  const file = proc.spawnargs[proc.spawnargs.indexOf("--config") + 1];
  const { page, errors } = await openPage(base);
  await page.waitForSelector('[data-tendon="flexor"]');
  await takeControl(page);
  await page.fill('input[name="controller.max_curvature"]', "90");
  await page.click("#config-save");
  await page.waitForFunction(() => /^Applied at the next cycle boundary; kept at restart \(written to .*\)\.$/.test(document.querySelector("#config-msg").textContent));
  const text = readFileSync(file, "utf8");
  assert.match(text, /^max_curvature = 90\.0 .*# /m, "written in place, its comment kept");
  assert.equal((await (await fetch(`${base}/api/config`)).json()).controller.max_curvature, 90);
  assert.deepEqual(errors, []);
  await page.close();
  await stopServer(proc);
});

test("the form describes each field from GET /api/config/keys and marks a number out of its range; the task-space inputs wait for the server's limits", async () => {
  const { base, proc } = await startServer("minimax");
  // A GET /api/config without max_tip_step and motion_scale: the page has no limits of its
  // own to fall back on, so the task-space inputs stay disabled even for the operator.
  const strip = async (route) => {
    const r = await route.fetch();
    const c = await r.json();
    delete c.controller.max_tip_step;
    delete c.controller.motion_scale;
    await route.fulfill({ response: r, json: c });
  };
  const { page, errors } = await openPage(base, (p) => p.route("**/api/config", strip));
  await page.waitForSelector('input[name="controller.max_curvature"]');
  await takeControl(page);
  const disabled = () => page.$$eval(["tip-x", "tip-z", "tip-go", "clutch"].map((id) => `#${id}`).join(","), (els) => els.map((e) => e.disabled));
  assert.deepEqual(await disabled(), [true, true, true, true], "no guessed limits: the task-space inputs stay disabled");
  assert.match(await page.$eval("#tip-keys", (e) => e.textContent), /max_tip_step not known yet/);
  // The server's configuration, whole: the limits known, the inputs on for the operator.
  await page.unroute("**/api/config", strip);
  await page.click("#config-reload");
  await page.waitForFunction(() => !document.querySelector("#tip-x").disabled);
  assert.deepEqual(await disabled(), [false, false, false, false], "the limits known: enabled for the operator");
  assert.match(await page.$eval("#tip-keys", (e) => e.textContent), /a step above max_tip_step = 5\.0 mm is clipped/);
  // Each field's title is its key's entry in the table; a value out of range is marked as typed.
  const field = 'input[name="controller.max_tip_step"]';
  assert.match(await page.$eval(field, (e) => e.title), /controller\.max_tip_step \[m\]: \[1e-6, 0\.1\]\. .*clipped/);
  const marked = () => page.$eval(field, (e) => [e.closest(".field").classList.contains("out-of-range"), e.getAttribute("aria-invalid")]);
  assert.deepEqual(await marked(), [false, "false"]);
  await page.fill(field, "0.5");
  assert.deepEqual(await marked(), [true, "true"]);
  await page.fill(field, "0.01");
  assert.deepEqual(await marked(), [false, "false"]);
  // A pair: each component against its own range.
  const limit = 'input[name="controller.feedback_limit"]';
  assert.match(await page.$eval(limit, (e) => e.title), /feedback_limit\[0\] \[1\/m\]: \[0, 1000\]/);
  await page.fill(limit, "[20, 0.6]");
  assert.equal(await page.$eval(limit, (e) => e.closest(".field").classList.contains("out-of-range")), true);
  // A tendon's key by its list's pattern.
  assert.match(await page.$eval('input[name="manipulator.tendons[1].stiffness"]', (e) => e.title), /manipulator\.tendons\[\]\.stiffness \[N\]: \[1, 1e9\]/);
  assert.deepEqual(errors, []);
  await page.close();
  await stopServer(proc);
});
