// @ts-check
// Compare's charts: one section per environment with four charts (the groups' mean ± std
// (Fig. 5), one line per run (Fig. 8), the unique-latent curves (Fig. 1b), the final return per
// run), each environment with its own expert and random reference lines. What is drawn comes
// from compare-data.js (compareView); this module only turns it into Plotly traces.
import {
  baseLayout,
  GL_MIN_POINTS,
  hasWebGL,
  hline,
  label,
  PLOT_CONFIG,
  plotlyReady,
  rgba,
  uniqueLatentsLayout,
} from "./charts.js";
import { groupCount, referenceLevels, X_MODES } from "./compare-data.js";
import { figLink, fmtReturn, h } from "./dom.js";
import { latentsOf } from "./outcome.js";
import { plotPurge, plotReact } from "./plots.js";

/** @typedef {import("./compare-data.js").EnvView} EnvView */
/** @typedef {import("./compare-data.js").GroupView} GroupView */
/** @typedef {import("./compare-data.js").CompareOptions} CompareOptions */
/** @typedef {import("./series.js").Series} Series */
/** @typedef {import("./api.js").Run} Run */
/** @typedef {{ mean: HTMLElement, seeds: HTMLElement, unique: HTMLElement, final: HTMLElement }} EnvPlots */
/** @typedef {Record<string, unknown>} Trace */

/**
 * @param {string} title
 * @param {string | null} fig
 * @param {HTMLElement} el
 * @param {string} caption
 */
function card(title, fig, el, caption) {
  return h(
    "section.card.chart-card",
    h(
      "header.card-head",
      h(
        "div",
        h("h3.card-title", title),
        fig ? h("span.figref", "mirrors ", figLink(fig), " of Struckmeier & Kyrki") : null,
      ),
    ),
    h("div.plot-wrap", el),
    h("p.caption", caption),
  );
}

/**
 * The expert and random reference lines of an environment's runs.
 * @param {Run[]} runs
 */
function references(runs) {
  const levels = referenceLevels(runs);
  const shapes = [];
  const annotations = [];
  for (const { kind, value } of levels.experts) {
    const color = kind === "noisy" ? "#c2410c" : "#1d4ed8";
    shapes.push(hline(value, color, "dash", 1.5));
    annotations.push(label(1, value, `${kind} expert ${fmtReturn(value)}`, color));
  }
  if (levels.random !== null) {
    shapes.push(hline(levels.random, "#64748b", "dot", 1.5));
    annotations.push(label(1, levels.random, `random ${fmtReturn(levels.random)}`, "#475569", { yanchor: "top" }));
  }
  return { shapes, annotations };
}

/**
 * The mean ± std band and the mean line of a group (nothing where it has no mean).
 * @param {GroupView} g
 * @returns {Trace[]}
 */
function meanTraces(g) {
  const { mean, color, label: name } = g;
  if (!mean) return [];
  const lo = mean.mean.map((m, i) => m - mean.std[i]);
  const hi = mean.mean.map((m, i) => m + mean.std[i]);
  const edge = { type: "scatter", mode: "lines", x: mean.steps, line: { width: 0, color }, hoverinfo: "skip" };
  return [
    { ...edge, y: lo, showlegend: false, legendgroup: name },
    { ...edge, y: hi, fill: "tonexty", fillcolor: rgba(color, 0.16), showlegend: false, legendgroup: name },
    {
      type: "scatter",
      mode: "lines",
      x: mean.steps,
      y: mean.mean,
      line: { width: 2.5, color, dash: g.mixed.length ? "dash" : "solid" },
      name: `${name} (${groupCount(g)})`,
      legendgroup: name,
      customdata: mean.n,
      hovertemplate: `${name}: %{y:.1f} (n=%{customdata})<extra></extra>`,
    },
  ];
}

/** Each environment's section and charts, made on first use and kept while the page lives. */
export class CompareCharts {
  /** @param {HTMLElement} container */
  constructor(container) {
    this.container = container;
    /** @type {Map<string, { section: HTMLElement, plots: EnvPlots }>} env -> its section */
    this.sections = new Map();
  }

  /** @param {string} env */
  section(env) {
    const known = this.sections.get(env);
    if (known) return known;
    /** @param {string} chart */
    const plot = (chart) =>
      h("div.plot", {
        "data-chart": chart,
        "data-env": env,
        "data-points": "0",
        role: "img",
        "aria-label": `Chart: ${chart.replace("cmp-", "")} for ${env}`,
      });
    /** @type {EnvPlots} */
    const plots = {
      mean: plot("cmp-mean"),
      seeds: plot("cmp-seeds"),
      unique: plot("cmp-unique"),
      final: plot("cmp-final"),
    };
    const section = h(
      "section.compare-env",
      { "data-env": env },
      h("h2.env-title", env),
      h(
        "div.chart-grid",
        card(
          "Return by group (mean ± std across seeds)",
          "Fig. 5",
          plots.mean,
          "Greedy remapping return, averaged over each group's runs with a ±1 standard deviation band, drawn only where every run of the group has a point: the group's shortest run ends it (one line per run below shows the rest). A dashed line is a mixed group, whose runs differ in config. Dashed: the expert, dotted: a random policy, for this environment.",
        ),
        card(
          "Return per run",
          "Fig. 8",
          plots.seeds,
          "One line per run. ILPO from deterministic experts typically succeeds for a few lucky seeds only; ILPO-MP should remove the catastrophic failures.",
        ),
        card(
          "Unique latent actions per batch",
          "Fig. 1b",
          plots.unique,
          "Every run's mode-collapse signal: curves that fall to the red line at 1 and stay there are collapsed runs.",
        ),
        card(
          "Final return per run",
          null,
          plots.final,
          "Each dot is one run's final return; the box shows the group's spread across seeds. Hover a dot for the run.",
        ),
      ),
    );
    this.container.append(section);
    const entry = { section, plots };
    this.sections.set(env, entry);
    return entry;
  }

  /**
   * Draws one environment's charts (its section is made if need be).
   * @param {EnvView} envView
   * @param {CompareOptions} opts
   * @param {(id: number) => Series | null | undefined} uniqueOf  a run's `latent/unique_latents`
   */
  draw(envView, opts, uniqueOf) {
    const { plots } = this.section(envView.env);
    if (!plotlyReady()) return;
    const list = envView.groups.flatMap((g) => g.members);
    const refs = references(list);
    /** @type {Trace[]} */
    const means = [];
    /** @type {Trace[]} */
    const seeds = [];
    /** @type {Trace[]} */
    const uniq = [];
    /** @type {Trace[]} */
    const finals = [];
    for (const g of envView.groups) {
      const { color, label: name } = g;
      means.push(...meanTraces(g));
      g.runs.forEach((c, j) => {
        if (c.curve)
          seeds.push({
            type: "scatter",
            mode: "lines",
            x: c.curve.x,
            y: c.curve.y,
            name,
            legendgroup: name,
            showlegend: j === 0,
            line: { width: 1.5, color },
            opacity: 0.85,
            hovertemplate: `#${c.id} seed ${c.seed}: %{y:.1f}<extra>${name}</extra>`,
          });
        const u = uniqueOf(c.id);
        if (u?.steps.length)
          uniq.push({
            type: hasWebGL && u.steps.length > GL_MIN_POINTS ? "scattergl" : "scatter",
            mode: "lines",
            x: u.steps,
            y: u.values,
            name,
            legendgroup: name,
            showlegend: j === 0,
            line: { width: 1.5, color },
            opacity: 0.8,
            hovertemplate: `#${c.id} seed ${c.seed}: %{y:.2f}<extra>${name}</extra>`,
          });
      });
      const done = g.members.filter((r) => typeof r.final_return === "number");
      if (done.length)
        finals.push({
          type: "box",
          name,
          y: done.map((r) => r.final_return),
          text: done.map((r) => `#${r.id} seed ${r.config?.seed}`),
          boxpoints: "all",
          jitter: 0.35,
          pointpos: 0,
          marker: { color, size: 8, opacity: 0.85 },
          line: { color },
          fillcolor: rgba(color, 0.12),
          hovertemplate: "%{text}: %{y:.1f}<extra></extra>",
          showlegend: false,
        });
    }
    const retLayout = baseLayout({
      xaxis: { title: X_MODES[opts.x].label },
      yaxis: { title: "episode return" },
      hovermode: "x unified",
      shapes: refs.shapes,
      annotations: refs.annotations,
    });
    plotReact(plots.mean, means, retLayout, PLOT_CONFIG);
    plotReact(plots.seeds, seeds, { ...retLayout, hovermode: "closest" }, PLOT_CONFIG);
    const maxZ = Math.max(2, ...list.map((r) => latentsOf(r).n || 0));
    plotReact(plots.unique, uniq, uniqueLatentsLayout(maxZ, "unique latent actions per batch"), PLOT_CONFIG);
    const finalLayout = baseLayout({
      xaxis: { title: "" },
      yaxis: { title: "final return" },
      hovermode: "closest",
      showlegend: false,
      shapes: refs.shapes,
      annotations: refs.annotations,
    });
    plotReact(plots.final, finals, finalLayout, PLOT_CONFIG);
    /** @param {Trace[]} traces @param {"x" | "y"} axis */
    const count = (traces, axis) => traces.reduce((a, t) => a + /** @type {unknown[]} */ (t[axis]).length, 0);
    plots.mean.dataset.points = String(
      count(
        means.filter((_, i) => i % 3 === 2),
        "x",
      ),
    );
    plots.seeds.dataset.points = String(count(seeds, "x"));
    plots.unique.dataset.points = String(count(uniq, "x"));
    plots.final.dataset.points = String(count(finals, "y"));
    plots.mean.dataset.refs = String(refs.shapes.length);
  }

  dispose() {
    if (!plotlyReady()) return;
    for (const { plots } of this.sections.values()) for (const p of Object.values(plots)) plotPurge(p);
  }
}
