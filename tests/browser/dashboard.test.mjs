// The dashboard in a real headless Chromium (Debian's /usr/bin/chromium) against
// `tendon-teleop serve` on the virtual CAN bus. Run: cd tests/browser && npm install && npm test
// (needs the debug binary: cargo build). Screenshots go to tests/browser/screenshots/.
import { test, before, after } from "node:test";
import assert from "node:assert/strict";
import { spawn } from "node:child_process";
import { mkdirSync, writeFileSync, readFileSync, mkdtempSync } from "node:fs";
import { tmpdir } from "node:os";
import { join, dirname } from "node:path";
import { fileURLToPath } from "node:url";
import { chromium } from "playwright-core";

const here = dirname(fileURLToPath(import.meta.url));
const root = join(here, "..", "..");
const bin = process.env.TENDON_TELEOP_BIN || join(root, "target", "debug", "tendon-teleop");
const shots = join(here, "screenshots");
mkdirSync(shots, { recursive: true });
const TOKEN = "browser-test-token-0123456789";
let browser;
const servers = [];

function config(port, resolver) {
  let t = readFileSync(join(root, "config", "fig11.toml"), "utf8");
  t = t.replace('resolver = "minimax"', `resolver = "${resolver}"`);
  t = t.replace('bind = "127.0.0.1:8080"', `bind = "127.0.0.1:${port}"`);
  t = t.replace(/allowed_origins = \[.*\]/, `allowed_origins = ["http://127.0.0.1:${port}"]`);
  const dir = mkdtempSync(join(tmpdir(), "tt-browser-"));
  const p = join(dir, `fig11-${resolver}.toml`);
  writeFileSync(p, t);
  return p;
}

async function startServer(resolver, fixedPort) {
  const port = fixedPort || 20000 + Math.floor(Math.random() * 20000);
  const cfg = config(port, resolver);
  const proc = spawn(bin, ["serve", "--config", cfg, "--bind", `127.0.0.1:${port}`], {
    cwd: root, env: { ...process.env, TENDON_TELEOP_TOKEN: TOKEN, RUST_LOG: "warn" }, stdio: ["ignore", "inherit", "inherit"],
  });
  servers.push(proc);
  const base = `http://127.0.0.1:${port}`;
  for (let i = 0; i < 200; i++) {
    try { if ((await fetch(`${base}/healthz`)).ok) return { base, proc }; } catch (e) { /* not yet */ }
    await new Promise((r) => setTimeout(r, 100));
  }
  throw new Error("server did not start");
}

async function stopServer(proc) {
  if (proc.exitCode !== null) return;
  const gone = new Promise((r) => proc.once("exit", r));
  proc.kill("SIGTERM");
  await gone;
}

async function openPage(base) {
  const page = await browser.newPage({ viewport: { width: 1400, height: 1000 } });
  const errors = [];
  page.on("console", (m) => { if (m.type() === "error") errors.push(m.text()); });
  page.on("pageerror", (e) => errors.push(String(e)));
  await page.goto(base + "/");
  return { page, errors };
}

async function state(base) { return (await fetch(`${base}/api/state`)).json(); }

async function waitFor(fn, what, ms = 15000) {
  const t0 = Date.now();
  for (;;) {
    const v = await fn();
    if (v) return v;
    if (Date.now() - t0 > ms) throw new Error(`timed out waiting for ${what}`);
    await new Promise((r) => setTimeout(r, 50));
  }
}

async function takeControl(page) {
  await page.fill("#token", TOKEN);
  await page.click("#take-control");
  await page.waitForFunction(() => window.__console.role === "operator");
}

async function setKappa(page, k) {
  await page.$eval("#kappa", (el, v) => { el.value = String(v); el.dispatchEvent(new Event("input", { bubbles: true })); }, k);
}

/** Each bar's data-tension and drawn length, read in the page. */
async function bars(page) {
  return page.$$eval("[data-tendon]", (els) => els.map((el) => {
    const track = el.querySelector(".track").clientWidth; // the padding box the fill's width % refers to
    const fill = el.querySelector(".fill").getBoundingClientRect();
    return { name: el.dataset.tendon, tension: Number(el.dataset.tension), slack: el.dataset.slack, frac: fill.width / track };
  }));
}

before(async () => {
  browser = await chromium.launch({
    executablePath: "/usr/bin/chromium",
    args: ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-quic",
      "--no-first-run", "--disable-component-update", "--disable-sync"],
  });
});

after(async () => {
  if (browser) await browser.close();
  for (const p of servers) p.kill("SIGTERM");
});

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
  // Reported, not asserted: wall-clock figures belong in the README, not in a test.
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
  await startServer("minimax", port);
  await page.waitForSelector('#conn[data-conn="open"]', { timeout: 20000 });
  await page.waitForFunction(() => ["holding", "running"].includes(document.querySelector("[data-state]").dataset.state));
  assert.equal(await page.evaluate(() => window.__console.role), "observer", "no automatic re-take of control");
  // The browser logs the refused connections while the server is down; nothing else.
  assert.deepEqual(errors.filter((e) => !/ERR_CONNECTION_REFUSED|WebSocket connection|Failed to fetch|status of 5/.test(e)), []);
  await page.close();
});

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
