// The runs table's state (runs-data.js): the URL round trip, filters and order, live messages.
import assert from "node:assert/strict";
import test from "node:test";
import { DEFAULT_COLUMNS } from "../../static/js/columns.js";
import {
  applyLiveEvent,
  applyLiveProgress,
  countText,
  runsHash,
  sortedBy,
  viewFromQuery,
  visibleRuns,
} from "../../static/js/runs-data.js";

const run = (id, over = {}) => ({
  id,
  status: "succeeded",
  env: "CartPole-v1",
  method: "ilpo-mp",
  name: null,
  tags: [],
  created_at: 1000 + id,
  final_return: 100 + id,
  config: { seed: 0, expert: "deterministic" },
  ...over,
});

test("the view round-trips through the URL, defaults left out", () => {
  const v = viewFromQuery({});
  assert.deepEqual(v, { status: "", env: "", method: "", text: "", sort: "id", dir: "desc", cols: DEFAULT_COLUMNS });
  assert.equal(runsHash(v), "#/runs");
  const q = {
    status: "active",
    env: "CartPole-v1",
    q: "paper",
    sort: "seed",
    dir: "asc",
    cols: "id,config:latent.epochs",
  };
  const hash = runsHash(viewFromQuery(q));
  assert.equal(hash, "#/runs?status=active&env=CartPole-v1&q=paper&sort=seed&dir=asc&cols=id,config:latent.epochs");
  assert.deepEqual(viewFromQuery(Object.fromEntries(new URLSearchParams(hash.split("?")[1]))), viewFromQuery(q));
  // stored columns when the URL has none; a bad direction reads as the default
  assert.deepEqual(viewFromQuery({ dir: "sideways" }, "id,seed").cols, ["id", "seed"]);
  assert.equal(viewFromQuery({ dir: "sideways" }).dir, "desc");
});

test("sorting: the same column flips, a new one starts in its own direction", () => {
  const v = viewFromQuery({});
  assert.deepEqual(sortedBy(v, "id"), { sort: "id", dir: "asc" });
  assert.deepEqual(sortedBy(v, "env"), { sort: "env", dir: "asc" });
  assert.deepEqual(sortedBy(v, "final_return"), { sort: "final_return", dir: "desc" });
});

test("filters and order", () => {
  const runs = [
    run(1),
    run(2, { status: "running", name: "paper-a" }),
    run(3, { env: "MountainCar-v0", method: "ilpo", final_return: null }),
    run(4, { status: "queued", tags: ["paper"] }),
  ];
  const ids = (q) => visibleRuns(runs, viewFromQuery(q)).map((r) => r.id);
  assert.deepEqual(ids({}), [4, 3, 2, 1]);
  assert.deepEqual(ids({ status: "active" }), [4, 2]);
  assert.deepEqual(ids({ status: "succeeded", env: "CartPole-v1" }), [1]);
  assert.deepEqual(ids({ method: "ilpo" }), [3]);
  assert.deepEqual(ids({ q: "PAPER" }), [4, 2]);
  assert.deepEqual(ids({ sort: "final_return", dir: "asc" }), [1, 2, 4, 3], "no return: last");
  assert.deepEqual(ids({ sort: "bogus" }), [4, 3, 2, 1], "an unknown column sorts by id");
});

test("live progress and collapse flags patch an active run only", () => {
  const r = run(1, { status: "running", live: { collapsed: false } });
  const d = { job_id: 1, phase: "latent", step: 5, total: 10, fraction: 0.5, live: { unique: 2 } };
  assert.ok(applyLiveProgress(r, d));
  assert.deepEqual(r.progress, { phase: "latent", step: 5, total: 10, fraction: 0.5 });
  assert.deepEqual(r.live, { collapsed: false, unique: 2 });
  assert.ok(applyLiveEvent(r, { job_id: 1, kind: "collapse", time: 0, message: "" }));
  assert.equal(r.live.collapsed, true);
  assert.equal(applyLiveEvent(r, { job_id: 1, kind: "note", time: 0, message: "" }), false);
  const done = run(2);
  assert.equal(applyLiveProgress(done, d), false);
  assert.equal(done.progress, undefined, "a finished run keeps its record");
});

test("the footer's count", () => {
  assert.equal(countText(0, 0, 0), "");
  assert.equal(countText(1, 1, 1), "1 of 1 run shown");
  assert.equal(countText(3, 10, 12), "3 of 10 runs shown (newest 10 of 12)");
});
