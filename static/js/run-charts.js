// The run page's charts: what each one selects, how it is styled and what its caption says
// (the paper figure it mirrors), and `buildCharts()` which puts one card per spec on the page.
import { COLORS, chartCard, hline, label, SeriesChart } from "./charts.js";
import { DrawQueue } from "./draw-queue.js";
import { fmtReturn } from "./format.js";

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

// Seven traces take three legend rows: below the x-axis title, not over it.
const SIGNALS_LEGEND = {
  orientation: "h",
  x: 0,
  xanchor: "left",
  y: -0.3,
  yanchor: "top",
  font: { size: 11 },
  bgcolor: "rgba(0,0,0,0)",
};

const SIGNAL_LABELS = {
  "latent/perplexity": "perplexity exp(H)/|Z|",
  "latent/agreement": "choice = L_min winner",
  "latent/choice_winner_gap": "choice vs winner gap (TV)",
  "latent/mutual_information": "MI proxy (nats)",
  "latent/probe_nmi": "probe NMI (expert actions)",
  "latent/dead_latents": "dead latents",
  "latent/mode_separation": "mode separation of G",
};

export function chartSpecs() {
  return [
    {
      id: "unique",
      title: "Unique latent actions per batch",
      fig: "Fig. 1b",
      zoom: true,
      log: false,
      caption:
        "How many different latent actions the latent policy picks in a batch of latent learning (mean over each logged window). A healthy run stays near the number of latent actions (dotted line). Mode collapse is this curve falling to the red line at 1 and staying there: one latent action explains every transition, and no remapping can turn it into several real actions.",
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
        ...(ctx.Z ? [label(1, ctx.Z, `all ${ctx.Z} latent actions`, "#64748b")] : []),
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
      style: (k) => ({ color: COLORS[zOf(k) % COLORS.length], name: `z = ${zOf(k)}` }),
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
        "Entropy of how the batch's samples spread over the latent actions (usage) and the mean entropy of π(z|s). The dotted line is the entropy of using every latent action equally; mode collapse drives the usage entropy to 0.",
      match: (k) => k === "latent/usage_entropy" || k === "latent/policy_entropy",
      style: (k) => ({ color: LOSS_COLORS[k], name: LOSS_LABELS[k] }),
      yTitle: "nats",
      xTitle: "latent learning step",
      shapes: (ctx) => (ctx.Z ? [hline(Math.log(ctx.Z), "#94a3b8", "dot", 1)] : []),
      annotations: (ctx) =>
        ctx.Z
          ? [label(1, Math.log(ctx.Z), `all ${ctx.Z} used equally (${Math.log(ctx.Z).toFixed(2)})`, "#64748b")]
          : [],
      layout: () => ({ yaxis: { rangemode: "tozero" } }),
      emptyText: "Appears when latent policy learning starts.",
    },
    {
      id: "signals",
      title: "Collapse signals",
      zoom: true,
      log: false,
      caption:
        "Per logging window (docs/diagnostics.md): normalized perplexity of latent usage exp(H)/|Z| (1 uniform, 1/|Z| collapsed), how often the policy's choice is the L_min winner (agreement), the total-variation gap between the two, the mutual-information proxy H(mean π) − mean H(π) in nats (at most log |Z|), and the expert-action probe's NMI (datasets with actions; diagnostics only). Dead latents and the generator's mode separation are on the right axis.",
      match: (k) => Object.hasOwn(SIGNAL_LABELS, k),
      order: (a, b) => Object.keys(SIGNAL_LABELS).indexOf(a) - Object.keys(SIGNAL_LABELS).indexOf(b),
      style: (k) => ({
        name: SIGNAL_LABELS[k],
        yaxis: k === "latent/dead_latents" || k === "latent/mode_separation" ? "y2" : undefined,
        dash: k === "latent/dead_latents" || k === "latent/mode_separation" ? "dot" : undefined,
      }),
      yTitle: "fraction · nats",
      xTitle: "latent learning step",
      layout: (_ctx, keys) =>
        keys.some((k) => k === "latent/dead_latents" || k === "latent/mode_separation")
          ? {
              legend: SIGNALS_LEGEND,
              yaxis: { rangemode: "tozero" },
              // counts and distances: never below 0 (negative ticks read as nonsense)
              yaxis2: { ...y2("dead latents · separation"), rangemode: "nonnegative" },
              margin: { l: 56, r: 56, t: 30, b: 44 },
            }
          : { legend: SIGNALS_LEGEND, yaxis: { rangemode: "tozero" } },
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
      style: (k) => ({ color: COLORS[zOf(k) % COLORS.length], name: `z* = ${zOf(k)}` }),
      yTitle: "share",
      xTitle: "environment steps of remapping",
      layout: () => ({ yaxis: { range: [0, 1.0001] } }),
      emptyText: "Appears when action remapping starts.",
    },
  ];
}

/** The run page's charts: one card and SeriesChart per spec, drawn with one shared context.
 * A full draw goes through a DrawQueue: the charts on screen first, the others one per task. */
export class RunCharts {
  /** Appends the cards to `grid`; the usage chart gets the kind select. */
  constructor(grid, store, usageSel) {
    this.list = chartSpecs().map((spec) => {
      const { card, plot, empty } = chartCard({
        id: spec.id,
        title: spec.title,
        caption: spec.caption,
        fig: spec.fig,
        figNote: spec.figNote,
        controls: spec.id === "usage" ? [usageSel] : [],
      });
      grid.append(card);
      const chart = new SeriesChart(plot, empty, store, spec);
      chart.card = card;
      return chart;
    });
    this.byId = Object.fromEntries(this.list.map((c) => [c.spec.id, c]));
    this.queue = new DrawQueue(
      (c) => c.card.getBoundingClientRect(),
      (c) => c.render(),
    );
  }

  /** Pixels across the first chart (how many points to read per series). */
  width() {
    return this.list[0]?.el.clientWidth;
  }

  setContext(ctx) {
    for (const c of this.list) c.ctx = { ...c.ctx, ...ctx };
  }

  /** Draws the charts (every one, or those of `ids`) again from the store. */
  render(ctx, ids = null) {
    this.setContext(ctx);
    this.queue.add(ids ? this.list.filter((c) => ids.includes(c.spec.id)) : this.list);
  }

  /** Adds a batch of new points; true when |Z| changed with it and every chart was redrawn. */
  extend(batch, ctx) {
    const zBefore = this.list[0].ctx.Z; // |Z| known only from the usage keys: rescale when it appears
    this.setContext(ctx);
    if (this.list[0].ctx.Z !== zBefore) {
      this.queue.add(this.list);
      return true;
    }
    // a chart waiting in the queue draws these points from the store when its turn comes
    for (const c of this.list) if (!this.queue.has(c)) c.extend(batch);
    return false;
  }

  destroy() {
    this.queue.stop();
    for (const c of this.list) c.destroy();
  }
}
