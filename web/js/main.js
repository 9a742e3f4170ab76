// tendon-teleop console: live telemetry for everyone, commands for the one operator.
// No framework, no build step, no network beyond this server.
//
// This module wires the others together; start() is the only code that touches the page
// at load. The JSON fields read from the server are named in fields.js alone.

import * as F from "./fields.js";
import { $ } from "./dom.js";
import {
  state, setHello, setConfig, setFeasibility, setTelemetry, markDirty, takeDirty, recordFrame,
  isSpatial, maxCurvature, tendonNames, tensionCeiling, setConfigNote,
} from "./state.js";
import { createConnection } from "./connection.js";
import { createControls } from "./controls.js";
import { buildBars, renderBars } from "./tensions.js";
import { drawShape } from "./shape.js";
import { drawFeasible } from "./feasible.js";
import { buildConfigForm, saveConfig } from "./config-form.js";
import { setConn, renderStatus, renderNotices } from "./status.js";

/** GET /api/config and /api/feasibility, and rebuild what depends on the design. */
async function loadDesign(controls) {
  try {
    const [c, f] = await Promise.all([fetch("/api/config"), fetch("/api/feasibility")]);
    if (c.ok) {
      setConfig(await c.json());
      buildBars(tendonNames());
      buildConfigForm(state.config);
    }
    if (f.ok) setFeasibility(await f.json());
    controls.designChanged();
    markDirty();
  } catch (e) {
    /* the server may be restarting; reconnect retries */
  }
}

function render(controls) {
  const t = state.telemetry;
  if (!t) return;
  renderStatus(t);
  renderBars(t, state.config, tensionCeiling());
  // A design of several sections sends q section by section (read as null here): this
  // console's shape, feasible region and curvature controls draw and command one section,
  // so they give way to a note saying so; the tensions stay live, STOP stays.
  const one = F.telemetry.q(t) !== null;
  for (const id of ["shape-panel", "feasible-panel", "control-panel"]) {
    if ($(id).hidden === one) $(id).hidden = !one;
  }
  if ($("design-note").hidden !== one) $("design-note").hidden = one;
  if (!one) return;
  drawShape(t, state.config, isSpatial());
  drawFeasible($("feasible"), t, state.feas, { maxCurvature: maxCurvature(), spatial: isSpatial(), eps: controls.currentEps() });
}

export function start() {
  window.__console = state; // for tests and for the curious
  let controls = null;
  const reload = () => loadDesign(controls);
  const conn = createConnection({
    conn: setConn,
    beforeReconnect: reload,
    hello(m) {
      setHello(m);
      controls.role(F.hello.role(m) || "observer");
      const tendons = F.hello.tendons(m);
      if (!state.config || (tendons.length && F.config.tendons(state.config).length !== tendons.length)) reload();
    },
    telemetry: (m) => setTelemetry(m, performance.now(), Date.now()),
    granted: () => controls.granted(),
    refused: () => controls.refused(),
    leaseLost: (msg) => controls.leaseLost(msg),
    stopped: () => controls.stopped(),
    serverError: (code, msg) => controls.serverError(code, msg),
    closed: () => controls.role("observer"),
  });
  controls = createControls(conn);

  $("config-save").addEventListener("click", (e) => {
    e.preventDefault();
    saveConfig(state.config, $("token").value || state.token, reload, setConfigNote);
  });
  $("config-reload").addEventListener("click", (e) => {
    e.preventDefault();
    reload();
  });

  let last = 0;
  const frame = () => {
    const now = performance.now();
    controls.pollGamepad(Math.min(0.1, (now - (last || now)) / 1000));
    last = now;
    renderNotices(now);
    if (takeDirty()) {
      const t0 = performance.now();
      render(controls);
      const stats = recordFrame(performance.now() - t0);
      if (stats) {
        window.__frameStats = stats;
        $("frame-stats").textContent = `${stats.p50_ms.toFixed(2)} ms p50, ${stats.p99_ms.toFixed(2)} ms p99 per telemetry frame`;
      }
    }
    requestAnimationFrame(frame);
  };

  reload().finally(conn.connect);
  requestAnimationFrame(frame);
}

start();
