// tendon-teleop console: live telemetry for everyone, commands for the one operator.
// No framework, no build step, no network beyond this server.
//
// This module wires the others together; start() is the only code that touches the page
// at load. The JSON fields read from the server are named in fields.js alone.

import * as F from "./fields.js";
import { $ } from "./dom.js";
import {
  state, setHello, setConfig, setConfigKeys, setFeasibility, setTelemetry, markDirty, takeDirty, recordFrame,
  isSpatial, maxCurvature, tendonNames, tensionCeiling, setConfigNote,
} from "./state.js";
import { createConnection } from "./connection.js";
import { createControls } from "./controls.js";
import { buildBars, renderBars } from "./tensions.js";
import { drawShape } from "./shape.js";
import { drawFeasible, buildSectionRegions, drawSectionRegions } from "./feasible.js";
import { designSections, sectionColour } from "./sections.js";
import { drawBackbone } from "./backbone.js";
import { buildConfigForm, saveConfig } from "./config-form.js";
import { setConn, renderStatus, renderNotices } from "./status.js";
import { createRecording, renderRecording } from "./recording.js";
import { createFeedbackSwitch, renderFeedback, renderPlant } from "./plant.js";

/** The design's sections (sections.js) when it has several, else null; set with the configuration. */
let design = null;

/** The one-section instruments, or those of a design of several sections. */
function showPanels(multi) {
  const main = document.querySelector("main");
  if (main.classList.contains("multi") !== multi) main.classList.toggle("multi", multi);
  for (const [id, show] of [["shape-panel", !multi], ["feasible-panel", !multi], ["backbone-panel", multi], ["regions-panel", multi]]) {
    if ($(id).hidden === show) $(id).hidden = !show;
  }
}

/** GET /api/config, /api/config/keys and /api/feasibility, and rebuild what depends on the design. */
async function loadDesign(controls) {
  try {
    const [c, f, k] = await Promise.all([fetch("/api/config"), fetch("/api/feasibility"), fetch("/api/config/keys")]);
    if (k.ok) setConfigKeys(await k.json());
    if (c.ok) {
      setConfig(await c.json());
      design = designSections(state.config);
      // Several sections: the bars grouped by the section where each tendon ends.
      const groups = design && design.map((s, j) => ({ name: s.name, colour: sectionColour(j), tendons: s.tendons }));
      buildBars(tendonNames(), groups);
      buildSectionRegions(design || []);
      buildConfigForm(state.config, state.configKeys);
      showPanels(!!design);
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
  controls.renderTip(t);
  renderBars(t, state.config, tensionCeiling());
  // A design of several sections sends q section by section: its backbone and a region per
  // section instead of the one-section shape and region.
  const multi = F.telemetrySections.q(t) !== null;
  showPanels(multi);
  // The plant's error, the sensor and the correction, section by section (one on a one-section design).
  renderPlant(t, multi ? (design || []).map((s) => s.name) : ["section"]);
  if (multi) {
    if (!design) return; // the configuration is not loaded yet: nothing to draw it with
    drawBackbone(t, state.config, design);
    drawSectionRegions(t, state.feas, design, { spatial: isSpatial(), eps: controls.sectionEps });
    return;
  }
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
    handedOver: () => controls.role("observer"),
    stopped: () => controls.stopped(),
    serverError: (code, msg) => controls.serverError(code, msg),
    closed: () => controls.role("observer"),
  });
  controls = createControls(conn);
  createRecording();
  createFeedbackSwitch();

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
    renderRecording(now);
    renderFeedback(now);
    controls.tipFrame(now);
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
