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

export class RunFollower {
  /**
   * @param {number[]} ids  the runs to follow
   * @param {string[]} keys  the series the page draws
   * @param {Map<number, import("./store.js").SeriesStore>} stores  one per run of the page
   * @param {object} opts
   * @param {(id: number) => Promise<void>} opts.readNew  reads what a run logged after its last held step
   * @param {() => void} opts.draw
   * @param {{metrics: number, status: number, fills: number}} opts.stats  counters (the browser tests read them)
   * @param {(job: object) => void} [opts.status]  a run's new record
   * @param {() => Promise<void> | void} [opts.resume]  what to read again after a (re)connect, before the gaps
   * @param {object} [opts.handlers]  more stream messages (progress, event)
   */
  constructor(ids, keys, stores, { readNew, draw, stats, status, resume, handlers = {} }) {
    Object.assign(this, { ids, keys, stores, readNew, draw, stats });
    this.on = { status, resume, handlers };
    this.filling = new Map(); // run -> live series maps held while its gap is read
    this.refill = new Set();
    this.reloading = new Set();
    this.disposed = false;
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
          if (!this.stores.has(job.id)) return;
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
      const held = this.filling.get(id);
      this.filling.delete(id);
      const store = this.stores.get(id);
      if (store) for (const series of held) store.append(series, "live");
      if (this.refill.delete(id) && !this.disposed) this.fill(id);
      else this.draw();
    }
  }

  _metrics(d) {
    const store = this.stores.get(d.job_id);
    if (!store) return;
    this.stats.metrics += 1;
    if (this.filling.has(d.job_id)) {
      this.filling.get(d.job_id).push(d.series);
      return;
    }
    store.append(d.series, "live");
    this._capped(d.job_id);
    this.draw();
  }

  async _capped(id) {
    const store = this.stores.get(id);
    const over = store ? store.overCap() : [];
    if (!over.length || this.reloading.has(id)) return;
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
