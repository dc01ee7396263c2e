// Run page: live charts over SSE (history once, then only new points), the collapse verdict,
// phase progress, config, summary, log tail, events and downloads.
import { api } from "./api.js";
import { LiveStream } from "./sse.js";
import { SeriesStore } from "./store.js";
import { SeriesChart, chartCard, hline, label, plotlyMissing, plotlyReady } from "./charts.js";
import {
  ACTIVE,
  PHASES,
  PHASE_LABEL,
  TERMINAL,
  badge,
  clear,
  fmtAgo,
  fmtBytes,
  fmtDuration,
  fmtNum,
  fmtReturn,
  h,
  methodLabel,
  overallFraction,
  progressBar,
  replace,
  setProgress,
} from "./dom.js";
import { latentsOf } from "./runs.js";
import { confirmAction, notify, notifyError } from "./ui.js";

const Z_COLORS = [
  "#2563eb",
  "#f97316",
  "#16a34a",
  "#dc2626",
  "#9333ea",
  "#0891b2",
  "#ca8a04",
  "#db2777",
  "#4b5563",
  "#65a30d",
  "#7c3aed",
  "#0d9488",
];

const LOSS_LABELS = {
  "latent/loss_min": "L_min (Eq. 5)",
  "latent/loss_exp": "L_exp (Eq. 6)",
  "latent/loss_total": "total",
  "latent/loss_pretrain": "L_pretrain (Eq. 10)",
  "latent/guidance_weight": "weight 1 − e/N →",
  "pretrain/loss_dynamics": "dynamics",
  "pretrain/loss_policy": "policy",
  "pretrain/loss_total": "L_pretrain (Eq. 9)",
  "pretrain/label_accuracy": "label accuracy →",
  "remap/loss": "action remapping network loss",
  "latent/usage_entropy": "usage entropy (nats)",
  "latent/policy_entropy": "policy entropy (nats)",
};

const LOSS_COLORS = {
  "latent/loss_min": "#2563eb",
  "latent/loss_exp": "#f97316",
  "latent/loss_total": "#334155",
  "latent/loss_pretrain": "#9333ea",
  "latent/guidance_weight": "#94a3b8",
  "pretrain/loss_dynamics": "#0891b2",
  "pretrain/loss_policy": "#db2777",
  "pretrain/loss_total": "#334155",
  "pretrain/label_accuracy": "#16a34a",
  "remap/loss": "#ca8a04",
  "latent/usage_entropy": "#dc2626",
  "latent/policy_entropy": "#2563eb",
};

const zOf = (key) => Number(key.split("/").pop());

function y2(title, range) {
  return {
    overlaying: "y",
    side: "right",
    showgrid: false,
    zeroline: false,
    range,
    automargin: true,
    title: { text: title, font: { size: 11, color: "#64748b" } },
    tickfont: { size: 11 },
  };
}

function chartSpecs(_ctx0) {
  return [
    {
      id: "unique",
      title: "Unique latent actions per batch",
      fig: "Fig. 1b",
      zoom: true,
      log: false,
      caption:
        "How many different latent actions the latent policy picks in a batch of latent learning (mean over each logged window). A healthy run stays near |Z|. Mode collapse is this curve falling to the red line at 1 and staying there: one latent action explains every transition, and no remapping can turn it into several real actions.",
      match: (k) => k === "latent/unique_latents",
      style: () => ({ color: "#2563eb", name: "unique latents per batch" }),
      yTitle: "unique z per batch",
      xTitle: "latent learning step",
      layout: (ctx) => ({
        yaxis: { range: [0, (ctx.Z || 2) + 0.6], dtick: 1, rangemode: "tozero" },
        showlegend: false,
      }),
      shapes: (ctx) => [
        {
          type: "rect",
          xref: "paper",
          x0: 0,
          x1: 1,
          yref: "y",
          y0: 0,
          y1: ctx.threshold ?? 1,
          fillcolor: "rgba(220,38,38,0.07)",
          line: { width: 0 },
          layer: "below",
        },
        hline(ctx.threshold ?? 1, "#dc2626", "dash", 2),
        ...(ctx.Z ? [hline(ctx.Z, "#94a3b8", "dot", 1)] : []),
      ],
      annotations: (ctx) => [
        label(1, ctx.threshold ?? 1, `collapse line (≤ ${ctx.threshold ?? 1})`, "#b91c1c"),
        ...(ctx.Z ? [label(1, ctx.Z, `|Z| = ${ctx.Z}`, "#64748b")] : []),
      ],
      emptyText: (ctx) =>
        ctx.method === "ilpo" || !ctx.method
          ? "Appears when latent policy learning starts."
          : "Appears when latent policy learning starts (after clustering and pre-training).",
    },
    {
      id: "return",
      title: "Remapping return",
      fig: "Fig. 1a",
      zoom: false,
      log: false,
      bands: false,
      caption:
        "Greedy return of the remapped policy against the environment steps spent on action remapping; faint dots are the ε-greedy training episodes, the star is the final return. Dashed lines: the expert's and a random policy's return. A collapsed latent policy stays at the random line however many steps are spent.",
      match: (k) => k === "eval/return" || k === "remap/episode_return" || k === "eval/final_return",
      order: (a, b) =>
        ["remap/episode_return", "eval/return", "eval/final_return"].indexOf(a) -
        ["remap/episode_return", "eval/return", "eval/final_return"].indexOf(b),
      style: (k, _i, ctx) =>
        k === "eval/return"
          ? { color: "#16a34a", mode: "lines+markers", name: "greedy evaluation", marker: { size: 6 } }
          : k === "eval/final_return"
            ? {
                color: "#15803d",
                mode: "markers",
                smooth: false,
                name: `final return (${ctx.finalEpisodes ?? "?"} episode${ctx.finalEpisodes === 1 ? "" : "s"})`,
                marker: { size: 15, symbol: "star", line: { width: 1, color: "#ffffff" } },
              }
            : {
                color: "#94a3b8",
                mode: "markers",
                smooth: false,
                name: "ε-greedy training episode",
                marker: { size: 5, opacity: 0.7 },
              },
      yTitle: "episode return",
      xTitle: "environment steps of remapping",
      shapes: (ctx) => [
        ...(ctx.expert !== undefined && ctx.expert !== null ? [hline(ctx.expert, "#f97316", "dash", 2)] : []),
        ...(ctx.random !== undefined && ctx.random !== null ? [hline(ctx.random, "#64748b", "dot", 2)] : []),
      ],
      annotations: (ctx) => [
        ...(ctx.expert !== undefined && ctx.expert !== null
          ? [
              label(
                1,
                ctx.expert,
                `expert ${fmtReturn(ctx.expert)}${ctx.expertNote ? ` (${ctx.expertNote})` : ""}`,
                "#c2410c",
              ),
            ]
          : []),
        ...(ctx.random !== undefined && ctx.random !== null
          ? [label(1, ctx.random, `random ${fmtReturn(ctx.random)}`, "#475569", { yanchor: "top" })]
          : []),
      ],
      emptyText: "Appears when action remapping starts (after latent learning).",
    },
    {
      id: "usage",
      title: "Which latent action wins",
      fig: "Fig. 1b",
      figNote: "(Eq. 11)",
      zoom: true,
      stack: true,
      log: false,
      bands: false,
      caption:
        "Share of each latent action z in the batches over latent learning: the policy's choice argmax π(z|s), or the winner of the minimum in Eq. 5. Healthy runs keep several colours; a collapsing run turns into one band as a single z wins every sample (Eq. 11), so only that mode of the forward model is trained.",
      match: (k, ctx) => new RegExp(`^latent/${ctx.usageKind || "usage"}/\\d+$`).test(k),
      order: (a, b) => zOf(a) - zOf(b),
      style: (k) => ({ color: Z_COLORS[zOf(k) % Z_COLORS.length], name: `z = ${zOf(k)}` }),
      yTitle: "share of batch",
      xTitle: "latent learning step",
      layout: () => ({ yaxis: { range: [0, 1.0001] }, hovermode: "x unified" }),
      emptyText: "Appears when latent policy learning starts.",
    },
    {
      id: "entropy",
      title: "Entropy of latent usage",
      zoom: true,
      log: false,
      caption:
        "Entropy of how the batch's samples spread over the latent actions (usage) and the mean entropy of π(z|s). The dotted line is log |Z|, all latents used equally; mode collapse drives the usage entropy to 0.",
      match: (k) => k === "latent/usage_entropy" || k === "latent/policy_entropy",
      style: (k) => ({ color: LOSS_COLORS[k], name: LOSS_LABELS[k] }),
      yTitle: "nats",
      xTitle: "latent learning step",
      shapes: (ctx) => (ctx.Z ? [hline(Math.log(ctx.Z), "#94a3b8", "dot", 1)] : []),
      annotations: (ctx) =>
        ctx.Z ? [label(1, Math.log(ctx.Z), `log |Z| = ${Math.log(ctx.Z).toFixed(2)}`, "#64748b")] : [],
      layout: () => ({ yaxis: { rangemode: "tozero" } }),
      emptyText: "Appears when latent policy learning starts.",
    },
    {
      id: "latent-loss",
      title: "Latent learning losses",
      zoom: true,
      caption:
        "The terms of latent policy learning: L_min (Eq. 5) trains only the best latent's prediction of Δ = s' − s, L_exp (Eq. 6) the policy-weighted prediction; guided ILPO-MP adds the pre-training term with the weight 1 − e/N (right axis, Eq. 10). Low losses do not rule out collapse: a collapsed model can predict the mean transition well.",
      match: (k) => /^latent\/(loss_|guidance_weight)/.test(k),
      order: (a, b) => a.localeCompare(b),
      style: (k) => ({
        color: LOSS_COLORS[k],
        name: LOSS_LABELS[k] || k,
        yaxis: k === "latent/guidance_weight" ? "y2" : undefined,
        dash: k === "latent/guidance_weight" ? "dot" : undefined,
      }),
      yTitle: "loss",
      xTitle: "latent learning step",
      layout: (_ctx, keys) =>
        keys.includes("latent/guidance_weight")
          ? { yaxis2: y2("weight", [0, 1.05]), margin: { l: 56, r: 56, t: 30, b: 44 } }
          : {},
      emptyText: "Appears when latent policy learning starts.",
    },
    {
      id: "pretrain-loss",
      title: "Pre-training (ILPO-MP's mode prior)",
      zoom: true,
      caption:
        "ILPO-MP fits the forward model and the latent policy to cluster labels z¹ of the expert transitions (Algorithm 1, Eq. 9): the dynamics term ‖Δ − G(s, z¹)‖², the policy term ‖z¹ − π(z|s)‖² and their sum. Label accuracy (right axis) is how often π picks the transition's cluster. ILPO skips this phase.",
      match: (k) => /^pretrain\/(loss_|label_accuracy)/.test(k),
      style: (k) => ({
        color: LOSS_COLORS[k] || "#64748b",
        name: LOSS_LABELS[k] || k,
        yaxis: k === "pretrain/label_accuracy" ? "y2" : undefined,
        dash: k === "pretrain/label_accuracy" ? "dot" : undefined,
      }),
      yTitle: "loss",
      xTitle: "pre-training step",
      layout: (_ctx, keys) =>
        keys.includes("pretrain/label_accuracy")
          ? { yaxis2: y2("accuracy", [0, 1.05]), margin: { l: 56, r: 56, t: 30, b: 44 } }
          : {},
      emptyText: (ctx) =>
        ctx.method === "ilpo"
          ? "ILPO has no pre-training: the mode prior is what ILPO-MP adds."
          : "Appears after clustering.",
    },
    {
      id: "remap-loss",
      title: "Action remapping loss",
      zoom: true,
      caption:
        "Loss of the network that learns P(a | z): which real action each latent action stands for, from the remapping interactions (replay of (s, a, z*)).",
      match: (k) => k === "remap/loss",
      style: (k) => ({ color: LOSS_COLORS[k], name: LOSS_LABELS[k] }),
      yTitle: "loss",
      xTitle: "environment steps of remapping",
      layout: () => ({ showlegend: false }),
      emptyText: "Appears when action remapping starts.",
    },
    {
      id: "zstar",
      title: "Latent actions seen while remapping",
      zoom: true,
      stack: true,
      log: false,
      bands: false,
      caption:
        "Share of each z* (the latent action whose predicted transition best matches the observed one) over the remapping steps. If only one z* ever appears, the remapping network cannot tell the real actions apart.",
      match: (k) => /^remap\/zstar\/\d+$/.test(k),
      order: (a, b) => zOf(a) - zOf(b),
      style: (k) => ({ color: Z_COLORS[zOf(k) % Z_COLORS.length], name: `z* = ${zOf(k)}` }),
      yTitle: "share",
      xTitle: "environment steps of remapping",
      layout: () => ({ yaxis: { range: [0, 1.0001] } }),
      emptyText: "Appears when action remapping starts.",
    },
  ];
}

export async function runPage(view, { params }) {
  const id = Number(params.id);
  if (!Number.isInteger(id)) throw new Error(`"${params.id}" is not a run id`);
  let run;
  try {
    run = await api.run(id);
  } catch (err) {
    replace(
      view,
      h(
        "section.page",
        h("h1", `Run #${params.id}`),
        h(
          "p.callout.callout-bad",
          err.status === 404
            ? `There is no run #${params.id} (${err.message}).`
            : `Could not load run #${params.id}: ${err.message}`,
        ),
        h("p", h("a", { href: "#/runs" }, "← All runs")),
      ),
    );
    return null;
  }
  const abort = new AbortController();
  const store = new SeriesStore(id);
  const page = { name: "run", id, store, live: [], charts: {}, stream: null, run };
  window.__studio.page = page;
  let disposed = false;
  const events = [];
  let defaults = null;
  api
    .runSchema()
    .then((s) => {
      defaults = s.defaults;
      renderConfig();
    })
    .catch(() => {});

  // ------------------------------------------------------------------ skeleton

  const titleEl = h("h1.run-title");
  const badgeSlot = h("span.badge-slot");
  const metaEl = h("div.meta-chips");
  const actionsEl = h("div.page-actions");
  const stepper = h("ol.stepper");
  const overallBar = progressBar(null);
  overallBar.classList.add("progress-large");
  const progressText = h("span.progress-text");
  const verdictEl = h("div.verdict", { "data-verdict": "none" });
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
      errorEl,
      h(
        "div.toolbar.chart-toolbar",
        h("label.control", h("span", "Smoothing (EMA)"), smoothInput, smoothValue),
        h("label.control", logInput, h("span", "Log-scale losses")),
        resetZoom,
        h("span.spacer"),
        h("span.muted.small", "Drag on a chart to zoom: finer points are read from the server."),
        connEl,
      ),
      grid,
      h(
        "div.detail-grid",
        h("section.card", h("h2.card-title", "Summary"), summaryEl),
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

  if (!plotlyReady()) grid.append(plotlyMissing());

  // ------------------------------------------------------------------ charts

  const charts = [];
  for (const spec of chartSpecs()) {
    const controls = [];
    if (spec.id === "usage") controls.push(usageSel);
    const { card, plot, empty } = chartCard({
      id: spec.id,
      title: spec.title,
      caption: spec.caption,
      fig: spec.fig,
      figNote: spec.figNote,
      controls,
    });
    grid.append(card);
    const chart = new SeriesChart(plot, empty, store, spec);
    chart.card = card;
    charts.push(chart);
    page.charts[spec.id] = chart;
  }
  const chartCtx = () => {
    const cfg = run.config || {};
    const s = run.summary || {};
    let Z = latentsOf(run).n;
    if (!Z) {
      const zs = store.keys().filter((k) => /^latent\/usage\/\d+$/.test(k));
      if (zs.length) Z = zs.length;
    }
    const ctx = {
      Z,
      method: run.method,
      threshold: cfg.collapse?.threshold ?? 1,
      finalEpisodes: cfg.remap?.final_episodes,
    };
    if (s.expert_return !== undefined) {
      ctx.expert = s.expert_return;
      ctx.expertNote = cfg.expert === "noisy" ? `noisy expert, ${cfg.remap?.final_episodes ?? "?"} episodes` : "";
      ctx.random = s.random_return;
    } else if (page.shippedExpert !== undefined) {
      ctx.expert = page.shippedExpert;
      ctx.expertNote = "shipped PPO, deterministic";
    }
    return ctx;
  };
  const setCtx = () => {
    const ctx = chartCtx();
    for (const c of charts) c.ctx = { ...c.ctx, ...ctx };
  };
  // Draws every chart from the store, which already holds every queued point: drop the queue.
  const renderAll = () => {
    pending = {};
    setCtx();
    for (const c of charts) c.render();
  };

  api
    .experts()
    .then((list) => {
      const e = list.find((x) => x.env_id === run.env);
      if (e?.deterministic_return) {
        page.shippedExpert = e.deterministic_return.mean;
        if (ready) renderAll();
      }
    })
    .catch(() => {});

  smoothInput.addEventListener("input", () => {
    const a = Number(smoothInput.value);
    smoothValue.textContent = a ? a.toFixed(2) : "off";
    for (const c of charts) if (!c.spec.stack) c.smoothing = a;
    renderAll();
  });
  logInput.addEventListener("change", () => {
    for (const c of charts) if (c.spec.log !== false) c.logY = logInput.checked;
    renderAll();
  });
  resetZoom.addEventListener("click", () => {
    for (const c of charts) c.resetZoom();
  });
  usageSel.addEventListener("change", () => {
    page.charts.usage.setContext({ usageKind: usageSel.value });
  });

  // ------------------------------------------------------------------ live data

  let ready = false; // history loaded and charts drawn
  let filling = 0; // fetches in flight: live points wait so they never jump a gap
  const buffered = [];
  let pending = {};

  function queue(added) {
    for (const [key, pts] of Object.entries(added)) {
      const p = pending[key] || (pending[key] = { steps: [], values: [] });
      p.steps.push(...pts.steps);
      p.values.push(...pts.values);
      if (pts.fresh) p.fresh = true;
    }
    flush();
  }

  // Live points are drawn in batches: at most every 250 ms, and never more than ~20% of the
  // time (an interval of 4x what the last batch cost), so long series on slow machines and
  // many open charts stay responsive.
  let flushTimer = null;
  let flushCost = 0;
  const flush = () => {
    if (flushTimer || disposed) return;
    flushTimer = setTimeout(
      () => {
        flushTimer = null;
        const t0 = performance.now();
        flushNow();
        flushCost = performance.now() - t0;
      },
      Math.max(250, Math.min(4000, flushCost * 4)),
    );
  };
  flush.cancel = () => {
    clearTimeout(flushTimer);
    flushTimer = null;
  };

  function flushNow() {
    if (!ready || disposed) return;
    const added = pending;
    pending = {};
    const n = Object.values(added).reduce((a, p) => a + p.steps.length, 0);
    if (!Object.keys(added).length) return;
    const zBefore = charts[0].ctx.Z; // |Z| known only from the usage keys: rescale when it appears
    setCtx();
    if (charts[0].ctx.Z !== zBefore) {
      renderAll();
      renderHead();
    } else {
      for (const c of charts) c.extend(added);
    }
    page.live.push({ t: Date.now(), status: run.status, points: n, keys: Object.keys(added).length });
    if (page.live.length > 500) page.live.splice(0, page.live.length - 500);
    const over = store.overCap();
    if (over.length) {
      filling += 1;
      store
        .reload(over, abort.signal)
        .then(renderAll)
        .catch((err) => console.warn(err))
        .finally(() => {
          filling -= 1;
          drain();
        });
    }
    updateVerdict();
  }

  function drain() {
    if (filling) return;
    while (buffered.length) queue(store.append(buffered.shift()));
  }

  async function guarded(fn) {
    filling += 1;
    try {
      return await fn();
    } finally {
      filling -= 1;
      drain();
    }
  }

  function onMetrics(d) {
    if (filling) {
      buffered.push(d.series);
      return;
    }
    queue(store.append(d.series));
  }

  async function onHello(d) {
    applyRun(d.job);
    try {
      if (!store.loaded) {
        await guarded(() => store.load(abort.signal));
        ready = true;
        renderAll();
        updateVerdict();
      } else {
        const added = await guarded(() => store.fillGaps(d.series, abort.signal));
        queue(added);
      }
    } catch (err) {
      if (err.name !== "AbortError") notifyError(err, `Reading the metrics of run #${id}`);
    }
  }

  const stream = new LiveStream(
    `/api/runs/${id}/stream`,
    {
      hello: onHello,
      metrics: onMetrics,
      progress: (d) => {
        run = { ...run, progress: { phase: d.phase, step: d.step, total: d.total, fraction: d.fraction } };
        renderProgress();
      },
      event: (d) => addEvent(d, true),
      status: (d) => applyRun(d),
      resync: () =>
        guarded(() => store.fillGaps(null, abort.signal))
          .then(queue)
          .catch((err) => notifyError(err, "Resync")),
      end: () => finish(),
    },
    (state, info) => {
      connEl.dataset.conn = state;
      connEl.textContent =
        state === "live"
          ? "live"
          : state === "reconnecting"
            ? info?.delay
              ? `reconnecting in ${Math.ceil(info.delay / 1000)} s…`
              : "reconnecting…"
            : state === "ended"
              ? "finished"
              : state === "connecting"
                ? "connecting…"
                : state;
      connEl.title = state === "live" ? "New points arrive over Server-Sent Events" : "";
    },
  );
  page.stream = stream;
  stream.start();

  // ------------------------------------------------------------------ header, progress

  function applyRun(next) {
    if (!next || next.id !== id) return;
    const prevStatus = run.status;
    run = next;
    page.run = run;
    renderHead();
    renderProgress();
    renderSummary();
    renderConfig();
    updateVerdict();
    if (ready && (prevStatus !== run.status || run.summary)) renderAll();
    if (TERMINAL.has(run.status) && !TERMINAL.has(prevStatus)) finish();
  }

  function renderHead() {
    const cfg = run.config || {};
    titleEl.textContent = run.name ? `${run.name}` : `Run #${id}`;
    document.title = `${run.name || `Run #${id}`} · ${run.status} · ILPO Studio`;
    replace(
      badgeSlot,
      badge(run.status),
      run.cancel_requested && ACTIVE.has(run.status) ? h("span.tag", "cancel requested") : null,
    );
    const z = latentsOf(run);
    if (z.n === null && z.text === "|A|" && chartCtx().Z) {
      z.text = `${chartCtx().Z} (real actions)`;
    }
    replace(
      metaEl,
      run.name ? h("span.chip-static", `#${id}`) : null,
      h("span.chip-static", run.env || "–"),
      h(`span.chip-static.method-${run.method}`, methodLabel(run.method)),
      cfg.expert
        ? h("span.chip-static", cfg.expert === "noisy" ? `noisy expert (${cfg.noise})` : "deterministic expert")
        : null,
      cfg.seed !== undefined ? h("span.chip-static", `seed ${cfg.seed}`) : null,
      h("span.chip-static", { title: z.title }, `|Z| = ${z.text}`),
      cfg.dataset
        ? h("span.chip-static", { title: cfg.dataset }, "own dataset")
        : cfg.dataset_size
          ? h("span.chip-static", `${fmtNum(cfg.dataset_size)} transitions`)
          : null,
      h("span.muted.small", `created ${fmtAgo(run.created_at)}`),
    );
    const buttons = [];
    if (ACTIVE.has(run.status)) {
      buttons.push(
        h(
          "button.btn.btn-ghost",
          { type: "button", "data-action": "cancel", disabled: run.cancel_requested, onclick: cancel },
          run.cancel_requested ? "Cancelling…" : "Cancel run",
        ),
      );
    }
    if (!run.external)
      buttons.push(
        h(
          "a.btn.btn-ghost",
          { href: `#/new?from=${id}`, title: "Open the New-run form with this run's config" },
          "New run from this",
        ),
      );
    buttons.push(h("a.btn.btn-ghost", { href: `#/compare?ids=${id}` }, "Compare"));
    if (TERMINAL.has(run.status))
      buttons.push(
        h("button.btn.btn-ghost.btn-danger", { type: "button", "data-action": "delete", onclick: remove }, "Delete"),
      );
    replace(actionsEl, buttons);
  }

  function renderProgress() {
    const phases = PHASES.filter((p) => (run.method === "ilpo" ? p !== "clustering" && p !== "pretrain" : true));
    const p = run.progress || {};
    const current = phases.indexOf(p.phase);
    clear(stepper);
    phases.forEach((ph, i) => {
      let st = "pending";
      if (run.status === "succeeded" || (current >= 0 && i < current)) st = "done";
      else if (i === current) st = ACTIVE.has(run.status) ? "current" : run.status === "succeeded" ? "done" : "stopped";
      const frac =
        i === current && p.fraction !== null && p.fraction !== undefined && st === "current"
          ? ` ${Math.round(p.fraction * 100)}%`
          : "";
      stepper.append(
        h(`li.step.step-${st}`, { "data-phase": ph }, h("span.step-dot"), h("span.step-name", PHASE_LABEL[ph] + frac)),
      );
    });
    setProgress(overallBar, run.status === "queued" ? 0 : overallFraction(run));
    overallBar.className = `progress progress-large progress-${run.status}${overallBar.classList.contains("indeterminate") ? " indeterminate" : ""}`;
    let text = "";
    if (run.status === "queued") text = "waiting for a worker";
    else if (run.status === "running") {
      text = p.phase
        ? `${PHASE_LABEL[p.phase] || p.phase}${p.total ? `: step ${fmtNum(p.step ?? 0)} of ${fmtNum(p.total)}` : ""}`
        : "starting the worker";
      if (run.started_at) text += ` · running for ${fmtDuration(Date.now() / 1000 - run.started_at)}`;
    } else if (run.finished_at && run.started_at)
      text = `${run.status} after ${fmtDuration(run.finished_at - run.started_at)}`;
    else text = run.status;
    progressText.textContent = text;
  }

  function updateVerdict() {
    const c = run.summary?.collapse;
    const cfg = run.config || {};
    const threshold = cfg.collapse?.threshold ?? 1;
    const window_ = cfg.collapse?.window ?? 500;
    let level = "none",
      head = "Collapse verdict",
      text;
    const u = store.get("latent/unique_latents");
    const flag = store.get("latent/collapsed");
    const lastU = u?.values.length ? u.values[u.values.length - 1] : null;
    const flagged = flag?.values.length ? flag.values[flag.values.length - 1] === 1 : false;
    const Z = chartCtx().Z;
    const flips = events.filter((e) => e.kind === "collapse" || e.kind === "recovered");
    const lastFlip = flips.length ? flips[flips.length - 1] : null;
    if (c) {
      level = c.collapsed ? "bad" : c.ever_collapsed ? "warn" : "ok";
      head = c.collapsed ? "Mode collapse" : c.ever_collapsed ? "Collapsed, then recovered" : "No mode collapse";
      text = capital(c.verdict);
    } else if (flagged || (lastFlip && lastFlip.kind === "collapse")) {
      level = "bad";
      head = "Mode collapse detected";
      text = flagged
        ? `The latent policy has picked ≤ ${threshold} latent action(s) per batch for ${window_} consecutive batches: the forward model explains the data with one mode.`
        : `${capital(lastFlip.message)}.`;
    } else if (lastU !== null) {
      if (lastU <= threshold) {
        level = "warn";
        head = "At the collapse line";
        text = `The latent policy uses ${fmtNum(lastU)} latent action(s) per batch right now; the detector flags collapse after ${window_} such batches in a row.`;
      } else {
        level = "ok";
        head = "No collapse so far";
        text = `The latent policy uses ${fmtNum(lastU)} of ${Z ?? "|Z|"} latent actions per batch (last point).`;
      }
    } else if (run.status === "failed" || run.status === "crashed" || run.status === "cancelled") {
      text = `The run ${run.status} before latent learning reported.`;
    } else {
      text =
        run.method === "ilpo"
          ? "The verdict appears when latent policy learning starts."
          : "The verdict appears when latent policy learning starts (after clustering and pre-training).";
    }
    verdictEl.dataset.verdict = level;
    replace(
      verdictEl,
      h(
        "span.verdict-icon",
        { "aria-hidden": "true" },
        level === "ok" ? "✓" : level === "bad" ? "!" : level === "warn" ? "≈" : "…",
      ),
      h(
        "div",
        h("strong.verdict-head", head),
        h("span.verdict-text", " " + text),
        h(
          "span.verdict-ref",
          " What collapse looks like: ",
          h("a.figlink", { href: "#/guide?fig=Fig.%201b" }, "Fig. 1b"),
          ".",
        ),
      ),
    );
  }

  // ------------------------------------------------------------------ details

  function renderSummary() {
    const s = run.summary;
    if (run.error) {
      errorEl.hidden = false;
      const [first, ...rest] = String(run.error).split("\n");
      replace(
        errorEl,
        h(
          "div.callout.callout-bad",
          h("strong", `Run ${run.status}: `),
          first,
          rest.length ? h("details", h("summary", "Traceback"), h("pre.log", rest.join("\n"))) : null,
        ),
      );
    } else errorEl.hidden = true;
    if (!s) {
      replace(
        summaryEl,
        h(
          "p.muted",
          ACTIVE.has(run.status)
            ? "The summary appears when the run has finished."
            : "No summary: the run did not finish.",
        ),
      );
      return;
    }
    const rows = [];
    const add = (k, v, title) => rows.push(h("tr", h("th", { title: title || null }, k), h("td", v)));
    if (s.final_return !== undefined)
      add("Final return", h("strong.big-number", fmtReturn(s.final_return)), "mean of the final greedy episodes");
    if (s.expert_return !== undefined) add("Expert return", fmtReturn(s.expert_return));
    if (s.random_return !== undefined) add("Random policy", fmtReturn(s.random_return));
    if (s.final_returns) add("Final episodes", s.final_returns.map((r) => fmtReturn(r)).join(", "));
    if (s.latents !== undefined) add("|Z|", `${s.latents}${s.latents_source ? ` (${s.latents_source})` : ""}`);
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
    if (s.collapse) add("Collapse", s.collapse.verdict);
    if (s.timings)
      add(
        "Timings",
        Object.entries(s.timings)
          .map(([k, v]) => `${k} ${fmtDuration(v)}`)
          .join(" · "),
      );
    if (s.stopped) add("Stopped", s.stopped);
    replace(summaryEl, h("table.kv", h("tbody", rows)));
  }

  function renderConfig() {
    const cfg = run.config || {};
    const rows = [];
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
              h("span.kv-val.mono", v === null ? "–" : String(v)),
              changed ? h("span.kv-def.muted.small", `default ${d === null ? "–" : d}`) : null,
            ),
          );
        }
      }
    };
    walk(cfg, "", defaults);
    replace(
      configEl,
      rows.length ? h("div.kv-grid", rows) : h("p.muted", "No config (external run)."),
      rows.some((r) => r.classList.contains("changed"))
        ? h("p.muted.small", "Highlighted: changed from the paper's default.")
        : null,
    );
  }

  function addEvent(ev, live = false) {
    if (events.some((e) => e.time === ev.time && e.message === ev.message)) return;
    events.push(ev);
    events.sort((a, b) => a.time - b.time);
    renderEvents();
    if (live && ev.kind === "collapse") notify(`Run #${id}: ${ev.message}`, "error");
    if (ev.kind === "collapse" || ev.kind === "recovered") updateVerdict();
  }

  function renderEvents() {
    const shown = events.slice(-200);
    replace(
      eventsEl,
      shown.length
        ? shown.map((e) =>
            h(
              `li.event.event-${e.kind}`,
              h("span.event-time.mono", new Date(e.time * 1000).toLocaleTimeString()),
              h("span.event-kind", e.kind),
              h("span.event-msg", e.message),
            ),
          )
        : h("li.muted", "No events yet."),
    );
    eventsEl.scrollTop = eventsEl.scrollHeight;
  }

  // log: the tail once, then follow with offsets while the run is active
  let logOffset = null;
  let logText = "";
  async function readLog() {
    try {
      const resp = await api.logs(id, logOffset === null ? { limit: 32768 } : { offset: logOffset, limit: 65536 });
      if (logOffset === null) for (const e of resp.events || []) addEvent(e);
      logText = (logText + resp.text).split("\n").slice(-400).join("\n");
      logOffset = resp.next_offset;
      logEl.textContent = logText || run.log_tail || "(no output yet)";
      logEl.scrollTop = logEl.scrollHeight;
      view.querySelector(".log-size").textContent = resp.size ? fmtBytes(resp.size) : "";
    } catch (err) {
      if (err.name !== "AbortError") notifyError(err, "Reading the log");
    }
  }
  readLog();
  const logTimer = setInterval(() => {
    if (ACTIVE.has(run.status)) readLog();
  }, 2000);

  async function renderDownloads() {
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
    let files = [];
    try {
      files = await api.artifacts(id);
    } catch (err) {
      notifyError(err, "Listing the run's files");
    }
    replace(
      downloadsEl,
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
                  ` ${fmtBytes(f.bytes)}${/\.pt$/.test(f.name) ? " · state dict: torch.load(..., weights_only=True)" : ""}`,
                ),
              ),
            ),
          )
        : h(
            "p.muted.small",
            ACTIVE.has(run.status)
              ? "Weights (latent_model.pt, arn.pt) and summary.json appear when the run has written them."
              : "No files.",
          ),
    );
  }
  renderDownloads();

  let finished = false;
  async function finish() {
    if (finished || disposed) return;
    finished = true;
    try {
      const fresh = await api.run(id);
      if (fresh.status !== run.status || fresh.summary !== run.summary) applyRun(fresh);
    } catch (err) {
      notifyError(err, "Reading the finished run");
    }
    readLog();
    renderDownloads();
  }

  async function cancel() {
    try {
      applyRun(await api.cancelRun(id));
      notify(`Run #${id}: cancel requested`, "ok");
    } catch (err) {
      notifyError(err, "Cancel");
    }
  }

  async function remove() {
    if (!confirmAction(`Delete run #${id}, its metrics, logs and files?`)) return;
    try {
      await api.deleteRun(id);
      notify(`Run #${id} deleted`, "ok");
      location.hash = "#/runs";
    } catch (err) {
      notifyError(err, "Delete");
    }
  }

  renderHead();
  renderProgress();
  renderSummary();
  renderConfig();
  updateVerdict();
  renderEvents();
  const tickTimer = setInterval(() => {
    if (run.status === "running") renderProgress();
  }, 1000);

  return () => {
    disposed = true;
    abort.abort();
    stream.stop();
    flush.cancel();
    clearInterval(logTimer);
    clearInterval(tickTimer);
    for (const c of charts) c.destroy();
    document.title = "ILPO Studio";
  };
}

function capital(s) {
  return s ? s[0].toUpperCase() + s.slice(1) : s;
}
