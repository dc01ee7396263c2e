// A Server-Sent-Events stream that survives lost connections.
//
// EventSource reconnects by itself only while the server keeps answering; on a refused
// connection, an HTTP error or a proxy cut it gives up. LiveStream closes the broken source
// and reconnects with exponential backoff (1 s, 2 s, 4 s ... 30 s, jittered). After every
// (re)connect the server sends `hello` again: the page then fills the gap with
// `/metrics?after=<last step it holds>` (see run.js / store.js). `end` closes for good.

const EVENTS = ["hello", "metrics", "progress", "event", "status", "resync", "end"];

export class LiveStream {
  /**
   * @param {string} url  e.g. /api/runs/3/stream
   * @param {object} handlers  {hello, metrics, progress, event, status, resync, end}: fn(data, stream)
   * @param {(state: string, info?: object) => void} onState  "connecting" | "live" | "reconnecting" | "ended" | "stopped"
   */
  constructor(url, handlers, onState = () => {}) {
    this.url = url;
    this.handlers = handlers;
    this.onState = onState;
    this.es = null;
    this.attempt = 0;
    this.connects = 0;
    this.timer = null;
    this.ended = false;
    this.stopped = false;
    this.state = "idle";
  }

  start() {
    this._connect();
    return this;
  }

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
      es.addEventListener(name, (e) => {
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
        const fn = this.handlers[name];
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
