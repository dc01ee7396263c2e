// @ts-check
// The analysis verdict in words, with the buttons that open the New-run form filled in
// (ILPO-MP with k = the chosen number of clusters, or plain ILPO, this dataset; nothing starts
// before "Start run"), and the evidence of the recommendation (criterion, runner-up, margin,
// confidence, warnings, every criterion's k).
import { capital, formLink, runConfigFor } from "./analysis-data.js";
import { h, replace } from "./dom.js";
import { CRITERION_SHORT, criterionLabel, kVerdict } from "./k-verdict.js";

/** @typedef {import("./analysis-data.js").AnalysisResult} AnalysisResult */
/** @typedef {import("./analysis-data.js").KChoice} KChoice */

/** @param {string} name */
const short = (name) => /** @type {Record<string, string>} */ (CRITERION_SHORT)[name] || name;

/**
 * Fills the verdict card.
 * @param {HTMLElement} verdictEl
 * @param {AnalysisResult} r
 * @param {{ jobConfig?: Record<string, unknown>, datasetPath?: string | null }} source  what the run would train on
 */
export function renderVerdict(verdictEl, r, { jobConfig, datasetPath }) {
  const ds = r.dataset || {};
  const sel = r.selection;
  const cl = r.clusterability || {};
  const k = sel ? sel.chosen_k : null;
  const kv = kVerdict(sel, cl);
  verdictEl.dataset.verdict = kv.level;
  // The run that uses this analysis: the same data file (or the same recording) and |Z| = k.
  const mpCfg = runConfigFor(ds, jobConfig, datasetPath, "ilpo-mp", k);
  const ilpoCfg = runConfigFor(ds, jobConfig, datasetPath, "ilpo", null);
  // The buttons open the New-run form filled in (method, |Z| = k, this dataset): the budgets
  // are reviewed there and nothing starts before "Start run" (docs/dashboard.md).
  const mpBtn = h(
    "a.btn.btn-primary",
    {
      href: formLink(mpCfg),
      "data-action": "start-ilpo-mp",
      title: "Opens the New-run form with ILPO-MP, k latent actions and this dataset",
    },
    kv.button,
  );
  const ilpoBtn = h(
    "a.btn",
    {
      href: formLink(ilpoCfg),
      "data-action": "start-ilpo",
      title: "Opens the New-run form with plain ILPO (as many latent actions as real actions) and this dataset",
    },
    "Start plain ILPO…",
  );
  const review = h("span.muted.small", "Opens the New-run form filled in: review the budgets, then start.");
  replace(
    verdictEl,
    h("span.verdict-icon", { "aria-hidden": "true" }, kv.icon),
    h(
      "div.verdict-main",
      h("strong.verdict-head", kv.head),
      h("p.verdict-text", capital(cl.message || "")),
      h(
        "p.verdict-text.muted.small",
        cl.clusterable
          ? `${capital(kv.why)} (its scores are the green curve of the chart below, on the right axis; every criterion's choice is listed under it); ILPO-MP pre-trains on these ${k} clusters (Algorithm 1).${kv.low ? " With a low confidence, compare a run at the runner-up k before trusting either." : ""}`
          : "If no number of clusters brings the transitions-vs-clusters disparity well below 1, the clusters are no useful prior (the paper's Acrobot, Sec. 6.2).",
      ),
    ),
    h(
      "div.verdict-actions-col",
      h("div.verdict-actions", cl.clusterable ? [mpBtn, ilpoBtn] : [ilpoBtn, mpBtn]),
      review,
      h("div.field-error"),
    ),
  );
}

/**
 * Chosen k, runner-up, confidence and warnings; every criterion's k (analysis.json v2).
 * @param {KChoice} ev  the criterion that chose k
 * @param {Record<string, KChoice> | undefined} criteria  every criterion's choice
 */
export function evidenceBlock(ev, criteria) {
  const warn = ev.flat ? "flat" : ev.ambiguous ? "ambiguous" : null;
  const rows = Object.entries(criteria || {}).map(([name, c]) =>
    h(
      name === ev.criterion ? "tr.row-current" : "tr",
      { "data-criterion": name },
      h("th", name === ev.criterion ? `${short(name)} (used)` : short(name)),
      h("td.num", String(c.k)),
      h("td.num", c.runner_up ?? "–"),
      h("td.num", c.margin.toFixed(2)),
      h("td", c.flat || c.ambiguous ? h("span.badge.badge-flag", c.flat ? "flat" : "ambiguous") : ""),
    ),
  );
  return h(
    "div.evidence",
    { "data-evidence": warn || "confident" },
    h(
      "p",
      h("strong", `Recommendation: k = ${ev.k}`),
      ` by ${criterionLabel(ev.criterion)} — runner-up ${ev.runner_up ?? "none"}, margin ${ev.margin.toFixed(2)} of the score range (confidence ${ev.ambiguous ? "low" : "high"}).`,
    ),
    ...(ev.warnings || []).map((w) => h("p.callout.callout-warn.small", { "data-warning": "" }, capital(w))),
    rows.length
      ? h(
          "details",
          h("summary", "What every criterion chooses"),
          h(
            "table.table.criteria",
            h(
              "thead",
              h(
                "tr",
                h("th", "criterion"),
                h("th.num", "k"),
                h("th.num", "runner-up"),
                h("th.num", "margin"),
                h("th", ""),
              ),
            ),
            h("tbody", rows),
          ),
          h(
            "p.muted.small",
            "All action-free: argmin (the paper), first local minimum, knee of the disparity, stability under subsampling, Calinski–Harabasz, silhouette, gap statistic. Margin: how far the runner-up scores, as a fraction of the score range.",
          ),
        )
      : null,
  );
}
