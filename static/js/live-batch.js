// @ts-check
// Pure: how the run page batches live points before drawing them (no DOM, no fetch).
//
// - `PointBuffer` merges the `{key: {steps, values, fresh?}}` maps that the store returns
//   for each SSE message into one pending batch, and holds raw messages back while a fetch
//   is in flight (`hold()` / `release()`), so live points never jump a gap being filled.
// - `flushDelay()` says when to draw the next batch: at most every 250 ms, and never more
//   than ~20% of the time (4x what the last batch cost), at most 4 s.

export const MIN_FLUSH_MS = 250;
export const MAX_FLUSH_MS = 4000;

/** @typedef {import("./store.js").Added} Added */
/** @typedef {import("./store.js").SeriesMap} SeriesMap */

/**
 * Milliseconds to wait before drawing the next batch, given what drawing the last one cost.
 * @param {number | null | undefined} lastCostMs
 */
export function flushDelay(lastCostMs) {
  return Math.max(MIN_FLUSH_MS, Math.min(MAX_FLUSH_MS, (lastCostMs || 0) * 4));
}

/**
 * Appends `added` ({key: {steps, values, fresh?}}) to `batch` in place; returns `batch`.
 * @param {Added} batch
 * @param {Added | null | undefined} added
 * @returns {Added}
 */
export function mergePoints(batch, added) {
  for (const [key, pts] of Object.entries(added || {})) {
    const p = batch[key] || (batch[key] = { steps: [], values: [] });
    p.steps.push(...pts.steps);
    p.values.push(...pts.values);
    if (pts.fresh) p.fresh = true;
  }
  return batch;
}

/**
 * Points in a batch, over every key.
 * @param {Added} batch
 */
export function pointCount(batch) {
  return Object.values(batch).reduce((a, p) => a + p.steps.length, 0);
}

export class PointBuffer {
  constructor() {
    /** @type {Added} points added to the store, not drawn yet */
    this.pending = {};
    /** @type {SeriesMap[]} raw SSE series maps that arrived while a fetch was in flight */
    this.held = [];
    this.fills = 0; // fetches in flight
  }

  /**
   * Queues points the store has taken.
   * @param {Added} added
   */
  add(added) {
    mergePoints(this.pending, added);
  }

  /** The pending batch, emptied. */
  take() {
    const batch = this.pending;
    this.pending = {};
    return batch;
  }

  /** Forgets the pending points (a full redraw from the store draws them). */
  clear() {
    this.pending = {};
  }

  get filling() {
    return this.fills > 0;
  }

  /**
   * Keeps a raw message for later when a fetch is in flight; false when it can go in now.
   * @param {SeriesMap} series
   */
  holdBack(series) {
    if (!this.fills) return false;
    this.held.push(series);
    return true;
  }

  hold() {
    this.fills += 1;
  }

  /** Ends one fetch; returns the held messages, in order, once none is in flight. */
  release() {
    this.fills = Math.max(0, this.fills - 1);
    return this.drain();
  }

  /** The held messages, in order, when no fetch is in flight (else none). */
  drain() {
    if (this.fills) return [];
    return this.held.splice(0);
  }
}
