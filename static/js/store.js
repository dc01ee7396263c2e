// @ts-check
// The metric series of one run held in the page: what the charts draw.
//
// - `load()` reads every series once (downsampled by the server to `maxPoints` buckets).
// - `appendLive()` takes the points of an SSE `metrics` message, keeping only steps above the
//   last step held for that key (live points may overlap what was fetched).
// - `fillGaps()` after a reconnect or a `resync`: `/metrics?after=<last step>` per group of
//   keys that share a last step (phases log their keys together), plus any new key.
// - `reload(keys)` re-reads series grown past `cap` points in the page, downsampled again, so
//   a run with 100,000 points per series keeps ~2,000 per trace in the browser.
import { api } from "./api.js";

/** @typedef {import("../types/api").MetricsResponse} MetricsResponse */
/** @typedef {import("../types/api").SeriesInfo} SeriesInfo */
/**
 * A series held in the page: its steps and values, the min/max band of a downsampled read.
 * @typedef {{ steps: number[], values: (number | null)[], min: (number | null)[] | null, max: (number | null)[] | null, downsampled: boolean, count: number }} StoredSeries
 */
/**
 * Points by key, as a live `metrics` message or a `/metrics` read carries them.
 * @typedef {Record<string, { steps: number[], values: (number | null)[], downsampled?: boolean }>} SeriesMap
 */
/** What `append` / `fillGaps` added: key -> points (`fresh`: a key read whole for the first time). @typedef {Record<string, { steps: number[], values: (number | null)[], fresh?: boolean }>} Added */
/** @typedef {{ keys?: string[], after?: number, before?: number, max_points?: number, digits?: number }} MetricsQuery */

export const DEFAULT_MAX_POINTS = 2000;
export const LIVE_CAP = 5000;

export class SeriesStore {
  /**
   * @param {number} runId
   * @param {{ maxPoints?: number, cap?: number }} [opts]  points per read; points per series in the page before a re-read
   */
  constructor(runId, { maxPoints = DEFAULT_MAX_POINTS, cap = LIVE_CAP } = {}) {
    this.runId = runId;
    this.maxPoints = maxPoints;
    this.cap = cap;
    /** @type {Map<string, StoredSeries>} */
    this.series = new Map();
    this.loaded = false;
    this.stats = { live: 0, fetched: 0, gapFills: 0, reloads: 0, dropped: 0 };
  }

  keys() {
    return [...this.series.keys()];
  }
  /** @param {string} key */
  get(key) {
    return this.series.get(key);
  }
  /** @param {string} key */
  lastStep(key) {
    const s = this.series.get(key);
    return s?.steps.length ? s.steps[s.steps.length - 1] : -Infinity;
  }
  /** @param {string} key */
  count(key) {
    const s = this.series.get(key);
    return s ? s.steps.length : 0;
  }

  /**
   * Replaces series from a /metrics response, keeping held points newer than the response.
   * @param {MetricsResponse} resp
   */
  replaceFrom(resp) {
    for (const [key, data] of Object.entries(resp.series || {})) {
      const old = this.series.get(key);
      /** @type {StoredSeries} */
      const fresh = {
        steps: data.steps.slice(),
        values: data.values.slice(),
        min: data.min ? data.min.slice() : null,
        max: data.max ? data.max.slice() : null,
        downsampled: !!data.downsampled,
        count: data.count,
      };
      this.stats.fetched += fresh.steps.length;
      if (old?.steps.length) {
        const last = fresh.steps.length ? fresh.steps[fresh.steps.length - 1] : -Infinity;
        for (let i = 0; i < old.steps.length; i += 1) {
          if (old.steps[i] > last) push(fresh, old.steps[i], old.values[i]);
        }
      }
      this.series.set(key, fresh);
    }
  }

  /**
   * Appends points with step > last held; returns {key: {steps, values}} of what was added.
   * @param {SeriesMap} seriesMap
   * @param {"live" | "gap"} [source]  live points are counted in `stats.live`
   * @returns {Added}
   */
  append(seriesMap, source = "live") {
    /** @type {Added} */
    const added = {};
    for (const [key, data] of Object.entries(seriesMap || {})) {
      let s = this.series.get(key);
      if (!s) {
        s = { steps: [], values: [], min: null, max: null, downsampled: false, count: 0 };
        this.series.set(key, s);
      }
      let last = s.steps.length ? s.steps[s.steps.length - 1] : -Infinity;
      /** @type {number[]} */
      const steps = [];
      /** @type {(number | null)[]} */
      const values = [];
      for (let i = 0; i < data.steps.length; i += 1) {
        const step = data.steps[i];
        if (step > last) {
          push(s, step, data.values[i]);
          steps.push(step);
          values.push(data.values[i]);
          last = step;
        } else {
          this.stats.dropped += 1;
        }
      }
      if (source === "live") this.stats.live += steps.length;
      if (steps.length) added[key] = { steps, values };
      if (data.downsampled) s.downsampled = true;
    }
    return added;
  }

  /** @param {AbortSignal} [signal] */
  async load(signal) {
    // 6 significant digits are more than a chart shows, and half the JSON of full floats.
    const resp = await api.metrics(this.runId, { max_points: this.maxPoints, digits: 6 }, { signal });
    this.replaceFrom(resp);
    this.loaded = true;
    return resp;
  }

  /**
   * After a reconnect / resync. `infos` is hello's SeriesInfo list. Returns added points.
   * @param {SeriesInfo[] | null | undefined} infos  none: every held key (a resync)
   * @param {AbortSignal} [signal]
   * @returns {Promise<Added>}
   */
  async fillGaps(infos, signal) {
    this.stats.gapFills += 1;
    /** @type {Map<string, string[]>} */
    const groups = new Map();
    /** @type {string[]} */
    const fresh = [];
    for (const info of infos || []) {
      if (!this.series.has(info.key)) {
        fresh.push(info.key);
        continue;
      }
      const last = this.lastStep(info.key);
      if (info.last_step !== null && info.last_step !== undefined && info.last_step <= last) continue;
      const k = String(last);
      groups.set(k, [...(groups.get(k) || []), info.key]);
    }
    if (!infos) {
      // a resync without a list: every held key
      for (const key of this.series.keys()) {
        const k = String(this.lastStep(key));
        groups.set(k, [...(groups.get(k) || []), key]);
      }
    }
    /** @type {Added} */
    const added = {};
    const reads = [];
    for (const [after, keys] of groups) {
      /** @type {MetricsQuery} */
      const query = { keys, max_points: 5000 };
      if (after !== "-Infinity") query.after = Number(after);
      reads.push(
        api.metrics(this.runId, query, { signal }).then((resp) => {
          Object.assign(added, this.append(resp.series, "gap"));
        }),
      );
    }
    if (fresh.length) {
      reads.push(
        api.metrics(this.runId, { keys: fresh, max_points: this.maxPoints }, { signal }).then((resp) => {
          this.replaceFrom(resp);
          for (const key of Object.keys(resp.series)) added[key] = { steps: [], values: [], fresh: true };
        }),
      );
    }
    await Promise.all(reads);
    return added;
  }

  /** Keys holding more points than the cap (re-read them downsampled). */
  overCap() {
    return this.keys().filter((k) => (this.series.get(k)?.steps.length ?? 0) > this.cap);
  }

  /**
   * @param {string[]} keys
   * @param {AbortSignal} [signal]
   */
  async reload(keys, signal) {
    if (!keys.length) return;
    this.stats.reloads += 1;
    const resp = await api.metrics(this.runId, { keys, max_points: this.maxPoints }, { signal });
    this.replaceFrom(resp);
  }

  /**
   * Reads what the run logged after the last step held for each of `keys` (a gap after a
   * reconnect, the end of a run), then re-reads downsampled what grew over the cap.
   * @param {string[]} keys
   * @param {number} maxPoints
   */
  async readNew(keys, maxPoints) {
    /** @type {Map<string, string[]>} */
    const groups = new Map();
    for (const key of keys) {
      const after = String(this.lastStep(key));
      groups.set(after, [...(groups.get(after) || []), key]);
    }
    for (const [after, group] of groups) {
      /** @type {MetricsQuery} */
      const query = { keys: group, max_points: maxPoints };
      if (after !== "-Infinity") query.after = Number(after);
      const resp = await api.metrics(this.runId, query);
      this.append(resp.series, "gap");
    }
    const over = this.overCap();
    if (over.length) await this.reload(over);
  }

  /**
   * A finer read of [x0, x1] for zooming (not stored).
   * @param {string[]} keys
   * @param {number} x0
   * @param {number} x1
   * @param {number} maxPoints
   * @param {AbortSignal} [signal]
   */
  async window(keys, x0, x1, maxPoints, signal) {
    /** @type {MetricsQuery} */
    const query = { keys, max_points: maxPoints, before: Math.ceil(x1) };
    if (x0 > 0) query.after = Math.floor(x0) - 1;
    return api.metrics(this.runId, query, { signal });
  }
}

/**
 * @param {StoredSeries} s
 * @param {number} step
 * @param {number | null} value
 */
function push(s, step, value) {
  s.steps.push(step);
  s.values.push(value);
  if (s.min) s.min.push(value);
  if (s.max) s.max.push(value);
  s.count = (s.count || 0) + 1;
}
