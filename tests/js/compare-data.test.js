// Compare like for like (issue 29, item 4): the default groups are the runs' distinct configs
// (the seed aside), a coarser grouping flags what its groups mix, and a group's mean stops
// where its shortest run stops.
import assert from "node:assert/strict";
import test from "node:test";
import {
  clampSmoothing,
  compareHash,
  compareView,
  finalStats,
  groupCount,
  groupCurve,
  groupRuns,
  LIKE_GROUP,
  likeKey,
  mixedFields,
  mixedText,
  PAPER_GROUP,
  paperColours,
  referenceLevels,
  varyingFields,
} from "../../static/js/compare-data.js";

const config = (over = {}) => ({
  seed: 0,
  expert: "deterministic",
  latents: 3,
  latent: { epochs: 5 },
  remap: { steps: 100 },
  ...over,
});
const run = (id, over = {}) => ({
  id,
  status: "succeeded",
  env: "CartPole-v1",
  method: "ilpo-mp",
  final_return: 100 + id,
  config: config(),
  ...over,
});
const labels = (runs, field) => [...groupRuns(runs, field).get("CartPole-v1").keys()];

test("the default groups: one per config, the seed, name and threads aside", () => {
  const a = run(1);
  const b = run(2, { config: config({ seed: 1, threads: 4, name: "x" }) });
  const longer = run(3, { config: config({ latent: { epochs: 10 } }) });
  const wider = run(4, { config: config({ latents: 4 }) });
  assert.equal(likeKey(a), likeKey(b));
  assert.notEqual(likeKey(a), likeKey(longer));
  const groups = groupRuns([wider, longer, b, a]).get("CartPole-v1");
  assert.deepEqual(
    [...groups.values()].map((g) => g.map((r) => r.id)),
    [[1, 2], [3], [4]],
  );
  assert.deepEqual(labels([a, b, longer, wider]), [
    "ILPO-MP · deterministic · latent.epochs = 5 · latents = 3",
    "ILPO-MP · deterministic · latent.epochs = 10 · latents = 3",
    "ILPO-MP · deterministic · latent.epochs = 5 · latents = 4",
  ]);
  // alike runs: the paper's label alone
  assert.deepEqual(labels([a, b]), ["ILPO-MP · deterministic"]);
  assert.equal(groupRuns([a]).size, 1);
  assert.equal(LIKE_GROUP, "config");
});

test("an external run's method and env count; a field only one run has makes it differ", () => {
  const a = run(1, { config: { seed: 0, latents: 3 } });
  const b = run(2, { method: "ilpo", config: { seed: 1, latents: 3 } });
  const c = run(3, { config: { seed: 2, latents: 3, noise: 0.2 } });
  assert.deepEqual(
    varyingFields([a, b, c]).map((f) => f.path),
    ["method", "noise"],
  );
  assert.equal(groupRuns([a, b, c]).get("CartPole-v1").size, 3);
});

test("a coarser grouping keeps them together and says what each group mixes", () => {
  const a = run(1);
  const b = run(2, { config: config({ seed: 1, latent: { epochs: 10 }, latents: 4 }) });
  const paper = groupRuns([a, b], PAPER_GROUP).get("CartPole-v1");
  assert.equal(paper.size, 1);
  const mixed = mixedFields([...paper.values()][0]);
  assert.deepEqual(mixed, [
    { path: "latent.epochs", values: [5, 10] },
    { path: "latents", values: [3, 4] },
  ]);
  assert.equal(mixedText(mixed), "latent.epochs 5 / 10, latents 3 / 4");
  assert.deepEqual(mixedFields([a, run(3, { config: config({ seed: 7 }) })]), []);
});

test("the mean only where every run of the group has a point, its n shown", () => {
  const long = { x: [0, 10, 20, 30], y: [0, 10, 20, 30] };
  const short = { x: [0, 10], y: [2, 12] };
  const m = groupCurve([long, short, null]);
  assert.deepEqual(m.steps, [0, 10]);
  assert.deepEqual(m.mean, [1, 11]);
  assert.deepEqual(m.n, [2, 2]);
  assert.ok(
    m.std.every((s) => s > 0),
    "a band wherever the mean is drawn",
  );
  // one run: its own curve, n = 1
  assert.deepEqual(groupCurve([short]).n, [1, 1]);
  assert.deepEqual(groupCurve([]).steps, []);
});

test("the page's view: groups, colours, counts, mixed groups only when coarser", () => {
  const series = {
    1: { steps: [0, 50, 100], values: [0, 5, 10] },
    2: { steps: [0, 50], values: [2, 7] },
    3: { steps: [0, 50, 100], values: [1, 1, 1] },
  };
  const runs = [run(1), run(2, { config: config({ seed: 1 }) }), run(3, { config: config({ latents: 4 }) })];
  const colors = { palette: ["#p0", "#p1", "#p2"], paper: { "ilpo-mp|deterministic": "#green" } };
  const view = compareView(runs, (id) => series[id], { group: LIKE_GROUP, x: "env", smoothing: 0 }, colors);
  const [g1, g2] = view.envs[0].groups;
  assert.deepEqual(
    g1.members.map((r) => r.id),
    [1, 2],
  );
  assert.deepEqual(g1.mean.steps, [0, 50], "not past the shorter run");
  assert.deepEqual([g1.mixed, groupCount(g1), groupCount(g2)], [[], "n=2", "n=1"]);
  assert.deepEqual([g1.color, g2.color], ["#p0", "#p1"], "two groups of one method: the palette");
  const paper = compareView(runs, (id) => series[id], { group: PAPER_GROUP, x: "env", smoothing: 0 }, colors);
  const [all] = paper.envs[0].groups;
  assert.equal(all.color, "#green");
  assert.equal(groupCount(all), "n=3 runs, 2 seeds, mixed", "runs 1 and 3 share seed 0");
  assert.deepEqual(
    all.mixed.map((f) => f.path),
    ["latents"],
  );
  assert.ok(paperColours(groupRuns(runs, PAPER_GROUP).get("CartPole-v1")));
});

test("references, final returns and the URL", () => {
  const runs = [
    run(1, { summary: { expert_return: 500, random_return: 20 } }),
    run(2, { summary: { expert_return: 490, random_return: 22 } }),
    run(3, { final_return: null }),
  ];
  assert.deepEqual(referenceLevels(runs), { experts: [{ kind: "deterministic", value: 495 }], random: 21 });
  const f = finalStats(runs);
  assert.deepEqual([f.n, f.mean, f.min, f.max], [2, 101.5, 101, 102]);
  assert.ok(Math.abs(f.std - Math.SQRT1_2) < 1e-12);
  assert.equal(finalStats([run(4, { final_return: null })]).mean, null);
  assert.equal(compareHash([1, 2], { group: LIKE_GROUP, x: "env", smoothing: 0 }), "#/compare?ids=1,2");
  assert.equal(
    compareHash([3], { group: PAPER_GROUP, x: "total", smoothing: 0.5 }),
    "#/compare?ids=3&group=paper&x=total&smooth=0.5",
  );
  assert.deepEqual(
    [clampSmoothing("0.5"), clampSmoothing(2), clampSmoothing("x"), clampSmoothing(null)],
    [0.5, 0.99, 0, 0],
  );
});
