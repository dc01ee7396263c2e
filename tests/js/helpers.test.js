// Unit tests of the dashboard's pure helpers: `node --test tests/js/` (no browser).
import assert from "node:assert/strict";
import { test } from "node:test";
import {
  availableColumns,
  columnById,
  comparator,
  DEFAULT_COLUMNS,
  parseColumns,
  searchText,
} from "../../static/js/columns.js";
import {
  compareRows,
  configDiff,
  curveOf,
  groupCurve,
  groupRuns,
  PAPER_GROUP,
  reducedBudgets,
  seedsOf,
} from "../../static/js/compare-data.js";
import { countTickStep, fmtAgo, fmtElapsed, progressLabel, STATUS_TEXT, toCSV } from "../../static/js/format.js";
import { collapseState, latentsOf, outcomeOf, runVerdict, scoreOf } from "../../static/js/outcome.js";
import { aggregate, ema, pointsFor } from "../../static/js/series.js";

const verdict = (state, extra = {}) => ({
  state,
  collapsed: state === "collapsed",
  ever_collapsed: state === "collapsed" || state === "recovered",
  collapsed_fraction: 0.5,
  verdict: `${state} verdict`,
  ...extra,
});
const run = (id, over = {}) => ({
  id,
  status: "succeeded",
  env: "CartPole-v1",
  method: "ilpo-mp",
  created_at: 1000,
  config: { seed: 0, expert: "deterministic", latent: { epochs: 10 }, remap: { steps: 1000 }, dataset_size: 500 },
  ...over,
});

test("outcome: the normalized score comes first, with the raw return", () => {
  const r = run(1, { summary: { final_return: 450, expert_return: 500, random_return: 20, normalized_score: 0.9 } });
  const o = outcomeOf(r);
  assert.equal(o.level, "ok");
  assert.equal(o.text, "0.90 · 450.0");
  // computed from the returns when the server did not send it
  assert.ok(
    Math.abs(scoreOf(run(2, { summary: { final_return: 260, expert_return: 500, random_return: 20 } })) - 0.5) < 1e-9,
  );
  assert.equal(outcomeOf(run(3, { status: "running" })).text, "pending");
});

test("|Z|: the resolved number, else what the config asked for", () => {
  assert.equal(latentsOf(run(1, { summary: { latents: 5, latents_source: "paper" } })).title, "from paper");
  const asked = (latents) => latentsOf(run(2, { config: { ...run(2).config, latents } }));
  assert.deepEqual(
    [asked("paper").text, asked("auto").text, asked(4).n, asked(null).text],
    ["paper", "auto", 4, "= actions"],
  );
});

test("a random-level Acrobot run is never shown as a green verdict", () => {
  const r = run(1, {
    env: "Acrobot-v1",
    summary: {
      final_return: -500,
      expert_return: -80,
      random_return: -500,
      normalized_score: 0,
      collapse: verdict("healthy"),
    },
  });
  assert.equal(outcomeOf(r).level, "bad");
  assert.equal(collapseState(r).level, "none", "healthy latents, failed imitation: neutral, not ok");
  const v = runVerdict(r);
  assert.equal(v.level, "bad");
  assert.match(v.head, /^Imitation failed/);
  assert.match(v.text, /did not collapse/);
});

test("collapse states come from the whole phase, recovered runs say so", () => {
  const r = run(1, { summary: { collapse: verdict("recovered") } });
  assert.deepEqual([collapseState(r).level, collapseState(r).text], ["warn", "recovered"]);
  assert.match(collapseState(r).title, /50% of batches/);
  assert.equal(collapseState(run(2, { summary: { collapse: verdict("collapsed") } })).level, "bad");
  assert.equal(collapseState(run(3, { summary: { collapse: verdict("intermittent") } })).text, "intermittent");
  const good = run(4, {
    summary: {
      normalized_score: 0.95,
      final_return: 1,
      expert_return: 1,
      random_return: 0,
      collapse: verdict("recovered"),
    },
  });
  assert.equal(runVerdict(good).level, "warn", "a good score with a collapse episode is not all green");
});

test("status words: succeeded reads as finished", () => {
  assert.equal(STATUS_TEXT.succeeded, "finished");
});

test("format: ago, elapsed, progress label says what the bar shows", () => {
  assert.equal(fmtAgo(100, 130), "30 s ago");
  assert.equal(fmtAgo(100, 100 + 125), "2 min ago");
  assert.equal(fmtElapsed({ status: "running", started_at: 100 }, 190), "1 min 30 s");
  assert.equal(fmtElapsed({ status: "queued" }, 190), "–");
  const label = progressLabel({
    status: "running",
    config: { method: "ilpo-mp" },
    progress: { phase: "latent", step: 5, total: 10, fraction: 0.5 },
  });
  assert.match(label, /^58% of the run · latent learning step 5 of 10$/);
});

test("toCSV quotes what needs quoting", () => {
  assert.equal(
    toCSV([
      ["a", "b,c"],
      [1, 'say "x"'],
      [null, Number.NaN],
    ]),
    'a,"b,c"\r\n1,"say ""x"""\r\n,\r\n',
  );
});

test("columns: config fields, final metrics and run fields (a sweep_id) become columns", () => {
  const runs = [run(1, { sweep_id: 7, summary: { normalized_score: 0.5, latent: { loss_min: 0.1 } } })];
  const ids = availableColumns(runs).map((c) => c.id);
  for (const id of ["outcome", "config:latent.epochs", "summary:latent.loss_min", "run:sweep_id"])
    assert.ok(ids.includes(id), id);
  assert.equal(columnById("config:latent.epochs").text(runs[0]), "10");
  assert.equal(columnById("run:sweep_id").value(runs[0]), 7);
  assert.deepEqual(parseColumns(""), DEFAULT_COLUMNS);
  assert.deepEqual(parseColumns("seed,bogus,config:remap.steps"), ["id", "seed", "config:remap.steps"]);
  assert.match(searchText({ id: 3, name: "x", tags: ["paper"] }), /paper/);
});

test("columns sort nulls last in both directions", () => {
  const col = columnById("final_return");
  const rows = [run(1, { final_return: 3 }), run(2, { final_return: null }), run(3, { final_return: 5 })];
  assert.deepEqual(
    [...rows].sort(comparator(col, "desc")).map((r) => r.id),
    [3, 1, 2],
  );
  assert.deepEqual(
    [...rows].sort(comparator(col, "asc")).map((r) => r.id),
    [1, 3, 2],
  );
});

test("compare: one environment per axis, distinct seeds, config diff, reduced budgets", () => {
  const a = run(1);
  const b = run(2, { config: { ...run(2).config, latent: { epochs: 2 } } });
  const c = run(3, { env: "MountainCar-v0" });
  const grouped = groupRuns([c, b, a], PAPER_GROUP);
  assert.deepEqual([...grouped.keys()], ["CartPole-v1", "MountainCar-v0"]);
  const members = [...grouped.get("CartPole-v1").values()][0];
  assert.deepEqual(seedsOf(members), { n: 1, runs: 2, repeats: 1 });
  assert.deepEqual(configDiff([a, b]), [{ path: "latent.epochs", values: [10, 2] }]);
  assert.deepEqual(reducedBudgets(b, { latent: { epochs: 10 }, remap: { steps: 1000 } }), [
    { path: "latent.epochs", value: 2, paper: 10 },
  ]);
  const byEpochs = groupRuns([a, b], "latent.epochs").get("CartPole-v1");
  assert.deepEqual([...byEpochs.keys()], ["latent.epochs = 10", "latent.epochs = 2"]);
});

test("compare: x axis modes, smoothing and the CSV of what is drawn", () => {
  const r = run(1);
  const s = { steps: [0, 500, 1000], values: [0, 10, 20] };
  assert.deepEqual(curveOf(r, s, { xMode: "total" }).x, [500, 1000, 1500]);
  assert.deepEqual(curveOf(r, s, { xMode: "fraction" }).x, [0, 0.5, 1]);
  assert.deepEqual(
    curveOf(r, s, { smoothing: 0.5 }).y.map((v) => Math.round(v * 100) / 100),
    [0, 6.67, 14.29],
  );
  const mean = groupCurve([curveOf(r, s), curveOf(r, { steps: [0, 1000], values: [10, 30] })]);
  assert.deepEqual(mean.mean, [5, 15, 25]);
  const rows = compareRows({
    envs: [{ env: "CartPole-v1", groups: [{ label: "g", mean, runs: [{ id: 1, seed: 0, curve: curveOf(r, s) }] }] }],
  });
  assert.equal(rows.length, 1 + 3 + 3);
  assert.deepEqual(rows[4], ["CartPole-v1", "g", 1, 0, 0, 0, "", ""]);
});

test("series: ema is debiased, aggregate counts each curve in its range, points follow width", () => {
  for (const v of ema([1, 1, 1], 0.9)) assert.ok(Math.abs(v - 1) < 1e-12, "a constant stays constant");
  assert.ok(Math.abs(ema([2], 0.9)[0] - 2) < 1e-12);
  const agg = aggregate([
    { steps: [0, 10], values: [0, 10] },
    { steps: [0, 5], values: [2, 2] },
  ]);
  assert.deepEqual(agg.n, [2, 2, 1]);
  assert.equal(pointsFor(700), 700);
  assert.equal(pointsFor(50), 200);
  assert.equal(pointsFor(99999), 2000);
});

test("searchText finds runs by collapse verdict, expert and method (issue 29 item 16)", () => {
  const collapsed = {
    id: 4,
    method: "ilpo",
    status: "succeeded",
    config: { expert: "deterministic" },
    summary: { collapse: { state: "collapsed", verdict: "mode collapse" } },
  };
  const healthy = {
    id: 5,
    method: "ilpo-mp",
    status: "succeeded",
    config: { expert: "noisy", noise: 0.2 },
    summary: { collapse: { state: "healthy", verdict: "no mode collapse" } },
  };
  const hits = (q) => [collapsed, healthy].filter((r) => searchText(r).includes(q)).map((r) => r.id);
  assert.deepEqual(hits("collapsed"), [4]);
  assert.deepEqual(hits("no collapse"), [5]);
  assert.deepEqual(hits("noisy"), [5]);
  assert.deepEqual(hits("deterministic"), [4]);
  assert.deepEqual(hits("ilpo-mp"), [5]);
});

test("runVerdict: a live collapse under the red alert is not a second red box (issue 29.10)", () => {
  const run = { id: 1, status: "running", config: {} };
  assert.equal(runVerdict(run, { flagged: true }).level, "bad");
  const under = runVerdict(run, { flagged: true, alerted: true });
  assert.notEqual(under.level, "bad");
  assert.doesNotMatch(under.head, /mode collapse/i);
});

test("unique-latent and count axes tick whole numbers, a handful of them for a large |Z|", () => {
  assert.equal(countTickStep(2), 1);
  assert.equal(countTickStep(5), 1);
  assert.equal(countTickStep(20), 4); // 0, 4, ..., 20: six labels, not 21
  for (const Z of [1, 3, 7, 12, 20, 64]) {
    const step = countTickStep(Z);
    assert.ok(Number.isInteger(step) && Z / step <= 5, `${Z}: ${step}`);
  }
});
