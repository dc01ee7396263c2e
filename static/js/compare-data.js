// @ts-check
// Compare's data, pure: runs grouped by environment first (one axis per environment), then
// like for like: by default every config field that differs between the runs makes its own
// group (the seed, a name, tags and output paths aside), so runs of other budgets or another
// |Z| are never averaged together; a coarser grouping the user picks flags each group that
// mixes configs. Seeds counted as distinct seeds; a group's mean only where every one of its
// runs has a point; the config diff of the compared runs; the x axis; the CSV of what the page
// shows. Unit-tested in tests/js/.
import { getPath, leaves } from "./columns.js";
import { methodLabel } from "./format.js";
import { aggregate, ema } from "./series.js";

/** @typedef {import("./api.js").Run} Run */
/** @typedef {import("./series.js").Series} Series */
/** @typedef {import("./series.js").Aggregate} Aggregate */
/** A run's curve on the chosen x axis. @typedef {{ x: number[], y: (number | null)[] }} Curve */
/** A config field whose values differ, with one value per run (or per distinct value). @typedef {{ path: string, values: unknown[] }} FieldValues */

/** The default: one group per distinct config (but the fields of LIKE_IGNORED). */
export const LIKE_GROUP = "config";
/** "paper" groups as the paper does: method and expert kind (Figs. 5 and 8). */
export const PAPER_GROUP = "paper";

/**
 * Config fields that say how a run was named, seeded, logged or where it wrote, not what was
 * trained: runs that differ only in these are alike (the seed is what a group averages over).
 */
export const LIKE_IGNORED = new Set(["seed", "name", "tags", "out", "out_dir", "threads", "log_every"]);

/** @param {string} path */
const ignored = (path) => LIKE_IGNORED.has(path) || LIKE_IGNORED.has(path.split(".")[0]);

/** @param {unknown} v */
const valueText = (v) => (v === undefined || v === null ? "–" : Array.isArray(v) ? v.join(",") : String(v));

/**
 * What makes runs alike: the config's leaves, without LIKE_IGNORED, with the run's method and
 * environment where the config lacks them (an external run's config holds what its script sent).
 * @param {Run} run
 * @returns {Map<string, unknown>} path -> value
 */
export function likeFields(run) {
  const out = new Map();
  const c = run.config || {};
  for (const [path, v] of leaves({ env: run.env, method: run.method, ...c })) if (!ignored(path)) out.set(path, v);
  return out;
}

/** @param {Run} run */
export function likeKey(run) {
  return JSON.stringify([...likeFields(run)].sort(([a], [b]) => (a < b ? -1 : a > b ? 1 : 0)));
}

/**
 * The alike-fields whose values differ across `runs` (a field a run lacks counts as a value),
 * each with its distinct values in first-seen order of ascending run id.
 * @param {Run[]} runs
 * @returns {FieldValues[]}
 */
export function varyingFields(runs) {
  const fields = [...runs].sort((a, b) => a.id - b.id).map(likeFields);
  const paths = new Set(fields.flatMap((f) => [...f.keys()]));
  /** @type {FieldValues[]} */
  const out = [];
  for (const path of [...paths].sort()) {
    const seen = new Map();
    for (const f of fields) {
      const v = f.get(path);
      const k = JSON.stringify(v ?? null);
      if (!seen.has(k)) seen.set(k, v);
    }
    if (seen.size > 1) out.push({ path, values: [...seen.values()] });
  }
  return out;
}

/** @param {Run} run */
const paperLabel = (run) => `${methodLabel(run.method)} · ${run.config?.expert || "?"}`;

/**
 * A run's group label under `field`: the paper's (method · expert), a config or summary field
 * (`latent.epochs = 10`), or, for LIKE_GROUP, the paper's label and each field of `varying`
 * besides the environment, method and expert (`ILPO-MP · deterministic · latent.epochs = 10`).
 * @param {Run} run
 * @param {string} [field]
 * @param {string[]} [varying]  the paths that tell this environment's groups apart (LIKE_GROUP)
 */
export function groupValue(run, field = LIKE_GROUP, varying = []) {
  const c = run.config || {};
  if (!field || field === PAPER_GROUP) return paperLabel(run);
  if (field === LIKE_GROUP) {
    const own = likeFields(run);
    const rest = varying
      .filter((p) => p !== "env" && p !== "method" && p !== "expert")
      .map((p) => `${p} = ${valueText(own.get(p))}`);
    return [paperLabel(run), ...rest].join(" · ");
  }
  const v = field.startsWith("summary.") ? getPath(run.summary || {}, field.slice(8)) : getPath(c, field);
  if (v === undefined || v === null) return `${field} = –`;
  return `${field} = ${valueText(v)}`;
}

/**
 * The paper's colour key of a run ("ilpo-mp|noisy"), for paper grouping.
 * @param {Run} run
 */
export function paperKey(run) {
  return `${run.method || "?"}|${run.config?.expert || "?"}`;
}

/**
 * Whether an environment's groups take the paper's colours: each group is of one method and
 * expert kind, and no two groups share them (otherwise the palette, by group).
 * @param {Map<string, Run[]>} groups
 */
export function paperColours(groups) {
  const keys = [];
  for (const members of groups.values()) {
    const own = new Set(members.map(paperKey));
    if (own.size !== 1) return false;
    keys.push(...own);
  }
  return new Set(keys).size === keys.length;
}

/**
 * Map env -> Map group label -> runs (both in first-seen order of ascending run id).
 * @param {Run[]} runs
 * @param {string} [field]  LIKE_GROUP (the default), PAPER_GROUP or a config / `summary.` path
 * @returns {Map<string, Map<string, Run[]>>}
 */
export function groupRuns(runs, field = LIKE_GROUP) {
  /** @type {Map<string, Run[]>} */
  const byEnv = new Map();
  for (const r of [...runs].sort((a, b) => a.id - b.id)) {
    const env = r.env || "?";
    const list = byEnv.get(env) || [];
    list.push(r);
    byEnv.set(env, list);
  }
  const out = new Map();
  for (const [env, list] of byEnv) {
    const varying = field === LIKE_GROUP ? varyingFields(list).map((f) => f.path) : [];
    /** @type {Map<string, Run[]>} */
    const groups = new Map();
    const labelOfKey = new Map(); // like groups: two configs never share a label
    for (const r of list) {
      let g = groupValue(r, field, varying);
      if (field === LIKE_GROUP) {
        const key = likeKey(r);
        if (!labelOfKey.has(key)) {
          let label = g;
          for (let i = 2; [...labelOfKey.values()].includes(label); i += 1) label = `${g} (${i})`;
          labelOfKey.set(key, label);
        }
        g = labelOfKey.get(key);
      }
      const members = groups.get(g) || [];
      members.push(r);
      groups.set(g, members);
    }
    out.set(env, groups);
  }
  return out;
}

/**
 * What a group mixes: its runs' alike-fields that differ (none for a like-for-like group).
 * @param {Run[]} members
 */
export function mixedFields(members) {
  return varyingFields(members);
}

/**
 * A mixed group in words: "latent.epochs 2 / 1, latents 3 / 4".
 * @param {FieldValues[]} mixed
 */
export function mixedText(mixed) {
  return mixed.map((f) => `${f.path} ${f.values.map(valueText).join(" / ")}`).join(", ");
}

/**
 * Distinct seeds of a group's runs: two runs of seed 0 are one seed, repeated.
 * @param {Run[]} members
 */
export function seedsOf(members) {
  const seeds = new Set();
  for (const r of members) {
    const s = r.config?.seed;
    seeds.add(s === undefined || s === null ? `run ${r.id}` : s);
  }
  return { n: seeds.size, runs: members.length, repeats: members.length - seeds.size };
}

/**
 * Config fields whose values differ across the runs: [{path, values: [per run]}].
 * @param {Run[]} runs
 * @returns {FieldValues[]}
 */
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

/**
 * Budget fields of a run below the paper's defaults: [{path, value, paper}].
 * @param {Run} run
 * @param {Record<string, unknown> | null} defaults
 * @returns {{ path: string, value: number, paper: number }[]}
 */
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

/** @typedef {{ label: string, of: (step: number, run: Run) => number }} XMode */
/** @type {Record<string, XMode>} */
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

/**
 * A run's curve mapped to the x axis and smoothed ({steps, values} in, {x, y} out).
 * @param {Run} run
 * @param {Series | null | undefined} series
 * @param {{ xMode?: string, smoothing?: number }} [opts]
 * @returns {Curve | null}
 */
export function curveOf(run, series, { xMode = "env", smoothing = 0 } = {}) {
  if (!series || !series.steps.length) return null;
  const mode = X_MODES[xMode] || X_MODES.env;
  const x = series.steps.map((s) => mode.of(s, run));
  const y = smoothing > 0 ? ema(series.values, smoothing) : series.values.slice();
  return { x, y };
}

/**
 * Mean ± std of a group's curves on the chosen x axis, only where every curve has a point:
 * past the shortest run's last step (or before the latest first step) the "mean" would be
 * the mean of fewer runs, down to one run drawn as if it were the group's. `n` says how many.
 * @param {(Curve | null)[]} curves
 * @returns {Aggregate}
 */
export function groupCurve(curves) {
  const present = curves.filter((c) => c !== null);
  const all = aggregate(present.map((c) => ({ steps: c.x, values: c.y })));
  const keep = all.n.map((n) => n === present.length);
  /** @template T @param {T[]} xs */
  const pick = (xs) => xs.filter((_, i) => keep[i]);
  return { steps: pick(all.steps), mean: pick(all.mean), std: pick(all.std), n: pick(all.n) };
}

/**
 * One group as the page draws it.
 * @typedef {object} GroupView
 * @property {string} label
 * @property {Aggregate | null} mean  null: no point where all its runs have one
 * @property {{ id: number, seed: unknown, curve: Curve | null }[]} runs
 * @property {{ n: number, runs: number, repeats: number }} seeds
 * @property {Run[]} members
 * @property {string} color
 * @property {FieldValues[]} mixed  the config fields its runs differ in (empty: alike)
 */
/** @typedef {{ env: string, groups: GroupView[] }} EnvView */
/** @typedef {{ envs: EnvView[] }} CompareView */
/** @typedef {{ group: string, x: string, smoothing: number }} CompareOptions */

/**
 * What the page draws: per environment, per group, its runs' curves and their mean.
 * @param {Run[]} runs
 * @param {(id: number) => Series | null | undefined} returnOf  a run's `eval/return` series
 * @param {CompareOptions} opts
 * @param {{ palette: string[], paper: Record<string, string> }} colors
 * @returns {CompareView}
 */
export function compareView(runs, returnOf, opts, colors) {
  /** @type {CompareView} */
  const view = { envs: [] };
  let gi = 0; // the palette runs on across environments: a colour names one group on the page
  for (const [env, groups] of groupRuns(runs, opts.group)) {
    const paper = paperColours(groups);
    /** @type {EnvView} */
    const envView = { env, groups: [] };
    for (const [label, members] of groups) {
      const fallback = colors.palette[gi % colors.palette.length];
      gi += 1;
      const runCurves = members.map((r) => ({
        id: r.id,
        seed: r.config?.seed,
        curve: curveOf(r, returnOf(r.id), { xMode: opts.x, smoothing: opts.smoothing }),
      }));
      const mean = groupCurve(runCurves.map((c) => c.curve));
      envView.groups.push({
        label,
        mean: mean.steps.length ? mean : null,
        runs: runCurves,
        seeds: seedsOf(members),
        members,
        color: (paper && colors.paper[paperKey(members[0])]) || fallback,
        mixed: opts.group === LIKE_GROUP ? [] : mixedFields(members),
      });
    }
    view.envs.push(envView);
  }
  return view;
}

/**
 * The legend's count of a group: "n=3", or "n=3 runs, 2 seeds" when a seed repeats; "mixed"
 * when its runs differ in config.
 * @param {GroupView} g
 */
export function groupCount(g) {
  const { seeds } = g;
  const n = `n=${seeds.runs}${seeds.repeats ? ` runs, ${seeds.n} seed${seeds.n === 1 ? "" : "s"}` : ""}`;
  return g.mixed.length ? `${n}, mixed` : n;
}

/**
 * The reference levels of an environment's runs: each expert kind's mean expert return and
 * the mean random-policy return (from the runs' summaries).
 * @param {Run[]} runs
 * @returns {{ experts: { kind: string, value: number }[], random: number | null }}
 */
export function referenceLevels(runs) {
  /** @param {number[]} xs */
  const mean = (xs) => (xs.length ? xs.reduce((a, b) => a + b, 0) / xs.length : null);
  /** @type {Map<string, number[]>} */
  const byKind = new Map();
  const randoms = [];
  for (const r of runs) {
    const s = r.summary;
    if (typeof s?.random_return === "number") randoms.push(s.random_return);
    if (typeof s?.expert_return !== "number") continue;
    const kind = r.config?.expert || "?";
    byKind.set(kind, [...(byKind.get(kind) || []), s.expert_return]);
  }
  const experts = [...byKind].map(([kind, es]) => ({ kind, value: /** @type {number} */ (mean(es)) }));
  return { experts, random: mean(randoms) };
}

/**
 * A group's final returns: mean, sample std (two runs or more), min and max of those that have one.
 * @param {Run[]} members
 */
export function finalStats(members) {
  const finals = members.map((r) => r.final_return).filter((v) => typeof v === "number");
  if (!finals.length) return { n: 0, mean: null, std: null, min: null, max: null };
  const m = finals.reduce((a, b) => a + b, 0) / finals.length;
  const sd = finals.length > 1 ? Math.sqrt(finals.reduce((a, b) => a + (b - m) ** 2, 0) / (finals.length - 1)) : null;
  return { n: finals.length, mean: m, std: sd, min: Math.min(...finals), max: Math.max(...finals) };
}

/**
 * Long-format CSV rows of what the compare page draws: group means and every run.
 * @param {CompareView} view
 * @returns {unknown[][]}
 */
export function compareRows(view) {
  /** @type {unknown[][]} */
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

/**
 * Smoothing from the URL or storage: a number in [0, 0.99], else 0 (off).
 * @param {unknown} value
 */
export function clampSmoothing(value) {
  const v = Number(value ?? 0);
  return Number.isFinite(v) ? Math.max(0, Math.min(0.99, v)) : 0;
}

/**
 * The page's URL for its runs and options (the defaults left out).
 * @param {number[]} ids
 * @param {CompareOptions} opts
 */
export function compareHash(ids, opts) {
  const q = new URLSearchParams({ ids: ids.join(",") });
  if (opts.group !== LIKE_GROUP) q.set("group", opts.group);
  if (opts.x !== "env") q.set("x", opts.x);
  if (opts.smoothing) q.set("smooth", String(opts.smoothing));
  return `#/compare?${q.toString().replace(/%2C/g, ",")}`;
}
