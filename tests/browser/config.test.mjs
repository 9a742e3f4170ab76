// The configuration form: a save with server.persist_config is written to the file.
import { test } from "node:test";
import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import { suite, startServer, stopServer, openPage, takeControl } from "./lib.mjs";

suite();

test("with server.persist_config, a save from the form is written to the file and the page says so", async () => {
  const persist = (t) => t.replace(/^max_clients = .*$/m, (l) => `${l}\npersist_config = true`);
  const { base, proc } = await startServer("minimax", undefined, { edit: persist });
  const file = proc.spawnargs[proc.spawnargs.indexOf("--config") + 1];
  const { page, errors } = await openPage(base);
  await page.waitForSelector('[data-tendon="flexor"]');
  await takeControl(page);
  await page.fill('input[name="controller.max_curvature"]', "90");
  await page.click("#config-save");
  await page.waitForFunction(() => /^Applied at the next cycle boundary; kept at restart \(written to .*\)\.$/.test(document.querySelector("#config-msg").textContent));
  const text = readFileSync(file, "utf8");
  assert.match(text, /^max_curvature = 90\.0 .*# /m, "written in place, its comment kept");
  assert.equal((await (await fetch(`${base}/api/config`)).json()).controller.max_curvature, 90);
  assert.deepEqual(errors, []);
  await page.close();
  await stopServer(proc);
});
