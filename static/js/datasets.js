// @ts-check
// Datasets page controller: the datasets (uploads and recordings cached by runs) with
// Analyse, Train on it and Delete; the forms (datasets-forms.js: options, record-and-analyse,
// upload); the list of analyses, kept current over the all-jobs stream.
import { analysisWhat, expertText, trainLink } from "./analysis-data.js";
import { api, ApiError } from "./api.js";
import { analysisOptions, recordForm, uploadForm } from "./datasets-forms.js";
import { badge, fmtAgo, fmtBytes, fmtNum, h, replace, TERMINAL } from "./dom.js";
import { LiveStream } from "./sse.js";
import { confirmAction, notify, notifyError } from "./ui.js";

/** @typedef {import("../types/api").DatasetPublic} DatasetPublic */
/** @typedef {import("../types/api").AnalysisPublic} AnalysisPublic */
/** @typedef {import("../types/api").AnalysisCreate} AnalysisCreate */
/** @typedef {import("./analysis-data.js").Selection} Selection */
/** @typedef {import("./analysis-data.js").Clusterability} Clusterability */

/** @param {string[]} titles */
const thead = (titles) =>
  h(
    "thead",
    h(
      "tr",
      titles.map((t) => h("th", t)),
    ),
  );

/** @param {HTMLElement} view */
export async function datasetsPage(view) {
  const [envs, schemaResp] = await Promise.all([api.envs(), api.analysisSchema().catch(() => null)]);
  /** @type {DatasetPublic[]} */
  let datasets = [];
  /** @type {Map<number, AnalysisPublic>} */
  const analyses = new Map();

  const dsBody = h("tbody");
  const anBody = h("tbody");
  const dsEmpty = h(
    "p.muted",
    { hidden: true },
    "No datasets yet: runs cache the demonstrations they record, and you can record or upload one below.",
  );
  const anEmpty = h("p.muted", { hidden: true }, "No analyses yet.");
  const options = analysisOptions(schemaResp);
  const optError = h("div.field-error");

  replace(
    view,
    h(
      "section.page.page-wide",
      h(
        "header.page-head",
        h(
          "div",
          h("h1", "Datasets & analysis"),
          h(
            "p.lede",
            "Check whether expert demonstrations suit a mode prior before training: the state/transition–action disparities of Table 1, the cluster-count selection of Fig. 7 (which picks |Z| without expert actions) and the clusterability verdict. The analysis reads the recorded ground-truth actions for these diagnostics only; training never sees them.",
          ),
        ),
      ),
      h(
        "section.card",
        h(
          "div.card-head",
          h("h2.card-title", "Datasets"),
          h("div.card-controls", h("span.muted.small", "Analysis options:"), options.fields),
        ),
        optError,
        h(
          "div.table-wrap",
          h(
            "table.table.datasets-table",
            thead([
              "Dataset",
              "Environment",
              "Transitions",
              "Episodes",
              "Expert",
              "Actions",
              "Source",
              "Size",
              "Added",
              "",
            ]),
            dsBody,
          ),
        ),
        dsEmpty,
      ),
      h(
        "div.two-col",
        h(
          "section.card",
          h("h2.card-title", "Record from a shipped expert and analyse"),
          h(
            "p.muted.small",
            "The worker records the demonstrations with the shipped PPO expert (cached for runs with the same settings), then analyses them. The paper's Table 1 uses 5,000 states.",
          ),
          recordForm(envs, start, options.values),
        ),
        h(
          "section.card",
          h("h2.card-title", "Upload your own dataset"),
          h(
            "p.muted.small",
            "A state-only .npz (observations, episode ends; optional actions for the diagnostics): see docs/dataset-format.md. It is validated without unpickling.",
          ),
          uploadForm(envs, loadDatasets),
        ),
      ),
      h(
        "section.card",
        h("h2.card-title", "Analyses"),
        h(
          "div.table-wrap",
          h(
            "table.table.analyses-table",
            thead(["Analysis", "Status", "Dataset", "Chosen k", "Verdict", "Created", ""]),
            anBody,
          ),
        ),
        anEmpty,
      ),
    ),
  );

  /**
   * @param {AnalysisCreate} body
   * @param {HTMLElement} [errEl]  where the error goes (else under the options)
   */
  async function start(body, errEl) {
    try {
      const job = await api.submitAnalysis(body);
      notify(`Analysis #${job.id} queued`, "ok");
      location.hash = `#/analyses/${job.id}`;
    } catch (err) {
      const fields = err instanceof ApiError ? err.fieldErrors : [];
      const msg = fields.length
        ? fields.map((x) => `${x.path}: ${x.msg}`).join("; ")
        : err instanceof Error
          ? err.message
          : String(err);
      (errEl || optError).textContent = msg;
      notifyError(err, "Could not start the analysis");
    }
  }

  /** @param {DatasetPublic} d */
  function datasetRow(d) {
    return h(
      "tr",
      { "data-dataset-id": d.id },
      h("td", h("span.mono.small", { title: d.path }, d.name)),
      h("td", d.env_id || "–"),
      h("td.num", fmtNum(d.size)),
      h("td.num", fmtNum(d.n_episodes)),
      h("td", expertText(d.meta, "space") || "–"),
      h(
        "td",
        d.has_actions ? "recorded" : h("span.muted", { title: "Table 1 and clusters-vs-actions need them" }, "none"),
      ),
      h("td", h("span.tag", { title: d.source === "upload" ? "uploaded" : "cached by a run" }, d.origin || d.source)),
      h("td.num", fmtBytes(d.bytes)),
      h("td.muted", fmtAgo(d.created_at)),
      h(
        "td.col-actions",
        h(
          "button.btn.btn-small.btn-primary",
          {
            type: "button",
            "data-action": "analyse",
            onclick: () => start({ dataset_id: d.id, config: options.values() }),
          },
          "Analyse",
        ),
        h(
          "a.btn.btn-small.btn-ghost",
          { href: trainLink(d), title: "Open the New-run form with this dataset" },
          "Train on it",
        ),
        h("button.btn.btn-small.btn-ghost.btn-danger", { type: "button", onclick: () => removeDataset(d) }, "Delete"),
      ),
    );
  }

  /** @param {AnalysisPublic} a */
  function analysisRow(a) {
    const s = a.summary || {};
    const sel = /** @type {Partial<Selection>} */ (s.selection || {});
    const cl = /** @type {Clusterability} */ (s.clusterability || {});
    const cancel = () =>
      confirmAction(`Cancel analysis #${a.id}?`) &&
      api
        .cancelAnalysis(a.id)
        .then(upsert)
        .catch((err) => notifyError(err, "Cancel"));
    return h(
      "tr",
      {
        "data-analysis-id": a.id,
        onclick: (/** @type {Event} */ e) => {
          if (!(e.target instanceof Element && e.target.closest("a,button"))) location.hash = `#/analyses/${a.id}`;
        },
      },
      h("td", h("a", { href: `#/analyses/${a.id}` }, `#${a.id}`), a.name ? h("span.run-name", a.name) : null),
      h("td", badge(a.status)),
      h("td", analysisWhat(a)),
      h("td.num", sel.chosen_k ?? "–"),
      h(
        "td",
        cl.recommendation
          ? h(
              `span.flag.flag-${cl.clusterable ? "ok" : "warn"}`,
              { title: cl.message || "" },
              cl.clusterable ? "clusters: ILPO-MP" : "does not cluster: ILPO",
            )
          : "–",
      ),
      h("td.muted", fmtAgo(a.created_at)),
      h(
        "td.col-actions",
        TERMINAL.has(a.status)
          ? h(
              "button.btn.btn-small.btn-ghost.btn-danger",
              { type: "button", onclick: () => removeAnalysis(a) },
              "Delete",
            )
          : h("button.btn.btn-small.btn-ghost", { type: "button", onclick: cancel }, "Cancel"),
      ),
    );
  }

  function renderDatasets() {
    dsEmpty.hidden = datasets.length > 0;
    replace(dsBody, datasets.map(datasetRow));
  }

  function renderAnalyses() {
    const list = [...analyses.values()].sort((a, b) => b.id - a.id);
    anEmpty.hidden = list.length > 0;
    replace(anBody, list.map(analysisRow));
  }

  /** @param {{ id: number, kind: string }} job */
  function upsert(job) {
    if (job.kind !== "analysis") return;
    analyses.set(job.id, /** @type {AnalysisPublic} */ (job));
    renderAnalyses();
  }

  /** @param {DatasetPublic} d */
  async function removeDataset(d) {
    if (!confirmAction(`Delete the dataset ${d.name}? Runs that used it keep their results.`)) return;
    try {
      await api.del(`/api/datasets/${d.id}`);
      notify(`Deleted ${d.name}`, "ok");
      await loadDatasets();
    } catch (err) {
      notifyError(err, "Delete dataset");
    }
  }

  /** @param {AnalysisPublic} a */
  async function removeAnalysis(a) {
    if (!confirmAction(`Delete analysis #${a.id}?`)) return;
    try {
      await api.deleteAnalysis(a.id);
      analyses.delete(a.id);
      renderAnalyses();
    } catch (err) {
      notifyError(err, "Delete analysis");
    }
  }

  async function loadDatasets() {
    datasets = await api.datasets();
    datasets.sort((a, b) => b.created_at - a.created_at);
    renderDatasets();
  }
  async function loadAnalyses() {
    const page = await api.analyses({ limit: 200 });
    analyses.clear();
    for (const a of page.items) analyses.set(a.id, a);
    renderAnalyses();
  }
  await Promise.all([
    loadDatasets().catch((err) => notifyError(err, "Listing datasets")),
    loadAnalyses().catch((err) => notifyError(err, "Listing analyses")),
  ]);

  const stream = new LiveStream("/api/stream", {
    status: (job) => {
      if (job.kind === "analysis") upsert(job);
      if (TERMINAL.has(job.status)) loadDatasets().catch(() => {}); // runs and analyses record datasets
    },
  }).start();
  window.__studio.page = { name: "datasets", stream };
  return () => stream.stop();
}
