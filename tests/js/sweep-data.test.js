// The sweep pages' pure parts (static/js/sweep-data.js).
import assert from "node:assert/strict";
import { test } from "node:test";
import { fieldId, groupName, groupTraces, referenceLines, sweepRequest } from "../../static/js/sweep-data.js";
import { sweepRunCount } from "../../static/js/sweep-notes.js";

test("sweepRequest: the form's values as POST /api/sweeps's body", () => {
  const body = sweepRequest({
    name: "  ",
    env: "CartPole-v1",
    methods: ["ilpo", "ilpo-mp"],
    experts: ["deterministic", "noisy"],
    noise: "0.3",
    seeds: " 12 ",
    remaps: "25",
    latents: { ilpo: "", "ilpo-mp": "2, 4", guided: "9" },
    run: { dataset_size: "600", "latent.epochs": " 6 ", "remap.steps": "", "remap.eval_every": "30" },
  });
  assert.deepEqual(body, {
    name: null,
    env: "CartPole-v1",
    methods: ["ilpo", "ilpo-mp"],
    experts: [{ kind: "deterministic" }, { kind: "noisy", noise: 0.3 }],
    seeds: "12",
    remaps: "25",
    latents: { "ilpo-mp": "2, 4" }, // guided is not checked
    run: { dataset_size: "600", latent: { epochs: "6" }, remap: { eval_every: "30" } },
  });
  assert.equal(sweepRunCount(body), 72);
  assert.equal(sweepRequest({ methods: [], experts: ["noisy"], noise: "" }).experts[0].noise, 0.2);
  assert.equal(fieldId("remap.final_episodes"), "sw-remap-final-episodes");
  assert.equal(groupName({ method: "ilpo-mp", expert: "noisy", group: "ilpo-mp-noisy-z4" }), "ILPO-MP · noisy · 4");
});

test("groupTraces: a line per seed, the ±1 std band and the mean with n", () => {
  const curves = [
    { runId: 7, seed: 0, steps: [0, 10], values: [1, 3] },
    { runId: 8, seed: 1, steps: [0, 10], values: [3, 5] },
  ];
  const { traces, points } = groupTraces(curves, {
    color: "#123456",
    fill: "rgba(0,0,0,0.2)",
    name: "ILPO",
    group: "g",
  });
  assert.equal(points, 4);
  assert.equal(traces.length, 5);
  assert.deepEqual(traces[2].y, [2 - Math.SQRT2, 4 - Math.SQRT2]);
  assert.deepEqual(traces[3].y, [2 + Math.SQRT2, 4 + Math.SQRT2]);
  assert.equal(traces[3].fill, "tonexty");
  assert.deepEqual(traces[4].y, [2, 4]);
  assert.equal(traces[4].name, "ILPO (n=2)");
  assert.match(traces[0].hovertemplate, /^#7 seed 0/);
  assert.deepEqual(groupTraces([], { color: "x", fill: "y", name: "n", group: "g" }), { traces: [], points: 0 });
});

test("referenceLines: each expert once, then the random policy", () => {
  const lines = referenceLines([
    { expert: "deterministic", expert_kind: "deterministic", expert_return: 500, random_return: 20 },
    { expert: "deterministic", expert_kind: "deterministic", expert_return: 500, random_return: 20 },
    { expert: "noisy", expert_kind: "noisy", expert_return: 300, random_return: 20 },
    { expert: "x", expert_kind: "noisy", expert_return: null, random_return: null },
  ]);
  assert.deepEqual(
    lines.map((l) => [l.label, l.y, l.dash]),
    [
      ["deterministic expert", 500, "dash"],
      ["noisy expert", 300, "dash"],
      ["random", 20, "dot"],
    ],
  );
  assert.equal(lines[2].below, true);
});
