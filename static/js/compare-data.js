// Compare's data, pure: runs grouped by environment first (one axis per environment), then by
// a chosen field; seeds counted as distinct seeds; the config diff of the compared runs; the
// x axis; the CSV of what the page shows. Unit-tested in tests/js/.
import { getPath, leaves } from "./columns.js";
import { methodLabel } from "./format.js";
import { aggregate, ema } from "./series.js";

/** "paper" groups as the paper does: method and expert kind (Figs. 5 and 8). */
export const PAPER_GROUP = "paper";

export function groupValue(run, field) {
  const c = run.config || {};
  if (!field || field === PAPER_GROUP) return `${methodLabel(run.method)} · ${c.expert || "?"}`;
  const v = field.startsWith("summary.") ? getPath(run.summary || {}, field.slice(8)) : getPath(c, field);
  if (v === undefined || v === null) return `${field} = –`;
  return `${field} = ${Array.isArray(v) ? v.join(",") : v}`;
}

/** The paper's colour key of a run ("ilpo-mp|noisy"), for paper grouping. */
export function paperKey(run) {
  return `${run.method || "?"}|${run.config?.expert || "?"}`;
}

/** Map env -> Map group label -> runs (both in first-seen order of ascending run id). */
export function groupRuns(runs, field = PAPER_GROUP) {
  const out = new Map();
  for (const r of [...runs].sort((a, b) => a.id - b.id)) {
    const env = r.env || "?";
    if (!out.has(env)) out.set(env, new Map());
    const groups = out.get(env);
    const g = groupValue(r, field);
    if (!groups.has(g)) groups.set(g, []);
    groups.get(g).push(r);
  }
  return out;
}

/** Distinct seeds of a group's runs: two runs of seed 0 are one seed, repeated. */
export function seedsOf(members) {
  const seeds = new Set();
  for (const r of members) {
    const s = r.config?.seed;
    seeds.add(s === undefined || s === null ? `run ${r.id}` : s);
  }
  return { n: seeds.size, runs: members.length, repeats: members.length - seeds.size };
}

/** Config fields whose values differ across the runs: [{path, values: [per run]}]. */
export function configDiff(runs) {
  const paths = new Set();
  for (const r of runs) for (const [p] of leaves(r.config)) paths.add(p);
  const out = [];
  for (const path of [...paths].sort()) {
    const values = runs.map((r) => getPath(r.config || {}, path));
    const keys = new Set(values.map((v) => JSON.stringify(v ?? null)));
    if (keys.size > 1) out.push({ path, values });
  }
  return out;
}

/** Budget fields of a run below the paper's defaults: [{path, value, paper}]. */
export function reducedBudgets(run, defaults) {
  if (!defaults) return [];
  const out = [];
  for (const [path, d] of leaves(defaults)) {
    if (typeof d !== "number" || !/(steps|epochs|size|episodes|repeats)$/.test(path)) continue;
    const v = getPath(run.config || {}, path);
    if (typeof v === "number" && v < d) out.push({ path, value: v, paper: d });
  }
  return out;
}

export const X_MODES = {
  env: { label: "environment steps of remapping", of: (step) => step },
  total: {
    label: "environment steps incl. the demonstrations",
    of: (step, run) => step + (run.config?.dataset_size || 0),
  },
  fraction: {
    label: "fraction of the run's remapping budget",
    of: (step, run) => step / Math.max(1, run.config?.remap?.steps || 1),
  },
};

/** A run's curve mapped to the x axis and smoothed ({steps, values} in, {x, y} out). */
export function curveOf(run, series, { xMode = "env", smoothing = 0 } = {}) {
  if (!series || !series.steps.length) return null;
  const mode = X_MODES[xMode] || X_MODES.env;
  const x = series.steps.map((s) => mode.of(s, run));
  const y = smoothing > 0 ? ema(series.values, smoothing) : series.values.slice();
  return { x, y };
}

/** Mean ± std of a group's curves on the chosen x axis. */
export function groupCurve(curves) {
  return aggregate(curves.filter(Boolean).map((c) => ({ steps: c.x, values: c.y })));
}

/** Long-format CSV rows of what the compare page draws: group means and every run. */
export function compareRows(view) {
  const rows = [["env", "group", "run", "seed", "x", "y", "std", "n"]];
  for (const env of view.envs) {
    for (const g of env.groups) {
      const m = g.mean;
      if (m)
        for (let i = 0; i < m.steps.length; i += 1)
          rows.push([env.env, g.label, "mean", "", m.steps[i], m.mean[i], m.std[i], m.n[i]]);
      for (const r of g.runs) {
        if (!r.curve) continue;
        for (let i = 0; i < r.curve.x.length; i += 1)
          rows.push([env.env, g.label, r.id, r.seed ?? "", r.curve.x[i], r.curve.y[i], "", ""]);
      }
    }
  }
  return rows;
}
