// @ts-check
// The run page's cards below the charts and its header pieces, as render functions of the
// run they show: the page controller (run.js) calls them whenever the run changes.
import {
  ACTIVE,
  fmtAgo,
  fmtBytes,
  fmtDuration,
  fmtNum,
  fmtReturn,
  h,
  methodLabel,
  PHASE_LABEL,
  progressBar,
  replace,
} from "./dom.js";
import { collapseRows, eventWords, fmtScore, latentsOf, outcomeOf } from "./outcome.js";
import { phaseSteps } from "./run-panels-data.js";

/** @typedef {import("./api.js").Run} Run */
/** @typedef {import("../types/api").NativeReport} NativeReport */

/**
 * @param {HTMLElement} el
 * @param {Pick<Run, "error" | "status">} run
 */
export function renderError(el, run) {
  if (!run.error) {
    el.hidden = true;
    return;
  }
  el.hidden = false;
  const [first, ...rest] = String(run.error).split("\n");
  replace(
    el,
    h(
      "div.callout.callout-bad",
      h("strong", `Run ${run.status}: `),
      first,
      rest.length ? h("details", h("summary", "Traceback"), h("pre.log", rest.join("\n"))) : null,
    ),
  );
}

/**
 * @param {HTMLElement} el
 * @param {Run} run
 */
export function renderSummary(el, run) {
  const s = run.summary;
  if (!s) {
    replace(
      el,
      h(
        "p.muted",
        ACTIVE.has(run.status)
          ? "The summary appears when the run has finished."
          : "No summary: the run did not finish.",
      ),
    );
    return;
  }
  /** @type {HTMLElement[]} */
  const rows = [];
  /**
   * @param {string} k
   * @param {DomChild} v
   * @param {string} [title]
   */
  const add = (k, v, title) => rows.push(h("tr", h("th", { title: title || null }, k), h("td", v)));
  const o = outcomeOf(run);
  if (o.score !== null)
    add("Normalized score", h("strong.big-number", fmtScore(o.score)), "(return − random) / (expert − random)");
  if (s.final_return !== undefined && s.final_return !== null)
    add(
      "Final return",
      h(o.score === null ? "strong.big-number" : "strong", fmtReturn(s.final_return)),
      "mean of the final greedy episodes",
    );
  if (s.expert_return !== undefined) add("Expert return", fmtReturn(s.expert_return));
  if (s.random_return !== undefined) add("Random policy", fmtReturn(s.random_return));
  if (s.final_returns) add("Final episodes", s.final_returns.map((r) => fmtReturn(r)).join(", "));
  if (s.latents !== undefined && s.latents !== null)
    add("Latent actions", `${s.latents}${s.latents_source ? ` (${s.latents_source})` : ""}`);
  if (s.cluster_sizes)
    add(
      "Cluster sizes",
      s.cluster_sizes.join(" · "),
      "agglomerative (Ward) clusters of the transitions: the mode prior",
    );
  if (s.zstar_counts)
    add("z* counts", s.zstar_counts.join(" · "), "how often each latent action was z* while remapping");
  if (s.dataset)
    add(
      "Dataset",
      `${fmtNum(s.dataset.size)} transitions, ${s.dataset.episodes ?? "?"} episode(s), ${s.dataset.expert || "?"} expert`,
    );
  for (const [k, v, title] of collapseRows(s.collapse)) add(k, v, title);
  if (s.timings)
    add(
      "Timings",
      Object.entries(s.timings)
        .map(([k, v]) => `${PHASE_LABEL[k] || k} ${fmtDuration(v)}`)
        .join(" · "),
    );
  if (s.native)
    add("Loops", nativePath(s.native), "ilpo.native's compiled loops or torch's (they differ at float rounding)");
  if (s.stopped) add("Stopped", s.stopped);
  replace(el, h("table.kv", h("tbody", rows)));
}

/** A run's ``native`` record in a few words: "native · avx2 · e3e0cc45…" or "torch (why)".
 * @param {Pick<NativeReport, "path"> & { variant?: string | null, sha256?: string | null, reason?: string | null }} n
 */
export function nativePath(n) {
  if (n.path === "native") return ["native", n.variant, n.sha256].filter(Boolean).join(" · ");
  return n.reason ? `torch (${n.reason})` : "torch";
}

/**
 * @param {HTMLElement} el
 * @param {Pick<Run, "config">} run
 * @param {Record<string, any> | null | undefined} defaults  RunConfig's (/api/schema/run)
 */
export function renderConfig(el, run, defaults) {
  const cfg = run.config || {};
  /** @type {HTMLElement[]} */
  const rows = [];
  /**
   * @param {object} obj
   * @param {string} prefix
   * @param {Record<string, any> | null | undefined} def
   */
  const walk = (obj, prefix, def) => {
    for (const [k, v] of Object.entries(obj)) {
      const path = prefix + k;
      const d = def ? def[k] : undefined;
      if (v && typeof v === "object" && !Array.isArray(v)) walk(v, `${path}.`, d);
      else {
        const changed = defaults && d !== undefined && JSON.stringify(d) !== JSON.stringify(v);
        rows.push(
          h(
            `div.kv-row${changed ? ".changed" : ""}`,
            { title: changed ? `paper default: ${d === null ? "none" : d}` : null },
            h("span.kv-key.mono", path),
            h("span.kv-val.mono", v === null ? "–" : Array.isArray(v) ? v.join(", ") : String(v)),
            changed ? h("span.kv-def.muted.small", `default ${d === null ? "–" : d}`) : null,
          ),
        );
      }
    }
  };
  walk(cfg, "", defaults);
  replace(
    el,
    rows.length ? h("div.kv-grid", rows) : h("p.muted", "No config (external run)."),
    rows.some((r) => r.classList.contains("changed"))
      ? h("p.muted.small", "Highlighted: changed from the paper's default.")
      : null,
  );
}

/**
 * @param {HTMLElement} el
 * @param {import("./run-state.js").RunEvent[]} events
 */
export function renderEvents(el, events) {
  const shown = events.slice(-200);
  replace(
    el,
    shown.length
      ? shown.map((e) =>
          h(
            `li.event.event-${e.kind}`,
            h("span.event-time.mono", new Date(e.time * 1000).toLocaleTimeString()),
            h("span.event-kind", eventWords(e).kind),
            h("span.event-msg", eventWords(e).message),
          ),
        )
      : h("li.muted", "No events yet."),
  );
  el.scrollTop = el.scrollHeight;
}

/**
 * @param {HTMLElement} el
 * @param {number} id
 * @param {Record<string, number | string>[]} files  GET /api/runs/{id}/artifacts: {name, bytes, ...}
 * @param {boolean} active
 */
export function renderDownloads(el, id, files, active) {
  const links = [
    h(
      "a.btn.btn-ghost.btn-small",
      { href: `/api/runs/${id}/metrics/export?format=csv`, download: `run-${id}-metrics.csv` },
      "Metrics CSV",
    ),
    h(
      "a.btn.btn-ghost.btn-small",
      { href: `/api/runs/${id}/metrics/export?format=json`, download: `run-${id}-metrics.json` },
      "Metrics JSON",
    ),
  ];
  replace(
    el,
    h("div.btn-row", links),
    files.length
      ? h(
          "ul.files",
          files.map((f) =>
            h(
              "li",
              h("a", { href: `/api/runs/${id}/artifacts/${encodeURIComponent(f.name)}`, download: f.name }, f.name),
              h(
                "span.muted.small",
                ` ${fmtBytes(Number(f.bytes))}${/\.pt$/.test(String(f.name)) ? " · state dict: torch.load(..., weights_only=True)" : ""}`,
              ),
            ),
          ),
        )
      : h(
          "p.muted.small",
          active
            ? "Weights (latent_model.pt, arn.pt) and summary.json appear when the run has written them."
            : "No files.",
        ),
  );
}

/**
 * Pixel runs: G's predicted next frame for each latent action beside the real one, for a few
 * dataset states (summary.frames, PNG artifacts). All z alike is the picture of mode collapse.
 * @param {HTMLElement} card
 * @param {HTMLElement} el
 * @param {Run} run
 */
export function renderFrames(card, el, run) {
  const f = run.summary?.frames;
  card.hidden = !f;
  if (!f) return;
  const src = (/** @type {string} */ name) => `/api/runs/${run.id}/artifacts/${encodeURIComponent(name)}`;
  /** @param {string} name @param {string} alt */
  const img = (name, alt) => h("img.frame", { src: src(name), alt, width: 128, height: 128 });
  const zs = Array.from({ length: f.latents }, (_, z) => z);
  replace(
    el,
    h(
      "p.muted.small",
      "Newest frame of each stack. ",
      h("strong", "π"),
      " marks the latent action the policy picks, ",
      h("strong", "≈"),
      " the prediction nearest the real next frame. Every z predicting the same frame is mode collapse.",
    ),
    h(
      "table.frame-grid",
      h(
        "thead",
        h(
          "tr",
          h("th", "state"),
          h("th", "current"),
          h("th", "real next"),
          zs.map((z) => h("th", `z = ${z}`)),
        ),
      ),
      h(
        "tbody",
        f.rows.map((r) =>
          h(
            "tr",
            { "data-row": r.row },
            h("th.mono", `#${r.row}`),
            h("td", img(r.current, `state ${r.row}`)),
            h("td.frame-real", img(r.real, `real next frame of state ${r.row}`)),
            zs.map((z) =>
              h(
                "td",
                { "data-z": z },
                img(r.predicted[z], `predicted next frame for z = ${z}`),
                h(
                  "div.small",
                  z === r.picked ? h("strong", { title: "argmax π(z|s)" }, "π ") : null,
                  z === r.best ? h("strong", { title: "nearest the real next frame" }, "≈") : null,
                ),
              ),
            ),
          ),
        ),
      ),
    ),
  );
}

/** The chips under the title; `zKnown` is |Z| read from the usage series when not in the config;
 *  `ilpo`: the run has ILPO's phases (an external run of another method has no |Z| chip). */
/**
 * @param {HTMLElement} el
 * @param {Run} run
 * @param {number | null | undefined} zKnown
 * @param {boolean} [ilpo]
 */
export function renderMeta(el, run, zKnown, ilpo = true) {
  const cfg = run.config || {};
  const z = latentsOf(run);
  if (z.n === null && zKnown) z.text = `${zKnown} (= actions)`;
  replace(
    el,
    run.name ? h("span.chip-static", `#${run.id}`) : null,
    ...(run.tags || []).map((t) => h("span.tag.tag-user", t)),
    h("span.chip-static", run.env || "–"),
    h(`span.chip-static.method-${run.method}`, methodLabel(run.method)),
    cfg.expert
      ? h("span.chip-static", cfg.expert === "noisy" ? `noisy expert (${cfg.noise})` : "deterministic expert")
      : null,
    cfg.seed !== undefined ? h("span.chip-static", `seed ${cfg.seed}`) : null,
    ilpo ? h("span.chip-static", { title: z.title }, `latent actions: ${z.text}`) : null,
    ilpo ? null : h("span.chip-static", { title: "logged through the ingest API by its own script" }, "external run"),
    cfg.dataset
      ? h("span.chip-static", { title: cfg.dataset }, "own dataset")
      : cfg.dataset_size
        ? h("span.chip-static", `${fmtNum(cfg.dataset_size)} transitions`)
        : null,
    h(
      "span.muted.small.created-ago",
      { title: new Date(run.created_at * 1000).toLocaleString(), "data-created": run.created_at },
      `created ${fmtAgo(run.created_at)}`,
    ),
  );
}

/** The phase checklist (run-panels-data.js's phaseSteps): hidden for a run without ILPO's
 *  phases, a phase never reported is never ticked.
 * @param {HTMLElement} el
 * @param {import("./run-panels-data.js").PanelRun} run
 * @param {string[]} [keys]
 */
export function renderStepper(el, run, keys = []) {
  const steps = phaseSteps(run, keys);
  el.hidden = !steps;
  if (!steps) {
    replace(el);
    return;
  }
  replace(
    el,
    steps.map((st) =>
      h(
        `li.step.step-${st.state}`,
        {
          "data-phase": st.phase,
          title: st.state === "unreported" ? "this external run reported nothing of this phase" : null,
        },
        h("span.step-dot"),
        h("span.step-name", st.label + (st.fraction !== null ? ` ${Math.round(st.fraction * 100)}%` : "")),
      ),
    ),
  );
}

/**
 * @param {HTMLElement} el
 * @param {ReturnType<typeof import("./outcome.js").runVerdict>} v
 */
export function renderVerdict(el, v) {
  el.dataset.verdict = v.level;
  replace(
    el,
    h(
      "span.verdict-icon",
      { "aria-hidden": "true" },
      v.level === "ok" ? "✓" : v.level === "bad" ? "!" : v.level === "warn" ? "≈" : "…",
    ),
    h(
      "div",
      h("strong.verdict-head", v.head),
      h("span.verdict-text", ` ${v.text}`),
      v.plain
        ? null
        : h(
            "span.verdict-ref",
            " What collapse looks like: ",
            h("a.figlink", { href: "#/guide?fig=Fig.%201b" }, "Fig. 1b"),
            ".",
          ),
    ),
  );
}

/** The run page's elements, built once; the controller fills them.
 * @param {HTMLElement} view
 * @param {number} id
 */
export function runSkeleton(view, id) {
  const titleEl = h("h1.run-title");
  const badgeSlot = h("span.badge-slot");
  const metaEl = h("div.meta-chips");
  const actionsEl = h("div.page-actions");
  const stepper = h("ol.stepper");
  const overallBar = progressBar(null);
  overallBar.classList.add("progress-large");
  const progressText = h("span.progress-text");
  const verdictEl = h("div.verdict", { "data-verdict": "none" });
  const alertEl = h("div.callout.callout-bad.collapse-alert", { hidden: true, role: "alert" });
  const connEl = h("span.conn", { "data-conn": "connecting" }, "connecting…");
  const smoothInput = h("input", {
    type: "range",
    min: 0,
    max: 0.99,
    step: 0.01,
    value: 0,
    "aria-label": "EMA smoothing",
  });
  const smoothValue = h("span.mono", "off");
  const logInput = h("input", { type: "checkbox", "aria-label": "Log-scale losses" });
  const addPanelBtn = h(
    "button.btn.btn-ghost.btn-small",
    {
      type: "button",
      "data-action": "add-panel",
      "aria-expanded": "false",
      title: "Draw any of the run's logged metrics in a panel of your own (kept in the page's address)",
    },
    "Add panel…",
  );
  const pickerEl = h("section.card.panel-picker", { hidden: true });
  const resetZoom = h(
    "button.btn.btn-ghost.btn-small",
    { type: "button", title: "Show every step again (double-click a chart does the same)" },
    "Reset zoom",
  );
  const usageSel = h(
    "select.input.input-small",
    { "aria-label": "Latent usage measure" },
    h("option", { value: "usage" }, "policy's choice"),
    h("option", { value: "min_wins" }, "L_min winner"),
  );

  const grid = h("div.chart-grid");
  const summaryEl = h("div.summary");
  const configEl = h("div.config");
  const eventsEl = h("ol.events");
  const logEl = h("pre.log", { tabindex: 0, "aria-label": "Worker log tail" });
  const downloadsEl = h("div.downloads");
  const framesEl = h("div.frames");
  const framesCard = h(
    "section.card.wide.frames-card",
    { hidden: true },
    h("h2.card-title", "Predicted next frames"),
    framesEl,
  );
  const errorEl = h("div.run-error", { hidden: true });

  replace(
    view,
    h(
      "section.page.page-wide.run-page",
      { "data-run-id": id },
      h("nav.crumbs", h("a", { href: "#/runs" }, "Runs"), " / ", h("span", `#${id}`)),
      h("header.page-head.run-head", h("div.run-head-main", h("div.title-row", titleEl, badgeSlot), metaEl), actionsEl),
      h("section.card.progress-card", stepper, h("div.progress-row", overallBar, progressText)),
      verdictEl,
      alertEl,
      errorEl,
      h(
        "div.toolbar.chart-toolbar",
        h("label.control", h("span", "Smoothing (EMA)"), smoothInput, smoothValue),
        h("label.control", logInput, h("span", "Log-scale losses")),
        resetZoom,
        addPanelBtn,
        h("span.spacer"),
        h("span.muted.small", "Drag on a chart to zoom: finer points are read from the server."),
        connEl,
      ),
      pickerEl,
      grid,
      h(
        "div.detail-grid",
        h("section.card", h("h2.card-title", "Summary"), summaryEl),
        framesCard,
        h("section.card", h("h2.card-title", "Events"), eventsEl),
        h("section.card.wide", h("h2.card-title", "Config"), configEl),
        h(
          "section.card.log-card",
          h("div.card-head", h("h2.card-title", "Log tail"), h("span.muted.small.log-size")),
          logEl,
        ),
        h("section.card", h("h2.card-title", "Downloads"), downloadsEl),
      ),
    ),
  );
  return {
    titleEl,
    badgeSlot,
    metaEl,
    actionsEl,
    stepper,
    overallBar,
    progressText,
    verdictEl,
    alertEl,
    connEl,
    smoothInput,
    smoothValue,
    logInput,
    resetZoom,
    addPanelBtn,
    pickerEl,
    usageSel,
    grid,
    summaryEl,
    configEl,
    eventsEl,
    logEl,
    downloadsEl,
    framesEl,
    framesCard,
    errorEl,
  };
}

/** The cards below the charts that follow the run record: error, summary, frames, config.
 * @param {Pick<ReturnType<typeof runSkeleton>, "errorEl" | "summaryEl" | "framesCard" | "framesEl" | "configEl">} els
 * @param {Run} run
 * @param {Record<string, any> | null | undefined} defaults
 */
export function renderDetails(els, run, defaults) {
  renderError(els.errorEl, run);
  renderSummary(els.summaryEl, run);
  renderFrames(els.framesCard, els.framesEl, run);
  renderConfig(els.configEl, run, defaults);
}
