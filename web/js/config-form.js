// The configuration form: every scalar (and array) of GET /api/config as an input named by
// its key path, described (unit, values, what it is) and ranged by the server's table of
// keys, GET /api/config/keys; Save sends the whole document back with PUT and shows each
// 422 issue beside its field, and after a save the server took, whether it is kept at
// restart (written to the configuration file) or not and why.

import * as F from "./fields.js";
import { $ } from "./dom.js";
import { putConfig, savedText } from "./http.js";

/** The GET /api/config/keys the form was built with (null: not known). */
let formKeys = null;

/**
 * The entries of GET /api/config/keys `keys` for the form's `path`: the key's own
 * (`manipulator.tendons[2].stiffness` is `manipulator.tendons[].stiffness`), or a pair's
 * two components (`controller.feedback_limit[0]`, `[1]`); [] when the table has none.
 */
function keysOf(keys, path) {
  const general = path.replace(/\[\d+\]/g, "[]");
  const all = keys ? F.configKeys.keys(keys) : [];
  const find = (p) => all.find((k) => F.configKeys.key.path(k) === p);
  const own = find(general);
  if (own) return [own];
  const pair = [find(`${general}[0]`), find(`${general}[1]`)];
  return pair.every((k) => k) ? pair : [];
}

/** Whether the number `v` lies in the range of key `k` (true for a key without one: the server decides). */
function inRange(k, v) {
  const K = F.configKeys.key, min = K.min(k), max = K.max(k);
  if (typeof v !== "number" || !Number.isFinite(v) || typeof min !== "number" || typeof max !== "number") return true;
  return v >= min && (K.maxExcluded(k) === true ? v < max : v <= max);
}

/** Whether the input's text `raw` lies within `ks` (keysOf): a number, or a pair of them. */
function textInRange(ks, raw) {
  if (raw.trim() === "") return true;
  let v;
  try {
    v = JSON.parse(raw);
  } catch (e) {
    return true; // not a number: the server names what is wrong with it
  }
  const values = ks.length === 2 && Array.isArray(v) ? v : [v];
  return values.length === ks.length && values.every((x, j) => inRange(ks[j], x));
}

/**
 * Build the form for the configuration `c`, with GET /api/config/keys `keys` (null when
 * not known): each field's title says its unit, values and what it is, and a number
 * outside its key's range is marked as it is typed (the server still decides).
 */
export function buildConfigForm(c, keys) {
  formKeys = keys;
  const form = $("config-form");
  form.innerHTML = "";
  const K = F.configKeys.key;
  const field = (path, value, parent) => {
    const d = document.createElement("div");
    d.className = "field";
    d.dataset.path = path;
    const l = document.createElement("label");
    l.textContent = path.split(".").slice(-1)[0];
    const i = document.createElement("input");
    i.name = path;
    i.value = Array.isArray(value) ? JSON.stringify(value) : String(value);
    i.dataset.kind = Array.isArray(value) ? "json" : typeof value;
    const ks = keysOf(keys, path);
    l.title = [path, ...ks.map((k) => `${K.path(k)} [${K.unit(k)}]: ${K.values(k)}. ${K.doc(k)}`)].join("\n");
    i.title = l.title;
    if (ks.some((k) => typeof K.min(k) === "number")) {
      const mark = () => {
        const out = !textInRange(ks, i.value);
        if (d.classList.contains("out-of-range") !== out) d.classList.toggle("out-of-range", out);
        i.setAttribute("aria-invalid", String(out));
      };
      i.addEventListener("input", mark);
      mark();
    }
    d.append(l, i);
    parent.append(d);
  };
  const section = (obj, prefix) => {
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
  // The configuration's own sections and keys, whatever they are: the form shows them all.
  for (const [name, obj] of Object.entries(c)) section(obj, name);
  F.config.tendons(c).forEach((t, i) => section(t, `manipulator.tendons[${i}]`));
}

/** A key that takes a number or a word ("none", "auto"): a number typed there is sent as one. */
function numberOrWord(path) {
  const [k, other] = keysOf(formKeys, path);
  return !!k && !other && typeof F.configKeys.key.word(k) === "string";
}

/** The configuration `base` with the form's values. */
function readConfigForm(base) {
  const c = JSON.parse(JSON.stringify(base));
  for (const input of $("config-form").querySelectorAll("input")) {
    const path = input.name;
    const m = path.match(/^manipulator\.tendons\[(\d+)\]\.(\w+)$/);
    let target, key;
    if (m) {
      target = F.config.tendons(c)[Number(m[1])];
      key = m[2];
    } else {
      const [sec, k] = path.split(".");
      target = c[sec];
      key = k;
    }
    const raw = input.value.trim();
    let v;
    if (input.dataset.kind === "number") v = raw === "" ? raw : Number(raw);
    else if (input.dataset.kind === "json") {
      try {
        v = JSON.parse(raw);
      } catch (e) {
        v = raw;
      }
    } else if (input.dataset.kind === "boolean") v = raw === "true";
    else if (numberOrWord(path) && raw !== "" && Number.isFinite(Number(raw))) v = Number(raw);
    else v = raw;
    if (input.dataset.kind === "number" && !Number.isFinite(v)) v = raw; // let the server name it
    target[key] = v;
  }
  return c;
}

/**
 * PUT the form over `base` with the token; `reload()` after a save the server took.
 * `note(text)` records the outcome for the configuration loaded at that moment (after the
 * reload on success), so a Reload takes the note away with the form it was about.
 */
export async function saveConfig(base, token, reload, note) {
  const form = $("config-form");
  for (const e of form.querySelectorAll(".error")) e.remove();
  for (const e of form.querySelectorAll(".invalid")) e.classList.remove("invalid");
  const { r, j } = await putConfig(token, JSON.stringify(readConfigForm(base)));
  if (r.ok) {
    await reload();
    note(`Applied at the next cycle boundary; ${savedText(j)}.`);
    return;
  }
  const error = F.httpError.error(j);
  if (r.status === 401) note("Not saved: the operator token is required (enter it above).");
  else if (r.status === 409) note(`Not saved: ${error || "cannot apply while the drives are enabled"}`);
  else note(`Not saved: ${error || r.status}`);
  for (const is of F.configError.issues(j)) {
    const path = F.configError.issue.path(is), message = F.configError.issue.message(is);
    let el = form.querySelector(`.field[data-path="${CSS.escape(path)}"]`);
    if (!el) el = form.querySelector(`.field[data-path^="${CSS.escape(path)}"]`);
    const err = document.createElement("div");
    err.className = "error";
    err.textContent = message;
    if (el) {
      el.classList.add("invalid");
      el.append(err);
    } else {
      err.textContent = `${path}: ${message}`;
      form.prepend(err);
    }
  }
}
