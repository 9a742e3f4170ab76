// What the console says, derived from the state it is about: the operator message from the
// connection, the role, the controller's state and the last server error; the staleness
// note from the time of the last telemetry. Nothing here is set and left behind: every
// frame asks again, so a message goes away with the state it belongs to.
//
// A leaf (no imports, no DOM) so Node can load it as well as the browser.

/** Errors that expire by themselves [ms] (the server's rate limit refills). */
export const ERROR_TTL_MS = { rate_limited: 5000 };

/**
 * The server's own error `code` as the console says it. `action` is what this page last
 * asked for ("auth", "stop" or null): a wrong token at stop is not a failed log-in.
 */
export function errorText(code, message, action) {
  switch (code) {
    case "lease_held":
      return "Another operator holds control: take over?";
    case "bad_token":
      return action === "stop"
        ? "Wrong token: the stop was refused. Enter the token again."
        : "Authentication failed: wrong token. You remain an observer.";
    case "rate_limited": {
      // A token refused unchecked (the address is backed off), or a message flood.
      const wait = /retry in (\d+)/.exec(message || "");
      if (/another client at this address/.test(message || "")) {
        return `Another client at this address sent wrong tokens: the token was not checked. Try again in ${wait ? wait[1] : "a few"} s.`;
      }
      if (action === "auth" || action === "stop") {
        return `Too many wrong tokens from this address: the token was not checked. Try again in ${wait ? wait[1] : "a few"} s.`;
      }
      return "Too many messages: wait a few seconds.";
    }
    case "lease_lost":
      return "You lost control: another operator took over.";
    case "stopped":
      return "Stopped by someone with the token: holding. Move a control to command again.";
    case "sensor_held":
      return "A sensor session is already open: one at a time.";
    case "no_sensor":
      return "No sensor session is open: nothing to drop.";
    case "not_operator":
      return "Only the operator can do that: take control first.";
    default:
      return `Server: ${message || code}`;
  }
}

/**
 * The operator message for `s`:
 * - conn: "connecting", "open" or "closed";
 * - role: "observer" or "operator";
 * - ctl: the controller's state from the latest telemetry (null before any);
 * - error: `{code, message, action}`, the last server error that still applies, or null;
 * - touched: the operator moved a control since taking control (or since stop);
 * - tokenStop: this page's token stop was honoured on this connection.
 * Returns `{id, text}`: id is the error code or a name of the state, for tests and styles.
 */
export function operatorMessage({ conn, role, ctl, error, touched, tokenStop }) {
  if (conn === "closed") return { id: "disconnected", text: "Disconnected: reconnecting. Take control again once connected." };
  if (conn !== "open") return { id: "connecting", text: "Connecting to the server..." };
  if (error) return { id: error.code, text: errorText(error.code, error.message, error.action) };
  if (role === "operator") {
    switch (ctl) {
      case "running":
        return { id: "operator-running", text: "You have control: commanding." };
      case "holding":
        return touched
          ? { id: "operator-holding", text: "You have control: holding." }
          : { id: "operator-holding", text: "You have control: holding. Move a control to command." };
      case "fault":
        return { id: "operator-fault", text: "You have control: fault, holding. Reset the fault to resume." };
      case "stopped":
        return { id: "controller-stopped", text: "The controller has stopped: nothing can be commanded." };
      case "init":
      case "enabling":
        return { id: "operator-starting", text: "You have control: the drives are starting." };
      default:
        return { id: "operator", text: "You have control." };
    }
  }
  if (ctl === "stopped") return { id: "controller-stopped", text: "The controller has stopped." };
  if (tokenStop && ctl === "holding") return { id: "token-stop", text: "Stopped with the token: the controller holds." };
  return { id: "observer", text: "Observing. Enter the token to take control; STOP works for anyone with the token." };
}

/**
 * The notice for telemetry's `command_error` (`{seq, message}` or null): the latest
 * command was not taken and the targets hold. Empty when there is none.
 */
export function commandErrorText(ce) {
  if (!ce) return "";
  const seq = Number.isInteger(ce.seq) && ce.seq > 0 ? ` ${ce.seq}` : "";
  return `Command${seq} not taken: ${ce.message || "the model could not resolve it"}. The tendons hold where they are.`;
}

/** "12:03:41" (local time) of the epoch milliseconds `ms`. */
export function clock(ms) {
  const d = new Date(ms);
  const p = (n) => String(n).padStart(2, "0");
  return `${p(d.getHours())}:${p(d.getMinutes())}:${p(d.getSeconds())}`;
}

/** The staleness note: "no data since 12:03:41 (7 s ago)", or "no data yet". */
export function staleText(lastWallMs, nowWallMs) {
  if (!lastWallMs) return "No data yet.";
  const ago = Math.max(0, Math.round((nowWallMs - lastWallMs) / 1000));
  return `Stale: no data since ${clock(lastWallMs)} (${ago} s ago). The instruments show the last values received.`;
}

/**
 * The header's recording badge for telemetry's `recording` (`{state, bytes, seconds,
 * dropped}`, or null when the server sends none):
 * - stale: the telemetry is stale (a recording it showed may have ended since);
 * - error: why the last recording stopped, from GET /api/recording (null: not known here).
 * Returns `{id, text}`; id "off" (nothing to show), "recording", "failed" or "stale".
 * `bytesText` and `durationText` are format.js's (passed in: this module stays a leaf).
 */
export function recordingBadge(rec, { stale, error, bytesText, durationText }) {
  if (!rec || !rec.state || rec.state === "off") return { id: "off", text: "" };
  if (stale) {
    return { id: "stale", text: rec.state === "recording" ? "REC? no data" : "recording: no data" };
  }
  if (rec.state === "recording") {
    const dropped = Number.isInteger(rec.dropped) && rec.dropped > 0 ? `, ${rec.dropped} dropped` : "";
    return { id: "recording", text: `REC ${bytesText(rec.bytes)} ${durationText(rec.seconds)}${dropped}` };
  }
  if (rec.state === "failed") {
    return { id: "failed", text: error ? `Recording stopped: ${error}` : "Recording stopped on an error" };
  }
  return { id: "other", text: `recording: ${rec.state}` };
}

/**
 * The shape sensor's badge for telemetry's `sensor` (`{state, source}`, or null when the
 * server sends none): "sensor: live (simulated)", "sensor: silent — correction held" (only
 * while feedback is "integral": with it off there is no correction to hold), "sensor: none".
 * `stale`: the telemetry is stale (the sensor's state now is not known).
 * Returns `{id, text}`; id "absent", "stale", "live", "silent", "none" or "other".
 */
export function sensorBadge(sensor, { stale, feedback }) {
  if (!sensor || typeof sensor.state !== "string") return { id: "absent", text: "sensor: not reported" };
  if (stale) return { id: "stale", text: "sensor: ? (no data)" };
  switch (sensor.state) {
    case "live":
      return { id: "live", text: `sensor: live${sensor.source ? ` (${sensor.source})` : ""}` };
    case "silent":
      return { id: "silent", text: feedback === "integral" ? "sensor: silent \u2014 correction held" : "sensor: silent" };
    case "none":
      return { id: "none", text: "sensor: none" };
    default:
      return { id: "other", text: `sensor: ${sensor.state}` };
  }
}

/**
 * What the feedback is doing, from telemetry alone: `mode` ("off", "integral", undefined when
 * the server sends none, null when the telemetry is not live) and the sensor's state.
 * Returns `{id, text}`; nothing here says "on" unless telemetry says "integral".
 */
export function feedbackStatus(mode, sensorState) {
  if (mode === undefined) return { id: "absent", text: "This server does not report a feedback mode." };
  if (mode === null) return { id: "unknown", text: "Feedback: not known (no live telemetry)." };
  if (mode === "off") return { id: "off", text: "Feedback off: the model alone drives the plant (open loop)." };
  if (mode === "integral") {
    if (sensorState === "live") return { id: "integral", text: "Feedback integral: q is corrected from the shape sensor." };
    if (sensorState === "silent") return { id: "integral-silent", text: "Feedback integral, but the sensor is silent: the correction holds." };
    return { id: "integral-no-sensor", text: "Feedback integral, but no sensor sample yet: nothing corrects q." };
  }
  return { id: "other", text: `Feedback: ${mode}.` };
}

/**
 * What the panel says of a start or stop the server took, by the state it answered
 * (`[text, is_bad]`): only what that state makes true.
 */
export function answerNote(action, s, error) {
  if (s === "recording") return ["Started.", false];
  if (s === "starting") return ["Starting: the server is still creating the file (a slow disk).", false];
  if (s === "stopping") return ["Stopping: the server is still writing the file's index (a slow disk).", false];
  if (s === "failed") return [`The recording failed: ${error || "no reason given"}.`, true];
  if (s === "off") return [action === "stop" ? "Stopped: the file is closed." : "Not recording.", action !== "stop"];
  return [`The recording is ${s}.`, false];
}
