// The REST plumbing the panels share: a response's JSON body, and PUT /api/config.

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
