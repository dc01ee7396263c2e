// @ts-check
// A Server-Sent-Events stream that survives lost connections.
//
// EventSource reconnects by itself only while the server keeps answering; on a refused
// connection, an HTTP error or a proxy cut it gives up. LiveStream closes the broken source
// and reconnects with exponential backoff (1 s, 2 s, 4 s ... 30 s, jittered). After every
// (re)connect the server sends `hello` again: the page then fills the gap with
// `/metrics?after=<last step it holds>` (see run.js / store.js). `end` closes for good.

// The messages and their data are typed from the server's OpenAPI schema (SseMessage).

/** @typedef {import("../types/api").SseMessage} SseMessage */
/** @typedef {SseMessage["event"]} SseEventName */
/**
 * The data of the message named `E`.
 * @template {SseEventName} E
 * @typedef {Extract<SseMessage, { event: E }>["data"]} SseData
 */
/**
 * A handler per message name, called with its data and the stream.
 * @typedef {{ [E in SseEventName]?: (data: SseData<E>, stream: LiveStream) => void }} SseHandlers
 */
/** @typedef {"idle" | "connecting" | "live" | "reconnecting" | "ended" | "stopped"} StreamState */
/** @typedef {(state: StreamState, info?: unknown) => void} StateListener */

/** @type {SseEventName[]} */
const EVENTS = ["hello", "metrics", "progress", "event", "status", "resync", "end"];

export class LiveStream {
  /**
   * @param {string} url  e.g. /api/runs/3/stream
   * @param {SseHandlers} handlers
   * @param {StateListener} [onState]
   */
  constructor(url, handlers, onState = () => {}) {
    this.url = url;
    this.handlers = handlers;
    this.onState = onState;
    /** @type {EventSource | null} */
    this.es = null;
    this.attempt = 0;
    this.connects = 0;
    /** @type {ReturnType<typeof setTimeout> | undefined} */
    this.timer = undefined;
    this.ended = false;
    this.stopped = false;
    /** @type {StreamState} */
    this.state = "idle";
  }

  start() {
    this._connect();
    return this;
  }

  /**
   * @param {StreamState} state
   * @param {unknown} [info]
   */
  _set(state, info) {
    this.state = state;
    this.onState(state, info);
  }

  _connect() {
    if (this.stopped || this.ended) return;
    this._set(this.connects ? "reconnecting" : "connecting");
    const es = new EventSource(this.url);
    this.es = es;
    es.onopen = () => {
      if (this.es !== es) return;
      this.attempt = 0;
      this.connects += 1;
      this._set("live", { reconnected: this.connects > 1 });
    };
    for (const name of EVENTS) {
      es.addEventListener(name, (/** @type {MessageEvent} */ e) => {
        if (this.es !== es) return;
        let data = null;
        try {
          data = e.data ? JSON.parse(e.data) : {};
        } catch {
          return;
        }
        if (name === "end") {
          this.ended = true;
          es.close();
          this._set("ended", data);
        }
        const fn = /** @type {((data: unknown, stream: LiveStream) => void) | undefined} */ (this.handlers[name]);
        if (fn) {
          try {
            fn(data, this);
          } catch (err) {
            console.error(`SSE ${name} handler`, err);
          }
        }
      });
    }
    es.onerror = () => {
      if (this.es !== es || this.ended || this.stopped) return;
      es.close();
      this._scheduleReconnect();
    };
  }

  _scheduleReconnect() {
    const base = Math.min(30000, 1000 * 2 ** this.attempt);
    const delay = Math.round(base * (0.75 + Math.random() * 0.5));
    this.attempt += 1;
    this._set("reconnecting", { delay });
    clearTimeout(this.timer);
    this.timer = setTimeout(() => this._connect(), delay);
  }

  /** Simulates a lost connection (used by the browser test and handy when debugging). */
  drop() {
    if (!this.es || this.ended || this.stopped) return false;
    this.es.close();
    this._scheduleReconnect();
    return true;
  }

  /** Reconnect now (after a network change); no-op once ended. */
  reconnectNow() {
    if (this.ended || this.stopped) return;
    clearTimeout(this.timer);
    if (this.es) this.es.close();
    this._connect();
  }

  stop() {
    this.stopped = true;
    clearTimeout(this.timer);
    if (this.es) this.es.close();
    this.es = null;
    this._set("stopped");
  }
}
