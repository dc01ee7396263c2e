// @ts-check
// Seed-level statistics for the sweep and Compare pages: the data work, pure and unit-tested
// (tests/js/seed-stats.test.js); seed-stats.js draws it.
//
// The definitions are ilpo/stats.py's (Agarwal et al. 2021, rliable): the IQM drops the
// floor(n/4) lowest and highest values; a stratified bootstrap resamples each group's seeds on
// its own and takes the percentile interval; P(X > Y) counts ties one half. The sweep page
// shows the server's numbers (`GET /api/sweeps/{id}`: groups[].returns / scores, comparisons);
// Compare, which compares any runs, computes the same here with a seeded generator.

/** @typedef {import("../types/api").Estimate} Estimate */
/** @typedef {import("../types/api").SweepPublic} SweepPublic */
/** @typedef {import("../types/api").GroupAggregate} GroupAggregate */
/** @typedef {(...strata: number[][]) => number} Statistic */
/**
 * One group of seeds as seed-stats.js draws it.
 * @typedef {object} SeedGroup
 * @property {string} key
 * @property {string | null | undefined} env
 * @property {string} name
 * @property {string} color
 * @property {number[]} values  its seeds' final returns
 * @property {number[]} scores  their normalized scores
 * @property {Estimate | null} mean
 * @property {Estimate | null} iqm
 * @property {Estimate | null} scoreIqm
 */
/** @typedef {{ groups: SeedGroup[], poi: Map<string, Estimate> }} SeedModel  poi: "a|b" -> P(a > b) */

export const REPS = 2000;

/** @param {number[]} xs */
export const mean = (xs) => xs.reduce((a, b) => a + b, 0) / xs.length;

/** @param {number[]} xs */
export function median(xs) {
  const s = [...xs].sort((a, b) => a - b);
  const mid = Math.floor(s.length / 2);
  return s.length % 2 ? s[mid] : (s[mid - 1] + s[mid]) / 2;
}

/**
 * Interquartile mean: the mean without the floor(n / 4) lowest and highest values.
 * @param {number[]} xs
 */
export function iqm(xs) {
  if (!xs.length) throw new Error("the IQM of no values");
  const s = [...xs].sort((a, b) => a - b);
  const cut = Math.floor(s.length / 4);
  return mean(s.slice(cut, s.length - cut));
}

/**
 * P(a > b) + P(a = b) / 2 over every pair of a seed of a and a seed of b.
 * @param {number[]} a
 * @param {number[]} b
 */
export function improvement(a, b) {
  let wins = 0;
  for (const x of a) for (const y of b) wins += x > y ? 1 : x === y ? 0.5 : 0;
  return wins / (a.length * b.length);
}

/**
 * mulberry32: a small seeded generator, so an interval is the same at every redraw.
 * @param {number} seed
 * @returns {() => number}  uniform in [0, 1)
 */
export function rng(seed) {
  let t = seed >>> 0;
  return () => {
    t = (t + 0x6d2b79f5) >>> 0;
    let r = Math.imul(t ^ (t >>> 15), 1 | t);
    r = (r + Math.imul(r ^ (r >>> 7), 61 | r)) ^ r;
    return ((r ^ (r >>> 14)) >>> 0) / 4294967296;
  };
}

/**
 * @param {number[]} sorted
 * @param {number} q
 */
function quantile(sorted, q) {
  const pos = (sorted.length - 1) * q;
  const lo = Math.floor(pos);
  const hi = Math.ceil(pos);
  return sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo);
}

/**
 * The 95 % percentile interval of `stat(...resampled strata)` over `reps` stratified
 * bootstrap replicates (each stratum resampled with replacement, its size kept); null when a
 * stratum has fewer than two values.
 * @param {number[][]} strata
 * @param {Statistic} stat
 * @param {{ reps?: number, seed?: number }} [opts]
 * @returns {[number, number] | null}
 */
export function bootstrapCI(strata, stat, { reps = REPS, seed = 0 } = {}) {
  if (strata.some((s) => s.length < 2)) return null;
  const next = rng(seed);
  const out = new Float64Array(reps);
  for (let r = 0; r < reps; r += 1) {
    const sample = strata.map((s) => s.map(() => s[Math.floor(next() * s.length)]));
    out[r] = stat(...sample);
  }
  const sorted = Array.from(out).sort((a, b) => a - b);
  return [quantile(sorted, 0.025), quantile(sorted, 0.975)];
}

// Compare redraws as points arrive; the finished runs' values seldom change: their estimates
// are kept (keyed by the statistic and the values), at most CACHE_SIZE of them.
const CACHE_SIZE = 500;
/** @type {Map<string, Estimate>} */
const cache = new Map();

/**
 * @param {number[][]} strata
 * @param {Statistic} stat
 * @returns {Estimate}
 */
function estimate(strata, stat) {
  const key = `${stat.name}:${strata.map((s) => s.join(",")).join("|")}`;
  const held = cache.get(key);
  if (held) return held;
  const out = { value: stat(...strata), ci95: bootstrapCI(strata, stat) };
  const oldest = cache.keys().next();
  if (cache.size >= CACHE_SIZE && !oldest.done) cache.delete(oldest.value);
  cache.set(key, out);
  return out;
}

/**
 * Fraction of the values above each threshold: one performance-profile curve.
 * @param {number[]} scores
 * @param {number[]} taus
 */
export function profile(scores, taus) {
  return taus.map((t) => scores.filter((s) => s > t).length / scores.length);
}

/**
 * Thresholds spanning every group's scores (and at least 0 .. 1), `n` of them.
 * @param {{ scores: number[] }[]} groups
 * @param {number} [n]
 */
export function profileGrid(groups, n = 101) {
  const all = groups.flatMap((g) => g.scores);
  const lo = Math.min(0, ...all);
  const hi = Math.max(1, ...all);
  return Array.from({ length: n }, (_, i) => lo + ((hi - lo) * i) / (n - 1));
}

/**
 * @param {unknown[]} xs
 * @returns {number[]}
 */
const finite = (xs) => /** @type {number[]} */ (xs.filter((v) => typeof v === "number" && Number.isFinite(v)));

/**
 * The model seed-stats.js draws, from a sweep as `GET /api/sweeps/{id}` returns it: per
 * group its seeds' final returns and normalized scores with the server's mean / IQM
 * intervals, and the probability-of-improvement matrix from `comparisons`.
 * @param {SweepPublic} sweep
 * @param {(g: GroupAggregate) => string} nameOf
 * @param {(g: GroupAggregate, i: number) => string} colorOf
 * @returns {SeedModel}
 */
export function fromSweep(sweep, nameOf, colorOf) {
  const groups = sweep.groups.map((g, i) => ({
    key: g.group,
    env: sweep.env,
    name: nameOf(g),
    color: colorOf(g, i),
    values: g.returns ? g.returns.values : [],
    scores: g.scores ? g.scores.values : [],
    mean: g.returns ? g.returns.mean : null,
    iqm: g.returns ? g.returns.iqm : null,
    scoreIqm: g.scores ? g.scores.iqm : null,
  }));
  /** @type {Map<string, Estimate>} */
  const poi = new Map();
  for (const c of sweep.comparisons || []) {
    poi.set(`${c.a}|${c.b}`, c.improvement);
    const ci = c.improvement.ci95;
    poi.set(`${c.b}|${c.a}`, { value: 1 - c.improvement.value, ci95: ci ? [1 - ci[1], 1 - ci[0]] : null });
  }
  return { groups, poi };
}

/**
 * The same model computed here from groups of runs (Compare): `[{key, env, name, color,
 * values, scores}]`, values and scores of the finished runs. P(X > Y) only within an env.
 * @param {{ key: string, env: string | null | undefined, name: string, color: string, values: unknown[], scores: unknown[] }[]} list
 * @returns {SeedModel}
 */
export function fromValues(list) {
  const groups = list.map((g) => {
    const values = finite(g.values);
    const scores = finite(g.scores);
    return {
      ...g,
      values,
      scores,
      mean: values.length ? estimate([values], mean) : null,
      iqm: values.length ? estimate([values], iqm) : null,
      scoreIqm: scores.length ? estimate([scores], iqm) : null,
    };
  });
  /** @type {Map<string, Estimate>} */
  const poi = new Map();
  for (const a of groups)
    for (const b of groups)
      if (a !== b && a.env === b.env && a.values.length && b.values.length)
        poi.set(`${a.key}|${b.key}`, estimate([a.values, b.values], improvement));
  return { groups, poi };
}

/**
 * Compare's groups (its view: envs[].groups[] with their runs) as `fromValues` reads them.
 * @param {import("./compare-data.js").CompareView} view
 * @param {(run: import("./api.js").Run) => number | null} scoreOf
 * @returns {SeedModel}
 */
export function fromCompareView(view, scoreOf) {
  const many = view.envs.length > 1;
  return fromValues(
    view.envs.flatMap((env) =>
      env.groups.map((g) => ({
        key: `${env.env}|${g.label}`,
        env: env.env,
        name: many ? `${env.env} · ${g.label}` : g.label,
        color: g.color,
        values: g.members.map((r) => r.final_return),
        scores: g.members.map((r) => (typeof r.final_return === "number" ? scoreOf(r) : null)),
      })),
    ),
  );
}
