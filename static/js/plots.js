// Plotly.react and Plotly.purge for charts that pages dispose of. Plotly finishes a render in
// steps after react has returned (a margin pushed by a legend redraws, then plotly_afterplot
// is emitted): a purge in between leaves those steps on a purged element, which throws
// ("e.emit is not a function", "reading '_redrawFromAutoMarginCount'"). So each element's
// last render is kept, and a purge waits for it.

const rendering = new WeakMap();

/**
 * Plotly.react, remembered until its steps are done.
 * @returns {Promise<unknown> | unknown}  Plotly's promise
 */
export function plotReact(el, data, layout, config, plotly = window.Plotly) {
  const done = plotly.react(el, data, layout, config);
  rendering.set(el, done);
  return done;
}

/** Plotly.extendTraces (live points), remembered as a render. */
export function plotExtend(el, update, indices, plotly = window.Plotly) {
  const done = plotly.extendTraces(el, update, indices);
  rendering.set(el, done);
  return done;
}

/**
 * Plotly.purge once the element's last render is done; none if a newer render began
 * meanwhile (the chart is in use again).
 */
export function plotPurge(el, plotly = window.Plotly) {
  const last = rendering.get(el);
  const run = () => {
    if (rendering.get(el) !== last) return;
    rendering.delete(el);
    plotly.purge(el);
  };
  if (last && typeof last.then === "function") last.then(run, run);
  else run();
}
