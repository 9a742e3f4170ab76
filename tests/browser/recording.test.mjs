// Recording from the console: MCAP start and stop, REC in the header, the server's refusals.
import { test } from "node:test";
import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import { join } from "node:path";
import { suite, shots, TOKEN, startServer, openPage, takeControl, setKappa } from "./lib.mjs";

suite();

test("recording: the operator starts and stops an MCAP recording from the console; REC in the header for everyone; the server's 400 shown; no live REC on stale telemetry", async () => {
  const { base, proc, recordings } = await startServer("minimax");
  const { page, errors } = await openPage(base);
  const obs = await openPage(base);
  await page.waitForSelector('[data-tendon="flexor"]');
  await obs.page.waitForSelector('[data-tendon="flexor"]');
  await page.waitForFunction(() => window.__console.telemetry && window.__console.telemetry.recording);
  const badge = (p = page) => p.$eval("#rec", (e) => ({ hidden: e.hidden, rec: e.dataset.rec, text: e.textContent }));
  const buttons = (p = page) => p.evaluate(() => ({ start: document.querySelector("#rec-start").disabled, stop: document.querySelector("#rec-stop").disabled }));
  const msg = (p = page) => p.$eval("#rec-msg", (e) => ({ kind: e.dataset.kind, text: e.textContent }));
  // Off: no badge; without the token neither button, and the page says why.
  assert.deepEqual(await badge(), { hidden: true, rec: "off", text: "" });
  assert.match(await page.$eval("#rec-path", (e) => e.value), /^recording-\d{8}-\d{6}\.mcap$/, "a default name from the time");
  assert.deepEqual(await buttons(), { start: true, stop: true });
  assert.match((await msg()).text, /Enter the operator token/);
  await page.fill("#token", TOKEN);
  await page.waitForSelector("#rec-start:not([disabled])");
  assert.equal((await buttons()).stop, true, "nothing to stop while off");

  // A path that is not a file name in the recordings directory: its 400 reason, verbatim.
  const bad = "/nonexistent-dir/x.mcap";
  const direct = await fetch(`${base}/api/recording`, { method: "POST", headers: { authorization: `Bearer ${TOKEN}` }, body: JSON.stringify({ action: "start", path: bad }) });
  assert.equal(direct.status, 400);
  const reason = (await direct.json()).error;
  await page.fill("#rec-path", bad);
  await page.click("#rec-start");
  await page.waitForFunction(() => document.querySelector("#rec-msg").dataset.kind === "error");
  assert.equal((await msg()).text, `Not started (HTTP 400): ${reason}.`);
  assert.equal((await badge()).hidden, true, "still off");

  // Start: REC with a size > 0 and a duration, for the operator and the observer alike.
  // A file name: the server writes it in its recordings directory and shows where.
  const file = join(recordings, "console.mcap");
  await page.fill("#rec-path", "console.mcap");
  await page.click("#rec-start");
  await page.waitForFunction(() => /^Started/.test(document.querySelector("#rec-msg").textContent));
  const live = /^REC (\d+(\.\d+)?) (kB|MB) (\d+):(\d\d)$/;
  const until = (p) => p.waitForFunction((re) => {
    const e = document.querySelector("#rec");
    const m = new RegExp(re).exec(e.textContent);
    return !e.hidden && e.dataset.rec === "recording" && m && Number(m[1]) > 0 && (Number(m[4]) > 0 || Number(m[5]) >= 1);
  }, live.source, { timeout: 10000 });
  await until(page);
  await until(obs.page);
  // The badge against the telemetry it was drawn from: read both in one page turn, after a
  // frame has rendered the latest telemetry (two separate reads straddle a 250 ms flush of
  // the file, which alone grows it by more than the bound).
  const agree = await page.waitForFunction((re) => {
    const text = document.querySelector("#rec").textContent;
    const t = window.__console.telemetry.recording;
    const m = new RegExp(re).exec(text);
    if (!m || t.state !== "recording") return false;
    const shown = Number(m[1]) * (m[3] === "MB" ? 1e6 : 1e3);
    return Math.abs(shown - t.bytes) < Math.max(2e4, t.bytes * 0.2) ? { text, bytes: t.bytes } : false;
  }, live.source, { timeout: 10000 }).then((h) => h.jsonValue(), () => null);
  assert.ok(agree, "the REC badge's size never matched telemetry's recording.bytes");
  const t = await page.evaluate(() => window.__console.telemetry.recording);
  assert.equal(t.state, "recording");
  assert.equal(await page.$eval("#rec-file", (e) => e.textContent), `Writing ${file}`);
  assert.deepEqual(await buttons(), { start: true, stop: false }, "Stop while recording");
  assert.deepEqual(await buttons(obs.page), { start: true, stop: true }, "the observer without the token can do neither");
  assert.match(await obs.page.$eval("#rec-file", (e) => e.textContent), /enter the token to see the file/);
  await takeControl(page);
  await setKappa(page, 40);
  await page.waitForFunction(() => Number(document.querySelector('[data-tendon="flexor"]').dataset.tension) > 4);
  await page.screenshot({ path: join(shots, "recording.png"), fullPage: true });

  // Stop: the badge goes, the file is closed (MCAP magic at both ends).
  await page.click("#rec-stop");
  await page.waitForFunction(() => document.querySelector("#rec").hidden && document.querySelector("#rec").dataset.rec === "off");
  await obs.page.waitForFunction(() => document.querySelector("#rec").hidden);
  assert.match((await msg()).text, /^Stopped/);
  const last = await page.$eval("#rec-file", (e) => e.textContent);
  assert.ok(last.startsWith(`Last recording: ${file}, `), last);
  assert.match(last.slice(`Last recording: ${file}, `.length), /^[0-9.]+ (kB|MB), \d+:\d\d, \d+ messages\.$/);
  const st = await (await fetch(`${base}/api/recording`, { headers: { authorization: `Bearer ${TOKEN}` } })).json();
  assert.equal(st.state, "off");
  assert.equal(st.path, file);
  const bytes = readFileSync(file);
  const magic = Buffer.from("\x89MCAP0\r\n", "latin1");
  assert.ok(bytes.length > 8 && bytes.length === st.bytes, `${bytes.length} B on disk, ${st.bytes} B reported`);
  assert.deepEqual(bytes.subarray(0, 8), magic, "MCAP magic first");
  assert.deepEqual(bytes.subarray(bytes.length - 8), magic, "and last: the file was closed");
  await page.waitForSelector("#rec-start:not([disabled])");
  assert.equal((await buttons()).stop, true);

  // Stale telemetry shows no live REC: record again, then the server stops answering
  // (SIGSTOP: the connection stays open, nothing arrives); it comes back live with SIGCONT.
  await page.fill("#rec-path", "second.mcap");
  await page.click("#rec-start");
  await until(page);
  proc.kill("SIGSTOP");
  try {
    await page.waitForFunction(() => document.querySelector("#rec").dataset.rec === "stale", null, { timeout: 10000 });
    assert.deepEqual(await badge(), { hidden: false, rec: "stale", text: "REC? no data" });
    assert.deepEqual(await buttons(), { start: true, stop: true }, "nothing to press without live telemetry");
  } finally {
    proc.kill("SIGCONT");
  }
  await page.waitForFunction(() => document.querySelector("#rec").dataset.rec === "recording", null, { timeout: 10000 });
  await page.click("#rec-stop");
  await page.waitForFunction(() => document.querySelector("#rec").hidden);
  assert.deepEqual(readFileSync(join(recordings, "second.mcap")).subarray(0, 8), magic);
  // The browser's own log line for the one 400 this test provokes; nothing else.
  assert.deepEqual(errors.filter((e) => !/status of 400/.test(e)), []);
  assert.equal(errors.length, 1, JSON.stringify(errors));
  assert.deepEqual(obs.errors, []);
  await page.close();
  await obs.page.close();
});
