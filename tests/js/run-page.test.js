// Unit tests of the run page's pure parts: live point batching, the controls' URL state.
import assert from "node:assert/strict";
import { test } from "node:test";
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
