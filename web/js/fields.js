// The one place that names the JSON fields the dashboard reads from the server.
//
// Every accessor below declares the field path it reads, so READS lists, per message type,
// every path the dashboard reads: "a.b" is field b of object a, "a[].b" is field b of each
// element of array a. The other modules read server JSON only through these accessors.
// tests/browser/messages.test.mjs loads this file and checks each path against real
// messages from the server (src/server/ws/, rest.rs, src/control/telemetry.rs).
//
// This module is a leaf: no imports, no DOM, nothing but the declarations and small
// pure functions, so Node can load it as well as the browser.

/** Message type -> the field paths the dashboard reads from it. */
export const READS = {};

/** What each message type of READS is (for the drift check's report). */
export const SOURCES = {
  hello: "WebSocket hello",
  auth: "WebSocket auth reply",
  lease_lost: "WebSocket lease_lost",
  error: "WebSocket error",
  stopped: "WebSocket stopped (the answer to a stop with the token from a non-operator)",
  telemetry: "WebSocket telemetry (and GET /api/state, the same object)",
  config: "GET /api/config",
  config_keys: "GET /api/config/keys (every configuration key: unit, values, default)",
  feasibility: "GET /api/feasibility, both kinds of design",
  feasibility_planar: "GET /api/feasibility of a planar design",
  feasibility_spatial: "GET /api/feasibility of a spatial design",
  http_error: "an HTTP error body (401, 409, 422 of PUT /api/config; 400, 401, 409, 422 of POST /api/recording)",
  config_error: "the 422 body of PUT /api/config with an invalid configuration",
  config_saved: "the 200 body of PUT /api/config (the configuration in force, and whether it was written to the file)",
  telemetry_sections: "WebSocket telemetry (and GET /api/state) of a design of several sections",
  config_sections: "GET /api/config of a design of several sections",
  feasibility_sections: "GET /api/feasibility of a design of several sections, both kinds",
  feasibility_sections_planar: "GET /api/feasibility of a planar design of several sections",
  feasibility_sections_spatial: "GET /api/feasibility of a spatial design of several sections",
  recording: "GET /api/recording and the answer of POST /api/recording (Bearer), off and recording",
  workspace: "GET /api/workspace (sampled reachable tip positions), every kind of design",
};

/**
 * Paths of READS the server may leave out (its optional keys, skipped when unset): the
 * drift check requires each to be seen at least once, not in every message.
 */
export const OPTIONAL = {};

function declare(type, path, optional = false) {
  if (!SOURCES[type]) throw new Error(`fields.js: unknown message type ${type}`);
  const list = (READS[type] ||= []);
  if (!list.includes(path)) list.push(path);
  if (optional) {
    const opt = (OPTIONAL[type] ||= []);
    if (!opt.includes(path)) opt.push(path);
  }
}

/** telemetry.command_error as `{seq, message}`, or null. */
function commandErrorField() {
  const f = field("telemetry", "command_error");
  return (t) => {
    const v = f(t);
    return v && typeof v === "object" ? { seq: v.seq, message: v.message } : null;
  };
}

/** The value at a dotted path (no "[]"), or undefined. */
function at(obj, path) {
  let v = obj;
  for (const k of path.split(".")) {
    if (v === null || typeof v !== "object") return undefined;
    v = v[k];
  }
  return v;
}

/** An accessor of one field of a message. */
function field(type, path) {
  declare(type, path);
  return (msg) => at(msg, path);
}

/** `v` if it is an array, else []. */
const asArray = (v) => (Array.isArray(v) ? v : []);

/** An accessor of an array field of a message: the array, or [] when absent. */
function list(type, path) {
  declare(type, path);
  return (msg) => asArray(at(msg, path));
}

/** An accessor of field `sub` of one element of the array at `arrayPath`; `optional`: see OPTIONAL. */
function item(type, arrayPath, sub, optional = false) {
  declare(type, `${arrayPath}[].${sub}`, optional);
  return (el) => at(el, sub);
}

/** As item, for an array field of each element: the array, or [] when absent. */
function itemList(type, arrayPath, sub) {
  declare(type, `${arrayPath}[].${sub}`);
  return (el) => asArray(at(el, sub));
}

/**
 * An accessor of a configuration q, `{"kappa": k, "eps": e}` (k a number on planar designs,
 * [kx, ky] on spatial ones): `{kappa: [kx, ky], eps, spatial}`, or null when absent.
 */
function qField(type, path) {
  declare(type, `${path}.kappa`);
  declare(type, `${path}.eps`);
  return (msg) => readQ(at(msg, path));
}

/** A q element `{"kappa": k, "eps": e}` as qField reads it, or null. */
function readQ(q) {
  if (!q || typeof q !== "object" || q.kappa === undefined || q.kappa === null) return null;
  const k = q.kappa;
  const spatial = Array.isArray(k);
  return { kappa: spatial ? [k[0], k[1]] : [k, 0], eps: q.eps, spatial };
}

/**
 * An accessor of a configuration q of a design of several sections,
 * `{"sections": [{"kappa": k, "eps": e}, ...]}` (base first): an array of what qField
 * gives, one per section, or null when absent (or in the one-section form).
 */
function sectionsQField(type, path) {
  declare(type, `${path}.sections[].kappa`);
  declare(type, `${path}.sections[].eps`);
  return (msg) => {
    const v = at(msg, path);
    return v && Array.isArray(v.sections) ? readQs(v) : null;
  };
}

/**
 * A q in either form, `{"kappa": k, "eps": e}` or `{"sections": [...]}`, as an array of what
 * readQ gives (one element per section, base first), or null when absent or malformed.
 */
export function readQs(v) {
  if (!v || typeof v !== "object") return null;
  if (Array.isArray(v.sections)) {
    const qs = v.sections.map(readQ);
    return qs.length && qs.every((q) => q !== null) ? qs : null;
  }
  const q = readQ(v);
  return q ? [q] : null;
}

/**
 * An accessor of a q that may be null (telemetry's q_correction, sensor.q), in either form:
 * readQs of it. Only the key is declared: its fields cannot be checked while it is null.
 */
function qsField(type, path) {
  declare(type, path);
  return (msg) => readQs(at(msg, path));
}

/** `[x, y, z]` of three finite numbers (a tip position [m]), else null. */
export function readVec3(v) {
  return Array.isArray(v) && v.length === 3 && v.every((x) => typeof x === "number" && Number.isFinite(x)) ? [v[0], v[1], v[2]] : null;
}

/** An accessor of a tip position `[x, y, z]` [m] (readVec3: null when absent, null or malformed). */
function vec3Field(type, path) {
  declare(type, path);
  return (msg) => readVec3(at(msg, path));
}

/** The `type` of a WebSocket message (declared for each type the dashboard handles). */
export const WS_TYPES = ["hello", "auth", "lease_lost", "error", "stopped", "telemetry"];
for (const t of WS_TYPES) declare(t, "type");
export const messageType = (m) => (m && typeof m === "object" ? m.type : undefined);

export const hello = {
  role: field("hello", "role"),
  tendons: list("hello", "tendons"),
  telemetryHz: field("hello", "telemetry_hz"),
};

export const auth = {
  ok: field("auth", "ok"),
  role: field("auth", "role"),
};

/** `by`: how the stop was authorised ("token"). */
export const stopped = { by: field("stopped", "by") };
export const leaseLost = { message: field("lease_lost", "message") };

export const wsError = {
  code: field("error", "code"),
  message: field("error", "message"),
};

export const telemetry = {
  state: field("telemetry", "state"),
  lease: field("telemetry", "lease"),
  qDes: qField("telemetry", "q_des"),
  q: qField("telemetry", "q"),
  clipped: field("telemetry", "clipped"),
  tensions: list("telemetry", "tensions"),
  displacements: list("telemetry", "displacements"),
  countsCmd: list("telemetry", "counts_cmd"),
  countsActual: list("telemetry", "counts_actual"),
  measuredQ: qField("telemetry", "measured.q"),
  measuredTensions: list("telemetry", "measured.tensions"),
  measuredSlack: list("telemetry", "measured.slack"),
  faults: list("telemetry", "faults"),
  fault: {
    name: item("telemetry", "faults", "name"),
    node: item("telemetry", "faults", "node"),
  },
  loopRateHz: field("telemetry", "loop.rate_hz"),
  loopJitterP99Us: field("telemetry", "loop.jitter_p99_us"),
  loopOverruns: field("telemetry", "loop.overruns"),
  // `{seq, message}` while the latest command could not be taken, else null. No command a
  // client can send produces one (the parser's bounds and the filter keep every command
  // resolvable; it is the loop's defence against the model failing), so the drift check
  // sees the key only; its two fields are the server's CommandErrorJson, checked in
  // tests/control/faults.rs.
  commandError: commandErrorField(),
  /** The server's MCAP recording: "off", "starting", "recording", "stopping" or "failed". */
  recordingState: field("telemetry", "recording.state"),
  /** Bytes written so far. */
  recordingBytes: field("telemetry", "recording.bytes"),
  /** Seconds since the recording started. */
  recordingSeconds: field("telemetry", "recording.seconds"),
  /** Records the controller could not hand to the recorder. */
  recordingDropped: field("telemetry", "recording.dropped"),
  /** The cycle counter: which telemetry a drawing was made from (test hook). */
  seq: field("telemetry", "seq"),
  /** The outer loop on the shape sensor: "off" or "integral". */
  feedback: field("telemetry", "feedback"),
  /** The feedback's correction of q (readQs: one per section), null while feedback is off. */
  qCorrection: qsField("telemetry", "q_correction"),
  /** The shape sensor: "none" (never heard), "live" or "silent" (the correction holds). */
  sensorState: field("telemetry", "sensor.state"),
  /** Where its last accepted sample came from: "simulated", "websocket" or null. */
  sensorSource: field("telemetry", "sensor.source"),
  /** Its last accepted sample's q (readQs), null before any. */
  sensorQ: qsField("telemetry", "sensor.q"),
  /** Samples the gate accepted and rejected. */
  sensorAccepted: field("telemetry", "sensor.accepted"),
  sensorRejected: field("telemetry", "sensor.rejected"),
  /** The correction sits at controller.feedback_limit in some component (true/false). */
  sensorAtLimit: field("telemetry", "sensor.at_limit"),
  /** The tracker session's address while one is authenticated, else null. */
  sensorAddress: field("telemetry", "sensor.address"),
  // Task space. The tips are the base frame's [x, y, z] [m] (z along the straight
  // manipulator), each the forward kinematics of a q.
  /** The tip of q (the commanded configuration). */
  tip: vec3Field("telemetry", "tip"),
  /** The task-space target being followed, null when not in task space. */
  tipTarget: vec3Field("telemetry", "tip_target"),
  /** The tip of measured.q: where the catheter's tip truly is. */
  tipMeasured: vec3Field("telemetry", "tip_measured"),
  /** The operator's clutch: "engaged" or "out" (tip deltas move nothing). */
  clutch: field("telemetry", "clutch"),
  /** Tip deltas clipped to controller.max_tip_step so far. */
  tipClipped: field("telemetry", "tip_clipped"),
  /** Why q differs from q_des: the filter's reasons and "tip_unreachable". */
  clip: list("telemetry", "clip"),
};

/** GET /api/workspace: sampled reachable tip positions [m], base frame (readVec3 each). */
export const workspace = {
  points: list("workspace", "points"),
  spatial: field("workspace", "spatial"),
  sections: field("workspace", "sections"),
};

/** GET /api/recording and POST /api/recording's answer (the same object). */
export const recording = {
  state: field("recording", "state"),
  /** The file being (or last) written; null before any recording. */
  path: field("recording", "path"),
  messages: field("recording", "messages"),
  dropped: field("recording", "dropped"),
  bytes: field("recording", "bytes"),
  seconds: field("recording", "seconds"),
  /** Why the last recording stopped early; null when it did not. */
  error: field("recording", "error"),
};

export const config = {
  tendons: list("config", "manipulator.tendons"),
  tendon: {
    name: item("config", "manipulator.tendons", "name"),
    /** A number (planar: the offset d) or [x, y] (spatial). */
    position: item("config", "manipulator.tendons", "position"),
  },
  bendingLength: field("config", "manipulator.bending_length"),
  maxCurvature: field("config", "controller.max_curvature"),
  maxTension: field("config", "controller.max_tension"),
  resolver: field("config", "controller.resolver"),
  ros2Enabled: field("config", "ros2.enabled"),
  ros2Commands: field("config", "ros2.commands"),
  /** A number, or "auto" = eps_min(max_curvature), eq. (36). */
  axialStrain: field("config", "controller.axial_strain"),
  /** The outer loop: "off" or "integral". */
  feedback: field("config", "controller.feedback"),
  /** Task space: the factor on a tip_delta [-], and the largest scaled tip_delta [m]. */
  motionScale: field("config", "controller.motion_scale"),
  maxTipStep: field("config", "controller.max_tip_step"),
};

/** GET /api/config/keys: every configuration key (`manipulator.tendons[].stiffness` for each tendon). */
export const configKeys = {
  keys: list("config_keys", "keys"),
  key: {
    path: item("config_keys", "keys", "path"),
    unit: item("config_keys", "keys", "unit"),
    /** The bounds of a number key ("float", "int"), null on the others. */
    min: item("config_keys", "keys", "min"),
    max: item("config_keys", "keys", "max"),
    /** True when max is excluded. */
    maxExcluded: item("config_keys", "keys", "max_excluded"),
    /** The word a number key also takes ("auto", "none"), else null. */
    word: item("config_keys", "keys", "word"),
    values: item("config_keys", "keys", "values"),
    doc: item("config_keys", "keys", "doc"),
  },
};

/** Set controller.feedback = `mode` in the configuration document `doc` (GET /api/config), in place. */
export function setFeedback(doc, mode) {
  if (doc && doc.controller && typeof doc.controller === "object") doc.controller.feedback = mode;
}

/**
 * Telemetry of a design of several sections: q_des, q and measured.q section by section
 * (the other fields are the one-section form's, read through `telemetry`).
 */
export const telemetrySections = {
  qDes: sectionsQField("telemetry_sections", "q_des"),
  q: sectionsQField("telemetry_sections", "q"),
  measuredQ: sectionsQField("telemetry_sections", "measured.q"),
};

/** GET /api/config of a design of several sections: the sections, and where each tendon ends. */
export const configSections = {
  sections: list("config_sections", "manipulator.sections"),
  section: {
    /** Absent: the server's default name ("section j"). */
    name: item("config_sections", "manipulator.sections", "name", true),
    bendingLength: item("config_sections", "manipulator.sections", "bending_length"),
    /** Absent: controller.max_curvature. */
    maxCurvature: item("config_sections", "manipulator.sections", "max_curvature", true),
  },
  /** The 1-based section where a tendon ends; absent: the last. */
  tendonSection: item("config_sections", "manipulator.tendons", "section", true),
  // Read with `config` accessors too (tendons, names, positions, max_curvature): declared here
  // as well so that the drift check sees them in this form of the document.
  tendons: list("config_sections", "manipulator.tendons"),
  tendonName: item("config_sections", "manipulator.tendons", "name"),
  tendonPosition: item("config_sections", "manipulator.tendons", "position"),
  maxCurvature: field("config_sections", "controller.max_curvature"),
  motionScale: field("config_sections", "controller.motion_scale"),
  maxTipStep: field("config_sections", "controller.max_tip_step"),
};

/**
 * GET /api/feasibility of a design of several sections: `{spatial, sections: [R_1, ...]}`,
 * each R_j of the one-section response's shape: section j alone, the sections beyond it
 * straight. `region` reads one R_j the way feasible.js reads a one-section response.
 */
export const feasibilitySections = {
  spatial: field("feasibility_sections", "spatial"),
  sections: list("feasibility_sections", "sections"),
  region: {
    kappa: itemList("feasibility_sections", "sections", "kappa"),
    defaultEps: item("feasibility_sections", "sections", "default_eps"),
    epsMin: itemList("feasibility_sections_planar", "sections", "eps_min"),
    epsMax: itemList("feasibility_sections_planar", "sections", "eps_max"),
    directions: itemList("feasibility_sections_spatial", "sections", "directions"),
    direction: {
      angleDeg: item("feasibility_sections_spatial", "sections[].directions", "angle_deg"),
      epsMin: itemList("feasibility_sections_spatial", "sections[].directions", "eps_min"),
      epsMax: itemList("feasibility_sections_spatial", "sections[].directions", "eps_max"),
    },
  },
};

export const feasibility = {
  spatial: field("feasibility", "spatial"),
  /** Planar: the sampled curvatures; spatial: the sampled magnitudes along each direction. */
  kappa: list("feasibility", "kappa"),
  /** The model's strain when a command gives none (eq. 36 when axial_strain is "auto"). */
  defaultEps: field("feasibility", "default_eps"),
};

export const feasibilityPlanar = {
  epsMin: list("feasibility_planar", "eps_min"),
  epsMax: list("feasibility_planar", "eps_max"),
};

export const feasibilitySpatial = {
  directions: list("feasibility_spatial", "directions"),
  direction: {
    angleDeg: item("feasibility_spatial", "directions", "angle_deg"),
    epsMin: itemList("feasibility_spatial", "directions", "eps_min"),
    epsMax: itemList("feasibility_spatial", "directions", "eps_max"),
  },
};

export const httpError = {
  error: field("http_error", "error"),
};

export const configSaved = {
  /** True when the change is in the server's configuration file (it survives a restart). */
  persisted: field("config_saved", "persisted"),
  /** Where it was written, or why not, for a person. */
  note: field("config_saved", "note"),
};

export const configError = {
  issues: list("config_error", "issues"),
  issue: {
    path: item("config_error", "issues", "path"),
    message: item("config_error", "issues", "message"),
  },
};

/**
 * Whether `path` (as in READS) exists in `msg`: every object on the way has the key (its
 * value may be null). For "a[].b", a must be an array and every element must have b; an
 * empty array cannot show its elements' fields, which is reported as "empty".
 * Returns "ok", "missing" (with where) or "empty".
 */
export function checkPath(msg, path) {
  const walk = (v, parts, where) => {
    if (parts.length === 0) return { result: "ok" };
    const [head, ...rest] = parts;
    const each = head.endsWith("[]");
    const key = each ? head.slice(0, -2) : head;
    const here = `${where}${where ? "." : ""}${key}`;
    if (v === null || typeof v !== "object" || Array.isArray(v) || !Object.hasOwn(v, key)) return { result: "missing", where: here };
    const next = v[key];
    if (!each) return walk(next, rest, here);
    if (!Array.isArray(next)) return { result: "missing", where: `${here} (not an array)` };
    if (next.length === 0) return { result: "empty", where: here };
    for (let i = 0; i < next.length; i++) {
      const r = walk(next[i], rest, `${here}[${i}]`);
      if (r.result !== "ok") return r;
    }
    return { result: "ok" };
  };
  return walk(msg, path.split("."), "");
}
