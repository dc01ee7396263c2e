// @ts-check
// When a page's charts are drawn: the ones on screen at once, then the others one per task,
// nearest to the screen first. Plotly takes tens of milliseconds a chart (more on a busy
// machine); drawing ten in one task kept the first screen blank until the last was done.
// `drawOrder` is pure (unit-tested in tests/js/); `DrawQueue` schedules with the browser's
// timers (or the ones it is given).

/**
 * The order to draw charts in: those overlapping the viewport [0, height) first (in page
 * order), then the others by their distance from it.
 * @param {{top: number, bottom: number}[]} boxes  each chart's box, relative to the viewport
 * @param {number} height  the viewport's height
 * @returns {{visible: number[], later: number[]}}  indexes into `boxes`
 */
export function drawOrder(boxes, height) {
  /** @type {number[]} */
  const visible = [];
  /** @type {number[]} */
  const later = [];
  boxes.forEach((b, i) => {
    if (b.bottom > 0 && b.top < height) visible.push(i);
    else later.push(i);
  });
  /** @param {{top: number, bottom: number}} b */
  const distance = (b) => (b.top >= height ? b.top - height : -b.bottom);
  later.sort((a, b) => distance(boxes[a]) - distance(boxes[b]) || a - b);
  return { visible, later };
}

/** @template T  what is drawn (a chart) */
export class DrawQueue {
  /**
   * @param {(item: T) => {top: number, bottom: number}} box  where an item stands now
   * @param {(item: T) => void} draw
   * @param {{height?: () => number, later?: (fn: () => void) => any, cancel?: (handle: any) => void}} [timers]
   */
  constructor(box, draw, timers = {}) {
    this.box = box;
    this.draw = draw;
    this.height = timers.height || (() => window.innerHeight);
    // a task of its own per chart: the browser paints what is drawn in between (timers, not
    // animation frames, which never come in a background tab)
    this.later = timers.later || ((fn) => setTimeout(fn, 0));
    this.cancelTimer = timers.cancel || ((handle) => clearTimeout(handle));
    /** @type {Set<T>} */
    this.pending = new Set();
    /** @type {any} the timer of the next draw */
    this.handle = null;
    this.stopped = false;
  }

  /**
   * Draws the items on screen now, the others later; an item asked for twice is drawn once.
   * @param {Iterable<T>} items
   */
  add(items) {
    for (const item of items) this.pending.add(item);
    const list = [...this.pending];
    const { visible } = drawOrder(list.map(this.box), this.height());
    for (const i of visible) this._drawOne(list[i]);
    this._next();
  }

  /** @param {T} item */
  has(item) {
    return this.pending.has(item);
  }

  /** Draws every waiting item now (a test or a screenshot that needs them all). */
  flush() {
    for (const item of [...this.pending]) this._drawOne(item);
  }

  stop() {
    this.stopped = true;
    this.pending.clear();
    if (this.handle !== null) this.cancelTimer(this.handle);
    this.handle = null;
  }

  /** @param {T} item */
  _drawOne(item) {
    this.pending.delete(item);
    this.draw(item);
  }

  _next() {
    if (this.handle !== null || this.stopped || !this.pending.size) return;
    this.handle = this.later(() => {
      this.handle = null;
      if (this.stopped || !this.pending.size) return;
      // whatever scrolled into view meanwhile comes first
      const list = [...this.pending];
      const { visible, later } = drawOrder(list.map(this.box), this.height());
      this._drawOne(list[visible.length ? visible[0] : later[0]]);
      this._next();
    });
  }
}
