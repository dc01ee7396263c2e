// @ts-check
// Seed-level results beside the means (issue 28; Agarwal et al. 2021): per group a strip plot
// of every seed's final return beside the bar of the mean, with the IQM and its 95 %
// bootstrap interval; the performance profiles (the fraction of seeds above each normalized
// score); a table of mean, IQM and normalized IQM with intervals; and the probability-of-
// improvement matrix P(row > column). The sweep page and Compare each hold one card and call
// `update(model)` whenever their data changes (a member finished): the charts follow live.
// The model comes from seed-stats-data.js (`fromSweep`, `fromValues`).
import { PLOT_CONFIG, baseLayout, plotlyReady } from "./charts.js";
import { fmtReturn, h, replace } from "./dom.js";
import { plotPurge, plotReact } from "./plots.js";
import { profile, profileGrid } from "./seed-stats-data.js";

/** @typedef {import("./seed-stats-data.js").SeedGroup} SeedGroup */
/** @typedef {import("./seed-stats-data.js").SeedModel} SeedModel */
/** @typedef {import("./seed-stats-data.js").Estimate} Estimate */
/** @typedef {(v: number) => string} Fmt */
/** @typedef {Record<string, unknown>} Trace */

/**
 * @param {[number, number] | null | undefined} ci
 * @param {Fmt} fmt
 */
const fmtCI = (ci, fmt) => (ci ? `[${fmt(ci[0])}, ${fmt(ci[1])}]` : "");
/** @param {number | null | undefined} v */
const fmt2 = (v) => (v === null || v === undefined ? "–" : v.toFixed(2));
/**
 * @param {Estimate | null} e
 * @param {Fmt} fmt
 */
const est = (e, fmt) => (e ? `${fmt(e.value)} ${fmtCI(e.ci95, fmt)}`.trim() : "–");

/**
 * A seed's horizontal place in its group's strip: spread evenly, the same at every redraw.
 * @param {number} i
 * @param {number} n
 */
const jitter = (i, n) => (n < 2 ? 0 : -0.25 + (0.5 * i) / (n - 1));

/** The seed-level card: its element, `update(model)` and `dispose()`. */
export function seedStatsCard() {
  const strip = h("div.plot", { "data-chart": "seed-strip", "data-seeds": "0" });
  const prof = h("div.plot", { "data-chart": "seed-profile", "data-seeds": "0" });
  const tableBody = h("tbody");
  const poi = h("div.table-wrap.poi-matrix");
  const el = h(
    "section.card.seed-stats",
    h("h2.card-title", "Seeds, robust aggregates and score distributions"),
    h(
      "div.chart-grid",
      h(
        "section.card.chart-card",
        h("header.card-head", h("h3.card-title", "Final return per seed, mean and IQM")),
        h("div.plot-wrap", strip),
        h(
          "p.caption",
          "Bars: mean final return of the finished seeds; dots: one per seed; diamonds: the interquartile mean (mean of the middle 50 %) with its 95 % stratified bootstrap interval. A seed that learns and one that collapses show apart, where a mean ± std hides them.",
        ),
      ),
      h(
        "section.card.chart-card",
        h("header.card-head", h("h3.card-title", "Performance profile (normalized score)")),
        h("div.plot-wrap", prof),
        h(
          "p.caption",
          "The fraction of a group's seeds whose normalized score ((return − random) / (expert − random)) is above each value: a curve above another is better over the whole distribution, not only on average.",
        ),
      ),
    ),
    h(
      "div.table-wrap",
      h(
        "table.table.seed-stats-table",
        h(
          "thead",
          h(
            "tr",
            ["Group", "Seeds", "Mean [95% bootstrap]", "IQM [95% bootstrap]", "Normalized IQM [95% bootstrap]"].map(
              (t) => h("th", t),
            ),
          ),
        ),
        tableBody,
      ),
    ),
    h("h3.card-title", "Probability of improvement P(row > column)"),
    h(
      "p.caption",
      "The chance that a random seed of the row's group ends above a random seed of the column's (ties count one half), with its 95 % stratified bootstrap interval; 0.5 is no difference.",
    ),
    poi,
  );

  /** @param {SeedGroup[]} groups */
  function drawStrip(groups) {
    const x = groups.map((g) => g.name);
    /** @type {Trace[]} */
    const traces = [
      {
        type: "bar",
        name: "mean",
        // the bars sit at positions 0..n-1 (the group names are tick labels), seeds beside them
        x: groups.map((_, i) => i),
        y: groups.map((g) => (g.mean ? g.mean.value : null)),
        marker: { color: groups.map((g) => g.color), opacity: 0.25 },
        text: x,
        textposition: "none", // the names are the axis' tick labels
        hovertemplate: "%{text}: mean %{y:.1f}<extra></extra>",
      },
    ];
    groups.forEach((g, gi) => {
      traces.push({
        type: "scatter",
        mode: "markers",
        name: `${g.name} seeds`,
        showlegend: false,
        x: g.values.map((_, i) => gi + jitter(i, g.values.length)),
        y: g.values,
        marker: { color: g.color, size: 8, line: { color: "#ffffff", width: 1 } },
        hovertemplate: `${g.name}: %{y:.1f}<extra>seed</extra>`,
      });
    });
    const withIqm = groups.flatMap((g, gi) => (g.iqm ? [{ gi, iqm: g.iqm }] : []));
    traces.push({
      type: "scatter",
      mode: "markers",
      name: "IQM",
      x: withIqm.map(({ gi }) => gi),
      y: withIqm.map(({ iqm }) => iqm.value),
      error_y: {
        type: "data",
        symmetric: false,
        array: withIqm.map(({ iqm }) => (iqm.ci95 ? iqm.ci95[1] - iqm.value : 0)),
        arrayminus: withIqm.map(({ iqm }) => (iqm.ci95 ? iqm.value - iqm.ci95[0] : 0)),
        color: "#0f172a",
        thickness: 1.5,
      },
      marker: { symbol: "diamond", size: 11, color: "#0f172a" },
      hovertemplate: "IQM %{y:.1f}<extra></extra>",
    });
    plotReact(
      strip,
      traces,
      baseLayout({
        hovermode: "closest",
        xaxis: {
          tickmode: "array",
          tickvals: groups.map((_, i) => i),
          ticktext: x,
          range: [-0.6, groups.length - 0.4],
        },
        yaxis: { title: "final return" },
      }),
      PLOT_CONFIG,
    );
  }

  /** @param {SeedGroup[]} groups */
  function drawProfile(groups) {
    const shown = groups.filter((g) => g.scores.length);
    const taus = profileGrid(shown);
    plotReact(
      prof,
      shown.map((g) => ({
        type: "scatter",
        mode: "lines",
        line: { shape: "hv", color: g.color, width: 2 },
        name: `${g.name} (${g.scores.length})`,
        x: taus,
        y: profile(g.scores, taus),
        hovertemplate: "score > %{x:.2f}: %{y:.2f} of seeds<extra></extra>",
      })),
      baseLayout({
        hovermode: "closest",
        xaxis: { title: "normalized score τ" },
        yaxis: { title: "fraction of seeds with score > τ", range: [0, 1.05] },
      }),
      PLOT_CONFIG,
    );
  }

  /**
   * @param {SeedGroup[]} groups
   * @param {Map<string, Estimate>} matrix
   */
  function drawTables(groups, matrix) {
    replace(
      tableBody,
      groups.map((g) =>
        h(
          "tr",
          { "data-group": g.key },
          h("td", h("span.swatch", { style: { background: g.color } }), g.name),
          h("td.num", String(g.values.length)),
          h("td.num", est(g.mean, fmtReturn)),
          h("td.num", est(g.iqm, fmtReturn)),
          h("td.num", est(g.scoreIqm, fmt2)),
        ),
      ),
    );
    const done = groups.filter((g) => g.values.length);
    if (done.length < 2) {
      replace(poi, h("p.muted", "Needs two groups with a finished seed."));
      return;
    }
    /**
     * @param {SeedGroup} a
     * @param {SeedGroup} b
     */
    const cell = (a, b) => {
      if (a === b) return h("td.num.muted", "–");
      const e = matrix.get(`${a.key}|${b.key}`);
      if (!e) return h("td.num.muted", "–");
      // shade: green where the row tends to win, red where it tends to lose
      const strength = Math.abs(e.value - 0.5) * 2;
      const color = e.value >= 0.5 ? `rgba(22,163,74,${0.45 * strength})` : `rgba(220,38,38,${0.45 * strength})`;
      return h(
        "td.num",
        { style: { background: color }, "data-poi": `${a.key}|${b.key}`, title: `P(${a.name} > ${b.name})` },
        `${fmt2(e.value)} ${fmtCI(e.ci95, fmt2)}`.trim(),
      );
    };
    replace(
      poi,
      h(
        "table.table.poi-table",
        h(
          "thead",
          h(
            "tr",
            h("th", "P(row > column)"),
            done.map((b) => h("th", b.name)),
          ),
        ),
        h(
          "tbody",
          done.map((a) =>
            h(
              "tr",
              { "data-group": a.key },
              h("th", a.name),
              done.map((b) => cell(a, b)),
            ),
          ),
        ),
      ),
    );
  }

  /** @param {SeedModel} model */
  function update(model) {
    const { groups, poi: matrix } = model;
    drawTables(groups, matrix);
    const seeds = groups.reduce((n, g) => n + g.values.length, 0);
    const scored = groups.reduce((n, g) => n + g.scores.length, 0);
    if (plotlyReady()) {
      drawStrip(groups);
      drawProfile(groups);
    }
    // what the page drew, for its tests: seeds in the strip plot and in the profiles
    strip.dataset.seeds = String(plotlyReady() ? seeds : 0);
    prof.dataset.seeds = String(plotlyReady() ? scored : 0);
  }

  function dispose() {
    if (plotlyReady()) for (const p of [strip, prof]) plotPurge(p);
  }

  return { el, update, dispose };
}
