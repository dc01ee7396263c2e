// @ts-check
// Live curves of several runs (the compare and sweep pages): one `/api/stream` that follows
// the runs still active, their points appended to each run's SeriesStore.
//
// - While a run's gap is read (`fill`: after a (re)connect, a resync, or its end), its live
//   points wait and are appended after it: no gap, no duplicate. A fill asked for while one
//   is in flight runs again after it.
// - A store grown past its cap is re-read downsampled (one read at a time per run).
// - The page draws (`draw`, throttled by the page) and keeps its own run records (`status`).
import { url } from "./api.js";
import { TERMINAL } from "./dom.js";
import { LiveStream } from "./sse.js";
import { notifyError } from "./ui.js";

/** @typedef {import("./api.js").Run} Run */
/** @typedef {import("./store.js").SeriesMap} SeriesMap */
/** @typedef {import("./sse.js").SseHandlers} SseHandlers */
/** @template {import("./sse.js").SseEventName} E @typedef {import("./sse.js").SseData<E>} SseData */

/**
 * A followed run's new record: a status message holds a run (the stream follows runs only);
 * anything else is not a run.
 * @param {SseData<"status">} job
 * @returns {job is Run}
 */
export function isRun(job) {
  return job.kind === "run" && "config" in job;
}

export class RunFollower {
  /**
   * @param {number[]} ids  the runs to follow
   * @param {string[]} keys  the series the page draws
   * @param {Map<number, import("./store.js").SeriesStore>} stores  one per run of the page
   * @param {object} opts
   * @param {(id: number) => Promise<void>} opts.readNew  reads what a run logged after its last held step
   * @param {() => void} opts.draw
   * @param {{metrics: number, status: number, fills: number}} opts.stats  counters (the browser tests read them)
   * @param {(job: Run) => void} [opts.status]  a run's new record
   * @param {() => Promise<void> | void} [opts.resume]  what to read again after a (re)connect, before the gaps
   * @param {Pick<SseHandlers, "progress" | "event">} [opts.handlers]  more stream messages
   */
  constructor(ids, keys, stores, { readNew, draw, stats, status, resume, handlers = {} }) {
    this.ids = ids;
    this.keys = keys;
    this.stores = stores;
    this.readNew = readNew;
    this.draw = draw;
    this.stats = stats;
    this.on = { status, resume, handlers };
    /** @type {Map<number, SeriesMap[]>} run -> live series maps held while its gap is read */
    this.filling = new Map();
    /** @type {Set<number>} */
    this.refill = new Set();
    /** @type {Set<number>} */
    this.reloading = new Set();
    this.disposed = false;
    /** @type {LiveStream | null} */
    this.stream = null;
  }

  /** Opens the stream (none when no run is active). */
  start() {
    if (!this.ids.length) return this;
    this.stream = new LiveStream(
      url("/api/stream", { follow: this.ids, keys: this.keys }),
      {
        metrics: (d) => this._metrics(d),
        status: (job) => {
          if (!this.stores.has(job.id) || !isRun(job)) return;
          this.stats.status += 1;
          if (TERMINAL.has(job.status)) this.fill(job.id); // whatever the last batch held
          this.on.status?.(job);
        },
        resync: () => this.resume(),
        ...this.on.handlers,
      },
      (state) => {
        if (state === "live") this.resume();
      },
    ).start();
    return this;
  }

  stop() {
    this.disposed = true;
    if (this.stream) this.stream.stop();
  }

  /** After every (re)connect: what the page reads again, then the gap of each run. */
  async resume() {
    if (this.disposed) return;
    await this.on.resume?.();
    await Promise.all(this.ids.map((id) => this.fill(id)));
  }

  /**
   * Reads a run's gap, its live points held meanwhile, then appends them.
   * @param {number} id
   */
  async fill(id) {
    if (this.filling.has(id)) {
      this.refill.add(id);
      return;
    }
    this.filling.set(id, []);
    this.stats.fills += 1;
    try {
      await this.readNew(id);
    } catch (err) {
      if (!this.disposed) notifyError(err, `Metrics of run #${id}`);
    } finally {
      const held = this.filling.get(id) || [];
      this.filling.delete(id);
      const store = this.stores.get(id);
      if (store) for (const series of held) store.append(series, "live");
      if (this.refill.delete(id) && !this.disposed) this.fill(id);
      else this.draw();
    }
  }

  /** @param {SseData<"metrics">} d */
  _metrics(d) {
    const store = this.stores.get(d.job_id);
    if (!store) return;
    this.stats.metrics += 1;
    // the schema says lists by key; they are the {steps, values} of store.js
    const series = /** @type {SeriesMap} */ (/** @type {unknown} */ (d.series));
    const held = this.filling.get(d.job_id);
    if (held) {
      held.push(series);
      return;
    }
    store.append(series, "live");
    this._capped(d.job_id);
    this.draw();
  }

  /** @param {number} id */
  async _capped(id) {
    const store = this.stores.get(id);
    const over = store ? store.overCap() : [];
    if (!store || !over.length || this.reloading.has(id)) return;
    this.reloading.add(id);
    try {
      await store.reload(over);
      this.draw();
    } catch (err) {
      notifyError(err, `Metrics of run #${id}`);
    } finally {
      this.reloading.delete(id);
    }
  }
}
