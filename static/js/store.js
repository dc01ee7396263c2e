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

export const DEFAULT_MAX_POINTS = 2000;
export const LIVE_CAP = 5000;

export class SeriesStore {
  constructor(runId, { maxPoints = DEFAULT_MAX_POINTS, cap = LIVE_CAP } = {}) {
    this.runId = runId;
    this.maxPoints = maxPoints;
    this.cap = cap;
    this.series = new Map();
    this.loaded = false;
    this.stats = { live: 0, fetched: 0, gapFills: 0, reloads: 0, dropped: 0 };
  }

  keys() {
    return [...this.series.keys()];
  }
  get(key) {
    return this.series.get(key);
  }
  lastStep(key) {
    const s = this.series.get(key);
    return s?.steps.length ? s.steps[s.steps.length - 1] : -Infinity;
  }
  count(key) {
    const s = this.series.get(key);
    return s ? s.steps.length : 0;
  }

  /** Replaces series from a /metrics response, keeping held points newer than the response. */
  replaceFrom(resp) {
    for (const [key, data] of Object.entries(resp.series || {})) {
      const old = this.series.get(key);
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

  /** Appends points with step > last held; returns {key: {steps, values}} of what was added. */
  append(seriesMap, source = "live") {
    const added = {};
    for (const [key, data] of Object.entries(seriesMap || {})) {
      let s = this.series.get(key);
      if (!s) {
        s = { steps: [], values: [], min: null, max: null, downsampled: false, count: 0 };
        this.series.set(key, s);
      }
      let last = s.steps.length ? s.steps[s.steps.length - 1] : -Infinity;
      const steps = [],
        values = [];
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

  async load(signal) {
    // 6 significant digits are more than a chart shows, and half the JSON of full floats.
    const resp = await api.metrics(this.runId, { max_points: this.maxPoints, digits: 6 }, { signal });
    this.replaceFrom(resp);
    this.loaded = true;
    return resp;
  }

  /** After a reconnect / resync. `infos` is hello's SeriesInfo list. Returns added points. */
  async fillGaps(infos, signal) {
    this.stats.gapFills += 1;
    const groups = new Map();
    const fresh = [];
    for (const info of infos || []) {
      if (!this.series.has(info.key)) {
        fresh.push(info.key);
        continue;
      }
      const last = this.lastStep(info.key);
      if (info.last_step !== null && info.last_step !== undefined && info.last_step <= last) continue;
      const k = String(last);
      if (!groups.has(k)) groups.set(k, []);
      groups.get(k).push(info.key);
    }
    if (!infos) {
      // a resync without a list: every held key
      for (const key of this.series.keys()) {
        const k = String(this.lastStep(key));
        if (!groups.has(k)) groups.set(k, []);
        groups.get(k).push(key);
      }
    }
    const added = {};
    const reads = [];
    for (const [after, keys] of groups) {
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
    return this.keys().filter((k) => this.series.get(k).steps.length > this.cap);
  }

  async reload(keys, signal) {
    if (!keys.length) return;
    this.stats.reloads += 1;
    const resp = await api.metrics(this.runId, { keys, max_points: this.maxPoints }, { signal });
    this.replaceFrom(resp);
  }

  /** Reads what the run logged after the last step held for each of `keys` (a gap after a
   * reconnect, the end of a run), then re-reads downsampled what grew over the cap. */
  async readNew(keys, maxPoints) {
    const groups = new Map();
    for (const key of keys) {
      const after = String(this.lastStep(key));
      if (!groups.has(after)) groups.set(after, []);
      groups.get(after).push(key);
    }
    for (const [after, group] of groups) {
      const query = { keys: group, max_points: maxPoints };
      if (after !== "-Infinity") query.after = Number(after);
      const resp = await api.metrics(this.runId, query);
      this.append(resp.series, "gap");
    }
    const over = this.overCap();
    if (over.length) await this.reload(over);
  }

  /** A finer read of [x0, x1] for zooming (not stored). */
  async window(keys, x0, x1, maxPoints, signal) {
    const query = { keys, max_points: maxPoints, before: Math.ceil(x1) };
    if (x0 > 0) query.after = Math.floor(x0) - 1;
    return api.metrics(this.runId, query, { signal });
  }
}

function push(s, step, value) {
  s.steps.push(step);
  s.values.push(value);
  if (s.min) s.min.push(value);
  if (s.max) s.max.push(value);
  s.count = (s.count || 0) + 1;
}
