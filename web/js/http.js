// The REST plumbing the panels share: a response's JSON body, PUT /api/config and what
// its answer means for a restart.

import * as F from "./fields.js";

/** The JSON body of the response `r`, or {} when it has none (or it is not JSON). */
export async function readJson(r) {
  try {
    return await r.json();
  } catch (e) {
    return {};
  }
}

/**
 * PUT /api/config with the operator `token`, `body` the configuration as JSON text.
 * Resolves to `{r, j}`: the response and its JSON body (readJson).
 */
export async function putConfig(token, body) {
  const r = await fetch("/api/config", {
    method: "PUT",
    headers: { "content-type": "application/json", authorization: `Bearer ${token}` },
    body,
  });
  return { r, j: await readJson(r) };
}

/**
 * What a PUT the server took (its answer `j`) means for a restart, in one sentence for the
 * page: written to the file, or applied until the server stops and why.
 */
export function savedText(j) {
  const note = F.configSaved.note(j);
  if (F.configSaved.persisted(j) === true) return `kept at restart (${note || "written to the configuration file"})`;
  if (F.configSaved.persisted(j) === false) return `NOT kept at restart: ${note || "not written to the configuration file"}`;
  return "the server did not say whether it is kept at restart";
}
