// @ts-check
// One analysis's result as cards: Table 1 beside the paper's value and why they differ, the
// cluster-count selection (Fig. 7) beside the measured return against k, the evidence, the
// transitions PCA (Fig. 4), the distance-matrix heatmaps (Fig. 3) and the facts (dataset,
// options, timings, notes). The charts are drawn by analysis-charts.js.
import { drawHeatmaps, drawPca, drawReturnVsK, drawSelection } from "./analysis-charts.js";
import { fmtDisp, PAPER_TABLE1, pct, returnCaption, table1Why } from "./analysis-data.js";
import { evidenceBlock } from "./analysis-verdict.js";
import { plotlyMissing, plotlyReady } from "./charts.js";
import { figLink, fmtNum, h, replace } from "./dom.js";

/** @typedef {import("./analysis-data.js").AnalysisResult} AnalysisResult */
/** @typedef {import("./analysis-data.js").ReturnVsK} ReturnVsK */

/**
 * The result's cards in `body`, and their charts.
 * @param {HTMLElement} body
 * @param {number} id  the analysis
 * @param {AnalysisResult} r
 * @param {ReturnVsK | null} returnVsK  the measured return against k of this env and expert
 */
export function renderResult(body, id, r, returnVsK) {
  const ds = r.dataset || {};
  const sel = r.selection;
  const cl = r.clusterability || {};
  const k = sel.chosen_k;
  /** @type {HTMLElement[]} */
  const cards = [];

  // Table 1
  const paper = ds.env_id ? PAPER_TABLE1[ds.env_id] : undefined;
  const t1 = r.table1;
  cards.push(
    h(
      "section.card",
      { "data-card": "table1" },
      h(
        "header.card-head",
        h(
          "div",
          h("h3.card-title", "State–action vs transition–action disparity"),
          h("span.figref", "mirrors ", figLink("Table 1"), " of Struckmeier & Kyrki"),
        ),
      ),
      t1
        ? h(
            "table.table.table1",
            h(
              "thead",
              h(
                "tr",
                h("th", "Procrustes disparity"),
                h("th.num", `this dataset (${fmtNum(t1.samples)})`),
                paper ? h("th.num", "paper (5,000 states)") : null,
              ),
            ),
            h(
              "tbody",
              h(
                "tr",
                h("th", "states vs actions"),
                h("td.num", { "data-value": t1.state_action }, fmtDisp(t1.state_action)),
                paper ? h("td.num.muted", fmtDisp(paper[0])) : null,
              ),
              h(
                "tr",
                h("th", "transitions vs actions"),
                h("td.num", { "data-value": t1.transition_action }, fmtDisp(t1.transition_action)),
                paper ? h("td.num.muted", fmtDisp(paper[1])) : null,
              ),
            ),
          )
        : h("p.muted", "Not available: the dataset has no ground-truth actions (or the expert used a single action)."),
      t1 && paper ? h("p.caption.table1-why", table1Why(t1, paper, ds)) : null,
      h(
        "p.caption",
        "0 means the distance matrix has the same structure as the action-inequality matrix, 1 means unrelated. The mode prior assumes that equal actions cause similar transitions: a transition–action disparity well below the state–action one.",
      ),
    ),
  );

  // Fig. 7 selection, beside the measured return against k
  const selPlot = h("div.plot", { "data-chart": "selection", "data-points": "0" });
  const rvk = returnVsK;
  const rvkPlot = h("div.plot", { "data-chart": "return-vs-k", "data-points": "0" });
  cards.push(
    h(
      "section.card.chart-card.wide",
      { "data-card": "selection" },
      h(
        "header.card-head",
        h(
          "div",
          h("h3.card-title", "Cluster-count selection"),
          h("span.figref", "mirrors ", figLink("Fig. 7"), " of Struckmeier & Kyrki"),
        ),
      ),
      h(
        "div.pair",
        h("div", h("h4.sub", "Procrustes disparity against k"), selPlot),
        h(
          "div",
          h("h4.sub", "ILPO-MP final return against k (measured)"),
          rvk
            ? rvkPlot
            : h(
                "p.muted.small",
                { "data-chart": "return-vs-k-missing" },
                `No measured return-vs-k for ${ds.env_id || "this dataset"}${ds.expert ? ` (${ds.expert} expert)` : ""}: the studio ships it for the paper's environments (docs/analysis.md, "Choosing k").`,
              ),
          rvk ? h("p.caption.small", { "data-protocol": "" }, returnCaption(rvk)) : null,
        ),
      ),
      h(
        "p.caption",
        `Procrustes disparity of Ward clusterings of the transitions for k = ${sel.k[0]}…${sel.k[sel.k.length - 1]}: transitions vs clusters (dark red) picks k without expert actions — the dashed red line at the chosen k = ${k}. Clusters vs the true actions (purple) checks the choice; states vs clusters (light blue) is a poor indicator. A curve that stays near 1 for every k means the data do not cluster.`,
      ),
      r.evidence ? evidenceBlock(r.evidence, r.criteria) : null,
      sel.cluster_sizes ? h("p.muted.small", `Cluster sizes at k = ${k}: ${sel.cluster_sizes.join(" · ")}`) : null,
    ),
  );

  // Fig. 4 PCA
  const pca = r.figures?.pca;
  const pcaA = h("div.plot.plot-square", { "data-chart": "pca-actions" });
  const pcaC = h("div.plot.plot-square", { "data-chart": "pca-clusters" });
  if (pca) {
    cards.push(
      h(
        "section.card.chart-card.wide",
        { "data-card": "pca" },
        h(
          "header.card-head",
          h(
            "div",
            h("h3.card-title", "Transitions PCA, by action and by cluster"),
            h("span.figref", "mirrors ", figLink("Fig. 4"), " of Struckmeier & Kyrki"),
          ),
        ),
        h(
          "div.pair",
          h("div", h("h4.sub", "coloured by expert action"), pcaA),
          h("div", h("h4.sub", `coloured by cluster (k = ${pca.k ?? k})`), pcaC),
        ),
        h(
          "p.caption",
          `Transitions Δ = s' − s of ${fmtNum(pca.samples)} samples on their first two principal components (${pct(pca.explained_variance_ratio)} of the variance). When the colours by action and by cluster form the same groups, the clusters are a good initialisation of the latent actions.`,
        ),
      ),
    );
  }

  // Fig. 3 heatmaps
  const dm = r.figures?.distance_matrices;
  const hm = {
    states: h("div.plot.plot-square", { "data-chart": "dm-states" }),
    transitions: h("div.plot.plot-square", { "data-chart": "dm-transitions" }),
    actions: h("div.plot.plot-square", { "data-chart": "dm-actions" }),
  };
  if (dm) {
    cards.push(
      h(
        "section.card.chart-card.wide",
        { "data-card": "heatmaps" },
        h(
          "header.card-head",
          h(
            "div",
            h("h3.card-title", "Distance matrices: states, transitions, actions"),
            h("span.figref", "mirrors ", figLink("Fig. 3"), " of Struckmeier & Kyrki"),
          ),
        ),
        h(
          "div.triple",
          h("div", h("h4.sub", "states ‖sᵢ − sⱼ‖"), hm.states),
          h("div", h("h4.sub", "transitions ‖Δᵢ − Δⱼ‖"), hm.transitions),
          h("div", h("h4.sub", "actions (1 = different)"), hm.actions),
        ),
        h(
          "p.caption",
          `Pairwise distances of the first ${dm.samples} samples, in data order. If the transitions matrix looks like the actions matrix and the states matrix does not, transitions are the better mode prior (Table 1).`,
        ),
      ),
    );
  }

  // facts
  /** @type {HTMLElement[]} */
  const facts = [];
  /**
   * @param {string} kk
   * @param {string} v
   */
  const add = (kk, v) => facts.push(h("tr", h("th", kk), h("td", v)));
  add(
    "Dataset",
    `${ds.env_id || "?"} · ${ds.expert || "?"} expert${ds.noise ? ` (${ds.noise})` : ""} · ${fmtNum(ds.size)} transitions, ${fmtNum(ds.n_episodes)} episode(s)`,
  );
  if (ds.samples !== ds.size) add("Analysed", `${fmtNum(ds.samples)} transitions (seeded subset)`);
  add("Observations", `${(ds.obs_shape || []).join(" × ")} · ${ds.n_actions ?? "?"} actions`);
  if (r.config)
    add(
      "Options",
      Object.entries(r.config)
        .filter(([kk]) => ["k_min", "k_max", "clusterability_threshold", "max_samples", "seed"].includes(kk))
        .map(([kk, v]) => `${kk} ${v ?? "–"}`)
        .join(" · "),
    );
  if (r.timings_s)
    add(
      "Timings",
      Object.entries(r.timings_s)
        .map(([kk, v]) => `${kk} ${v}s`)
        .join(" · "),
    );
  for (const note of r.notes || []) add("Note", note);
  // Table 1 and the facts share the first row; the figures take the full width below.
  cards.splice(
    1,
    0,
    h(
      "section.card",
      { "data-card": "facts" },
      h("h3.card-title", "About this analysis"),
      h("table.kv", h("tbody", facts)),
      h("p", h("a", { href: `/api/analyses/${id}/result`, download: `analysis-${id}.json` }, "Download analysis.json")),
    ),
  );

  replace(body, h("div.analysis-grid", cards));
  if (!plotlyReady()) {
    body.prepend(plotlyMissing());
    return;
  }
  const threshold = /** @type {number | null | undefined} */ (r.config?.clusterability_threshold);
  drawSelection(selPlot, sel, threshold ?? cl.threshold, r.evidence);
  if (rvk) drawReturnVsK(rvkPlot, rvk, k, sel.k);
  if (pca) drawPca(pcaA, pcaC, pca);
  if (dm) drawHeatmaps(hm, dm);
}
