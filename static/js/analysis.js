// @ts-check
// Analysis page controller: one dataset analysis (`ilpo analyze` as a job), followed over its
// stream until it has finished, then its result: the clusterability verdict with the buttons
// that open the New-run form with the chosen k (analysis-verdict.js), and the cards of Table
// 1, the cluster-count selection curves (Fig. 7), the transitions PCA (Fig. 4) and the
// distance-matrix heatmaps (Fig. 3) (analysis-result.js, analysis-charts.js). What is computed
// from the result lives in analysis-data.js (pure). The datasets page is datasets.js.
import { analysisStatusText } from "./analysis-data.js";
import { renderResult } from "./analysis-result.js";
import { renderVerdict } from "./analysis-verdict.js";
import { api } from "./api.js";
import { ACTIVE, fmtAgo, fmtNum, h, progressBar, replace, statusBadge, TERMINAL } from "./dom.js";
import { plotPurge } from "./plots.js";
import { LiveStream } from "./sse.js";
import { notifyError } from "./ui.js";

/** @typedef {import("../types/api").AnalysisPublic} AnalysisPublic */
/** @typedef {import("./analysis-data.js").AnalysisResult} AnalysisResult */
/** @typedef {import("./analysis-data.js").AnalysedDataset} AnalysedDataset */

// Kept for callers of the old module (the helper lives in analysis-data.js; the datasets
// page, once here too, is datasets.js: pages never import each other).
export { table1Why } from "./analysis-data.js";

/** @param {unknown} err */
const message = (err) => (err instanceof Error ? err.message : String(err));

/**
 * @param {HTMLElement} view
 * @param {{ params: Record<string, string> }} route
 */
export async function analysisPage(view, { params }) {
  const id = Number(params.id);
  /** @type {AnalysisPublic} */
  let job;
  try {
    job = await api.analysis(id);
  } catch (err) {
    const missing = err instanceof Error && "status" in err && err.status === 404;
    replace(
      view,
      h(
        "section.page",
        h("h1", `Analysis #${params.id}`),
        h("p.callout.callout-bad", missing ? `There is no analysis #${params.id} (${message(err)}).` : message(err)),
        h("p", h("a", { href: "#/datasets" }, "← Datasets & analysis")),
      ),
    );
    return null;
  }
  const page = {
    name: "analysis",
    id,
    job,
    /** @type {AnalysisResult | null} */
    result: null,
    /** @type {import("../types/api").ReturnVsK | null} */
    returnVsK: null,
    /** @type {string | null} */
    datasetPath: null,
    /** @type {LiveStream | null} */
    stream: null,
  };
  window.__studio.page = page;

  const titleEl = h("h1");
  const badgeSlot = h("span.badge-slot");
  const metaEl = h("div.meta-chips");
  const bar = progressBar(null);
  const statusText = h("span.progress-text");
  const verdictEl = h("div.verdict", { "data-verdict": "none" });
  const body = h("div.analysis-body");
  const errorEl = h("div", { hidden: true });
  const logEl = h("pre.log", { hidden: true });

  replace(
    view,
    h(
      "section.page.page-wide.analysis-page",
      { "data-analysis-id": id },
      h("nav.crumbs", h("a", { href: "#/datasets" }, "Datasets & analysis"), " / ", h("span", `analysis #${id}`)),
      h("header.page-head", h("div", h("div.title-row", titleEl, badgeSlot), metaEl)),
      h("section.card.progress-card.progress-row", bar, statusText),
      errorEl,
      verdictEl,
      body,
      logEl,
    ),
  );

  function renderHead() {
    titleEl.textContent = job.name || `Analysis #${id}`;
    replace(badgeSlot, statusBadge(job.status));
    const ds = /** @type {AnalysedDataset} */ (job.summary?.dataset || {});
    const rec = /** @type {{ env?: string, expert?: string, size?: number } | undefined} */ (job.config?.recording);
    const path = typeof job.config?.dataset_path === "string" ? job.config.dataset_path : null;
    replace(
      metaEl,
      ds.env_id || rec ? h("span.chip-static", ds.env_id || rec?.env) : null,
      ds.expert || rec ? h("span.chip-static", `${ds.expert || rec?.expert} expert`) : null,
      ds.size || rec ? h("span.chip-static", `${fmtNum(ds.samples ?? ds.size ?? rec?.size)} transitions`) : null,
      path ? h("span.chip-static.mono", { title: path }, path.split("/").pop()) : null,
      h("span.muted.small", `created ${fmtAgo(job.created_at)}`),
    );
    const running = ACTIVE.has(job.status);
    bar.className = `progress progress-${job.status}${running ? " indeterminate" : ""}`;
    const fill = bar.querySelector(".progress-fill");
    if (!running && fill instanceof HTMLElement) fill.style.width = job.status === "succeeded" ? "100%" : "0%";
    statusText.textContent = analysisStatusText(job);
    if (job.error) {
      errorEl.hidden = false;
      replace(
        errorEl,
        h(
          "div.callout.callout-bad",
          h("strong", `Analysis ${job.status}: `),
          String(job.error).split("\n")[0],
          h("details", h("summary", "Details"), h("pre.log", String(job.error))),
        ),
      );
    }
  }

  let loaded = false;
  async function loadResult() {
    if (loaded) return;
    loaded = true;
    try {
      const [result, datasets] = await Promise.all([api.analysisResult(id), api.datasets().catch(() => [])]);
      page.result = result;
      // The measured return-vs-k of this env and expert, if the studio ships one (issue 15).
      const ds = result.dataset || {};
      page.returnVsK = ds.env_id
        ? await api
            .returnVsK({ env: ds.env_id, expert: ds.expert || undefined })
            .then((t) => t.entries[0] || null)
            .catch(() => null)
        : null;
      const jobPath = typeof job.config?.dataset_path === "string" ? job.config.dataset_path : "";
      const abs = jobPath || result.dataset?.path || "";
      const known =
        datasets.find((d) => d.id === job.config?.dataset_id) || datasets.find((d) => abs.endsWith(`/${d.path}`));
      page.datasetPath = known ? known.path : abs || null;
      renderVerdict(verdictEl, result, { jobConfig: job.config, datasetPath: page.datasetPath });
      renderResult(body, id, result, page.returnVsK);
    } catch (err) {
      loaded = false;
      notifyError(err, `Reading analysis #${id}`);
      replace(body, h("p.callout.callout-bad", `Could not read the result: ${message(err)}`));
    }
  }

  async function showLog() {
    try {
      const logs = await api.logs(id, { limit: 16384 }, "analyses");
      if (logs.text) {
        logEl.hidden = false;
        logEl.textContent = logs.text;
      }
    } catch {
      /* the error callout says enough */
    }
  }

  /** @param {{ id: number } | null | undefined} next  the job's new record */
  function onJob(next) {
    if (!next || next.id !== id) return;
    job = /** @type {AnalysisPublic} */ (next);
    page.job = job;
    renderHead();
    if (job.status === "succeeded") loadResult();
    else if (TERMINAL.has(job.status)) showLog();
    else
      replace(
        body,
        h(
          "p.muted.waiting",
          job.status === "queued"
            ? "The analysis waits for a free analysis slot (analyses have their own lane: they never wait behind training runs). This page fills in when it has finished."
            : "The analysis is running: Ward clustering of the transitions for every k, Procrustes disparities, PCA and heatmaps. This page fills in when it has finished.",
        ),
      );
  }

  const stream = new LiveStream(`/api/analyses/${id}/stream`, {
    hello: (d) => onJob(d.job),
    status: (d) => onJob(d),
    end: async () => {
      try {
        onJob(await api.analysis(id));
      } catch (err) {
        notifyError(err, "Reading the analysis");
      }
    },
  }).start();
  page.stream = stream;
  onJob(job);

  return () => {
    stream.stop();
    for (const el of view.querySelectorAll(".js-plotly-plot")) if (el instanceof HTMLElement) plotPurge(el);
  };
}
