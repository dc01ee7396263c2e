// Unit tests of the seed-level statistics the sweep and Compare pages draw (seed-stats-data.js):
// the same definitions as ilpo/stats.py, hand-computed.
import assert from "node:assert/strict";
import { test } from "node:test";
import {
  bootstrapCI,
  fromCompareView,
  fromSweep,
  fromValues,
  improvement,
  iqm,
  mean,
  median,
  profile,
  profileGrid,
  rng,
} from "../../static/js/seed-stats-data.js";

test("iqm drops the floor(n/4) lowest and highest, as ilpo.stats.iqm", () => {
  assert.equal(iqm([1, 2, 3, 4]), 2.5);
  assert.equal(iqm([8, 1, 7, 2, 6, 3, 5, 4]), 4.5);
  assert.equal(iqm([0, 0, 0, 100]), 0);
  assert.equal(iqm([1, 2, 10]), 13 / 3);
  assert.throws(() => iqm([]));
  assert.equal(median([3, 1, 2]), 2);
  assert.equal(median([4, 1, 2, 3]), 2.5);
});

test("improvement counts ties one half", () => {
  assert.equal(improvement([1, 2, 3], [2, 2]), 0.5);
  assert.equal(improvement([5, 6], [1, 2, 3]), 1);
  assert.equal(improvement([1], [5, 6]), 0);
});

test("the bootstrap is seeded, stratified and brackets the estimate", () => {
  const a = rng(7);
  const b = rng(7);
  assert.deepEqual([a(), a(), a()], [b(), b(), b()]);
  const x = [-200, -180, -150, -199, -120];
  const ci = bootstrapCI([x], mean);
  assert.deepEqual(ci, bootstrapCI([x], mean));
  assert.notDeepEqual(ci, bootstrapCI([x], mean, { seed: 1 }));
  assert.ok(ci[0] <= mean(x) && mean(x) <= ci[1]);
  assert.ok(ci[0] >= -200 && ci[1] <= -120);
  assert.equal(bootstrapCI([[1]], mean), null); // one seed: no interval
  const sizes = new Set();
  bootstrapCI(
    [x, [1, 2]],
    (p, q) => {
      sizes.add(`${p.length},${q.length}`);
      return mean(p) - mean(q);
    },
    { reps: 20 },
  );
  assert.deepEqual([...sizes], ["5,2"]);
});

test("profile: the fraction of seeds above each score", () => {
  assert.deepEqual(profile([0, 0.5, 1, 1], [-0.1, 0, 0.5, 0.9, 1]), [1, 0.75, 0.5, 0.5, 0]);
  const grid = profileGrid([{ scores: [-0.5, 2] }], 6);
  assert.equal(grid[0], -0.5);
  assert.equal(grid.at(-1), 2);
});

test("fromSweep reads the server's numbers and fills the matrix both ways", () => {
  const g = (group, values) => ({
    group,
    returns: { values, mean: { value: mean(values), ci95: null }, iqm: { value: iqm(values), ci95: null } },
    scores: { values: values.map((v) => (v + 200) / 100), iqm: { value: 0, ci95: null } },
  });
  const sweep = {
    env: "MountainCar-v0",
    groups: [g("a", [-150, -140]), g("b", [-200, -190]), { group: "c", returns: null, scores: null }],
    comparisons: [{ a: "a", b: "b", improvement: { value: 0.75, ci95: [0.5, 1] } }],
  };
  const model = fromSweep(
    sweep,
    (x) => x.group,
    () => "#000",
  );
  assert.deepEqual(
    model.groups.map((x) => x.values.length),
    [2, 2, 0],
  );
  assert.deepEqual(model.poi.get("a|b"), { value: 0.75, ci95: [0.5, 1] });
  assert.deepEqual(model.poi.get("b|a"), { value: 0.25, ci95: [0, 0.5] });
  assert.equal(model.poi.get("a|c"), undefined);
});

test("fromValues computes the same here, P(X > Y) within an environment only", () => {
  const model = fromValues([
    { key: "e1|a", env: "e1", name: "a", values: [1, 2, 3, null], scores: [0.1, 0.2, 0.3] },
    { key: "e1|b", env: "e1", name: "b", values: [0, 0.5], scores: [0, 0.05] },
    { key: "e2|c", env: "e2", name: "c", values: [10], scores: [1] },
  ]);
  assert.deepEqual(model.groups[0].values, [1, 2, 3]);
  assert.equal(model.groups[0].iqm.value, 2);
  assert.ok(model.groups[0].mean.ci95);
  assert.equal(model.groups[2].mean.ci95, null);
  assert.equal(model.poi.get("e1|a|e1|b").value, 1);
  assert.equal(model.poi.get("e1|a|e2|c"), undefined);
  const view = {
    envs: [
      {
        env: "e1",
        groups: [{ label: "ILPO", color: "#111", members: [{ final_return: 5 }, { final_return: null }] }],
      },
    ],
  };
  const fromView = fromCompareView(view, () => 0.5);
  assert.deepEqual(fromView.groups[0].values, [5]);
  assert.deepEqual(fromView.groups[0].scores, [0.5]); // an unfinished run has no score
});
