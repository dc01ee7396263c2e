// Unit tests of the run page's pure parts: live point batching, the controls' URL state,
// what the page derives from a run and its series.
import assert from "node:assert/strict";
import { test } from "node:test";
import { addEventTo, chartContext, isFlip, logTail, verdictSignals } from "../../static/js/run-state.js";
import { clampSmoothing, parseSmoothing, runHash, smoothingLabel } from "../../static/js/run-controls.js";
import {
  flushDelay,
  MAX_FLUSH_MS,
  MIN_FLUSH_MS,
  mergePoints,
  PointBuffer,
  pointCount,
} from "../../static/js/live-batch.js";

test("flushDelay: at least 250 ms, 4x the last batch's cost, at most 4 s", () => {
  assert.equal(flushDelay(0), MIN_FLUSH_MS);
  assert.equal(flushDelay(undefined), MIN_FLUSH_MS);
  assert.equal(flushDelay(50), MIN_FLUSH_MS);
  assert.equal(flushDelay(100), 400);
  assert.equal(flushDelay(10_000), MAX_FLUSH_MS);
});

test("mergePoints appends per key in order and keeps the fresh flag", () => {
  const batch = {};
  mergePoints(batch, { a: { steps: [1, 2], values: [10, 20] } });
  mergePoints(batch, { a: { steps: [3], values: [30] }, b: { steps: [], values: [], fresh: true } });
  assert.deepEqual(batch, { a: { steps: [1, 2, 3], values: [10, 20, 30] }, b: { steps: [], values: [], fresh: true } });
  assert.equal(pointCount(batch), 3);
  assert.equal(pointCount({}), 0);
});

test("mergePoints copies the points: later changes to the input do not leak in", () => {
  const pts = { steps: [1], values: [1] };
  const batch = mergePoints({}, { k: pts });
  pts.steps.push(2);
  assert.deepEqual(batch.k.steps, [1]);
});

test("PointBuffer: take empties the batch, clear drops it", () => {
  const b = new PointBuffer();
  b.add({ a: { steps: [1], values: [1] } });
  b.add({ a: { steps: [2], values: [4] } });
  assert.deepEqual(b.take(), { a: { steps: [1, 2], values: [1, 4] } });
  assert.deepEqual(b.take(), {});
  b.add({ a: { steps: [3], values: [9] } });
  b.clear();
  assert.deepEqual(b.take(), {});
});

test("PointBuffer holds messages back until every fetch in flight is done, in order", () => {
  const b = new PointBuffer();
  assert.equal(b.holdBack({ a: 1 }), false); // nothing in flight: goes in now
  b.hold();
  b.hold();
  assert.equal(b.filling, true);
  assert.equal(b.holdBack({ m: 1 }), true);
  assert.equal(b.holdBack({ m: 2 }), true);
  assert.deepEqual(b.release(), []); // one fetch still in flight
  assert.deepEqual(b.release(), [{ m: 1 }, { m: 2 }]);
  assert.equal(b.filling, false);
  assert.deepEqual(b.drain(), []);
  assert.deepEqual(b.release(), []); // an extra release never goes below zero
  b.hold();
  assert.equal(b.holdBack({ m: 3 }), true);
});

test("parseSmoothing: the URL's number first, then the stored one, clamped to [0, 0.99]", () => {
  assert.equal(parseSmoothing("0.6", "0.2"), 0.6);
  assert.equal(parseSmoothing("0", "0.2"), 0); // an explicit ?smooth=0 turns it off
  assert.equal(parseSmoothing("abc", "0.2"), 0.2); // not a number: the stored value
  assert.equal(parseSmoothing(undefined, "0.3"), 0.3);
  assert.equal(parseSmoothing(undefined, null), 0); // nothing stored
  assert.equal(parseSmoothing(undefined, "junk"), 0);
  assert.equal(parseSmoothing("5", null), 0.99);
  assert.equal(parseSmoothing("-1", null), 0);
  assert.equal(clampSmoothing(0.995), 0.99);
});

test("runHash keeps the smoothing in the URL only when it is on, and round-trips", () => {
  assert.equal(runHash(7, 0), "#/runs/7");
  assert.equal(runHash(7, 0.6), "#/runs/7?smooth=0.6");
  const smooth = new URLSearchParams(runHash(7, 0.85).split("?")[1]).get("smooth");
  assert.equal(parseSmoothing(smooth, null), 0.85);
  assert.equal(smoothingLabel(0), "off");
  assert.equal(smoothingLabel(0.6), "0.60");
});

test("chartContext: |Z| from the summary, else the config, else the usage keys held", () => {
  const run = {
    method: "ilpo-mp",
    config: { latents: "auto", collapse: { threshold: 2 }, remap: { final_episodes: 5 } },
  };
  const keys = ["latent/usage/0", "latent/usage/1", "latent/usage/2", "latent/usage_entropy"];
  assert.equal(chartContext(run, keys).Z, 3);
  assert.equal(chartContext(run, []).Z, null);
  assert.equal(chartContext({ ...run, config: { ...run.config, latents: 4 } }, keys).Z, 4);
  assert.equal(chartContext({ ...run, summary: { latents: 6 } }, keys).Z, 6);
  const ctx = chartContext(run, keys);
  assert.equal(ctx.threshold, 2);
  assert.equal(ctx.finalEpisodes, 5);
  assert.equal(ctx.method, "ilpo-mp");
  assert.equal(chartContext({ config: {} }).threshold, 1); // the default threshold
});

test("chartContext: the run's own expert and random returns win over the shipped expert", () => {
  const run = { config: { expert: "noisy", remap: { final_episodes: 10 } } };
  assert.equal(chartContext(run, [], 500).expert, 500);
  assert.equal(chartContext(run, [], 500).expertNote, "shipped PPO, deterministic");
  assert.equal(chartContext(run, []).expert, undefined);
  const own = chartContext({ ...run, summary: { expert_return: 480, random_return: 20 } }, [], 500);
  assert.deepEqual([own.expert, own.random, own.expertNote], [480, 20, "noisy expert, 10 episodes"]);
});

test("verdictSignals: the last unique-latents value and the collapsed flag from series or events", () => {
  const series = new Map([
    ["latent/unique_latents", { values: [4, 3, 1] }],
    ["latent/collapsed", { values: [0, 0, 1] }],
  ]);
  assert.deepEqual(verdictSignals(series, []), { lastUnique: 1, flagged: true });
  assert.deepEqual(verdictSignals(new Map(), []), { lastUnique: null, flagged: false });
  const flips = [
    { kind: "collapse", time: 1 },
    { kind: "info", time: 2 },
  ];
  assert.equal(verdictSignals(new Map(), flips).flagged, true);
  assert.equal(verdictSignals(new Map(), [...flips, { kind: "recovered", time: 3 }]).flagged, false);
  assert.equal(isFlip({ kind: "recovered" }), true);
  assert.equal(isFlip({ kind: "info" }), false);
});

test("addEventTo keeps events sorted by time and drops repeats", () => {
  const events = [];
  assert.equal(addEventTo(events, { time: 2, message: "b" }), true);
  assert.equal(addEventTo(events, { time: 1, message: "a" }), true);
  assert.equal(addEventTo(events, { time: 2, message: "b" }), false); // from the log and the stream
  assert.deepEqual(
    events.map((e) => e.message),
    ["a", "b"],
  );
});

test("logTail keeps the last lines of what was read", () => {
  assert.equal(logTail("a\nb", "\nc\nd", 2), "c\nd");
  assert.equal(logTail("", "one"), "one");
  const long = Array.from({ length: 500 }, (_, i) => `line ${i}`).join("\n");
  const tail = logTail("", long);
  assert.equal(tail.split("\n").length, 400);
  assert.ok(tail.endsWith("line 499"));
});
