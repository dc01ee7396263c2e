// @ts-check
// The analysis page's charts: the cluster-count selection curves with the chosen k and the
// criterion that decided it (Fig. 7), the measured ILPO-MP return against k beside them, the
// transitions PCA by action and by cluster (Fig. 4) and the distance-matrix heatmaps (Fig. 3).
import { share } from "./analysis-data.js";
import { axis, baseLayout, COLORS, hasWebGL, hline, label, PLOT_CONFIG, vline } from "./charts.js";
import { h } from "./dom.js";
import { CRITERION_SHORT } from "./k-verdict.js";
import { plotReact } from "./plots.js";

/** @typedef {import("./analysis-data.js").Selection} Selection */
/** @typedef {import("./analysis-data.js").KChoice} KChoice */
/** @typedef {import("./analysis-data.js").PcaFigure} PcaFigure */
/** @typedef {import("./analysis-data.js").DistanceMatrices} DistanceMatrices */
/** @typedef {import("./analysis-data.js").ReturnVsK} ReturnVsK */
/** @typedef {Record<string, unknown>} Trace */
/** A text on a chart (Plotly annotation). @typedef {Record<string, unknown>} Annotation */

const SEL_COLORS = { transitions: "#8b1a1a", states: "#6baed6", actions: "#7b3294" };

/** @param {string} name */
const short = (name) => /** @type {Record<string, string>} */ (CRITERION_SHORT)[name] || name;

/**
 * Fig. 7: the disparities against k, the chosen k, the threshold, the deciding criterion.
 * @param {HTMLElement} el
 * @param {Selection} sel
 * @param {number | null | undefined} threshold  the clusterability threshold
 * @param {KChoice | undefined} evidence  the criterion that chose k
 */
export function drawSelection(el, sel, threshold, evidence) {
  /** @type {Trace[]} */
  const traces = [];
  /**
   * @param {number[]} y
   * @param {string} name
   * @param {string} color
   * @param {string} [dash]
   * @returns {Trace}
   */
  const line = (y, name, color, dash) => ({
    type: "scatter",
    mode: "lines+markers",
    x: sel.k,
    y,
    name,
    line: { color, width: 2.5, dash },
    marker: { size: 6, color },
  });
  traces.push(line(sel.transitions_vs_clusters, "transitions vs clusters", SEL_COLORS.transitions));
  if (sel.states_vs_clusters) traces.push(line(sel.states_vs_clusters, "states vs clusters", SEL_COLORS.states));
  if (sel.clusters_vs_actions)
    traces.push(line(sel.clusters_vs_actions, "clusters vs actions", SEL_COLORS.actions, "dot"));
  // The criterion that decided k, on its own axis (its scale is not a disparity's): the
  // chosen k is its best score, whatever the disparity curves do.
  const deciding = evidence?.scores?.length && evidence.criterion !== "argmin" ? evidence : null;
  if (deciding)
    traces.push({
      ...line(
        deciding.scores,
        // two lines: one is wider than a 390 px screen's legend
        `${short(deciding.criterion)} (decides k, right axis)<br>${deciding.better} is better`,
        "#15803d",
      ),
      x: deciding.ks,
      yaxis: "y2",
    });
  const shapes = [vline(sel.chosen_k, "#dc2626", "dash", 2)];
  /** @type {Annotation[]} */
  const annotations = [
    {
      x: sel.chosen_k,
      y: 1,
      xref: "x",
      yref: "paper",
      text: `chosen k = ${sel.chosen_k}`,
      showarrow: false,
      xanchor: "left",
      yanchor: "top",
      xshift: 4,
      font: { color: "#b91c1c", size: 12 },
    },
  ];
  if (threshold) {
    shapes.push(hline(threshold, "#94a3b8", "dot", 1));
    annotations.push(label(1, threshold, `clusterability threshold ${threshold}`, "#64748b"));
  }
  plotReact(
    el,
    traces,
    baseLayout({
      xaxis: { title: "number of clusters k", dtick: 1 },
      yaxis: { title: "Procrustes disparity", range: [-0.02, 1.05] },
      ...(deciding
        ? {
            // Only the criterion's name: a vertical title longer than the plot is tall runs
            // into the top margin, under the mode bar (issue 29); the legend says which way
            // is better.
            yaxis2: axis({
              title: short(deciding.criterion),
              overlaying: "y",
              side: "right",
              showgrid: false,
            }),
          }
        : {}),
      hovermode: "x unified",
      shapes,
      annotations,
      margin: { l: 60, r: deciding ? 64 : 20, t: 30, b: 48 },
    }),
    PLOT_CONFIG,
  );
  el.dataset.points = String(traces.reduce((a, t) => a + /** @type {unknown[]} */ (t.x).length, 0));
  el.dataset.chosenK = String(sel.chosen_k);
  el.dataset.deciding = deciding ? deciding.criterion : "argmin";
}

/**
 * The measured ILPO-MP final return against k, on the selection chart's k axis.
 * @param {HTMLElement} el
 * @param {ReturnVsK} rvk
 * @param {number} chosen  the analysis's k
 * @param {number[]} ks  the selection's k axis
 */
export function drawReturnVsK(el, rvk, chosen, ks) {
  const pts = [...rvk.points].sort((a, b) => a.k - b.k);
  // the same k axis as the disparity chart beside it
  const lo = Math.min(ks[0], pts[0]?.k ?? ks[0]) - 1;
  const hi = Math.max(ks[ks.length - 1], pts[pts.length - 1]?.k ?? 0) + 1;
  const traces = [
    {
      type: "scatter",
      mode: "lines+markers",
      x: pts.map((p) => p.k),
      y: pts.map((p) => p.mean),
      error_y: { type: "data", array: pts.map((p) => p.std ?? 0), visible: true, color: "#1f6f43" },
      name: "final return (mean ± std over seeds)",
      line: { color: "#1f6f43", width: 2.5 },
      marker: { size: 7, color: "#1f6f43" },
      customdata: pts.map((p) => [p.seeds, p.seeds_collapsed]),
      hovertemplate: "k = %{x}: %{y:.1f}<br>%{customdata[0]} seeds, %{customdata[1]} collapsed<extra></extra>",
    },
  ];
  const shapes = [vline(chosen, "#dc2626", "dash", 2)];
  /** @type {Annotation[]} */
  const annotations = [];
  if (rvk.paper_k) {
    shapes.push(vline(rvk.paper_k, "#64748b", "dot", 1.5));
    annotations.push({
      x: rvk.paper_k,
      y: 0,
      xref: "x",
      yref: "paper",
      text: `paper k = ${rvk.paper_k}`,
      showarrow: false,
      xanchor: "left",
      yanchor: "bottom",
      xshift: 4,
      font: { size: 11, color: "#64748b" },
    });
  }
  /** @type {[number | null | undefined, string][]} */
  const refs = [
    [rvk.expert_return, "expert"],
    [rvk.random_return, "random"],
  ];
  for (const [y, name] of refs) {
    if (y == null) continue;
    shapes.push(hline(y, "#94a3b8", "dot", 1));
    annotations.push(label(1, y, name, "#64748b"));
  }
  plotReact(
    el,
    traces,
    baseLayout({
      xaxis: { title: "number of latent actions k", dtick: 1, range: [lo, hi] },
      yaxis: { title: "final return" },
      showlegend: false,
      shapes,
      annotations,
      margin: { l: 60, r: 20, t: 30, b: 48 },
    }),
    PLOT_CONFIG,
  );
  el.dataset.points = String(pts.length);
  el.dataset.chosenK = String(chosen);
}

/**
 * Fig. 4: the transitions on their first two principal components, by action and by cluster.
 * @param {HTMLElement} elA
 * @param {HTMLElement} elC
 * @param {PcaFigure} pca
 */
export function drawPca(elA, elC, pca) {
  const type = hasWebGL && pca.samples > 5000 ? "scattergl" : "scatter";
  const ev = pca.explained_variance_ratio || [];
  const layout = () =>
    baseLayout({
      xaxis: { title: `PC1 (${share(ev[0])} of the variance)`, zeroline: false },
      yaxis: { title: `PC2 (${share(ev[1])})`, zeroline: false },
      hovermode: "closest",
      margin: { l: 56, r: 10, t: 30, b: 44 },
      legend: { orientation: "h", x: 0, y: 1.02, yanchor: "bottom", font: { size: 11 } },
    });
  /**
   * @param {number[] | null | undefined} labels
   * @param {string} prefix
   * @returns {Trace[]}
   */
  const byLabel = (labels, prefix) => {
    if (!labels)
      return [
        {
          type,
          mode: "markers",
          x: pca.x,
          y: pca.y,
          marker: { size: 4, color: "#64748b", opacity: 0.6 },
          name: "transitions",
        },
      ];
    /** @type {Map<number, number[]>} */
    const groups = new Map();
    labels.forEach((l, i) => {
      groups.set(l, [...(groups.get(l) || []), i]);
    });
    return [...groups.keys()]
      .sort((a, b) => a - b)
      .map((l) => {
        const idx = groups.get(l) || [];
        return {
          type,
          mode: "markers",
          x: idx.map((i) => pca.x[i]),
          y: idx.map((i) => pca.y[i]),
          name: `${prefix} ${l}`,
          marker: { size: 5, color: COLORS[l % COLORS.length], opacity: 0.65 },
        };
      });
  };
  plotReact(elA, byLabel(pca.actions, "action"), layout(), PLOT_CONFIG);
  plotReact(elC, byLabel(pca.clusters, "cluster"), layout(), PLOT_CONFIG);
  elA.dataset.points = String(pca.x.length);
  elC.dataset.points = String(pca.x.length);
}

/**
 * Fig. 3: the distance matrices of states, transitions and actions.
 * @param {{ states: HTMLElement, transitions: HTMLElement, actions: HTMLElement }} els
 * @param {DistanceMatrices} dm
 */
export function drawHeatmaps(els, dm) {
  const layout = baseLayout({
    xaxis: { title: "sample j", showgrid: false, constrain: "domain" },
    yaxis: { title: "sample i", showgrid: false, autorange: "reversed", scaleanchor: "x", constrain: "domain" },
    hovermode: "closest",
    margin: { l: 50, r: 10, t: 6, b: 44 },
  });
  /**
   * @param {HTMLElement} el
   * @param {number[][] | null | undefined} z
   * @param {string | [number, string][]} colorscale
   * @param {string} name
   * @param {Record<string, unknown>} [extra]
   */
  const draw = (el, z, colorscale, name, extra = {}) => {
    if (!z) {
      el.append(h("p.muted", "not available (no actions)"));
      return;
    }
    plotReact(
      el,
      [
        {
          type: "heatmap",
          z,
          colorscale,
          showscale: true,
          name,
          hovertemplate: "i %{y}, j %{x}: %{z}<extra></extra>",
          colorbar: { thickness: 10, len: 0.9, outlinewidth: 0, tickfont: { size: 10 } },
          ...extra,
        },
      ],
      layout,
      PLOT_CONFIG,
    );
    el.dataset.points = String(z.length * z.length);
  };
  draw(els.states, dm.states, "Viridis", "states");
  draw(els.transitions, dm.transitions, "Viridis", "transitions");
  draw(
    els.actions,
    dm.actions,
    [
      [0, "#f8fafc"],
      [1, "#1e293b"],
    ],
    "actions",
    {
      zmin: 0,
      zmax: 1,
      colorbar: { thickness: 10, len: 0.9, tickvals: [0, 1], ticktext: ["same", "differ"], outlinewidth: 0 },
    },
  );
}
