// @ts-check
// The live data of one run page: the SSE subscription, the points waiting to be drawn and
// when they are drawn. The page hands it the run's SeriesStore and a few callbacks; it calls
// `points(batch)` with each batch of new points (already in the store), `redraw()` when the
// store was read afresh (history loaded, series re-read downsampled), and passes the
// stream's other messages on. Batching rules: live-batch.js (pure, unit-tested).
import { flushDelay, PointBuffer, pointCount } from "./live-batch.js";
import { pointsFor } from "./series.js";
import { LiveStream } from "./sse.js";
import { notifyError } from "./ui.js";

/** @typedef {import("./store.js").Added} Added */
/** @template {import("./sse.js").SseEventName} E @typedef {import("./sse.js").SseData<E>} SseData */
/**
 * What the page does with the stream.
 * @typedef {object} RunLiveHandlers
 * @property {(batch: Added) => void} points  new points, already in the store
 * @property {() => void} redraw  the store was read afresh
 * @property {(job: SseData<"hello">["job"] | SseData<"status">) => void} run  the run's new record
 * @property {(p: SseData<"progress">) => void} progress
 * @property {(ev: SseData<"event">) => void} event
 * @property {() => void} end
 * @property {import("./sse.js").StateListener} [conn]
 */

const BATCH_LOG = 500; // drawn batches kept in `batches` (the browser tests read them)

export class RunLive {
  /**
   * @param {number} id  the run
   * @param {import("./store.js").SeriesStore} store
   * @param {RunLiveHandlers} on
   * @param {{chartWidth?: () => number | undefined, status?: () => string}} opts  the first chart's width
   *   (how many points to read), the run's status (logged with each batch)
   */
  constructor(id, store, on, { chartWidth = () => undefined, status = () => "" } = {}) {
    this.id = id;
    this.store = store;
    this.on = on;
    this.chartWidth = chartWidth;
    this.status = status;
    this.buffer = new PointBuffer();
    this.ready = false; // history loaded and drawn: batches may be drawn from now on
    /** @type {Promise<void> | null} */
    this.loading = null; // the preloaded first read, until the stream's hello
    /** @type {{ t: number, status: string, points: number, keys: number }[]} */
    this.batches = [];
    this.abort = new AbortController();
    /** @type {ReturnType<typeof setTimeout> | null} */
    this.timer = null;
    this.cost = 0; // ms the last batch took to draw
    this.stopped = false;
    this.stream = new LiveStream(
      `/api/runs/${id}/stream`,
      {
        hello: (d) => this._hello(d),
        metrics: (d) => {
          // the schema's series are any JSON arrays: steps and values, as the store holds them
          const series = /** @type {import("./store.js").SeriesMap} */ (/** @type {unknown} */ (d.series));
          if (!this.buffer.holdBack(series)) this._queue(store.append(series));
        },
        progress: (d) => on.progress(d),
        event: (d) => on.event(d),
        status: (d) => on.run(d),
        resync: () =>
          this._guarded(() => store.fillGaps(null, this.signal))
            .then((added) => this._queue(added))
            .catch((err) => notifyError(err, "Resync")),
        end: () => on.end(),
      },
      on.conn,
    );
  }

  get signal() {
    return this.abort.signal;
  }

  /** `preload`: read the series now, not after the stream's hello (a finished run: nothing
   * is logged between the read and the subscription). */
  /** @param {{ preload?: boolean }} [opts] */
  start({ preload = false } = {}) {
    if (preload) this.loading = this._load();
    this.stream.start();
    return this;
  }

  stop() {
    this.stopped = true;
    this.abort.abort();
    this.stream.stop();
    if (this.timer !== null) clearTimeout(this.timer);
    this.timer = null;
  }

  /** Forgets the waiting points: the page is redrawing every chart from the store. */
  discardPending() {
    this.buffer.clear();
  }

  /** The first read of every series, then the first draw. */
  async _load() {
    try {
      // About one point per pixel of a chart: a finished paper run reads ~10x less JSON.
      // (no width yet: pointsFor's default)
      this.store.maxPoints = pointsFor(/** @type {number} */ (this.chartWidth()));
      await this._guarded(() => this.store.load(this.signal));
      this.ready = true;
      this.on.redraw();
    } catch (err) {
      if (/** @type {Error} */ (err).name !== "AbortError") notifyError(err, `Reading the metrics of run #${this.id}`);
    }
  }

  /** @param {SseData<"hello">} d */
  async _hello(d) {
    this.on.run(d.job);
    try {
      if (this.loading) {
        await this.loading; // preloaded: this hello is the first, nothing is missing
        this.loading = null;
      } else if (!this.store.loaded) {
        await this._load();
      } else {
        this._queue(await this._guarded(() => this.store.fillGaps(d.series, this.signal)));
      }
    } catch (err) {
      if (/** @type {Error} */ (err).name !== "AbortError") notifyError(err, `Reading the metrics of run #${this.id}`);
    }
  }

  /** Runs a fetch with live points held back until it (and every other one) is done.
   * @template T
   * @param {() => Promise<T>} fn
   * @returns {Promise<T>}
   */
  async _guarded(fn) {
    this.buffer.hold();
    try {
      return await fn();
    } finally {
      this._drain(this.buffer.release());
    }
  }

  /** @param {import("./store.js").SeriesMap[]} held */
  _drain(held) {
    for (const series of held) this._queue(this.store.append(series));
  }

  /** @param {Added} added */
  _queue(added) {
    this.buffer.add(added);
    this._schedule();
  }

  _schedule() {
    if (this.timer || this.stopped) return;
    this.timer = setTimeout(() => {
      this.timer = null;
      const t0 = performance.now();
      this._flush();
      this.cost = performance.now() - t0;
    }, flushDelay(this.cost));
  }

  _flush() {
    if (!this.ready || this.stopped) return;
    const batch = this.buffer.take();
    const keys = Object.keys(batch).length;
    if (!keys) return;
    this.on.points(batch);
    this.batches.push({ t: Date.now(), status: this.status(), points: pointCount(batch), keys });
    if (this.batches.length > BATCH_LOG) this.batches.splice(0, this.batches.length - BATCH_LOG);
    const over = this.store.overCap();
    if (over.length) {
      // series grown past the store's cap: re-read them downsampled, then redraw
      this._guarded(() => this.store.reload(over, this.signal))
        .then(() => this.on.redraw())
        .catch((err) => console.warn(err));
    }
  }
}
