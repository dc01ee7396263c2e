// The datasets and analysis pages' pure helpers (analysis-data.js).
import assert from "node:assert/strict";
import test from "node:test";
import {
  analysisStatusText,
  analysisWhat,
  capital,
  datasetLabel,
  expertText,
  fmtDisp,
  formLink,
  pct,
  returnCaption,
  runConfigFor,
  share,
  table1Why,
  trainLink,
} from "../../static/js/analysis-data.js";

test("a dataset and an analysis in words", () => {
  const d = { env_id: "CartPole-v1", size: 5000, meta: { expert: "noisy", noise: 0.2 }, path: "cache/cp.npz" };
  assert.equal(datasetLabel(d), "CartPole-v1 · noisy (0.2) expert · 5,000 transitions");
  assert.equal(datasetLabel({ env_id: null, size: null, meta: {} }), "unknown env");
  assert.equal(expertText(d.meta, "space"), "noisy 0.2");
  assert.equal(expertText({ expert: "deterministic" }), "deterministic");
  assert.equal(expertText(null), null);
  assert.equal(trainLink(d), "#/new?env=CartPole-v1&dataset=cache%2Fcp.npz&expert=noisy");
  const a = (over) => ({ id: 1, status: "succeeded", config: {}, summary: null, ...over });
  assert.equal(
    analysisWhat(a({ summary: { dataset: { env_id: "CartPole-v1", expert: "noisy", size: 9000, samples: 5000 } } })),
    "CartPole-v1 · noisy · 5,000 transitions",
  );
  assert.equal(
    analysisWhat(a({ config: { recording: { env: "Acrobot-v1", expert: "deterministic", size: 100 } } })),
    "record Acrobot-v1 · deterministic · 100",
  );
  assert.equal(analysisWhat(a({ config: { dataset_path: "/data/up/x.npz" } })), "x.npz");
  assert.equal(analysisWhat(a({})), "–");
  assert.equal(analysisStatusText(a({ status: "queued" })), "waiting for a worker");
  assert.equal(analysisStatusText(a({ status: "running", progress: { phase: "clustering" } })), "clustering…");
  assert.equal(analysisStatusText(a({ started_at: 10, finished_at: 15 })), "succeeded after 5.0 s");
});

test("numbers: disparities, variance shares, capitals", () => {
  assert.deepEqual([fmtDisp(null), fmtDisp(-0.1), fmtDisp(0.004), fmtDisp(0.5)], ["–", "0.0", "0.0040", "0.500"]);
  assert.deepEqual(
    [share(0.42), share(0.031), share(0), pct([0.5, 0.25]), pct(null)],
    ["42%", "3.1%", "0%", "75%", "?"],
  );
  assert.equal(capital("the data"), "The data");
  assert.equal(capital(""), "");
});

test("Table 1: why it differs from the paper, and whether the ordering holds", () => {
  const why = table1Why({ state_action: 0.9, transition_action: 0.1, samples: 1000 }, [0.93, 0.003], {
    expert: "noisy",
  });
  assert.match(why, /1,000 samples instead of the paper's 5,000/);
  assert.match(why, /a noisy expert/);
  assert.match(why, /largest difference is 0\.097/);
  assert.match(why, /the ordering .* is the paper's/);
  assert.match(table1Why({ state_action: 0.1, transition_action: 0.9, samples: 5000 }, [0.93, 0.003], {}), /differs/);
});

test("the New-run link of an analysis: its dataset file or recording, its expert, k", () => {
  const ds = { env_id: "MountainCar-v0", expert: "noisy" };
  assert.deepEqual(runConfigFor(ds, {}, "cache/mc.npz", "ilpo-mp", 4), {
    env: "MountainCar-v0",
    method: "ilpo-mp",
    latents: 4,
    dataset: "cache/mc.npz",
    expert: "noisy",
  });
  const rec = { recording: { size: 300, seed: 2, noise: 0.2, expert: "deterministic" } };
  assert.deepEqual(runConfigFor({ env_id: "CartPole-v1" }, rec, null, "ilpo", null), {
    env: "CartPole-v1",
    method: "ilpo",
    dataset_size: 300,
    dataset_seed: 2,
    noise: 0.2,
    expert: "deterministic",
  });
  assert.equal(formLink({ env: "CartPole-v1", latents: 3 }), "#/new?env=CartPole-v1&latents=3");
});

test("the return-vs-k caption names its protocol and references", () => {
  const rvk = {
    env: "CartPole-v1",
    expert: "deterministic",
    protocol: "3 seeds",
    paper_k: 2,
    random_return: 22.4,
    expert_return: 500,
    complete: false,
  };
  const text = returnCaption(rvk);
  assert.match(text, /^Measured for CartPole-v1 \(deterministic expert\)/);
  assert.match(text, /partial/);
  assert.match(text, /paper's Table 2 k = 2, random policy 22, expert 500/);
});
