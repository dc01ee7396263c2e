// The sweep page's notes (issue 29 item 13): the members' budgets and a small-n warning.
import assert from "node:assert/strict";
import { test } from "node:test";
import { budgetLine, fewSeedsWarning } from "../../static/js/sweep-notes.js";

const DEFAULTS = { dataset_size: 50000, pretrain: { epochs: 20 }, latent: { epochs: 50 }, remap: { steps: 1000 } };

test("budgetLine: the sweep's own settings over the defaults", () => {
  const line = budgetLine({ dataset_size: 300, latent: { epochs: 2 } }, DEFAULTS);
  assert.equal(
    line,
    "Budgets of every member: 300 transitions · pre-training 20 epochs (ILPO-MP, guided) · latent learning 2 epochs · remapping 1,000 steps.",
  );
  assert.equal(budgetLine({}, {}), "");
});

test("fewSeedsWarning: an interval of n = 2 is flagged, n = 12 is not", () => {
  const two = { finished: 2, final_return: { ci95: [-206.5, 830.3] } };
  const twelve = { finished: 12, final_return: { ci95: [480, 500] } };
  assert.match(fewSeedsWarning([two, twelve]), /n = 2 finished seeds are very wide/);
  assert.equal(fewSeedsWarning([twelve]), "");
  assert.equal(fewSeedsWarning([{ finished: 1, final_return: { ci95: null } }]), "");
});

test("sweepRunCount: methods x experts x |Z| values x seeds; a confirmation above 12", async () => {
  const { sweepRunCount, sweepConfirmText } = await import("../../static/js/sweep-notes.js");
  // the form's defaults: 2 methods x 2 experts x 12 seeds = 48 paper-budget runs (issue 29.8)
  const defaults = {
    methods: ["ilpo", "ilpo-mp"],
    experts: [{ kind: "deterministic" }, { kind: "noisy" }],
    seeds: "12",
  };
  assert.equal(sweepRunCount(defaults), 48);
  assert.match(sweepConfirmText(defaults, DEFAULTS), /^This sweep queues 48 runs \(50,000 transitions/);
  assert.equal(sweepRunCount({ ...defaults, latents: { "ilpo-mp": "2, 4" } }), 72);
  assert.equal(sweepRunCount({ methods: ["ilpo"], experts: [{}], seeds: "0, 3" }), 2);
  assert.equal(sweepConfirmText({ methods: ["ilpo"], experts: [{}], seeds: "2" }, DEFAULTS), "");
});
