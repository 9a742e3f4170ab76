// The browser suite's shared helpers. The suite: the dashboard in a real headless Chromium
// (Debian's /usr/bin/chromium) against `tendon-teleop serve` on the virtual CAN bus, one
// *.test.mjs file per panel. Run: cd tests/browser && npm ci && npm test (needs the debug
// binary: cargo build). Screenshots go to tests/browser/screenshots/.
//
// Here: the server (a copy of a config/ design on a port of its own), pages on the console
// and what the tests read from them. Each test file calls suite() first: one browser per
// file, each test's servers stopped after it, and any left stopped at the file's end.
import { before, after, afterEach } from "node:test";
import { spawn } from "node:child_process";
import { mkdirSync, writeFileSync, readFileSync, mkdtempSync } from "node:fs";
import { tmpdir } from "node:os";
import { join, dirname } from "node:path";
import { fileURLToPath } from "node:url";
import { chromium } from "playwright-core";

const here = dirname(fileURLToPath(import.meta.url));
export const root = join(here, "..", "..");
const bin = process.env.TENDON_TELEOP_BIN || join(root, "target", "debug", "tendon-teleop");
export const shots = join(here, "screenshots");
mkdirSync(shots, { recursive: true });
export const TOKEN = "browser-test-token-0123456789";
export let browser;
const servers = [];

/**
 * A copy of config/`file` on `port` with `resolver`, recording into `recordings/` beside
 * it (server.recordings_dir); `edit(text)` changes it further. Returns the file's path.
 */
export function config(port, resolver, file = "fig11.toml", edit = (t) => t) {
  const dir = mkdtempSync(join(tmpdir(), "tt-browser-"));
  let t = readFileSync(join(root, "config", file), "utf8");
  t = t.replace('resolver = "minimax"', `resolver = "${resolver}"`);
  t = t.replace('bind = "127.0.0.1:8080"', `bind = "127.0.0.1:${port}"`);
  t = t.replace(/allowed_origins = \[.*\]/, `allowed_origins = ["http://127.0.0.1:${port}"]`);
  // Pure sleep between cycles: a spinning SCHED_FIFO loop per server would starve the
  // browser on a 2-core machine.
  t = t.replace(/spin_margin_us = \d+/, "spin_margin_us = 0");
  const recordings = `recordings_dir = ${JSON.stringify(join(dir, "recordings"))}`;
  t = /^recordings_dir = /m.test(t)
    ? t.replace(/^recordings_dir = .*$/m, recordings)
    : t.replace(/^(max_clients = .*)$/m, `$1\n${recordings}`);
  t = edit(t);
  const p = join(dir, `${file.replace(/\.toml$/, "")}-${resolver}.toml`);
  writeFileSync(p, t);
  return p;
}

/**
 * `tendon-teleop serve` on the virtual bus; `design`: { file, edit } as for config(). A
 * random port below the kernel's ephemeral range (32768 up, where the browser's own client
 * sockets sit); one taken anyway (the server exits: cannot bind) is tried again elsewhere.
 */
export async function startServer(resolver, fixedPort, design = {}) {
  for (let attempt = 1; ; attempt++) {
    const port = fixedPort || 20000 + Math.floor(Math.random() * 12000);
    const cfg = config(port, resolver, design.file, design.edit);
    const proc = spawn(bin, ["serve", "--config", cfg, "--bind", `127.0.0.1:${port}`, "--can", "virtual"], {
      cwd: root, env: { ...process.env, TENDON_TELEOP_TOKEN: TOKEN, RUST_LOG: "warn" }, stdio: ["ignore", "inherit", "inherit"],
    });
    servers.push(proc);
    const base = `http://127.0.0.1:${port}`;
    const recordings = join(dirname(cfg), "recordings");
    for (let i = 0; i < 200 && proc.exitCode === null; i++) {
      try { if ((await fetch(`${base}/healthz`)).ok && proc.exitCode === null) return { base, proc, recordings }; } catch (e) { /* not yet */ }
      await new Promise((r) => setTimeout(r, 100));
    }
    if (proc.exitCode === null || fixedPort || attempt === 5) throw new Error(`server did not start (attempt ${attempt})`);
  }
}

export async function stopServer(proc) {
  if (proc.exitCode !== null) return;
  const gone = new Promise((r) => proc.once("exit", r));
  proc.kill("SIGTERM");
  await gone;
}

/** A page on the console; `setup(page)` runs before it loads (to listen from the first frame). */
export async function openPage(base, setup = null) {
  const page = await browser.newPage({ viewport: { width: 1400, height: 1000 } });
  const errors = [];
  page.on("console", (m) => { if (m.type() === "error") errors.push(m.text()); });
  page.on("pageerror", (e) => errors.push(String(e)));
  if (setup) await setup(page);
  await page.goto(base + "/");
  return { page, errors };
}

export async function state(base) { return (await fetch(`${base}/api/state`)).json(); }

export async function waitFor(fn, what, ms = 15000) {
  const t0 = Date.now();
  for (;;) {
    const v = await fn();
    if (v) return v;
    if (Date.now() - t0 > ms) throw new Error(`timed out waiting for ${what}`);
    await new Promise((r) => setTimeout(r, 50));
  }
}

export async function takeControl(page) {
  await page.fill("#token", TOKEN);
  await page.click("#take-control");
  await page.waitForFunction(() => window.__console.role === "operator");
}

export async function setKappa(page, k) {
  await page.$eval("#kappa", (el, v) => { el.value = String(v); el.dispatchEvent(new Event("input", { bubbles: true })); }, k);
}

/** Each bar's data-tension and drawn length, read in the page. */
export async function bars(page) {
  return page.$$eval("[data-tendon]", (els) => els.map((el) => {
    const track = el.querySelector(".track").clientWidth; // the padding box the fill's width % refers to
    const fill = el.querySelector(".fill").getBoundingClientRect();
    return { name: el.dataset.tendon, tension: Number(el.dataset.tension), slack: el.dataset.slack, frac: fill.width / track };
  }));
}

/** The bars' scale: ceiling, its source and label, and each tick's value, text and place (fraction of the track). */
export async function barScale(page) {
  return page.evaluate(() => {
    const track = document.querySelector("[data-tendon] .track");
    const tr = track.getBoundingClientRect(), left = tr.left + track.clientLeft;
    return {
      ceiling: Number(document.querySelector("#bars").dataset.ceiling),
      source: document.querySelector("#bars").dataset.ceilingSource,
      label: document.querySelector("#ceiling").textContent,
      ticks: [...document.querySelectorAll("#bar-scale .tick")].map((el) => {
        const r = el.getBoundingClientRect();
        return { n: Number(el.dataset.n), text: el.textContent, frac: (r.left + r.width / 2 - left) / track.clientWidth };
      }),
    };
  });
}

/** web/js/`file` loaded as a module in Node (a leaf: no imports). */
export async function loadLeaf(file) {
  const src = readFileSync(join(root, "web", "js", file), "utf8");
  return import(`data:text/javascript;base64,${Buffer.from(src).toString("base64")}`);
}

/** Planar two-section: config/two-section.toml with its tendons at offsets on the x axis. */
export function planarTwoSection(t) {
  const d = [0.0015, 0.0005, -0.0015, -0.0005, 0.001, -0.001, -0.0012, 0.0012];
  let i = 0;
  return t.replace(/^position = \[.*\]$/gm, () => `position = ${d[i++]}`);
}

/** Drag on the canvas `sel` from its centre to the fraction (fx, fy) of its box (y down). */
export async function drag(page, sel, fx, fy) {
  await page.$eval(sel, (e) => e.scrollIntoView({ block: "center" }));
  // The box is read once, as an operator's hand would: the page must not move under the pointer.
  const r = await page.$eval(sel, (e) => { const b = e.getBoundingClientRect(); return { x: b.x, y: b.y, w: b.width, h: b.height }; });
  await page.mouse.move(r.x + r.w / 2, r.y + r.h / 2);
  await page.mouse.down();
  await page.mouse.move(r.x + r.w * fx, r.y + r.h * fy, { steps: 6 });
  await page.mouse.up();
}

/** The distance of two points [x, y, z]. */
export const dist3 = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
/** A pause of `ms` milliseconds. */
export const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

/** x with d decimals, never "-0.000" (as web/js/format.js's fmt). */
export const fix = (x, d) => { const s = x.toFixed(d); return Number(s) === 0 ? (0).toFixed(d) : s; };

/** Wait for telemetry in the page with `pred(t)` true; returns it. */
export async function telemetryWhere(page, pred, arg, what, ms = 15000) {
  try {
    return await (await page.waitForFunction(new Function("arg", `const t = window.__console.telemetry; return !!t && (${pred})(t, arg) && t;`), arg, { timeout: ms })).jsonValue();
  } catch (e) {
    throw new Error(`timed out waiting for ${what}; last telemetry: ${JSON.stringify(await page.evaluate(() => window.__console.telemetry)).slice(0, 1500)}`);
  }
}

/** Frames this page sent on its WebSocket: `{at, m}`, in order. */
export function recordSent(list) {
  return (page) => page.on("websocket", (ws) => ws.on("framesent", (f) => {
    try { list.push({ at: Date.now(), m: JSON.parse(f.payload) }); } catch (e) { /* not JSON */ }
  }));
}

/** The hooks of a test file: the browser for its tests, each test's servers stopped after it. */
export function suite() {
  // Each test's servers end with it, so no test runs beside the previous ones' servers.
  afterEach(async () => {
    for (const p of servers.splice(0)) await stopServer(p);
  });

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
}
