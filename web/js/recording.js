// The server's MCAP recording: the header badge for everyone (from telemetry's
// `recording`), and Start / Stop for anyone who has entered the token (POST
// /api/recording, Bearer, as the configuration's Save), with the file being written and
// the server's answer. The path and an error's detail come from GET /api/recording, which
// needs the token: telemetry carries neither.

import * as F from "./fields.js";
import { $, setText, setData } from "./dom.js";
import { bytesText, durationText } from "./format.js";
import { readJson } from "./http.js";
import { answerNote, recordingBadge } from "./messages.js";
import { state, isStale, setToken, setRecording, setRecordingBusy, setRecordingNote } from "./state.js";

/** The default file name, in the server's recordings directory (server.recordings_dir): recording-YYYYMMDD-HHMMSS.mcap (local time). */
export function defaultPath(d) {
  const p = (n) => String(n).padStart(2, "0");
  return `recording-${d.getFullYear()}${p(d.getMonth() + 1)}${p(d.getDate())}-${p(d.getHours())}${p(d.getMinutes())}${p(d.getSeconds())}.mcap`;
}
const DEFAULT_PATH = /^recording-\d{8}-\d{6}\.mcap$/;

/** A note stays this long after its request even if telemetry has not caught up yet [ms]. */
const NOTE_GRACE_MS = 2000;
/** A POST's answer is newer than telemetry for this long [ms]. */
const ANSWER_FRESH_MS = 1000;

/** Telemetry's recording `{state, bytes, seconds, dropped}`, or null (none yet, or a server without it). */
function telemetryRecording() {
  const t = state.telemetry;
  if (!t) return null;
  const T = F.telemetry;
  const s = T.recordingState(t);
  if (typeof s !== "string") return null;
  return { state: s, bytes: T.recordingBytes(t), seconds: T.recordingSeconds(t), dropped: T.recordingDropped(t) };
}

/** The token the operator entered: the token field's, else the one this page holds. */
const enteredToken = () => $("token").value || state.token;

/** The last GET or POST answer, when it is about the recording state `s`; else null. */
function statusFor(s) {
  const st = state.recording;
  return st && F.recording.state(st) === s ? st : null;
}

async function call(method, token, body) {
  const headers = { authorization: `Bearer ${token}` };
  if (body) headers["content-type"] = "application/json";
  const r = await fetch("/api/recording", { method, headers, body: body ? JSON.stringify(body) : undefined });
  return { ok: r.ok, status: r.status, json: await readJson(r) };
}

/** What the automatic GET was last sent for (the recording state and the token held). */
let fetchedFor = "";

/** GET /api/recording with the token this page holds, once per recording state. */
async function refresh(recState) {
  const key = `${recState}\n${state.token}`;
  if (!state.token || state.recordingBusy || fetchedFor === key) return;
  fetchedFor = key;
  try {
    const r = await call("GET", state.token);
    if (r.ok) setRecording(r.json, performance.now());
  } catch (e) {
    /* the server may be restarting; the next state change asks again */
  }
}

/** POST `body` ({action: "start", path} or {action: "stop"}); `known`: the state the page saw. */
async function post(body, known) {
  const token = enteredToken();
  const verb = body.action === "start" ? "Not started" : "Not stopped";
  setRecordingBusy(true);
  try {
    const r = await call("POST", token, body);
    const now = performance.now();
    // A stop whose recording failed is a 500 that carries the recorder's state and its error.
    const answered = r.ok || (r.status === 500 && typeof F.recording.state(r.json) === "string");
    if (!answered) {
      const why = F.httpError.error(r.json) || "no reason given";
      const hint = r.status === 401 ? " Check the operator token above." : "";
      setRecordingNote(`${verb} (HTTP ${r.status}): ${why}.${hint}`, true, known, now);
      return;
    }
    setRecording(r.json, now);
    setToken(token); // the server took it
    const s = F.recording.state(r.json);
    const [note, bad] = answerNote(body.action, s, F.recording.error(r.json));
    setRecordingNote(note, bad, s, now);
    // A fresh default name for the next recording (a name the operator typed stays).
    if (body.action === "stop" && DEFAULT_PATH.test($("rec-path").value.trim())) $("rec-path").value = defaultPath(new Date());
  } catch (e) {
    setRecordingNote(`${verb}: the server did not answer (${e.message}).`, true, known, performance.now());
  } finally {
    setRecordingBusy(false);
  }
}

/** The state the buttons go by: a POST's fresh answer, else live telemetry's (null: not known). */
function knownState(now, live) {
  const st = state.recording;
  if (st && now - state.recordingAt < ANSWER_FRESH_MS) return F.recording.state(st);
  return live ? live.state : null;
}

/** Wire the panel's controls (once, at start). */
export function createRecording() {
  $("rec-path").value = defaultPath(new Date());
  $("rec-start").addEventListener("click", (e) => {
    e.preventDefault();
    post({ action: "start", path: $("rec-path").value.trim() }, knownState(performance.now(), liveRecording(performance.now())));
  });
  $("rec-stop").addEventListener("click", (e) => {
    e.preventDefault();
    post({ action: "stop" }, knownState(performance.now(), liveRecording(performance.now())));
  });
}

/** Telemetry's recording while it is current (connected, not stale), else null. */
function liveRecording(now) {
  const rec = telemetryRecording();
  return rec && state.conn === "open" && !isStale(now) ? rec : null;
}

/** The badge and the panel, from the state: call every frame (`now`: performance.now()). */
export function renderRecording(now) {
  const rec = telemetryRecording();
  const live = liveRecording(now);
  const failed = statusFor("failed");
  const detail = failed ? F.recording.error(failed) : null;

  // The header badge, for everyone; stale telemetry shows no live REC.
  const b = recordingBadge(rec, { stale: !!rec && !live, error: detail, bytesText, durationText });
  const badge = $("rec");
  if (badge.hidden !== (b.id === "off")) badge.hidden = b.id === "off";
  setData(badge, "rec", b.id);
  setText(badge, b.text);
  const title = b.id === "failed" && !detail ? "the reason is shown to whoever has entered the operator token" : b.id === "stale" ? "no telemetry: the recording's state is not known" : "the server's MCAP recording";
  if (badge.title !== title) badge.title = title;

  // Ask the server for the path and the detail when the state changes (with the token held).
  if (live && live.state !== "off") refresh(live.state);

  // The panel: Start when off or failed, Stop while recording, for anyone with the token.
  const known = knownState(now, live);
  const token = !!enteredToken();
  const can = token && !!live && !state.recordingBusy;
  const start = $("rec-start"), stop = $("rec-stop");
  const startOk = can && (known === "off" || known === "failed");
  const stopOk = can && known === "recording";
  if (start.disabled === startOk) start.disabled = !startOk;
  if (stop.disabled === stopOk) stop.disabled = !stopOk;

  // The file being written (or what became of the last one).
  let file = "";
  if (!rec) file = state.telemetry ? "This server does not report a recording." : "";
  else if (!live) file = "";
  else if (live.state === "recording") {
    const st = statusFor("recording");
    const path = st && F.recording.path(st);
    file = path ? `Writing ${path}` : token ? "Recording (asking the server where)." : "Recording: enter the token to see the file.";
  } else if (live.state === "failed") {
    const path = failed && F.recording.path(failed);
    file = `The last recording stopped on an error${detail ? `: ${detail}` : ""}${path ? ` (${path})` : ""}.`;
  } else {
    const st = statusFor("off");
    const path = st && F.recording.path(st);
    if (path) {
      const n = F.recording.messages(st);
      file = `Last recording: ${path}, ${bytesText(F.recording.bytes(st))}, ${durationText(F.recording.seconds(st))}${Number.isInteger(n) ? `, ${n} messages` : ""}.`;
    } else file = "Not recording.";
  }
  setText($("rec-file"), file);

  // The server's answer, while the state it is about lasts.
  const n = state.recordingNote;
  const note = n && (n.state === (live && live.state) || now - n.at < NOTE_GRACE_MS) ? n : null;
  const msg = $("rec-msg");
  setText(msg, note ? note.text : token ? "" : "Enter the operator token above to start or stop a recording.");
  setData(msg, "kind", note ? (note.error ? "error" : "ok") : "hint");
}
