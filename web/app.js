// tendon-teleop console: live telemetry for everyone, commands for the one operator.
// No framework, no build step, no network beyond this server.
//
// Safety rules this page keeps:
// - nothing is sent that could move the catheter unless this page holds the operator lease
//   and the operator has touched a control since taking it;
// - on taking control the controls start at the catheter's current commanded q, so the
//   steady command stream holds the pose instead of jumping;
// - losing the lease or the connection disables every control at once.
"use strict";

const $ = (id) => document.getElementById(id);
const kappaRange = $("kappa"); // the planar slider; spatial designs hand the id #kappa to the pad
const S = {
  ws: null, connected: false, role: "observer", hello: null, config: null, feas: null,
  telemetry: null, dirty: false, touched: false, kappa: [0, 0], eps: 0.1, seq: 0,
  retry: 0, sendTimer: null, frames: [], lastTelemetryAt: 0, pendingTakeOver: false,
};
window.__console = S; // for tests and for the curious

// ---------- connection ----------
function wsUrl() {
  const p = location.protocol === "https:" ? "wss:" : "ws:";
  return `${p}//${location.host}/ws`;
}

function connect() {
  setConn("connecting");
  let ws;
  try { ws = new WebSocket(wsUrl()); } catch (e) { scheduleReconnect(); return; }
  S.ws = ws;
  ws.onopen = () => { S.connected = true; S.retry = 0; setConn("open"); };
  ws.onmessage = (ev) => {
    let m;
    try { m = JSON.parse(ev.data); } catch (e) { return; }
    onMessage(m);
  };
  ws.onclose = () => {
    S.connected = false;
    if (S.ws === ws) S.ws = null;
    setRole("observer");
    setConn("closed");
    scheduleReconnect();
  };
  ws.onerror = () => {};
}

function scheduleReconnect() {
  const delay = Math.min(5000, 500 * 2 ** S.retry++);
  setTimeout(() => { loadDesign().finally(connect); }, delay);
}

function send(obj) {
  if (S.ws && S.ws.readyState === WebSocket.OPEN) S.ws.send(JSON.stringify(obj));
}

function setConn(c) {
  const el = $("conn");
  el.dataset.conn = c;
  el.textContent = c === "open" ? "connected" : c === "closed" ? "disconnected, reconnecting" : "connecting";
  if (c !== "open") setBanner("disconnected");
}

function setBanner(state) {
  const el = $("state");
  el.dataset.state = state;
  el.textContent = state;
}

// ---------- messages ----------
function onMessage(m) {
  switch (m.type) {
    case "hello":
      S.hello = m;
      setRole(m.role || "observer");
      if (!S.config || (m.tendons && S.config.manipulator.tendons.length !== m.tendons.length)) loadDesign();
      break;
    case "auth":
      if (m.ok && m.role === "operator") {
        setRole("operator");
        $("lease").hidden = true;
        opMsg("You have control. Controls start at the current pose.");
      } else {
        setRole("observer");
        opMsg("Authentication failed: wrong token. You remain an observer.");
      }
      break;
    case "lease_lost":
      leaseLost(m.message);
      break;
    case "error":
      onError(m);
      break;
    case "telemetry":
      S.telemetry = m;
      S.lastTelemetryAt = performance.now();
      S.dirty = true;
      break;
    default:
      break;
  }
}

function onError(m) {
  if (m.code === "lease_held") {
    const el = $("lease");
    el.hidden = false;
    el.innerHTML = "";
    el.append(`Another operator holds control. `);
    const b = document.createElement("button");
    b.id = "take-over";
    b.textContent = "Take over";
    b.onclick = () => {
      if (confirm("Take control from the current operator? They will be told and lose control immediately.")) {
        send({ type: "auth", token: $("token").value, take_over: true });
      }
    };
    el.append(b);
    el.dataset.code = "lease_held";
  } else if (m.code === "lease_lost") {
    leaseLost(m.message);
  } else if (m.code === "bad_token") {
    opMsg("Wrong token: you remain an observer.");
  } else {
    opMsg(`Server: ${m.code}: ${m.message || ""}`);
  }
}

function leaseLost(msg) {
  setRole("observer");
  const el = $("lease");
  el.hidden = false;
  el.dataset.code = "lease_lost";
  el.textContent = `You lost control: ${msg || "another operator took over"}.`;
}

function opMsg(t) { $("op-msg").textContent = t; }

function setRole(role) {
  const was = S.role;
  S.role = role;
  $("role").textContent = role;
  const op = role === "operator";
  for (const id of ["eps", "eps-auto", "stop", "reset", "release"]) $(id).disabled = !op;
  kappaRange.disabled = !op;
  $("eps").disabled = !op || $("eps-auto").checked;
  if (op && was !== "operator") {
    // Start the controls at the current commanded pose: no jump on taking control.
    const t = S.telemetry;
    if (t && t.q) {
      const k = t.q.kappa;
      S.kappa = Array.isArray(k) ? [k[0], k[1]] : [k, 0];
      if (!$("eps-auto").checked) $("eps").value = t.q.eps;
    }
    S.touched = false;
    syncControls();
    startSending();
  }
  if (!op) stopSending();
}

// ---------- commands ----------
function autoEps() {
  // Eq. (36): eps_min(max_curvature), from the design's feasible region.
  const f = S.feas;
  if (f && typeof f.default_eps === "number" && f.axial_auto) return f.default_eps;
  if (f && Array.isArray(f.eps_min)) return Math.max(...f.eps_min.filter((x) => typeof x === "number"));
  return f && typeof f.default_eps === "number" ? f.default_eps : 0.1;
}

function currentEps() { return $("eps-auto").checked ? autoEps() : Number($("eps").value); }

function commandNow() {
  if (S.role !== "operator" || !S.touched) return;
  const eps = currentEps();
  if (!Number.isFinite(eps)) return;
  const kappa = spatial() ? [S.kappa[0], S.kappa[1]] : S.kappa[0];
  send({ type: "command", kappa, eps, seq: ++S.seq });
}

function startSending() {
  stopSending();
  const hz = 20; // well inside command_timeout_ms; the server holds if these stop
  S.sendTimer = setInterval(commandNow, 1000 / hz);
}

function stopSending() { if (S.sendTimer) clearInterval(S.sendTimer); S.sendTimer = null; }

function spatial() {
  return !!(S.config && Array.isArray(S.config.manipulator.tendons[0].position));
}

function maxCurvature() { return S.config ? S.config.controller.max_curvature : 100; }

function setKappa(k, touched = true) {
  const m = maxCurvature();
  let [x, y] = k;
  const n = Math.hypot(x, y);
  if (n > m) { x *= m / n; y *= m / n; }
  S.kappa = [x, spatial() ? y : 0];
  if (touched) S.touched = true;
  syncControls();
}

function syncControls() {
  const m = maxCurvature();
  kappaRange.min = -m;
  kappaRange.max = m;
  if (!spatial()) kappaRange.value = S.kappa[0];
  $("kappa-out").textContent = S.kappa[0].toFixed(1);
  $("pad-out").textContent = `[${S.kappa[0].toFixed(1)}, ${S.kappa[1].toFixed(1)}] 1/m`;
  drawPad();
}

kappaRange.addEventListener("input", (e) => setKappa([Number(e.target.value), 0]));
$("eps").addEventListener("input", () => { S.touched = true; });
$("eps-auto").addEventListener("change", (e) => { $("eps").disabled = e.target.checked || S.role !== "operator"; S.touched = true; });
$("take-control").addEventListener("click", () => {
  if (!S.connected) { opMsg("Not connected."); return; }
  send({ type: "auth", token: $("token").value, take_over: false });
});
$("release").addEventListener("click", () => { if (S.ws) S.ws.close(); });
$("stop").addEventListener("click", () => { send({ type: "stop" }); S.touched = false; opMsg("Stop sent: holding. Move a control to command again."); });
$("reset").addEventListener("click", () => send({ type: "reset" }));

document.addEventListener("keydown", (e) => {
  if (S.role !== "operator" || e.target.tagName === "INPUT" && e.target.type !== "range") return;
  const step = e.shiftKey ? 10 : 1;
  let [x, y] = S.kappa;
  if (e.key === "ArrowRight") x += step;
  else if (e.key === "ArrowLeft") x -= step;
  else if (e.key === "ArrowUp" && spatial()) y += step;
  else if (e.key === "ArrowDown" && spatial()) y -= step;
  else if (e.key === " ") { $("stop").click(); e.preventDefault(); return; }
  else return;
  e.preventDefault();
  setKappa([x, y]);
});

// Gamepad: the left stick is a curvature *rate*, so letting go holds the pose.
function pollGamepad(dt) {
  if (S.role !== "operator" || !navigator.getGamepads) return;
  for (const gp of navigator.getGamepads()) {
    if (!gp) continue;
    const dz = (v) => (Math.abs(v) < 0.15 ? 0 : v);
    const ax = dz(gp.axes[0] || 0), ay = dz(-(gp.axes[1] || 0));
    if (ax || ay) {
      const rate = maxCurvature(); // full stick: full range in one second
      setKappa([S.kappa[0] + ax * rate * dt, S.kappa[1] + (spatial() ? ay * rate * dt : 0)]);
    }
    if (gp.buttons[1] && gp.buttons[1].pressed) $("stop").click();
    break;
  }
}

// ---------- the 2-D pad (spatial designs) ----------
const pad = $("pad");
function drawPad() {
  const g = pad.getContext("2d"), w = pad.width, h = pad.height, m = maxCurvature();
  g.clearRect(0, 0, w, h);
  g.strokeStyle = "#ccd"; g.beginPath(); g.arc(w / 2, h / 2, w / 2 - 4, 0, 2 * Math.PI); g.stroke();
  g.beginPath(); g.moveTo(w / 2, 4); g.lineTo(w / 2, h - 4); g.moveTo(4, h / 2); g.lineTo(w - 4, h / 2); g.stroke();
  const px = w / 2 + (S.kappa[0] / m) * (w / 2 - 4), py = h / 2 - (S.kappa[1] / m) * (h / 2 - 4);
  g.fillStyle = S.role === "operator" ? "#2f7dd1" : "#9aa3ae";
  g.beginPath(); g.arc(px, py, 7, 0, 2 * Math.PI); g.fill();
}
function padEvent(e) {
  if (S.role !== "operator" || !(e.buttons & 1)) return;
  const r = pad.getBoundingClientRect(), m = maxCurvature();
  const x = ((e.clientX - r.left) / r.width - 0.5) * 2 * m * (pad.width / (pad.width - 8));
  const y = -((e.clientY - r.top) / r.height - 0.5) * 2 * m * (pad.height / (pad.height - 8));
  setKappa([x, y]);
}
pad.addEventListener("pointerdown", padEvent);
pad.addEventListener("pointermove", padEvent);

// ---------- design: config and feasible region ----------
async function loadDesign() {
  try {
    const [c, f] = await Promise.all([fetch("/api/config"), fetch("/api/feasibility")]);
    if (c.ok) { S.config = await c.json(); buildBars(); buildConfigForm(); }
    if (f.ok) S.feas = await f.json();
    const sp = spatial();
    $("kappa-row").hidden = sp;
    $("pad-row").hidden = !sp;
    kappaRange.id = sp ? "kappa-range" : "kappa";
    pad.id = sp ? "kappa" : "pad";
    syncControls();
    S.dirty = true;
  } catch (e) { /* the server may be restarting; reconnect retries */ }
}

function tendonNames() {
  return S.config ? S.config.manipulator.tendons.map((t) => t.name) : (S.hello ? S.hello.tendons : []);
}

function buildBars() {
  const root = $("bars");
  root.innerHTML = "";
  for (const name of tendonNames()) {
    const row = document.createElement("div");
    row.className = "bar";
    row.dataset.tendon = name;
    row.dataset.tension = "0";
    row.dataset.slack = "false";
    row.innerHTML = `<span class="name"></span><div class="track"><div class="fill"></div><span class="tag"></span></div>` +
      `<span class="value">-</span><span class="detail"></span>`;
    row.querySelector(".name").textContent = name;
    root.append(row);
  }
}

// ---------- rendering (coalesced to animation frames) ----------
function render() {
  const t = S.telemetry;
  if (!t) return;
  setBanner(t.state);
  const lp = t.loop || {};
  $("loop").textContent = `loop ${lp.rate_hz ?? "-"} Hz, jitter p99 ${fmt(lp.jitter_p99_us, 0)} us, overruns ${lp.overruns ?? "-"}`;
  const faults = t.faults || [];
  const fEl = $("faults");
  fEl.hidden = faults.length === 0;
  fEl.textContent = faults.length ? `Fault: ${faults.map((f) => (typeof f === "string" ? f : f.name + (f.node ? ` (node ${f.node})` : "") + (f.message ? `: ${f.message}` : ""))).join("; ")}` : "";
  fEl.dataset.faults = faults.map((f) => (typeof f === "string" ? f : f.name)).join(",");
  const max = (S.config && S.config.controller.max_tension) || Math.max(1, ...t.tensions.map(Math.abs));
  const slack = (t.measured && t.measured.slack) || [];
  const rows = $("bars").children;
  for (let i = 0; i < rows.length; i++) {
    const row = rows[i], tau = t.tensions[i];
    if (typeof tau !== "number") continue;
    const frac = Math.min(1, Math.abs(tau) / max);
    row.dataset.tension = String(tau);
    row.dataset.slack = String(!!slack[i]);
    row.dataset.negative = String(tau < 0);
    row.dataset.level = tau > max ? "over" : tau >= 0.9 * max ? "near" : "ok";
    row.querySelector(".fill").style.width = `${(frac * 100).toFixed(3)}%`;
    row.querySelector(".value").textContent = `${tau.toFixed(2)} N`;
    row.querySelector(".tag").textContent = slack[i] ? "SLACK" : tau < 0 ? "NEGATIVE" : "";
    const y = t.displacements ? t.displacements[i] : NaN;
    const cc = t.counts_cmd ? t.counts_cmd[i] : "-", ca = t.counts_actual ? t.counts_actual[i] : "-";
    const mt = t.measured && t.measured.tensions ? t.measured.tensions[i] : NaN;
    row.querySelector(".detail").textContent = `y ${fmt(y * 1e3, 3)} mm  counts cmd ${cc} act ${ca}  measured ${fmt(mt, 2)} N`;
  }
  $("resolver").textContent = S.config ? `resolver: ${S.config.controller.resolver}` : "";
  drawShape(t);
  drawFeasible(t);
  const qd = t.q_des, q = t.q, qm = t.measured && t.measured.q;
  $("qtext").textContent = `q_des ${qs(qd)}   q ${qs(q)}${t.clipped ? " (clipped)" : ""}   measured ${qs(qm)}`;
}

function fmt(x, d) { return typeof x === "number" && Number.isFinite(x) ? x.toFixed(d) : "-"; }
function qs(q) {
  if (!q) return "-";
  const k = Array.isArray(q.kappa) ? `[${fmt(q.kappa[0], 1)}, ${fmt(q.kappa[1], 1)}]` : fmt(q.kappa, 1);
  return `kappa ${k} 1/m, eps ${fmt(q.eps, 4)}`;
}
function kvec(q) { if (!q) return null; return Array.isArray(q.kappa) ? q.kappa : [q.kappa, 0]; }

// A constant-curvature arc of length lb (1 - eps) bending towards -kappa (SPEC section 2:
// a tensioned tendon at d < 0 gives kappa > 0 and the section bends towards it).
function arcPoints(k, eps, L, axis) {
  const s = L * (1 - (eps || 0)), pts = [];
  const kk = Math.abs(k) < 1e-9 ? 1e-9 : k;
  for (let i = 0; i <= 40; i++) {
    const u = (s * i) / 40;
    pts.push([-(1 - Math.cos(kk * u)) / kk * axis, Math.sin(kk * u) / kk]);
  }
  return pts;
}

function drawShape(t) {
  const L = S.config ? S.config.manipulator.bending_length : 0.05;
  const views = spatial() ? [["x", 0], ["y", 1]] : [["d", 0]];
  // Fixed scale (the section's length fills 55 % of the height) so shapes compare at a glance;
  // the base sits low but leaves room for arcs that curl past 180 degrees.
  const W = 420, H = 250, scale = (0.55 * H) / L;
  let svg = `<svg viewBox="0 0 ${W} ${H}" xmlns="http://www.w3.org/2000/svg">`;
  views.forEach(([label, c], vi) => {
    const cx = (W / views.length) * (vi + 0.5), base = H - 75;
    svg += `<rect x="${cx - 6}" y="${base}" width="12" height="22" fill="#cfd5dc"/>`;
    svg += `<line x1="${cx - 60}" y1="${base}" x2="${cx + 60}" y2="${base}" stroke="#999"/>`;
    svg += `<text x="${cx - 60}" y="${H - 2}" font-size="11" fill="#666">${views.length > 1 ? label + "-z projection" : "bend plane"}, ${(L * 1e3).toFixed(0)} mm section</text>`;
    const draw = (q, dash, color) => {
      const k = kvec(q);
      if (!k) return;
      const pts = arcPoints(k[c], q.eps, L, 1);
      const d = pts.map(([x, y], i) => `${i ? "L" : "M"}${(cx + x * scale).toFixed(1)},${(base - y * scale).toFixed(1)}`).join(" ");
      svg += `<path d="${d}" fill="none" stroke="${color}" stroke-width="${dash ? 2 : 4}" ${dash ? 'stroke-dasharray="6 4"' : ""} stroke-linecap="round"/>`;
    };
    draw(t.q, false, "#2f7dd1");
    if (t.measured) draw(t.measured.q, true, "#c62828");
  });
  svg += `</svg>`;
  $("shape").innerHTML = svg;
}

function drawFeasible(t) {
  const el = $("feasible"), f = S.feas;
  const W = 420, H = 260, ml = 44, mb = 28, mt = 10, mr = 10;
  const m = maxCurvature();
  let ks = [], lo = [], hi = [];
  if (f && Array.isArray(f.kappa)) { ks = f.kappa; lo = f.eps_min; hi = f.eps_max || []; }
  else if (f && Array.isArray(f.directions)) {
    // Spatial: the region along the commanded direction.
    const k = kvec(t.q_des) || [1, 0];
    const ang = Math.atan2(k[1], k[0]);
    let best = f.directions[0];
    for (const d of f.directions) if (Math.abs(angDiff(d.angle, ang)) < Math.abs(angDiff(best.angle, ang))) best = d;
    ks = best.kappa; lo = best.eps_min; hi = best.eps_max || [];
  }
  const finite = (a) => a.filter((x) => typeof x === "number" && Number.isFinite(x));
  const epsTop = Math.max(0.05, ...finite(lo).map((x) => x * 1.6), currentEpsSafe() * 1.4, ((t.q_des && t.q_des.eps) || 0) * 1.2);
  const kmin = spatial() ? 0 : -m, kmax = m;
  const X = (k) => ml + ((k - kmin) / (kmax - kmin)) * (W - ml - mr);
  const Y = (e) => H - mb - (Math.min(e, epsTop) / epsTop) * (H - mb - mt);
  let s = "";
  if (ks.length) {
    const top = ks.map((k, i) => [X(k), Y(typeof hi[i] === "number" ? hi[i] : epsTop)]);
    const bot = ks.map((k, i) => [X(k), Y(typeof lo[i] === "number" ? lo[i] : epsTop)]).reverse();
    s += `<path d="M${top.concat(bot).map((p) => p.map((v) => v.toFixed(1)).join(",")).join(" L")} Z" fill="#dfe6ee" stroke="#9aa3ae"/>`;
  }
  s += `<line x1="${ml}" y1="${H - mb}" x2="${W - mr}" y2="${H - mb}" stroke="#555"/><line x1="${ml}" y1="${mt}" x2="${ml}" y2="${H - mb}" stroke="#555"/>`;
  for (const k of [kmin, (kmin + kmax) / 2, kmax]) s += `<text x="${X(k) - 10}" y="${H - 10}" font-size="10">${k.toFixed(0)}</text>`;
  s += `<text x="${W / 2 - 40}" y="${H - 1}" font-size="11">${spatial() ? "|kappa| along command" : "kappa"} [1/m]</text>`;
  for (const e of [0, epsTop / 2, epsTop]) s += `<text x="2" y="${Y(e) + 3}" font-size="10">${e.toFixed(3)}</text>`;
  const pt = (q) => { const k = kvec(q); if (!k) return null; return [X(spatial() ? Math.hypot(k[0], k[1]) : k[0]), Y(q.eps)]; };
  const a = pt(t.q_des), b = pt(t.q), c = pt(t.measured && t.measured.q);
  if (a) s += `<circle cx="${a[0]}" cy="${a[1]}" r="6" fill="none" stroke="#111" stroke-width="2"/>`;
  if (b) s += `<circle cx="${b[0]}" cy="${b[1]}" r="4" fill="#2f7dd1"/>`;
  if (c) s += `<path d="M${c[0] - 5},${c[1] - 5} L${c[0] + 5},${c[1] + 5} M${c[0] - 5},${c[1] + 5} L${c[0] + 5},${c[1] - 5}" stroke="#c62828" stroke-width="2"/>`;
  el.innerHTML = s;
}
function angDiff(a, b) { let d = a - b; while (d > Math.PI) d -= 2 * Math.PI; while (d < -Math.PI) d += 2 * Math.PI; return d; }
function currentEpsSafe() { const e = currentEps(); return Number.isFinite(e) ? e : 0; }

function frame() {
  const now = performance.now();
  pollGamepad(Math.min(0.1, (now - (frame.last || now)) / 1000));
  frame.last = now;
  if (S.dirty) {
    S.dirty = false;
    const t0 = performance.now();
    render();
    const dt = performance.now() - t0;
    S.frames.push(dt);
    if (S.frames.length > 600) S.frames.shift();
    if (S.frames.length % 30 === 0) {
      const f = [...S.frames].sort((x, y) => x - y);
      const p = (q) => f[Math.min(f.length - 1, Math.floor(q * f.length))];
      window.__frameStats = { n: f.length, p50_ms: p(0.5), p99_ms: p(0.99), max_ms: f[f.length - 1] };
      $("frame-stats").textContent = `${p(0.5).toFixed(2)} ms p50, ${p(0.99).toFixed(2)} ms p99 per telemetry frame`;
    }
  }
  requestAnimationFrame(frame);
}

// ---------- configuration form ----------
function buildConfigForm() {
  const form = $("config-form"), c = S.config;
  form.innerHTML = "";
  const field = (path, value, parent) => {
    const d = document.createElement("div");
    d.className = "field";
    d.dataset.path = path;
    const l = document.createElement("label");
    l.textContent = path.split(".").slice(-1)[0];
    l.title = path;
    const i = document.createElement("input");
    i.name = path;
    i.value = Array.isArray(value) ? JSON.stringify(value) : String(value);
    i.dataset.kind = Array.isArray(value) ? "json" : typeof value;
    d.append(l, i);
    parent.append(d);
  };
  const section = (name, obj, prefix) => {
    const fs = document.createElement("fieldset");
    const lg = document.createElement("legend");
    lg.textContent = prefix;
    fs.append(lg);
    for (const [k, v] of Object.entries(obj)) {
      if (k === "tendons") continue;
      if (v !== null && typeof v === "object" && !Array.isArray(v)) continue;
      field(`${prefix}.${k}`, v, fs);
    }
    form.append(fs);
  };
  for (const [name, obj] of Object.entries(c)) section(name, obj, name);
  c.manipulator.tendons.forEach((t, i) => section(`tendon ${i}`, t, `manipulator.tendons[${i}]`));
}

function readConfigForm() {
  const c = JSON.parse(JSON.stringify(S.config));
  for (const input of $("config-form").querySelectorAll("input")) {
    const path = input.name;
    const m = path.match(/^manipulator\.tendons\[(\d+)\]\.(\w+)$/);
    let target, key;
    if (m) { target = c.manipulator.tendons[Number(m[1])]; key = m[2]; }
    else { const [sec, k] = path.split("."); target = c[sec]; key = k; }
    const raw = input.value.trim();
    let v;
    if (input.dataset.kind === "number") v = raw === "" ? raw : Number(raw);
    else if (input.dataset.kind === "json") { try { v = JSON.parse(raw); } catch (e) { v = raw; } }
    else if (input.dataset.kind === "boolean") v = raw === "true";
    else v = raw;
    if (input.dataset.kind === "number" && !Number.isFinite(v)) v = raw; // let the server name it
    target[key] = v;
  }
  return c;
}

async function saveConfig() {
  for (const e of $("config-form").querySelectorAll(".error")) e.remove();
  for (const e of $("config-form").querySelectorAll(".invalid")) e.classList.remove("invalid");
  const body = JSON.stringify(readConfigForm());
  const r = await fetch("/api/config", { method: "PUT", headers: { "content-type": "application/json", authorization: `Bearer ${$("token").value}` }, body });
  const msg = $("config-msg");
  if (r.ok) { msg.textContent = "Saved: applied at the next cycle boundary."; await loadDesign(); return; }
  let j = {};
  try { j = await r.json(); } catch (e) { /* empty */ }
  if (r.status === 401) msg.textContent = "Not saved: the operator token is required (enter it above).";
  else if (r.status === 409) msg.textContent = `Not saved: ${j.message || j.error || "cannot apply while the drives are enabled"}`;
  else msg.textContent = `Not saved: ${j.error || r.status}`;
  for (const is of j.issues || []) {
    let el = $("config-form").querySelector(`.field[data-path="${CSS.escape(is.path)}"]`);
    if (!el) el = $("config-form").querySelector(`.field[data-path^="${CSS.escape(is.path)}"]`);
    const err = document.createElement("div");
    err.className = "error";
    err.textContent = is.message;
    if (el) { el.classList.add("invalid"); el.append(err); } else { err.textContent = `${is.path}: ${is.message}`; $("config-form").prepend(err); }
  }
}
$("config-save").addEventListener("click", (e) => { e.preventDefault(); saveConfig(); });
$("config-reload").addEventListener("click", (e) => { e.preventDefault(); loadDesign(); });

loadDesign().finally(connect);
requestAnimationFrame(frame);
