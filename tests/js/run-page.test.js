// Unit tests of the run page's pure parts: live point batching, the controls' URL state.
import assert from "node:assert/strict";
import { test } from "node:test";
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
