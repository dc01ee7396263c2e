// The cost estimate in words (static/js/estimate-data.js) and the sweep form's question.
import assert from "node:assert/strict";
import { test } from "node:test";
import {
  basisText,
  fmtSeconds,
  phaseRows,
  runConfirmText,
  sameRequest,
  unavailableText,
} from "../../static/js/estimate-data.js";
import { sweepConfirmText } from "../../static/js/sweep-notes.js";

const ESTIMATE = {
  members: 48,
  worker_hours: 3.5,
  confirm: true,
  summary:
    "48 runs in 4 groups: about 3.5 h of worker time (3.5 worker-hours), 1.8 h on 2 workers, from the default calibration (no finished run of CartPole-v1 on this server yet).",
  job_estimates: [{ engine: "batched" }],
  phases: [
    { phase: "dataset", seconds: 14, work: 100000, basis: "measured", runs: 1 },
    { phase: "latent", seconds: 6000, work: 3.7e6, basis: "other-engine", runs: 3 },
    { phase: "pretrain", seconds: 0, work: 0, basis: "none", runs: 0 },
    { phase: "remap", seconds: 4000, work: 1.2e6, basis: "default", runs: 0 },
  ],
};

test("fmtSeconds words durations as the server does", () => {
  assert.equal(fmtSeconds(0.2), "1 s");
  assert.equal(fmtSeconds(45.4), "45 s");
  assert.equal(fmtSeconds(600), "10 min");
  assert.equal(fmtSeconds(3 * 3600), "3.0 h");
  assert.equal(fmtSeconds(Number.NaN), "–");
});

test("phaseRows: the phases with work, largest first, with their basis", () => {
  assert.deepEqual(
    phaseRows(ESTIMATE).map((r) => [r.label, r.text, r.basis]),
    [
      ["latent learning", "1.7 h", "measured: 3 runs trained alone"],
      ["remapping", "67 min", "default calibration"],
      ["recording", "14 s", "measured: 1 run"],
    ],
  );
  assert.equal(basisText({ basis: "other-methods", runs: 2 }), "measured: 2 runs of other methods");
  assert.equal(basisText({ basis: "none", runs: 0 }), "");
});

test("the questions above the threshold state the cost; below it there is none", () => {
  assert.equal(
    runConfirmText({
      ...ESTIMATE,
      members: 1,
      summary: "1 run: about 1.2 h of worker time (1.2 worker-hours), from x.",
    }),
    "This starts 1 run: about 1.2 h of worker time (1.2 worker-hours), from x. Start it?",
  );
  assert.equal(runConfirmText({ ...ESTIMATE, confirm: false }), "");
  assert.equal(runConfirmText(null), "");
  const body = { methods: ["ilpo", "ilpo-mp"], experts: [{ kind: "deterministic" }, { kind: "noisy" }], seeds: "12" };
  const ask = sweepConfirmText(body, {}, ESTIMATE);
  assert.match(
    ask,
    /^This sweep queues 48 runs \(.*\): about 3\.5 h of worker time \(3\.5 worker-hours\), 1\.8 h on 2/,
  );
  assert.match(ask, /Start them\?$/);
  // 2 runs, but an estimate over an hour: asked too
  const two = { methods: ["ilpo"], experts: [{ kind: "deterministic" }], seeds: "2" };
  assert.equal(sweepConfirmText(two, {}, { ...ESTIMATE, confirm: false }), "");
  assert.match(sweepConfirmText(two, {}, ESTIMATE), /^This sweep queues 2 runs/);
});

test("unavailable estimates and the same request", () => {
  assert.match(unavailableText({ status: 401, message: "x" }), /needs its token/);
  assert.match(unavailableText({ status: 422, message: "run.latent.epochs: too small" }), /until the form is valid/);
  assert.equal(unavailableText(null), "");
  assert.ok(sameRequest({ a: 1, b: { c: [1, 2] } }, { b: { c: [1, 2] }, a: 1 }));
  assert.ok(!sameRequest({ a: 1 }, { a: 2 }));
  assert.ok(!sameRequest(null, { a: 1 }));
});
