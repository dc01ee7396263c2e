// Datasets & analysis: the datasets (uploads and recordings), starting an analysis
// (`ilpo analyze` as a job), and one analysis's result: Table 1, the cluster-count selection
// curves (Fig. 7), the transitions PCA (Fig. 4), the distance-matrix heatmaps (Fig. 3) and
// the clusterability verdict, with a button that starts ILPO-MP with the chosen k.
import { api } from "./api.js";
import { LiveStream } from "./sse.js";
import {
  COLORS,
  PLOT_CONFIG,
  axis,
  baseLayout,
  hasWebGL,
  plotlyMissing,
  plotlyReady,
  hline,
  label,
  vline,
} from "./charts.js";
import {
  ACTIVE,
  TERMINAL,
  badge,
  fmtAgo,
  fmtBytes,
  fmtDuration,
  fmtNum,
  h,
  progressBar,
  replace,
  figLink,
  statusBadge,
} from "./dom.js";
import { confirmAction, notify, notifyError } from "./ui.js";
import { plotPurge, plotReact } from "./plots.js";
import { CRITERION_SHORT, criterionLabel, kVerdict } from "./k-verdict.js";

/** Table 1 of the paper (5,000 states), for reference next to the dataset's own values. */
const PAPER_TABLE1 = {
  "Acrobot-v1": [0.99, 0.94],
  "CartPole-v1": [0.93, 0.003],
  "MountainCar-v0": [0.66, 0.61],
  "LunarLander-v3": [0.9, 0.42],
  "ilpo/Pong-v0": [0.99, 0.64],
};

const SEL_COLORS = { transitions: "#8b1a1a", states: "#6baed6", actions: "#7b3294" };

function datasetLabel(d) {
  const m = d.meta || {};
  const expert = m.expert ? (m.expert === "noisy" ? `noisy (${m.noise})` : m.expert) : null;
  return [
    d.env_id || "unknown env",
    expert ? `${expert} expert` : null,
    d.size ? `${fmtNum(d.size)} transitions` : null,
  ]
    .filter(Boolean)
    .join(" · ");
}

// ============================================================================ datasets page

export async function datasetsPage(view) {
  const [envs, schemaResp] = await Promise.all([api.envs(), api.analysisSchema().catch(() => null)]);
  let datasets = [];
  const analyses = new Map();

  const dsBody = h("tbody");
  const anBody = h("tbody");
  const dsEmpty = h(
    "p.muted",
    { hidden: true },
    "No datasets yet: runs cache the demonstrations they record, and you can record or upload one below.",
  );
  const anEmpty = h("p.muted", { hidden: true }, "No analyses yet.");

  // analysis options from the AnalysisConfig schema (the few that matter in the UI)
  const opt = {};
  const optionFields = [];
  const defaults = schemaResp ? schemaResp.defaults : { k_min: 2, k_max: 20, max_samples: null };
  const optProps = schemaResp ? schemaResp.schema.properties : {};
  for (const key of ["k_min", "k_max", "max_samples", "clusterability_threshold"]) {
    if (schemaResp && !(key in optProps)) continue;
    const p = optProps[key] || {};
    const input = h("input.input.input-narrow", {
      type: "number",
      name: key,
      value: defaults[key] ?? "",
      placeholder: defaults[key] === null ? "all" : "",
      step: key === "clusterability_threshold" ? "any" : "1",
      min: p.minimum,
      max: p.maximum,
      id: `a-${key}`,
    });
    opt[key] = input;
    optionFields.push(
      h("label.field.field-inline", { title: p.description || "" }, h("span.field-label", p.title || key), input),
    );
  }
  // how k is chosen (AnalysisConfig.criterion): every criterion is reported either way
  const crit = optProps.criterion;
  if (crit?.enum) {
    const select = h(
      "select.input",
      { name: "criterion", id: "a-criterion" },
      crit.enum.map((v) => h("option", { value: v, selected: v === defaults.criterion }, v)),
    );
    opt.criterion = select;
    optionFields.push(
      h(
        "label.field.field-inline",
        { title: crit.description || "" },
        h("span.field-label", crit.title || "criterion"),
        select,
      ),
    );
  }
  const optError = h("div.field-error");
  function options() {
    const out = {};
    for (const [k, input] of Object.entries(opt)) {
      if (input.value === "") continue;
      const n = Number(input.value);
      out[k] = Number.isFinite(n) ? n : input.value;
    }
    return out;
  }

  // record-and-analyse form
  const recEnv = h(
    "select.input",
    { name: "rec-env" },
    envs.filter((e) => e.expert_shipped).map((e) => h("option", { value: e.env_id }, e.env_id)),
  );
  const recExpert = h(
    "select.input",
    { name: "rec-expert" },
    h("option", { value: "deterministic" }, "deterministic"),
    h("option", { value: "noisy" }, "noisy (20% random)"),
  );
  const recSize = h("input.input.input-narrow", { type: "number", name: "rec-size", value: 5000, min: 1, step: 1 });
  const recSeed = h("input.input.input-narrow", { type: "number", name: "rec-seed", value: 0, min: 0, step: 1 });
  const recBtn = h("button.btn.btn-primary", { type: "submit" }, "Record & analyse");
  const recError = h("div.field-error");
  const recForm = h(
    "form.inline-form",
    { novalidate: true },
    h("label.field.field-inline", h("span.field-label", "Environment"), recEnv),
    h("label.field.field-inline", h("span.field-label", "Expert"), recExpert),
    h("label.field.field-inline", h("span.field-label", "Transitions"), recSize),
    h("label.field.field-inline", h("span.field-label", "Seed"), recSeed),
    recBtn,
    recError,
  );
  recForm.addEventListener("submit", async (e) => {
    e.preventDefault();
    recError.textContent = "";
    const recording = {
      env: recEnv.value,
      expert: recExpert.value,
      size: Number(recSize.value),
      seed: Number(recSeed.value),
    };
    await start({ recording, config: options() }, recError);
  });

  // upload
  const upFile = h("input", { type: "file", accept: ".npz", name: "upload" });
  const upEnv = h(
    "select.input",
    { name: "upload-env" },
    h("option", { value: "" }, "any environment"),
    envs.map((e) => h("option", { value: e.env_id }, e.env_id)),
  );
  const upBtn = h("button.btn", { type: "submit" }, "Upload");
  const upError = h("div.field-error");
  const upForm = h(
    "form.inline-form",
    { novalidate: true },
    h("label.field.field-inline", h("span.field-label", "File (.npz)"), upFile),
    h("label.field.field-inline", h("span.field-label", "Check against"), upEnv),
    upBtn,
    upError,
  );
  upForm.addEventListener("submit", async (e) => {
    e.preventDefault();
    upError.textContent = "";
    const file = upFile.files?.[0];
    if (!file) {
      upError.textContent = "choose a .npz file first";
      return;
    }
    upBtn.disabled = true;
    try {
      const d = await api.upload("/api/datasets", file, { name: file.name, env: upEnv.value || undefined });
      notify(`Uploaded ${d.name}: ${datasetLabel(d)}`, "ok");
      upFile.value = "";
      await loadDatasets();
    } catch (err) {
      upError.textContent = err.fieldErrors?.length ? err.fieldErrors.map((x) => x.msg).join("; ") : err.message;
    } finally {
      upBtn.disabled = false;
    }
  });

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
          h("div.card-controls", h("span.muted.small", "Analysis options:"), optionFields),
        ),
        optError,
        h(
          "div.table-wrap",
          h(
            "table.table.datasets-table",
            h(
              "thead",
              h(
                "tr",
                [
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
                ].map((t) => h("th", t)),
              ),
            ),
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
          recForm,
        ),
        h(
          "section.card",
          h("h2.card-title", "Upload your own dataset"),
          h(
            "p.muted.small",
            "A state-only .npz (observations, episode ends; optional actions for the diagnostics): see docs/dataset-format.md. It is validated without unpickling.",
          ),
          upForm,
        ),
      ),
      h(
        "section.card",
        h("h2.card-title", "Analyses"),
        h(
          "div.table-wrap",
          h(
            "table.table.analyses-table",
            h(
              "thead",
              h(
                "tr",
                ["Analysis", "Status", "Dataset", "Chosen k", "Verdict", "Created", ""].map((t) => h("th", t)),
              ),
            ),
            anBody,
          ),
        ),
        anEmpty,
      ),
    ),
  );

  async function start(body, errEl) {
    try {
      const job = await api.submitAnalysis(body);
      notify(`Analysis #${job.id} queued`, "ok");
      location.hash = `#/analyses/${job.id}`;
    } catch (err) {
      const msg = err.fieldErrors?.length ? err.fieldErrors.map((x) => `${x.path}: ${x.msg}`).join("; ") : err.message;
      (errEl || optError).textContent = msg;
      notifyError(err, "Could not start the analysis");
    }
  }

  function renderDatasets() {
    dsEmpty.hidden = datasets.length > 0;
    replace(
      dsBody,
      datasets.map((d) => {
        const m = d.meta || {};
        const train = `#/new?env=${encodeURIComponent(d.env_id || "")}&dataset=${encodeURIComponent(d.path)}${m.expert ? `&expert=${m.expert}` : ""}`;
        return h(
          "tr",
          { "data-dataset-id": d.id },
          h("td", h("span.mono.small", { title: d.path }, d.name)),
          h("td", d.env_id || "–"),
          h("td.num", fmtNum(d.size)),
          h("td.num", fmtNum(d.n_episodes)),
          h("td", m.expert ? (m.expert === "noisy" ? `noisy ${m.noise}` : m.expert) : "–"),
          h(
            "td",
            d.has_actions
              ? "recorded"
              : h("span.muted", { title: "Table 1 and clusters-vs-actions need them" }, "none"),
          ),
          h(
            "td",
            h("span.tag", { title: d.source === "upload" ? "uploaded" : "cached by a run" }, d.origin || d.source),
          ),
          h("td.num", fmtBytes(d.bytes)),
          h("td.muted", fmtAgo(d.created_at)),
          h(
            "td.col-actions",
            h(
              "button.btn.btn-small.btn-primary",
              {
                type: "button",
                "data-action": "analyse",
                onclick: () => start({ dataset_id: d.id, config: options() }),
              },
              "Analyse",
            ),
            h(
              "a.btn.btn-small.btn-ghost",
              { href: train, title: "Open the New-run form with this dataset" },
              "Train on it",
            ),
            h(
              "button.btn.btn-small.btn-ghost.btn-danger",
              { type: "button", onclick: () => removeDataset(d) },
              "Delete",
            ),
          ),
        );
      }),
    );
  }

  function renderAnalyses() {
    const list = [...analyses.values()].sort((a, b) => b.id - a.id);
    anEmpty.hidden = list.length > 0;
    replace(
      anBody,
      list.map((a) => {
        const s = a.summary || {};
        const sel = s.selection || {};
        const cl = s.clusterability || {};
        const ds = s.dataset || {};
        const rec = a.config?.recording;
        const what = ds.env_id
          ? `${ds.env_id}${ds.expert ? ` · ${ds.expert}` : ""} · ${fmtNum(ds.samples ?? ds.size)} transitions`
          : rec
            ? `record ${rec.env} · ${rec.expert} · ${fmtNum(rec.size)}`
            : a.config?.dataset_path?.split("/").pop() || "–";
        return h(
          "tr",
          {
            "data-analysis-id": a.id,
            onclick: (e) => {
              if (!e.target.closest("a,button")) location.hash = `#/analyses/${a.id}`;
            },
          },
          h("td", h("a", { href: `#/analyses/${a.id}` }, `#${a.id}`), a.name ? h("span.run-name", a.name) : null),
          h("td", badge(a.status)),
          h("td", what),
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
              : h(
                  "button.btn.btn-small.btn-ghost",
                  {
                    type: "button",
                    onclick: () =>
                      confirmAction(`Cancel analysis #${a.id}?`) &&
                      api
                        .cancelAnalysis(a.id)
                        .then(upsert)
                        .catch((err) => notifyError(err, "Cancel")),
                  },
                  "Cancel",
                ),
          ),
        );
      }),
    );
  }

  function upsert(job) {
    if (job.kind !== "analysis") return;
    analyses.set(job.id, job);
    renderAnalyses();
  }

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

// ============================================================================ analysis page

export async function analysisPage(view, { params }) {
  const id = Number(params.id);
  let job;
  try {
    job = await api.analysis(id);
  } catch (err) {
    replace(
      view,
      h(
        "section.page",
        h("h1", `Analysis #${params.id}`),
        h(
          "p.callout.callout-bad",
          err.status === 404 ? `There is no analysis #${params.id} (${err.message}).` : err.message,
        ),
        h("p", h("a", { href: "#/datasets" }, "← Datasets & analysis")),
      ),
    );
    return null;
  }
  const page = { name: "analysis", id, job, result: null };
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
    const ds = job.summary?.dataset || {};
    const rec = job.config?.recording;
    replace(
      metaEl,
      ds.env_id || rec ? h("span.chip-static", ds.env_id || rec.env) : null,
      ds.expert || rec ? h("span.chip-static", `${ds.expert || rec.expert} expert`) : null,
      ds.size || rec ? h("span.chip-static", `${fmtNum(ds.samples ?? ds.size ?? rec.size)} transitions`) : null,
      job.config?.dataset_path
        ? h("span.chip-static.mono", { title: job.config.dataset_path }, job.config.dataset_path.split("/").pop())
        : null,
      h("span.muted.small", `created ${fmtAgo(job.created_at)}`),
    );
    const running = ACTIVE.has(job.status);
    bar.className = `progress progress-${job.status}${running ? " indeterminate" : ""}`;
    if (!running) bar.querySelector(".progress-fill").style.width = job.status === "succeeded" ? "100%" : "0%";
    statusText.textContent =
      job.status === "queued"
        ? "waiting for a worker"
        : job.status === "running"
          ? `${job.progress?.phase || "starting"}…`
          : job.finished_at && job.started_at
            ? `${job.status} after ${fmtDuration(job.finished_at - job.started_at)}`
            : job.status;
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
      const abs = job.config?.dataset_path || result.dataset?.path || "";
      const known =
        datasets.find((d) => d.id === job.config?.dataset_id) || datasets.find((d) => abs.endsWith(`/${d.path}`));
      page.datasetPath = known ? known.path : abs || null;
      renderResult(result);
    } catch (err) {
      loaded = false;
      notifyError(err, `Reading analysis #${id}`);
      replace(body, h("p.callout.callout-bad", `Could not read the result: ${err.message}`));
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

  function onJob(next) {
    if (!next || next.id !== id) return;
    job = next;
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

  // ------------------------------------------------------------------ the result

  function renderResult(r) {
    const ds = r.dataset || {};
    const sel = r.selection;
    const cl = r.clusterability || {};
    const k = sel ? sel.chosen_k : null;
    // The run that uses this analysis: the same data file (or the same recording) and |Z| = k.
    const runConfig = (method, latents) => {
      const cfg = { env: ds.env_id, method };
      if (latents) cfg.latents = latents;
      const rec = job.config?.recording;
      if (page.datasetPath) cfg.dataset = page.datasetPath;
      else if (rec) Object.assign(cfg, { dataset_size: rec.size, dataset_seed: rec.seed, noise: rec.noise });
      const expert = ds.expert || rec?.expert;
      if (expert === "deterministic" || expert === "noisy") cfg.expert = expert;
      return cfg;
    };
    const formLink = (cfg) => `#/new?${new URLSearchParams(Object.entries(cfg).map(([kk, v]) => [kk, String(v)]))}`;
    const startError = h("div.field-error");

    // verdict + the button that starts ILPO-MP with the chosen k (paper budgets; or review them first)
    const kv = kVerdict(sel, cl);
    verdictEl.dataset.verdict = kv.level;
    const mpCfg = runConfig("ilpo-mp", k);
    const ilpoCfg = runConfig("ilpo", null);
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
        startError,
      ),
    );

    const cards = [];

    // Table 1
    const paper = PAPER_TABLE1[ds.env_id];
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
          : h(
              "p.muted",
              "Not available: the dataset has no ground-truth actions (or the expert used a single action).",
            ),
        t1 && paper ? h("p.caption.table1-why", table1Why(t1, paper, ds)) : null,
        h(
          "p.caption",
          "0 means the distance matrix has the same structure as the action-inequality matrix, 1 means unrelated. The mode prior assumes that equal actions cause similar transitions: a transition–action disparity well below the state–action one.",
        ),
      ),
    );

    // Fig. 7 selection, beside the measured return against k
    const selPlot = h("div.plot", { "data-chart": "selection", "data-points": "0" });
    const rvk = page.returnVsK;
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
    const facts = [];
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
    cards.push(
      h(
        "section.card",
        { "data-card": "facts" },
        h("h3.card-title", "About this analysis"),
        h("table.kv", h("tbody", facts)),
        h(
          "p",
          h("a", { href: `/api/analyses/${id}/result`, download: `analysis-${id}.json` }, "Download analysis.json"),
        ),
      ),
    );

    // Table 1 and the facts share the first row; the figures take the full width below.
    const facts_ = cards.pop();
    cards.splice(1, 0, facts_);
    replace(body, h("div.analysis-grid", cards));
    if (!plotlyReady()) {
      body.prepend(plotlyMissing());
      return;
    }
    drawSelection(selPlot, sel, r.config?.clusterability_threshold ?? cl.threshold, r.evidence);
    if (rvk) drawReturnVsK(rvkPlot, rvk, k, sel.k);
    if (pca) drawPca(pcaA, pcaC, pca);
    if (dm) drawHeatmaps(hm, dm);
  }

  return () => {
    stream.stop();
    for (const el of view.querySelectorAll(".js-plotly-plot")) plotPurge(el);
  };
}

function drawSelection(el, sel, threshold, evidence) {
  const traces = [];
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
        `${CRITERION_SHORT[deciding.criterion] || deciding.criterion} (decides k, right axis)`,
        "#15803d",
      ),
      x: deciding.ks,
      yaxis: "y2",
    });
  const shapes = [vline(sel.chosen_k, "#dc2626", "dash", 2)];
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
            yaxis2: axis({
              title: `${CRITERION_SHORT[deciding.criterion] || deciding.criterion} (${deciding.better} is better)`,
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
  el.dataset.points = String(traces.reduce((a, t) => a + t.x.length, 0));
  el.dataset.chosenK = String(sel.chosen_k);
  el.dataset.deciding = deciding ? deciding.criterion : "argmin";
}

/** Chosen k, runner-up, confidence and warnings; every criterion's k (analysis.json v2). */
function evidenceBlock(ev, criteria) {
  const warn = ev.flat ? "flat" : ev.ambiguous ? "ambiguous" : null;
  const rows = Object.entries(criteria || {}).map(([name, c]) =>
    h(
      name === ev.criterion ? "tr.row-current" : "tr",
      { "data-criterion": name },
      h("th", name === ev.criterion ? `${CRITERION_SHORT[name] || name} (used)` : CRITERION_SHORT[name] || name),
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

function returnCaption(rvk) {
  const ref = [
    rvk.paper_k ? `paper's Table 2 k = ${rvk.paper_k}` : null,
    rvk.random_return != null ? `random policy ${rvk.random_return.toFixed(0)}` : null,
    rvk.expert_return != null ? `expert ${rvk.expert_return.toFixed(0)}` : null,
  ]
    .filter(Boolean)
    .join(", ");
  return `Measured for ${rvk.env} (${rvk.expert} expert) by experiments/k_grid.py, ${rvk.protocol}; mean ± std over seeds${rvk.complete ? "" : " (partial: the experiment has not measured every k yet)"}. ${ref}. This is the studio's recording, not necessarily this dataset.`;
}

function drawReturnVsK(el, rvk, chosen, ks) {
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
  for (const [y, name] of [
    [rvk.expert_return, "expert"],
    [rvk.random_return, "random"],
  ]) {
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

function drawPca(elA, elC, pca) {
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
    const groups = new Map();
    labels.forEach((l, i) => {
      if (!groups.has(l)) groups.set(l, []);
      groups.get(l).push(i);
    });
    return [...groups.keys()]
      .sort((a, b) => a - b)
      .map((l) => {
        const idx = groups.get(l);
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

function drawHeatmaps(els, dm) {
  const layout = baseLayout({
    xaxis: { title: "sample j", showgrid: false, constrain: "domain" },
    yaxis: { title: "sample i", showgrid: false, autorange: "reversed", scaleanchor: "x", constrain: "domain" },
    hovermode: "closest",
    margin: { l: 50, r: 10, t: 6, b: 44 },
  });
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

function fmtDisp(v) {
  if (v === null || v === undefined) return "–";
  const x = Math.max(0, v);
  return x < 0.01 ? x.toPrecision(2) : x.toFixed(3);
}

function pct(ratios) {
  if (!ratios || !ratios.length) return "?";
  return share(ratios[0] + (ratios[1] || 0));
}

function share(ratio) {
  const p = (ratio || 0) * 100;
  return p >= 10 || p === 0 ? `${Math.round(p)}%` : `${p.toPrecision(2)}%`;
}

function capital(s) {
  return s ? s[0].toUpperCase() + s.slice(1) : s;
}

/** Why this dataset's Table 1 values differ from the paper's: what is not the same. */
export function table1Why(t1, paper, ds) {
  const reasons = [];
  if (t1.samples && t1.samples !== 5000)
    reasons.push(
      `${fmtNum(t1.samples)} samples instead of the paper's 5,000 (Procrustes disparities shift with the sample)`,
    );
  reasons.push("the shipped PPO expert instead of the paper's experts (other policies visit other states)");
  if (ds.expert === "noisy") reasons.push("a noisy expert (random actions blur the state–action structure)");
  reasons.push("one recording seed");
  const d = Math.max(Math.abs(t1.state_action - paper[0]), Math.abs(t1.transition_action - paper[1]));
  const same = t1.transition_action < t1.state_action === paper[1] < paper[0];
  return `Why the values differ from the paper's: ${reasons.join("; ")}. The largest difference is ${fmtDisp(d)}; ${same ? "the ordering (transitions closer to the actions than states, or not) is the paper's" : "the ordering differs from the paper's: read the verdict with care"}.`;
}
