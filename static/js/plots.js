// @ts-check
// Plotly.react and Plotly.purge for charts that pages dispose of. Plotly finishes a render in
// steps after react has returned (a margin pushed by a legend redraws, then plotly_afterplot
// is emitted): a purge in between leaves those steps on a purged element, which throws
// ("e.emit is not a function", "reading '_redrawFromAutoMarginCount'"). So each element's
// last render is kept, and a purge waits for it.

/** @type {WeakMap<HTMLElement, unknown>} each element's last render (Plotly's promise) */
const rendering = new WeakMap();

/** @param {PlotlyStatic | undefined} plotly */
function loaded(plotly) {
  if (!plotly) throw new Error("plotly.js is not loaded");
  return plotly;
}

/**
 * Plotly.react, remembered until its steps are done.
 * @param {HTMLElement} el
 * @param {object[]} data  the traces
 * @param {object} [layout]
 * @param {object} [config]
 * @param {PlotlyStatic} [plotly]
 * @returns {Promise<unknown> | unknown}  Plotly's promise
 */
export function plotReact(el, data, layout, config, plotly = window.Plotly) {
  const done = loaded(plotly).react(el, data, layout, config);
  rendering.set(el, done);
  return done;
}

/**
 * Plotly.extendTraces (live points), remembered as a render.
 * @param {HTMLElement} el
 * @param {object} update  {x: [[...]], y: [[...]]}
 * @param {number[]} indices  the traces extended
 * @param {PlotlyStatic} [plotly]
 */
export function plotExtend(el, update, indices, plotly = window.Plotly) {
  const done = loaded(plotly).extendTraces(el, update, indices);
  rendering.set(el, done);
  return done;
}

/**
 * Plotly.purge once the element's last render is done; none if a newer render began
 * meanwhile (the chart is in use again).
 * @param {HTMLElement} el
 * @param {PlotlyStatic} [plotly]
 */
export function plotPurge(el, plotly = window.Plotly) {
  const last = rendering.get(el);
  const run = () => {
    if (rendering.get(el) !== last) return;
    rendering.delete(el);
    plotly?.purge(el);
  };
  if (last instanceof Promise || (last && typeof (/** @type {any} */ (last).then) === "function"))
    /** @type {Promise<unknown>} */ (last).then(run, run);
  else run();
}
