// What the console reads and says: every JSON field web/js/fields.js reads, checked against
// the server's real messages, and what messages.js and format.js say (loaded in Node).
import { test } from "node:test";
import assert from "node:assert/strict";
import { suite, TOKEN, browser, startServer, stopServer, state, waitFor, loadLeaf, planarTwoSection } from "./lib.mjs";

suite();

/** web/js/fields.js, loaded as the module the browser runs (a leaf: no imports). */
const loadFields = () => loadLeaf("fields.js");

/**
 * Real WebSocket messages, from a browser page on the server's origin: hello and telemetry
 * (observer), a refused auth (bad_token), a granted one, lease_held, lease_lost after a take
 * over; with `fault`, the new operator then commands until telemetry lists a fault.
 */
async function captureWs(base, fault) {
  const page = await browser.newPage();
  await page.goto(`${base}/healthz`);
  try {
    return await page.evaluate(async ({ token, fault }) => {
      const open = () => new Promise((resolve, reject) => {
        const ws = new WebSocket(`ws://${location.host}/ws`);
        const c = { ws, msgs: [] };
        ws.onmessage = (e) => c.msgs.push(JSON.parse(e.data));
        ws.onopen = () => resolve(c);
        ws.onerror = () => reject(new Error("WebSocket error"));
      });
      const until = async (c, what, pred, ms = 15000) => {
        const t0 = Date.now();
        for (;;) {
          const m = c.msgs.find(pred);
          if (m) return m;
          if (Date.now() - t0 > ms) throw new Error(`no ${what}: ${JSON.stringify(c.msgs.slice(-3))}`);
          await new Promise((r) => setTimeout(r, 20));
        }
      };
      const send = (c, m) => c.ws.send(JSON.stringify(m));
      const a = await open(), b = await open();
      const hello = await until(a, "hello", (m) => m.type === "hello");
      const telemetry = await until(a, "telemetry", (m) => m.type === "telemetry" && ["holding", "running"].includes(m.state));
      send(a, { type: "auth", token: "not-the-token" });
      const refused = await until(a, "refused auth", (m) => m.type === "auth");
      const badToken = await until(a, "bad_token", (m) => m.type === "error" && m.code === "bad_token");
      send(a, { type: "auth", token });
      const granted = await until(a, "granted auth", (m) => m.type === "auth" && m.ok === true);
      send(b, { type: "auth", token });
      const leaseHeld = await until(b, "lease_held", (m) => m.type === "error" && m.code === "lease_held");
      send(b, { type: "auth", token, take_over: true });
      const leaseLost = await until(a, "lease_lost", (m) => m.type === "lease_lost");
      const out = { hello: [hello], telemetry: [telemetry], auth: [refused, granted], error: [badToken, leaseHeld], lease_lost: [leaseLost] };
      if (fault) {
        await until(b, "granted take over", (m) => m.type === "auth" && m.ok === true);
        const timer = setInterval(() => send(b, { type: "command", kappa: 40 }), 50);
        try {
          out.telemetry.push(await until(b, "telemetry with a fault", (m) => m.type === "telemetry" && Array.isArray(m.faults) && m.faults.length > 0));
        } finally {
          clearInterval(timer);
        }
      }
      // Anyone with the token can stop: a (now an observer) stops with it (last: the
      // operator's commands are refused after it until the operator stops too).
      send(a, { type: "stop", token });
      out.stopped = [await until(a, "stopped", (m) => m.type === "stopped")];
      a.ws.close();
      b.ws.close();
      return out;
    }, { token: TOKEN, fault });
  } finally {
    await page.close();
  }
}

/**
 * Real REST answers: GET /api/config, /api/config/keys, /api/feasibility, /api/state and PUT
 * refusals (401, 422, 409). `sections`: a design of several sections (its config and
 * feasibility are the sections form's message types).
 */
async function captureRest(base, spatial, sections = false) {
  const get = async (path) => {
    const r = await fetch(base + path);
    assert.equal(r.status, 200, path);
    return r.json();
  };
  const config = await get("/api/config");
  const keys = await get("/api/config/keys");
  const feas = await get("/api/feasibility");
  const st = await get("/api/state");
  const put = async (doc, auth, status) => {
    const headers = { "content-type": "application/json" };
    if (auth) headers.authorization = `Bearer ${TOKEN}`;
    const r = await fetch(`${base}/api/config`, { method: "PUT", headers, body: JSON.stringify(doc) });
    assert.equal(r.status, status, `PUT /api/config: ${r.status}`);
    return r.json();
  };
  const unauthorized = await put(config, false, 401);
  const saved = await put(config, true, 200);
  assert.equal(saved.persisted, false, `this server's file has persist_config off: ${JSON.stringify(saved).slice(-300)}`);
  const bad = structuredClone(config);
  bad.manipulator.tendons[0].stiffness = -5;
  const invalid = await put(bad, true, 422);
  const rate = structuredClone(config);
  rate.controller.rate_hz = config.controller.rate_hz + 1;
  const conflict = await put(rate, true, 409);
  const workspace = await get("/api/workspace");
  assert.ok(workspace.points.length > 0 && workspace.spatial === spatial, `GET /api/workspace: ${JSON.stringify(workspace).slice(0, 200)}`);
  const kind = sections
    ? { config_sections: [config], feasibility_sections: [feas], [spatial ? "feasibility_sections_spatial" : "feasibility_sections_planar"]: [feas] }
    : { config: [config], feasibility: [feas], [spatial ? "feasibility_spatial" : "feasibility_planar"]: [feas] };
  return { ...kind, config_keys: [keys], state: [st], http_error: [unauthorized, invalid, conflict], config_error: [invalid], config_saved: [saved], workspace: [workspace] };
}

/**
 * Real answers of GET and POST /api/recording (Bearer): off, a start (a file in the
 * server's recordings directory), recording (once bytes are written), the stop; the
 * refusals (409 a second start, 400 a path that is not a file name, 401 no token); GET
 * /api/state while recording (the telemetry object).
 */
async function captureRecording(base) {
  const call = async (method, body, status, auth = true) => {
    const headers = {};
    if (auth) headers.authorization = `Bearer ${TOKEN}`;
    if (body) headers["content-type"] = "application/json";
    const r = await fetch(`${base}/api/recording`, { method, headers, body: body ? JSON.stringify(body) : undefined });
    const j = await r.json();
    assert.equal(r.status, status, `${method} /api/recording ${JSON.stringify(body)}: ${r.status} ${JSON.stringify(j)}`);
    return j;
  };
  const off = await call("GET", null, 200);
  const started = await call("POST", { action: "start", path: "drift.mcap" }, 200);
  const recording = await waitFor(async () => { const j = await call("GET", null, 200); return j.bytes > 0 && j; }, "a recording with bytes written");
  const st = await state(base);
  assert.equal(st.recording.state, "recording", JSON.stringify(st.recording));
  const busy = await call("POST", { action: "start", path: "other.mcap" }, 409);
  const stopped = await call("POST", { action: "stop" }, 200);
  const unwritable = await call("POST", { action: "start", path: "/nonexistent-dir/x.mcap" }, 400);
  const unauthorized = await call("POST", { action: "stop" }, 401, false);
  assert.deepEqual([off.state, started.state, recording.state, stopped.state], ["off", "recording", "recording", "off"]);
  return { recording: [off, started, recording, stopped], http_error: [busy, unwritable, unauthorized], telemetry: [st] };
}

test("drift check: every JSON field the dashboard reads (web/js/fields.js) is in the server's real messages, planar and spatial, one section and several", async () => {
  const fields = await loadFields();
  // Planar: fig11, with a following-error limit of one count so that a move faults and the
  // telemetry shows real fault objects. Spatial: the catheter. Several sections: the
  // two-section catheter (spatial) and a planar variant of it.
  const designs = [
    ["fig11 (planar)", { file: "fig11.toml", edit: (t) => t.replace(/following_error_limit = \d+/, "following_error_limit = 1").replace(/^max_velocity = .*$/m, "max_velocity = 1000.0") }, false, false],
    ["catheter (spatial)", { file: "catheter.toml" }, true, false],
    ["two-section (spatial)", { file: "two-section.toml" }, true, true],
    ["two-section (planar)", { file: "two-section.toml", edit: planarTwoSection }, false, true],
  ];
  const seen = {}; // type -> [{ design, msg }]
  for (const [name, design, spatial, sections] of designs) {
    const { base, proc } = await startServer("minimax", undefined, design);
    const ws = await captureWs(base, !spatial && !sections);
    const rest = await captureRest(base, spatial, sections);
    // The recording: once, on the first design (its telemetry while recording, its REST answers).
    const rec = name.startsWith("fig11") ? await captureRecording(base) : { recording: [], http_error: [], telemetry: [] };
    await stopServer(proc);
    assert.equal(ws.hello[0].spatial, spatial, `${name}: hello.spatial`);
    // GET /api/state is the telemetry object: the same fields.
    const telemetry = [...ws.telemetry, ...rest.state, ...rec.telemetry];
    const captured = { ...ws, ...rest, http_error: [...rest.http_error, ...rec.http_error], [sections ? "telemetry_sections" : "telemetry"]: telemetry };
    if (rec.recording.length) captured.recording = rec.recording;
    delete captured.state;
    if (sections) delete captured.telemetry;
    for (const [type, msgs] of Object.entries(captured)) for (const msg of msgs) (seen[type] ||= []).push({ design: name, msg });
    if (sections) for (const msg of telemetry) (seen.telemetry_shared ||= []).push({ design: name, msg });
  }
  const problems = [];
  const types = Object.keys(fields.READS);
  assert.ok(types.length >= 10 && fields.READS.telemetry.length > 10, JSON.stringify(fields.READS));
  for (const type of types) {
    const msgs = seen[type] || [];
    if (!msgs.length) {
      problems.push(`${type} (${fields.SOURCES[type]}): no real message of this type captured`);
      continue;
    }
    for (const path of fields.READS[type]) {
      let ok = 0;
      const optional = (fields.OPTIONAL[type] || []).includes(path);
      for (const { design, msg } of msgs) {
        const r = fields.checkPath(msg, path);
        if (r.result === "ok") ok++;
        else if (r.result === "missing" && !optional) problems.push(`${type} ${path}: missing in ${design}'s ${fields.SOURCES[type]} at ${r.where}: ${JSON.stringify(msg).slice(0, 300)}`);
      }
      if (!ok) problems.push(`${type} ${path}: never seen (every captured ${type} had an empty array on the way)`);
    }
  }
  // The one-section telemetry accessors the console also reads on a design of several
  // sections (all but q_des, q and measured.q): in its telemetry too.
  for (const path of fields.READS.telemetry.filter((p) => !/^(q_des|q|measured\.q)\./.test(p))) {
    for (const { design, msg } of seen.telemetry_shared) {
      const r = fields.checkPath(msg, path);
      if (r.result === "missing") problems.push(`telemetry ${path}: missing in ${design}'s telemetry at ${r.where}`);
    }
  }
  assert.deepEqual(problems, [], `the dashboard reads fields the server does not send:\n${problems.join("\n")}`);
  // Spot checks that the capture is what it claims.
  assert.ok(seen.telemetry.some(({ msg }) => msg.faults.some((f) => f.name === "following_error")), "a real fault was captured");
  assert.ok(seen.feasibility_spatial.every(({ msg }) => msg.spatial === true && msg.directions.length === 16));
  assert.ok(seen.telemetry.some(({ msg }) => msg.recording.state === "recording" && msg.recording.bytes > 0), "telemetry while recording was captured");
  assert.ok(seen.recording.some(({ msg }) => msg.state === "off" && typeof msg.path === "string"), "the stop's answer names the file");
  assert.ok([...seen.telemetry, ...seen.telemetry_sections].every(({ msg }) => msg.tip.length === 3 && msg.tip_measured.length === 3 && ["engaged", "out"].includes(msg.clutch)), "telemetry's task-space fields");
  assert.ok(seen.workspace.every(({ msg }) => msg.points.every((p) => p.length === 3)), "the workspace's points are [x, y, z]");
});

test("messages.js says the server's own code; format.js never prints -0", async () => {
  const M = await loadLeaf("messages.js");
  const open = { conn: "open", role: "observer", ctl: "holding", error: null, touched: false, tokenStop: false };
  const say = (s) => M.operatorMessage({ ...open, ...s });
  assert.equal(say({ error: { code: "lease_held", action: "auth" } }).text, "Another operator holds control: take over?");
  assert.match(say({ error: { code: "bad_token", action: "auth" } }).text, /wrong token/);
  assert.match(say({ error: { code: "bad_token", action: "stop" } }).text, /stop was refused/);
  // A backed-off address: the server says how long; a message flood is another matter.
  const backedOff = { code: "rate_limited", message: "too many wrong tokens from this address; retry in 7 s" };
  assert.match(say({ error: { ...backedOff, action: "auth" } }).text, /wrong tokens.*not checked.*in 7 s/);
  assert.match(say({ error: { ...backedOff, action: "stop" } }).text, /in 7 s/);
  // Refused for another client's wrong tokens: the console says whose.
  const other = { code: "rate_limited", message: "another client at this address sent wrong tokens; retry in 3 s" };
  assert.match(say({ error: { ...other, action: "auth" } }).text, /^Another client at this address sent wrong tokens.*in 3 s/);
  assert.match(say({ error: { code: "sensor_held", action: null } }).text, /sensor session is already open/);
  assert.equal(say({ error: { code: "rate_limited", message: "too many messages", action: null } }).text, "Too many messages: wait a few seconds.");
  // What the recording panel says of the server's answer: only what its state makes true.
  assert.deepEqual(M.answerNote("start", "recording", null), ["Started.", false]);
  assert.match(M.answerNote("start", "starting", null)[0], /^Starting: .*still creating the file/);
  assert.match(M.answerNote("stop", "stopping", null)[0], /^Stopping: .*still writing/);
  assert.deepEqual(M.answerNote("stop", "off", null), ["Stopped: the file is closed.", false]);
  assert.deepEqual(M.answerNote("start", "failed", "No space left on device (os error 28)"),
    ["The recording failed: No space left on device (os error 28).", true]);
  // A command the loop could not take.
  assert.equal(M.commandErrorText(null), "");
  assert.equal(M.commandErrorText({ seq: 8, message: "the command overflows the model (a non-finite value)" }),
    "Command 8 not taken: the command overflows the model (a non-finite value). The tendons hold where they are.");
  assert.equal(say({ error: { code: "brand_new", message: "something new", action: null } }).text, "Server: something new");
  assert.equal(say({ error: { code: "brand_new", action: null } }).text, "Server: brand_new");
  // Each message goes with its state.
  assert.equal(say({ role: "operator", ctl: "running" }).id, "operator-running");
  assert.doesNotMatch(say({ role: "operator", ctl: "running" }).text, /holding|Stop/);
  assert.doesNotMatch(say({ role: "operator", ctl: "stopped" }).text, /You have control/);
  assert.doesNotMatch(say({ role: "operator", conn: "closed" }).text, /You have control/);
  assert.equal(say({ tokenStop: true }).id, "token-stop");
  assert.match(say({ role: "operator", error: { code: "stopped", action: null } }).text, /Stopped by someone with the token/);
  assert.equal(say({ tokenStop: true, ctl: "running" }).id, "observer");
  assert.match(M.staleText(Date.UTC(2024, 0, 1, 12, 3, 41), Date.UTC(2024, 0, 1, 12, 3, 48)), /no data since \d\d:\d\d:41 \(7 s ago\)/);
  const Fm = await loadLeaf("format.js");
  assert.equal(Fm.fmt(-0, 3), "0.000");
  assert.equal(Fm.fmt(-1e-12, 3), "0.000");
  assert.equal(Fm.fmt(-0.0004, 3), "0.000");
  assert.equal(Fm.fmt(-0.0006, 3), "-0.001");
  assert.equal(Fm.fmt(NaN, 3), "-");
  // The recording badge: REC with size and m:ss, the failure with its reason when known,
  // nothing when off, never a live REC on stale telemetry.
  assert.equal(Fm.bytesText(0), "0 kB");
  assert.equal(Fm.bytesText(119017), "119.0 kB");
  assert.equal(Fm.bytesText(2345678), "2.35 MB");
  assert.equal(Fm.bytesText(undefined), "-");
  assert.equal(Fm.durationText(7.9), "0:07");
  assert.equal(Fm.durationText(723.2), "12:03");
  assert.equal(Fm.durationText(4500), "75:00");
  const badge = (rec, o = {}) => M.recordingBadge(rec, { stale: false, error: null, bytesText: Fm.bytesText, durationText: Fm.durationText, ...o });
  const rec = { state: "recording", bytes: 119017, seconds: 63.4, dropped: 0 };
  assert.deepEqual(badge(rec), { id: "recording", text: "REC 119.0 kB 1:03" });
  assert.equal(badge({ ...rec, dropped: 3 }).text, "REC 119.0 kB 1:03, 3 dropped");
  assert.deepEqual(badge(rec, { stale: true }), { id: "stale", text: "REC? no data" });
  assert.equal(badge({ ...rec, state: "off" }).id, "off");
  assert.equal(badge(null).id, "off");
  assert.equal(badge({ ...rec, state: "off" }, { stale: true }).id, "off");
  assert.deepEqual(badge({ ...rec, state: "failed" }), { id: "failed", text: "Recording stopped on an error" });
  assert.equal(badge({ ...rec, state: "failed" }, { error: "No space left on device (os error 28)" }).text, "Recording stopped: No space left on device (os error 28)");
  assert.equal(badge({ ...rec, state: "failed" }, { stale: true }).id, "stale");
  // The shape sensor's badge and the feedback's status: "correction held" only with a
  // correction to hold, "on" only when telemetry says integral.
  const sb = (sensor, o = {}) => M.sensorBadge(sensor, { stale: false, feedback: "off", ...o });
  assert.deepEqual(sb({ state: "live", source: "simulated" }), { id: "live", text: "sensor: live (simulated)" });
  assert.equal(sb({ state: "live", source: "websocket" }).text, "sensor: live (websocket)");
  assert.equal(sb({ state: "silent", source: "simulated" }, { feedback: "integral" }).text, "sensor: silent \u2014 correction held");
  assert.equal(sb({ state: "silent", source: "simulated" }).text, "sensor: silent");
  assert.deepEqual(sb({ state: "none", source: null }), { id: "none", text: "sensor: none" });
  assert.equal(sb({ state: "live", source: "simulated" }, { stale: true }).id, "stale");
  assert.equal(sb(null).id, "absent");
  assert.equal(M.feedbackStatus("off", "live").id, "off");
  assert.equal(M.feedbackStatus("integral", "live").id, "integral");
  assert.equal(M.feedbackStatus("integral", "silent").id, "integral-silent");
  assert.equal(M.feedbackStatus("integral", "none").id, "integral-no-sensor");
  assert.equal(M.feedbackStatus(null, "live").id, "unknown");
  assert.equal(M.feedbackStatus(undefined, undefined).id, "absent");
  for (const m of ["off", null, undefined]) assert.doesNotMatch(M.feedbackStatus(m, "live").text, /integral|on\b/, `${m}`);
});
