// @ts-check
// Plotly helpers and the live series chart.
//
// SeriesChart draws the series of a SeriesStore whose keys a spec selects. New points arrive
// with `extend()` (Plotly.extendTraces: no redraw of what is there); a new key, a smoothing or
// log-scale change, or a zoom re-renders with Plotly.react (uirevision keeps the user's zoom).
// Long traces use scattergl when WebGL exists. Zooming into a downsampled series asks the
// server for the window [x0, x1] at full `max_points` resolution.
// The colours are ilpo's (ilpo/assets/colors.json, served here by the service): the figures of
// REPRODUCTION.md draw each method in the same colour as these charts.
import SHARED_COLORS from "./colors.json" with { type: "json" };
import { debounce, figLink, h } from "./dom.js";
import { countTickStep } from "./format.js";
import { ema } from "./series.js";
import { plotExtend, plotPurge, plotReact } from "./plots.js";

/** A palette for series without a colour of their own. */
export const COLORS = SHARED_COLORS.palette;

/** The paper's colours: ILPO blue/orange (det./noisy), ILPO-MP green/red, guided purple/brown. */
export const GROUP_COLORS = SHARED_COLORS.groups;

export const GL_MIN_POINTS = 1500;

/** A plot element once plotly.js drew into it: its traces and its event hook. */
/** @typedef {HTMLElement & { data?: { x?: unknown[] }[], on?: (event: string, fn: (ev: Record<string, any>) => void) => void }} PlotElement */
/** A held series as a chart reads it. @typedef {{ steps: number[], values: (number | null)[], min?: (number | null)[] | null, max?: (number | null)[] | null, downsampled?: boolean }} ChartSeries */
/** A series' trace style. @typedef {{ color?: string, name?: string, yaxis?: string, smooth?: boolean, mode?: string, dash?: string, marker?: object, width?: number, shape?: string, opacity?: number }} TraceStyle */
/**
 * What a SeriesChart draws and how.
 * @typedef {object} ChartSpec
 * @property {string} [id]
 * @property {(key: string, ctx: Record<string, any>) => boolean} match
 * @property {(a: string, b: string) => number} [order]
 * @property {(key: string, i: number, ctx: Record<string, any>) => TraceStyle} [style]
 * @property {(key: string) => string} [label]
 * @property {(keys: string[], ctx: Record<string, any>) => void} [prepare]
 * @property {boolean} [stack]
 * @property {boolean} [smooth]
 * @property {boolean} [bands]
 * @property {boolean} [log]
 * @property {boolean} [zoom]
 * @property {string} [yTitle]
 * @property {string} [xTitle]
 * @property {(ctx: Record<string, any>, keys: string[]) => Record<string, any>} [layout]
 * @property {(ctx: Record<string, any>, keys: string[]) => object[]} [shapes]
 * @property {(ctx: Record<string, any>, keys: string[]) => object[]} [annotations]
 * @property {string | ((ctx: Record<string, any>) => string)} [emptyText]
 */

export const hasWebGL = (() => {
  try {
    // localStorage.ilpoStudioWebGL = "off" draws every chart as SVG (slow software WebGL).
    if (localStorage.getItem("ilpoStudioWebGL") === "off") return false;
    const c = document.createElement("canvas");
    return !!(window.WebGLRenderingContext && (c.getContext("webgl") || c.getContext("experimental-webgl")));
  } catch {
    return false;
  }
})();

export function plotlyReady() {
  return typeof window.Plotly !== "undefined";
}

export function plotlyMissing() {
  return h(
    "p.callout.callout-bad",
    "plotly.js could not be loaded from /vendor/plotly.min.js: is the ",
    h("code", "plotly"),
    " Python package installed in the server's environment?",
  );
}

export const PLOT_CONFIG = {
  responsive: true,
  displaylogo: false,
  displayModeBar: "hover",
  modeBarButtonsToRemove: [
    "lasso2d",
    "select2d",
    "autoScale2d",
    "toggleSpikelines",
    "zoomIn2d",
    "zoomOut2d",
    "hoverClosestCartesian",
    "hoverCompareCartesian",
  ],
  toImageButtonOptions: { format: "png", scale: 2 },
};

const FONT = "Inter, ui-sans-serif, system-ui, -apple-system, 'Segoe UI', Roboto, Helvetica, Arial, sans-serif";

/** @param {Record<string, any>} [extra] */
export function axis(extra = {}) {
  return {
    gridcolor: "#edf0f5",
    zeroline: false,
    linecolor: "#cbd5e1",
    showline: true,
    ticks: "outside",
    tickcolor: "#cbd5e1",
    ticklen: 4,
    automargin: true,
    // Log axes read 10⁻⁷, not SI prefixes ("100n", "1u") nobody expects on a loss.
    ...(extra.type === "log" ? { exponentformat: "power", tickformat: "~g" } : {}),
    ...extra,
    title: { text: extra.title || "", standoff: 8, font: { size: 11, color: "#64748b" } },
  };
}

/** @param {Record<string, any>} [extra] */
export function baseLayout(extra = {}) {
  const { xaxis, yaxis, ...rest } = extra;
  return {
    margin: { l: 56, r: 18, t: 30, b: 44 },
    paper_bgcolor: "rgba(0,0,0,0)",
    plot_bgcolor: "#ffffff",
    font: { family: FONT, size: 12, color: "#334155" },
    hovermode: "x unified",
    // namelength -1: hover labels show whole trace names, never "unique latents p…".
    hoverlabel: { font: { family: FONT, size: 12 }, namelength: -1 },
    // The legend sits under the plot: the toolbar (top right, on hover) never covers it.
    legend: {
      orientation: "h",
      x: 0,
      xanchor: "left",
      y: -0.2,
      yanchor: "top",
      font: { size: 11 },
      bgcolor: "rgba(0,0,0,0)",
    },
    uirevision: "keep",
    xaxis: axis(xaxis || {}),
    yaxis: axis(yaxis || {}),
    ...rest,
  };
}

/** @param {string} hex @param {number} alpha */
export function rgba(hex, alpha) {
  const n = parseInt(hex.replace("#", ""), 16);
  return `rgba(${(n >> 16) & 255},${(n >> 8) & 255},${n & 255},${alpha})`;
}

export { ema } from "./series.js";

/** @param {number} y @param {string} color @param {string} [dash] @param {number} [width] */
export function hline(y, color, dash = "dash", width = 1.5) {
  return {
    type: "line",
    xref: "paper",
    x0: 0,
    x1: 1,
    yref: "y",
    y0: y,
    y1: y,
    line: { color, dash, width },
    layer: "above",
  };
}

/** @param {number} x @param {string} color @param {string} [dash] @param {number} [width] */
export function vline(x, color, dash = "dash", width = 1.5) {
  return {
    type: "line",
    yref: "paper",
    y0: 0,
    y1: 1,
    xref: "x",
    x0: x,
    x1: x,
    line: { color, dash, width },
    layer: "above",
  };
}

/**
 * @param {number} x
 * @param {number} y
 * @param {string} text
 * @param {string} color
 * @param {{ xref?: string, yref?: string, xanchor?: string, yanchor?: string }} [opts]
 */
export function label(x, y, text, color, opts = {}) {
  return {
    x,
    y,
    xref: opts.xref || "paper",
    yref: opts.yref || "y",
    text,
    showarrow: false,
    xanchor: opts.xanchor || "right",
    yanchor: opts.yanchor || "bottom",
    font: { size: 11, color },
    bgcolor: "rgba(255,255,255,0.8)",
  };
}

/** The layout of a unique-latents chart across runs (compare, sweep): 0 to |Z| and the
 * collapse line at 1.
 * @param {number} maxZ
 * @param {string} yTitle
 */
export function uniqueLatentsLayout(maxZ, yTitle) {
  return baseLayout({
    xaxis: { title: "latent learning step" },
    yaxis: { title: yTitle, range: [0, maxZ + 0.6], dtick: countTickStep(maxZ) },
    hovermode: "closest",
    shapes: [hline(1, "#dc2626", "dash", 2)],
    annotations: [label(1, 1, "collapse line", "#b91c1c")],
  });
}

/** A card with a title, a caption (what you see, what collapse looks like, the paper figure).
 * @param {{ title: string, caption?: DomChild, fig?: string, figNote?: string, controls?: DomChild, tall?: boolean, id?: string }} opts
 */
export function chartCard({ title, caption, fig, figNote, controls, tall, id }) {
  // An accessible name for each chart: screen readers announce what it shows.
  const plot = h("div.plot", {
    id: id ? `plot-${id}` : null,
    "data-chart": id || null,
    "data-points": "0",
    role: "img",
    "aria-label": `Chart: ${title}${fig ? ` (mirrors the paper's ${fig})` : ""}`,
  });
  const empty = h("div.chart-empty", { hidden: true });
  const card = h(
    `section.card.chart-card${tall ? ".tall" : ""}`,
    { "data-card": id || null },
    h(
      "header.card-head",
      h(
        "div",
        h("h3.card-title", title),
        fig
          ? h("span.figref", "mirrors ", figLink(fig), figNote ? ` ${figNote}` : "", " of Struckmeier & Kyrki")
          : null,
      ),
      controls ? h("div.card-controls", controls) : null,
    ),
    h("div.plot-wrap", plot, empty),
    caption ? h("p.caption", caption) : null,
  );
  return { card, plot, empty };
}

export class SeriesChart {
  /**
   * spec: {id, match(key) -> bool, order?(a, b), style?(key, i) -> trace props, stack?, smooth?,
   *        yTitle, xTitle, layout?(ctx) -> partial layout, shapes?(ctx), annotations?(ctx),
   *        emptyText, bands? (draw min/max of downsampled buckets, default true)}
   * @param {PlotElement} plotEl
   * @param {HTMLElement} emptyEl
   * @param {import("./store.js").SeriesStore} store
   * @param {ChartSpec} spec
   */
  constructor(plotEl, emptyEl, store, spec) {
    this.el = plotEl;
    this.emptyEl = emptyEl;
    this.store = store;
    this.spec = spec;
    this.smoothing = 0;
    this.logY = false;
    /** @type {{ x0: number, x1: number, data: Record<string, ChartSeries> } | null} */
    this.zoom = null;
    /** @type {Record<string, any>} */
    this.ctx = {};
    /** @type {Map<string, { lo?: number, hi?: number, raw?: number, line?: number }>} key -> its traces' indices */
    this.map = new Map();
    /** @type {Map<string, { last: number, n: number }>} */
    this.emaState = new Map();
    this.renders = 0;
    this.gl = false;
    this.bound = false;
    this.zoomSeq = 0;
    this.onZoom = debounce((/** @type {number} */ x0, /** @type {number} */ x1) => this.fetchZoom(x0, x1), 300);
  }

  keys() {
    const keys = this.store.keys().filter((k) => this.spec.match(k, this.ctx));
    return keys.sort(this.spec.order || naturalOrder);
  }

  /** @param {Record<string, any>} ctx */
  setContext(ctx) {
    this.ctx = { ...this.ctx, ...ctx };
    this.render();
  }
  /** @param {number} alpha */
  setSmoothing(alpha) {
    this.smoothing = alpha;
    this.render();
  }
  /** @param {boolean} on */
  setLogY(on) {
    this.logY = on;
    this.render();
  }

  /**
   * @param {string} key
   * @returns {ChartSeries | undefined}
   */
  source(key) {
    if (this.zoom?.data[key]) return this.zoom.data[key];
    return this.store.get(key);
  }

  render() {
    if (!plotlyReady()) return;
    const keys = this.keys();
    const spec = this.spec;
    spec.prepare?.(keys, this.ctx);
    this.map = new Map();
    this.emaState = new Map();
    if (!keys.length) {
      this.emptyEl.hidden = false;
      this.emptyEl.textContent =
        typeof spec.emptyText === "function" ? spec.emptyText(this.ctx) : spec.emptyText || "No points yet.";
      this.el.dataset.points = "0";
      this.el.dataset.traces = "0";
      if (this.renders) {
        plotPurge(this.el);
        this.renders = 0;
        this.bound = false;
      }
      return;
    }
    this.emptyEl.hidden = true;
    let total = 0;
    for (const k of keys) total += this.source(k)?.steps.length || 0;
    this.gl = hasWebGL && !spec.stack && total / keys.length > GL_MIN_POINTS;
    const type = this.gl ? "scattergl" : "scatter";
    /** @type {PlotlyObject[]} */
    const traces = [];
    const smooth = spec.smooth !== false && this.smoothing > 0 && !spec.stack;
    keys.forEach((key, i) => {
      const s = /** @type {ChartSeries} */ (this.source(key)); // a held key
      const style = spec.style ? spec.style(key, i, this.ctx) : {};
      const color = style.color || COLORS[i % COLORS.length];
      const name = style.name || (spec.label ? spec.label(key) : key);
      /** @type {{ lo?: number, hi?: number, raw?: number, line?: number }} */
      const entry = {};
      const base = { type, x: s.steps.slice(), legendgroup: key, yaxis: style.yaxis };
      if (spec.bands !== false && !spec.stack && s.downsampled && s.min && s.max) {
        entry.lo = traces.length;
        traces.push({
          ...base,
          y: s.min.slice(),
          mode: "lines",
          line: { width: 0, color },
          hoverinfo: "skip",
          showlegend: false,
          name: `${name} min`,
        });
        entry.hi = traces.length;
        traces.push({
          ...base,
          y: s.max.slice(),
          mode: "lines",
          line: { width: 0, color },
          fill: "tonexty",
          fillcolor: rgba(color, 0.14),
          hoverinfo: "skip",
          showlegend: false,
          name: `${name} max`,
        });
      }
      if (smooth && style.smooth !== false) {
        entry.raw = traces.length;
        traces.push({
          ...base,
          y: s.values.slice(),
          mode: "lines",
          line: { width: 1, color },
          opacity: 0.25,
          hoverinfo: "skip",
          showlegend: false,
          name: `${name} (raw)`,
        });
        const state = { last: 0, n: 0 };
        this.emaState.set(key, state);
        entry.line = traces.length;
        traces.push({
          ...base,
          y: ema(s.values, this.smoothing, state),
          mode: style.mode || "lines",
          line: { width: 2, color, dash: style.dash },
          marker: style.marker,
          name,
        });
      } else {
        entry.line = traces.length;
        const t = {
          ...base,
          y: s.values.slice(),
          mode: style.mode || "lines",
          name,
          line: { width: style.width || 2, color, dash: style.dash, shape: style.shape },
          marker: style.marker,
          opacity: style.opacity,
        };
        if (spec.stack)
          Object.assign(t, { stackgroup: "stack", line: { width: 0.6, color }, fillcolor: rgba(color, 0.55) });
        traces.push(t);
      }
      this.map.set(key, entry);
    });
    const extra = spec.layout ? spec.layout(this.ctx, keys) : {};
    const layout = baseLayout({
      ...extra,
      xaxis: { title: spec.xTitle || "step", ...(extra.xaxis || {}) },
      yaxis: {
        title: spec.yTitle || "",
        ...(extra.yaxis || {}),
        type: this.logY && spec.log !== false ? "log" : extra.yaxis?.type || "linear",
      },
      shapes: spec.shapes ? spec.shapes(this.ctx, keys) : [],
      annotations: spec.annotations ? spec.annotations(this.ctx, keys) : [],
    });
    plotReact(this.el, traces.map(prune), prune(layout), PLOT_CONFIG);
    this.renders += 1;
    this.el.dataset.renders = String(this.renders);
    this.el.dataset.traces = String(traces.length);
    this.el.dataset.gl = this.gl ? "1" : "0";
    this.countPoints();
    if (!this.bound && this.el.on) {
      this.bound = true;
      this.el.on("plotly_relayout", (ev) => this.relayout(ev));
    }
  }

  countPoints() {
    let n = 0;
    for (const entry of this.map.values()) {
      const t = entry.line === undefined ? undefined : this.el.data?.[entry.line];
      if (t?.x) n += t.x.length;
    }
    this.el.dataset.points = String(n);
    return n;
  }

  /** New live points: {key: {steps, values}}.
   * @param {import("./store.js").Added} added
   */
  extend(added) {
    if (!plotlyReady()) return;
    const keys = Object.keys(added).filter((k) => this.spec.match(k, this.ctx));
    if (!keys.length) return;
    if (!this.renders || keys.some((k) => !this.map.has(k) || added[k].fresh)) {
      this.render();
      return;
    }
    /** @type {number[][]} */
    const xs = [];
    /** @type {(number | null)[][]} */
    const ys = [];
    /** @type {number[]} */
    const idx = [];
    for (const key of keys) {
      const { steps, values } = added[key];
      if (!steps.length) continue;
      const entry = /** @type {{ lo?: number, hi?: number, raw?: number, line?: number }} */ (this.map.get(key));
      if (this.zoom?.data[key]) {
        const z = this.zoom.data[key];
        for (let i = 0; i < steps.length; i += 1) {
          z.steps.push(steps[i]);
          z.values.push(values[i]);
          if (z.min) z.min.push(values[i]);
          if (z.max) z.max.push(values[i]);
        }
      }
      for (const which of /** @type {const} */ (["lo", "hi", "raw"])) {
        const at = entry[which];
        if (at !== undefined) {
          xs.push(steps);
          ys.push(values);
          idx.push(at);
        }
      }
      const state = this.emaState.get(key);
      xs.push(steps);
      ys.push(state ? ema(values, this.smoothing, state) : values);
      idx.push(/** @type {number} */ (entry.line));
    }
    if (!idx.length) return;
    plotExtend(this.el, { x: xs, y: ys }, idx);
    const n = this.countPoints();
    if (hasWebGL && !this.gl && !this.spec.stack && n / Math.max(1, this.map.size) > GL_MIN_POINTS * 1.5) this.render();
  }

  /** @param {Record<string, any>} ev  plotly_relayout's */
  relayout(ev) {
    if (!this.spec.zoom) return;
    if (ev["xaxis.autorange"]) {
      this.onZoom.cancel();
      if (this.zoom) {
        this.zoom = null;
        delete this.el.dataset.zoom;
        this.render();
      }
      return;
    }
    let x0 = ev["xaxis.range[0]"],
      x1 = ev["xaxis.range[1]"];
    if (Array.isArray(ev["xaxis.range"])) [x0, x1] = ev["xaxis.range"];
    if (x0 === undefined || x1 === undefined) return;
    const anyDownsampled = [...this.map.keys()].some((k) => this.store.get(k)?.downsampled);
    if (!anyDownsampled) return; // every raw point is already drawn
    this.onZoom(Number(x0), Number(x1));
  }

  /** @param {number} x0 @param {number} x1 */
  async fetchZoom(x0, x1) {
    const seq = ++this.zoomSeq;
    const keys = [...this.map.keys()];
    try {
      const resp = await this.store.window(keys, Math.max(0, x0), x1, this.store.maxPoints);
      if (seq !== this.zoomSeq) return;
      /** @type {Record<string, ChartSeries>} */
      const data = {};
      for (const [k, s] of Object.entries(resp.series)) {
        data[k] = { steps: s.steps, values: s.values, min: s.min, max: s.max, downsampled: s.downsampled };
      }
      this.zoom = { x0, x1, data };
      this.el.dataset.zoom = `${Math.round(x0)}-${Math.round(x1)}`;
      this.render();
    } catch (err) {
      console.warn("zoom read failed", err);
    }
  }

  resetZoom() {
    if (!this.renders) return;
    // relayout fires plotly_relayout with xaxis.autorange, which drops the zoom data above
    window.Plotly?.relayout(this.el, { "xaxis.autorange": true, "yaxis.autorange": true });
  }

  destroy() {
    this.onZoom.cancel();
    if (this.renders && plotlyReady()) plotPurge(this.el);
  }
}

/** Drops undefined values (plotly.js treats a present-but-undefined `marker` as an object). */
/**
 * @template T
 * @param {T} obj
 * @returns {T}
 */
export function prune(obj) {
  if (Array.isArray(obj) || obj === null || typeof obj !== "object") return obj;
  /** @type {Record<string, unknown>} */
  const out = {};
  for (const [k, v] of Object.entries(obj)) {
    if (v === undefined) continue;
    out[k] = v !== null && typeof v === "object" && !Array.isArray(v) ? prune(v) : v;
  }
  return /** @type {T} */ (out);
}

/** @param {string} a @param {string} b */
export function naturalOrder(a, b) {
  return a.localeCompare(b, "en", { numeric: true });
}
