// The console for an observer and an operator (tests/browser/lib.mjs: the server, the
// browser): the page loads and follows telemetry, the operator commands and is told what
// the state is, the page reconnects, STOP works for anyone with the token, and the page
// runs under the server's strict Content-Security-Policy. Run: cd tests/browser && npm test.
import { test } from "node:test";
import assert from "node:assert/strict";
import { writeFileSync } from "node:fs";
import { join } from "node:path";
import { suite, shots, TOKEN, browser, startServer, stopServer, openPage, state, waitFor, takeControl, setKappa, bars, barScale } from "./lib.mjs";

suite();

test("observer: page loads without console errors, bars appear, telemetry arrives", async () => {
  const { base } = await startServer("minimax");
  const { page, errors } = await openPage(base);
  await page.waitForSelector('[data-tendon="flexor"]');
  const names = await page.$$eval("[data-tendon]", (els) => els.map((e) => e.dataset.tendon));
  assert.deepEqual(names, ["extensor", "centre", "flexor"], "bars in the config's tendon order");
  await page.waitForFunction(() => ["holding", "running"].includes(document.querySelector("[data-state]").dataset.state));
  await page.waitForFunction(() => window.__console.telemetry && window.__console.telemetry.type === "telemetry");
  assert.equal(await page.$eval("#kappa", (e) => e.disabled), true, "observers can command nothing");
  await page.screenshot({ path: join(shots, "observer.png"), fullPage: true });
  assert.deepEqual(errors, []);
  await page.close();
});

test("operator moves the curvature: bars agree with telemetry within 1 %; stop, reset, lease, config errors", async () => {
  const { base } = await startServer("minimax");
  const { page, errors } = await openPage(base);
  await page.waitForSelector('[data-tendon="flexor"]');
  await takeControl(page);
  await setKappa(page, 40);
  await waitFor(async () => { const s = await state(base); return s.q_des && Math.abs(s.q_des.kappa - 40) < 1e-9 && s.state === "running"; }, "command at the server");
  // Fig. 12(b) at kappa = 40: (F + M)/3 = 4.667 N on flexor and centre, (F - 2M)/3 = 0.667 N on the extensor.
  await page.waitForFunction(() => { const t = window.__console.telemetry; return t && Math.abs(t.q_des.kappa - 40) < 1e-9; });
  await new Promise((r) => setTimeout(r, 300));
  const t = await page.evaluate(() => window.__console.telemetry);
  const b = await bars(page);
  const max = 50;
  for (let i = 0; i < 3; i++) {
    assert.ok(Math.abs(b[i].tension - t.tensions[i]) <= 0.01 * Math.max(Math.abs(t.tensions[i]), 1e-9), `${b[i].name} data-tension ${b[i].tension} vs ${t.tensions[i]}`);
    assert.ok(Math.abs(b[i].frac - Math.abs(t.tensions[i]) / max) <= 0.01 * Math.max(Math.abs(t.tensions[i]) / max, 0.01), `${b[i].name} drawn ${b[i].frac} vs ${t.tensions[i] / max}`);
  }
  assert.ok(Math.abs(t.tensions[2] - 14 / 3) < 1e-9 && Math.abs(t.tensions[0] - 2 / 3) < 1e-9, JSON.stringify(t.tensions));
  // The bars' scale: ticks in N at their place on the track, ending at max_tension.
  const sc = await barScale(page);
  assert.equal(sc.ceiling, 50);
  assert.equal(sc.source, "max_tension");
  assert.match(sc.label, /max 50 N/);
  for (const n of [0, 10, 20, 30, 40, 50]) {
    const tk = sc.ticks.find((x) => x.n === n);
    assert.ok(tk, `a tick at ${n} N: ${JSON.stringify(sc.ticks)}`);
    assert.ok(Math.abs(tk.frac - n / 50) < 0.005, `tick ${n} N at ${tk.frac} of the track`);
    if (n < 50) assert.equal(tk.text, String(n));
  }
  await page.screenshot({ path: join(shots, "operator.png"), fullPage: true });

  // A second operator sees the lease banner.
  const second = await openPage(base);
  await second.page.waitForSelector('[data-tendon="flexor"]');
  await second.page.fill("#token", TOKEN);
  await second.page.click("#take-control");
  await second.page.waitForSelector('#lease[data-code="lease_held"]:not([hidden])');
  await second.page.screenshot({ path: join(shots, "lease.png") });
  await second.page.close();

  // Stop holds; moving a control again resumes; reset is accepted.
  await page.click("#stop");
  await waitFor(async () => (await state(base)).state === "holding", "holding after stop");
  await page.waitForFunction(() => document.querySelector("[data-state]").dataset.state === "holding");
  await setKappa(page, 20);
  await waitFor(async () => (await state(base)).state === "running", "running again");
  await page.click("#reset");

  // A bad config value shows its error beside the field, and the running config is unchanged.
  await page.fill('input[name="manipulator.tendons[0].stiffness"]', "-5");
  await page.click("#config-save");
  await page.waitForSelector('.field[data-path="manipulator.tendons[0].stiffness"] .error');
  const msg = await page.$eval('.field[data-path="manipulator.tendons[0].stiffness"] .error', (e) => e.textContent);
  assert.match(msg, /positive/);
  const cfg = await (await fetch(`${base}/api/config`)).json();
  assert.equal(cfg.manipulator.tendons[0].stiffness, 5000);
  await page.screenshot({ path: join(shots, "config-error.png"), fullPage: true });

  // Rendering keeps up: per-frame render time measured in the page.
  await page.waitForFunction(() => window.__frameStats && window.__frameStats.n >= 60, null, { timeout: 20000 });
  const fs = await page.evaluate(() => window.__frameStats);
  writeFileSync(join(shots, "frame-stats.json"), JSON.stringify(fs));
  console.log(`render time per telemetry frame: p50 ${fs.p50_ms.toFixed(3)} ms, p99 ${fs.p99_ms.toFixed(3)} ms, max ${fs.max_ms.toFixed(3)} ms over ${fs.n} frames`);
  // Reported, not asserted: wall-clock figures belong in the book (docs/src/performance.md), not in a test.
  // The one expected network error: the 422 of the bad configuration above.
  assert.deepEqual(errors.filter((e) => !/status of 422/.test(e)), []);
  await page.close();
});

test("the page reconnects by itself when the server restarts, and comes back as an observer", async () => {
  const first = await startServer("minimax");
  const port = Number(new URL(first.base).port);
  const { page, errors } = await openPage(first.base);
  await page.waitForSelector('[data-tendon="flexor"]');
  await takeControl(page);
  await page.waitForSelector('#conn[data-conn="open"]');
  await stopServer(first.proc);
  await page.waitForSelector('#conn[data-conn="closed"]', { timeout: 15000 });
  assert.equal(await page.$eval("#kappa", (e) => e.disabled), true, "losing the connection disables the controls");
  // The last values stay on screen, greyed, with the time of the last data.
  for (const id of ["tensions-panel", "shape-panel", "feasible-panel"]) await page.waitForSelector(`#${id}.stale`, { timeout: 5000 });
  const note = await page.$eval("#stale-note", (e) => ({ hidden: e.hidden, text: e.textContent }));
  assert.equal(note.hidden, false, "the staleness note shows");
  assert.match(note.text, /no data since \d\d:\d\d:\d\d \(\d+ s ago\)/);
  assert.doesNotMatch(await page.$eval("#op-msg", (e) => e.textContent), /You have control/, "no control claimed while disconnected");
  await page.screenshot({ path: join(shots, "stale.png"), fullPage: true });
  await startServer("minimax", port);
  await page.waitForSelector('#conn[data-conn="open"]', { timeout: 20000 });
  await page.waitForFunction(() => ["holding", "running"].includes(document.querySelector("[data-state]").dataset.state));
  await page.waitForFunction(() => !document.querySelector(".stale") && document.querySelector("#stale-note").hidden, null, { timeout: 5000 });
  assert.equal(await page.evaluate(() => window.__console.role), "observer", "no automatic re-take of control");
  // The browser logs the refused connections while the server is down; nothing else.
  assert.deepEqual(errors.filter((e) => !/ERR_CONNECTION_REFUSED|WebSocket connection|Failed to fetch|status of 5/.test(e)), []);
  await page.close();
});

test("the operator message follows the state: lease_held is not a wrong token, stop and config notes go with their state", async () => {
  const { base, proc } = await startServer("minimax");
  const { page, errors } = await openPage(base);
  await page.waitForSelector('[data-tendon="flexor"]');
  const msg = async (p = page) => p.$eval("#op-msg", (e) => ({ id: e.dataset.msg, text: e.textContent }));
  await page.waitForFunction(() => document.querySelector("#op-msg").dataset.msg === "observer");
  await takeControl(page);
  await page.waitForFunction(() => document.querySelector("#op-msg").dataset.msg === "operator-holding");
  await setKappa(page, 40);
  await page.waitForFunction(() => document.querySelector("#op-msg").dataset.msg === "operator-running");
  await page.click("#stop");
  await page.waitForFunction(() => document.querySelector("#op-msg").dataset.msg === "operator-holding");
  await setKappa(page, 20);
  await page.waitForFunction(() => document.querySelector("#op-msg").dataset.msg === "operator-running");
  assert.doesNotMatch((await msg()).text, /[Hh]olding|Stop sent/, "no stale stop message while running");

  // A second operator with the right token: the server says lease_held, and so does the page.
  const second = await openPage(base);
  await second.page.waitForSelector('[data-tendon="flexor"]');
  await second.page.fill("#token", TOKEN);
  await second.page.click("#take-control");
  await second.page.waitForFunction(() => document.querySelector("#op-msg").dataset.msg === "lease_held");
  const held = await msg(second.page);
  assert.equal(held.text, "Another operator holds control: take over?");
  assert.doesNotMatch(held.text, /wrong token/);
  assert.equal(await second.page.$eval("#take-over", (e) => e.hidden), false, "take over offered");
  // A wrong token is a wrong token.
  await second.page.fill("#token", "not-the-token");
  await second.page.click("#take-control");
  await second.page.waitForFunction(() => document.querySelector("#op-msg").dataset.msg === "bad_token");
  assert.match((await msg(second.page)).text, /wrong token/);
  assert.equal(await second.page.$eval("#lease", (e) => e.hidden), true, "the lease notice went with lease_held");
  assert.deepEqual(second.errors, []);
  await second.page.close();

  // A save the server took says whether a restart keeps it: this server's file has
  // server.persist_config = false, so it does not, and the page says why.
  await page.click("#config-save");
  await page.waitForFunction(() => /^Applied at the next cycle boundary; NOT kept at restart: not written to .*server\.persist_config is false/.test(document.querySelector("#config-msg").textContent));

  // "Not saved" belongs to the form it was about: Reload takes it away.
  await page.fill('input[name="manipulator.tendons[0].stiffness"]', "-5");
  await page.click("#config-save");
  await page.waitForFunction(() => /Not saved/.test(document.querySelector("#config-msg").textContent));
  await page.click("#config-reload");
  await page.waitForFunction(() => document.querySelector("#config-msg").textContent === "");
  assert.equal(await page.$$eval("#config-form .error", (els) => els.length), 0);

  // The server stops: "You have control" goes.
  await stopServer(proc);
  await page.waitForFunction(() => !/You have control/.test(document.querySelector("#op-msg").textContent), null, { timeout: 10000 });
  assert.deepEqual(errors.filter((e) => !/status of 422|ERR_CONNECTION_REFUSED|WebSocket connection|Failed to fetch|status of 5/.test(e)), []);
  await page.close();
});

test("STOP for everyone: an observer's STOP asks for the token, then holds the controller without taking the lease", async () => {
  const { base } = await startServer("minimax");
  const op = await openPage(base);
  await op.page.waitForSelector('[data-tendon="flexor"]');
  await takeControl(op.page);
  await setKappa(op.page, 40);
  await waitFor(async () => (await state(base)).state === "running", "running");
  const { page, errors } = await openPage(base);
  await page.waitForSelector('[data-tendon="flexor"]');
  await page.waitForSelector("#stop:not([disabled])");
  assert.equal(await page.$eval("#stop", (e) => e.checkVisibility()), true, "STOP is visible to observers");
  // No token yet: the page asks. A wrong one is refused and asked for again.
  await page.click("#stop");
  await page.waitForSelector("#stop-ask:not([hidden])");
  await page.fill("#stop-token", "not-the-token");
  await page.click("#stop-send");
  await page.waitForFunction(() => document.querySelector("#op-msg").dataset.msg === "bad_token");
  assert.match(await page.$eval("#op-msg", (e) => e.textContent), /stop was refused/);
  assert.equal((await state(base)).state, "running");
  await page.click("#stop");
  await page.waitForSelector("#stop-ask:not([hidden])");
  await page.screenshot({ path: join(shots, "stop-ask.png") });
  await page.fill("#stop-token", TOKEN);
  await page.click("#stop-send");
  await waitFor(async () => (await state(base)).state === "holding", "holding after the observer's STOP");
  await page.waitForFunction(() => document.querySelector("#op-msg").dataset.msg === "token-stop");
  assert.equal(await page.evaluate(() => window.__console.role), "observer", "STOP takes no lease");
  // The operator keeps control and resumes by moving a control.
  assert.equal(await op.page.evaluate(() => window.__console.role), "operator");
  // The operator's command stream does not undo the room's stop: the page is told, holds
  // its stream, and resumes only when a control moves.
  await op.page.waitForFunction(() => document.querySelector("#op-msg").dataset.msg === "stopped");
  assert.match(await op.page.$eval("#op-msg", (e) => e.textContent), /Stopped by someone with the token/);
  await new Promise((r) => setTimeout(r, 500));
  assert.equal((await state(base)).state, "holding", "still holding half a second after the token stop");
  await setKappa(op.page, 30);
  await waitFor(async () => (await state(base)).state === "running", "running again");
  await page.waitForFunction(() => document.querySelector("#op-msg").dataset.msg === "observer");
  // Now the page holds the token: STOP sends at once.
  await page.click("#stop");
  await waitFor(async () => (await state(base)).state === "holding", "holding after the second STOP");
  assert.equal(await page.$eval("#stop-ask", (e) => e.hidden), true);
  assert.deepEqual(errors, []);
  assert.deepEqual(op.errors, []);
  await page.close();
  await op.page.close();
});

test("the server sends a strict Content-Security-Policy, and the page runs under it (no inline script, style or handlers)", async () => {
  const { base } = await startServer("minimax");
  const head = await fetch(base + "/");
  const csp = head.headers.get("content-security-policy") || "";
  for (const d of ["default-src 'none'", "script-src 'self'", "style-src 'self'", "connect-src 'self'", "frame-ancestors 'none'", "form-action 'none'", "base-uri 'none'"]) {
    assert.ok(csp.includes(d), `the CSP ${JSON.stringify(csp)} has ${d}`);
  }
  assert.equal(head.headers.get("x-content-type-options"), "nosniff");
  assert.equal(head.headers.get("x-frame-options"), "DENY");
  const page = await browser.newPage({ viewport: { width: 1400, height: 1000 } });
  const errors = [];
  page.on("console", (m) => { if (m.type() === "error") errors.push(m.text()); });
  page.on("pageerror", (e) => errors.push(String(e)));
  await page.addInitScript(() => {
    window.__cspViolations = [];
    document.addEventListener("securitypolicyviolation", (e) => window.__cspViolations.push(`${e.violatedDirective} ${e.blockedURI}`));
  });
  await page.goto(base + "/");
  await page.waitForSelector('[data-tendon="flexor"]');
  await takeControl(page);
  await setKappa(page, 40);
  await page.waitForFunction(() => { const t = window.__console.telemetry; return t && Math.abs(t.q_des.kappa - 40) < 1e-9; });
  await page.waitForFunction(() => Number(document.querySelector('[data-tendon="flexor"]').dataset.tension) > 4);
  await page.waitForSelector("#feasible path.region");
  assert.deepEqual(await page.evaluate(() => window.__cspViolations), []);
  assert.deepEqual(errors, []);
  await page.close();
});
