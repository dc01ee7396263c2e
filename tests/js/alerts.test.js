// The collapse alert's links (issue 29 item 3): "Try the mode prior" changes the method and
// |Z| only, never the collapsed run's budgets.
import assert from "node:assert/strict";
import { test } from "node:test";
import { collapseAlertText, modePriorLink } from "../../static/js/alerts.js";

test("modePriorLink fills the form from the collapsed run: its budgets, data and seed", () => {
  const run = {
    id: 12,
    env: "MountainCar-v0",
    config: { env: "MountainCar-v0", method: "ilpo", seed: 3, latent: { epochs: 10 }, pretrain: { epochs: 2 } },
  };
  const link = modePriorLink(run, "ilpo-mp", 5);
  assert.ok(link.startsWith("#/new?"), link);
  const q = new URLSearchParams(link.slice("#/new?".length));
  // `from` makes the form copy the run's whole config (as "New run from this" does)
  assert.equal(q.get("from"), "12");
  assert.equal(q.get("method"), "ilpo-mp");
  assert.equal(q.get("latents"), "5");
  // nothing else overrides the copied config: no data or budget field goes back to a default
  assert.deepEqual([...q.keys()].sort(), ["from", "latents", "method"]);
});

test("collapseAlertText: the card's bold 'Mode collapse' is not repeated by the message", () => {
  assert.equal(
    collapseAlertText("mode collapse at step 560: flagged signals: perplexity"),
    " at step 560: flagged signals: perplexity",
  );
  assert.equal(collapseAlertText("Mode collapse: the latent policy used <= 1"), " the latent policy used <= 1");
  assert.equal(collapseAlertText("latent usage fell"), " latent usage fell");
  assert.equal(collapseAlertText(undefined), "");
});
