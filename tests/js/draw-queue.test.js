// Unit tests of the chart draw queue: on-screen charts first, the rest one per task.
import assert from "node:assert/strict";
import { test } from "node:test";
import { DrawQueue, drawOrder } from "../../static/js/draw-queue.js";

const box = (top, height = 300) => ({ top, bottom: top + height });

test("drawOrder: charts overlapping the viewport first, then the nearest", () => {
  const boxes = [box(-400), box(100), box(850), box(2000), box(1200), box(-900)];
  const { visible, later } = drawOrder(boxes, 900);
  assert.deepEqual(visible, [1, 2]);
  // distances: 0 -> 100 above, 3 -> 1100 below, 4 -> 300 below, 5 -> 600 above
  assert.deepEqual(later, [0, 4, 5, 3]);
});

test("drawOrder: a chart just below the fold or just above is not visible", () => {
  const { visible } = drawOrder([box(900), box(-300)], 900);
  assert.deepEqual(visible, []);
});

/** A queue over named charts with manual timers. */
function fixture(tops, height = 900) {
  const drawn = [];
  const tasks = [];
  const charts = tops.map((top, i) => ({ name: `c${i}`, top }));
  const q = new DrawQueue(
    (c) => box(c.top),
    (c) => drawn.push(c.name),
    {
      height: () => height,
      later: (fn) => tasks.push(fn),
      cancel: () => {},
    },
  );
  const runTask = () => tasks.shift()();
  return { q, drawn, tasks, charts, runTask };
}

test("DrawQueue draws the visible charts at once and one more per task", () => {
  const { q, drawn, tasks, charts, runTask } = fixture([0, 400, 1000, 1600, 2200]);
  q.add(charts);
  assert.deepEqual(drawn, ["c0", "c1"]);
  assert.equal(tasks.length, 1);
  runTask();
  assert.deepEqual(drawn, ["c0", "c1", "c2"]);
  runTask();
  runTask();
  assert.deepEqual(drawn, ["c0", "c1", "c2", "c3", "c4"]);
  assert.equal(tasks.length, 0);
  assert.equal(q.has(charts[4]), false);
});

test("DrawQueue: a chart scrolled into view jumps the queue; one asked twice draws once", () => {
  const { q, drawn, charts, runTask } = fixture([0, 1000, 1600, 2200]);
  q.add(charts);
  assert.deepEqual(drawn, ["c0"]);
  charts[3].top = 100; // the user scrolled to the last chart
  runTask();
  assert.deepEqual(drawn, ["c0", "c3"]);
  q.add([charts[1]]); // asked again while waiting
  runTask();
  runTask();
  assert.deepEqual(drawn, ["c0", "c3", "c1", "c2"]);
});

test("DrawQueue.stop drops what waits; flush draws it all now", () => {
  const a = fixture([0, 1000, 1600]);
  a.q.add(a.charts);
  a.q.flush();
  assert.deepEqual(a.drawn, ["c0", "c1", "c2"]);
  const b = fixture([0, 1000, 1600]);
  b.q.add(b.charts);
  b.q.stop();
  b.runTask();
  assert.deepEqual(b.drawn, ["c0"]);
});
