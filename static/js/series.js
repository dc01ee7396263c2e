// @ts-check
// Pure series helpers (no DOM): smoothing, interpolation, mean ± std across runs, chart-width
// point budgets. Unit-tested in tests/js/.

/** A series: steps and their values (null: no value at that step). @typedef {{ steps: number[], values: (number | null)[] }} Series */
/** Mean, sample std and count across curves at each step. @typedef {{ steps: number[], mean: number[], std: number[], n: number[] }} Aggregate */

/**
 * Debiased exponential moving average (TensorBoard's smoothing); nulls pass through.
 * @param {(number | null | undefined)[]} values
 * @param {number} alpha
 * @param {{ last: number, n: number }} [state]  carried over from the previous call (live points)
 * @returns {(number | null)[]}
 */
export function ema(values, alpha, state = { last: 0, n: 0 }) {
  const out = new Array(values.length);
  for (let i = 0; i < values.length; i += 1) {
    const v = values[i];
    if (v === null || v === undefined || !Number.isFinite(v)) {
      out[i] = null;
      continue;
    }
    state.last = alpha * state.last + (1 - alpha) * v;
    state.n += 1;
    out[i] = alpha > 0 ? state.last / (1 - alpha ** state.n) : v;
  }
  return out;
}

/**
 * Linear interpolation of (xs, ys) at x; null outside [xs[0], xs[last]].
 * @param {number[]} xs
 * @param {(number | null)[]} ys
 * @param {number} x
 * @returns {number | null}
 */
export function interp(xs, ys, x) {
  if (!xs.length || x < xs[0] || x > xs[xs.length - 1]) return null;
  let lo = 0;
  let hi = xs.length - 1;
  while (hi - lo > 1) {
    const mid = (lo + hi) >> 1;
    if (xs[mid] <= x) lo = mid;
    else hi = mid;
  }
  if (xs[lo] === x) return ys[lo];
  if (xs[hi] === x) return ys[hi];
  const a = ys[lo];
  const b = ys[hi];
  if (a === null || b === null) return null;
  return a + ((b - a) * (x - xs[lo])) / (xs[hi] - xs[lo]);
}

/**
 * Mean, sample std and count across curves ({steps, values}) on the union of their steps;
 * each curve counts only within its own range.
 * @param {Series[]} curves
 * @returns {Aggregate}
 */
export function aggregate(curves) {
  const all = new Set();
  for (const c of curves) for (const s of c.steps) all.add(s);
  const steps = [...all].sort((a, b) => a - b);
  const mean = [];
  const std = [];
  const n = [];
  const outSteps = [];
  for (const x of steps) {
    const ys = [];
    for (const c of curves) {
      const y = interp(c.steps, c.values, x);
      if (y !== null) ys.push(y);
    }
    if (!ys.length) continue;
    const m = ys.reduce((a, b) => a + b, 0) / ys.length;
    const v = ys.length > 1 ? ys.reduce((a, b) => a + (b - m) ** 2, 0) / (ys.length - 1) : 0;
    outSteps.push(x);
    mean.push(m);
    std.push(Math.sqrt(v));
    n.push(ys.length);
  }
  return { steps: outSteps, mean, std, n };
}

/**
 * Points worth reading for a chart `width` px wide: ~1 per pixel, within [min, max].
 * @param {number} width
 * @param {{ min?: number, max?: number }} [bounds]
 */
export function pointsFor(width, { min = 200, max = 2000 } = {}) {
  const w = Number.isFinite(width) && width > 0 ? Math.round(width) : 600;
  return Math.max(min, Math.min(max, w));
}
