// @ts-check
// What a run wrote, on its page: the log (the tail once, then followed by offset every 2 s
// while the run is active), the events (collapse flips toast), the files to download.
import { browserNotify } from "./alerts.js";
import { api } from "./api.js";
import { ACTIVE, fmtBytes } from "./dom.js";
import { renderDownloads, renderEvents } from "./run-details.js";
import { addEventTo, isFlip, logTail } from "./run-state.js";
import { notify, notifyError } from "./ui.js";

const FOLLOW_MS = 2000;

export class RunLog {
  /**
   * @param {number} id  the run
   * @param {{logEl: HTMLElement, eventsEl: HTMLElement, downloadsEl: HTMLElement, view: HTMLElement}} els
   *   runSkeleton's elements and the page's view
   * @param {{run: () => import("./api.js").Run, onFlip: () => void}} on  the run now; called after a
   *   collapse flip
   */
  constructor(id, els, on) {
    this.id = id;
    this.els = els;
    this.on = on;
    /** @type {import("./run-state.js").RunEvent[]} */
    this.events = [];
    /** @type {number | null} */
    this.offset = null; // where the next read starts; null: read the tail
    this.text = "";
    /** @type {ReturnType<typeof setInterval> | undefined} */
    this.timer = undefined;
  }

  active() {
    return ACTIVE.has(this.on.run().status);
  }

  /** Reads the tail, then follows the log while the run is active; lists the files. */
  start() {
    this.read();
    this.files();
    this.timer = setInterval(() => {
      if (this.active()) this.read();
    }, FOLLOW_MS);
  }

  stop() {
    clearInterval(this.timer);
  }

  async read() {
    const { logEl, view } = this.els;
    try {
      const resp = await api.logs(
        this.id,
        this.offset === null ? { limit: 32768 } : { offset: this.offset, limit: 65536 },
      );
      if (this.offset === null) for (const e of resp.events || []) this.addEvent(e);
      this.text = logTail(this.text, resp.text);
      this.offset = resp.next_offset;
      logEl.textContent = this.text || this.on.run().log_tail || "(no output yet)";
      logEl.scrollTop = logEl.scrollHeight;
      const size = view.querySelector(".log-size");
      if (size) size.textContent = resp.size ? fmtBytes(resp.size) : ""; // gone if the page was left
    } catch (err) {
      if (/** @type {Error} */ (err).name !== "AbortError") notifyError(err, "Reading the log");
    }
  }

  /** An event from the log or, `live`, from the stream.
   * @param {import("./run-state.js").RunEvent} ev
   */
  addEvent(ev, live = false) {
    if (!addEventTo(this.events, ev)) return;
    this.render();
    // One toast per run, replaced by the next flip and gone after a while: the verdict card
    // above the charts keeps the state.
    if (live && isFlip(ev))
      notify(`Run #${this.id}: ${ev.message}`, ev.kind === "collapse" ? "error" : "ok", {
        key: `collapse-${this.id}`,
        timeout: 8000,
      });
    if (live && ev.kind === "collapse")
      browserNotify(`ILPO Studio: run #${this.id} collapsed`, ev.message, `collapse-${this.id}`);
    if (isFlip(ev)) this.on.onFlip();
  }

  render() {
    renderEvents(this.els.eventsEl, this.events);
  }

  async files() {
    /** @type {Awaited<ReturnType<typeof api.artifacts>>} */
    let files = [];
    try {
      files = await api.artifacts(this.id);
    } catch (err) {
      notifyError(err, "Listing the run's files");
    }
    renderDownloads(this.els.downloadsEl, this.id, files, this.active());
  }
}
