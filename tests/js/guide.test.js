// The Guide names the cards as the pages title them (issue 29 item 14: it described charts
// the pages no longer had, "Return by method", "Return per seed", "Transitions PCA"): every
// “quoted” card of a figure's dashboard text is a string literal of another module.
import assert from "node:assert/strict";
import { readdirSync, readFileSync } from "node:fs";
import { test } from "node:test";
import { FIGURES, PAGES } from "../../static/js/figures.js";

const DIR = new URL("../../static/js/", import.meta.url);

function literals() {
  const out = new Set();
  for (const name of readdirSync(DIR)) {
    if (!name.endsWith(".js") || name === "figures.js") continue;
    const text = readFileSync(new URL(name, DIR), "utf8");
    for (const m of text.matchAll(/"((?:[^"\\\n]|\\.)*)"/g)) out.add(m[1]);
  }
  return out;
}

test("every card the Guide quotes is titled so on its page", () => {
  const known = literals();
  const quoted = FIGURES.flatMap((f) => [...f.dashboard.matchAll(/“([^”]+)”/g)].map((m) => [f.id, m[1]]));
  assert.ok(quoted.length >= 7, "the figures quote their cards");
  const missing = quoted.filter(([, name]) => !known.has(name) && !name.startsWith("Start ILPO-MP"));
  assert.deepEqual(missing, []);
});

test("the Guide's pages are the header's routes", () => {
  const html = readFileSync(new URL("../index.html", DIR), "utf8");
  for (const [href] of PAGES) assert.ok(html.includes(`href="${href}"`), href);
});
