// The New-run form's pure parts (static/js/newrun-data.js).
import assert from "node:assert/strict";
import { test } from "node:test";
import {
  EMPTY,
  fieldForLoc,
  flatten,
  isBudget,
  latentsMode,
  latentsValue,
  parseSeeds,
  parseValue,
  runName,
  seedCount,
  setPath,
  submitLabel,
} from "../../static/js/newrun-data.js";

test("parseSeeds: single seeds, lists and ranges, distinct; errors say why", () => {
  assert.deepEqual(parseSeeds("0"), [0]);
  assert.deepEqual(parseSeeds("0-2, 5 5"), [0, 1, 2, 5]);
  assert.deepEqual(parseSeeds("3..4"), [3, 4]);
  assert.throws(() => parseSeeds("x"), /"x" is not a seed/);
  assert.throws(() => parseSeeds("4-1"), /goes up/);
  assert.throws(() => parseSeeds("0-100"), /at most 100/);
  assert.throws(() => parseSeeds(" "), /at least one/);
  assert.equal(seedCount("0-4"), 5);
  assert.equal(seedCount("nope"), 1);
  assert.equal(submitLabel(1), "Start run");
  assert.equal(submitLabel(5), "Start 5 runs");
});

test("parseValue: numbers, an emptied budget is EMPTY, text empty is null", () => {
  assert.equal(parseValue("int", "12", 50), 12);
  assert.equal(parseValue("int", "", 50), EMPTY);
  assert.equal(parseValue("int", "", null), undefined);
  assert.equal(parseValue("float", "1e-3", 2e-4), 0.001);
  assert.equal(parseValue("int", "1.5x", 50), "1.5x"); // the server explains
  assert.equal(parseValue("bool", "", false), false);
  assert.equal(parseValue("string", "", null), null);
  assert.equal(parseValue("enum", "raw", "raw"), "raw");
});

test("the request body: nested paths, |Z| from its mode, each seed's name", () => {
  const body = {};
  setPath(body, "latent.epochs", 3);
  setPath(body, "latent.lr", 0.1);
  setPath(body, "dataset_size", 300);
  assert.deepEqual(body, { latent: { epochs: 3, lr: 0.1 }, dataset_size: 300 });
  assert.equal(latentsValue("default", "7"), null);
  assert.equal(latentsValue("auto", ""), "auto");
  assert.equal(latentsValue("custom", "4"), 4);
  assert.equal(latentsValue("custom", ""), "");
  assert.equal(latentsValue("custom", "4.5"), "4.5");
  assert.deepEqual(latentsMode(null), ["default", ""]);
  assert.deepEqual(latentsMode("paper"), ["paper", ""]);
  assert.deepEqual(latentsMode(5), ["custom", "5"]);
  assert.equal(runName("cp", 3, 2), "cp-s3");
  assert.equal(runName("cp", 3, 1), "cp");
  assert.equal(runName(undefined, 3, 2), undefined);
  assert.ok(isBudget("remap.steps") && isBudget("log_every") && !isBudget("env"));
});

test("a 422 loc names its longest field prefix; a config flattens to paths", () => {
  const fields = new Set(["remap.steps", "latents", "seed"]);
  assert.equal(
    fieldForLoc(["remap", "steps"], (p) => fields.has(p)),
    "remap.steps",
  );
  assert.equal(
    fieldForLoc(["latents", "int"], (p) => fields.has(p)),
    "latents",
  );
  assert.equal(
    fieldForLoc(["nope"], (p) => fields.has(p)),
    null,
  );
  assert.deepEqual(flatten({ env: "CartPole-v1", remap: { steps: 5, arn_hidden: [64, 32] }, latents: null }), [
    ["env", "CartPole-v1"],
    ["remap.steps", 5],
    ["remap.arn_hidden", [64, 32]],
    ["latents", null],
  ]);
});
