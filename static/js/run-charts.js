// @ts-check
// The run page's charts: what each one selects, how it is styled and what its caption says
// (the paper figure it mirrors), and `buildCharts()` which puts one card per spec on the page.
import { COLORS, chartCard, hline, label, SeriesChart } from "./charts.js";
import { h } from "./dom.js";
import { DrawQueue } from "./draw-queue.js";
import { countTickStep, fmtReturn } from "./format.js";
import {
  chartOrder,
  countAxis,
  isIlpoRun,
  keyLabel,
  leadChart,
  namespaceOf,
  namespacePanels,
  nsPanelTitle,
  phaseNow,
  rightAxisKeys,
  signalAxes,
  userPanelTitle,
} from "./run-panels-data.js";

/** @typedef {import("./api.js").Run} Run */
/** @typedef {import("./charts.js").ChartSpec} ChartSpec */
/** @typedef {import("./charts.js").TraceStyle} TraceStyle */
/** @typedef {import("./run-panels-data.js").PanelRun} PanelRun */
/** @typedef {import("./run-state.js").ChartContext} ChartContext */
/** @typedef {import("./store.js").Added} Added */
/** @typedef {import("./store.js").SeriesStore} SeriesStore */
/**
 * What the run charts draw with: chartContext's fields, merged in by `setContext` (a chart
 * starts with `{}`, so each may be missing), and the usage chart's measure (run-controls.js).
 * @typedef {Partial<ChartContext> & { usageKind?: string }} RunChartContext
 */
/**
 * A run chart's spec: a SeriesChart's, its card's title and caption, the paper figure it
 * mirrors, and (`generic`) whether it is a panel of any keys (genericSpec).
 * @typedef {object} RunChartSpec
 * @property {string} id
 * @property {string} title
 * @property {string} caption
 * @property {string} [fig]
 * @property {string} [figNote]
 * @property {boolean} [generic]
 * @property {(key: string, ctx: RunChartContext) => boolean} match
 * @property {(a: string, b: string) => number} [order]
 * @property {(key: string, i: number, ctx: RunChartContext) => TraceStyle} [style]
 * @property {(keys: string[]) => void} [prepare]
 * @property {boolean} [stack]
 * @property {boolean} [bands]
 * @property {boolean} [log]
 * @property {boolean} [zoom]
 * @property {string} [yTitle]
 * @property {string} [xTitle]
 * @property {(ctx: RunChartContext, keys: string[]) => PlotlyObject} [layout]
 * @property {(ctx: RunChartContext) => object[]} [shapes]
 * @property {(ctx: RunChartContext) => object[]} [annotations]
 * @property {string | ((ctx: RunChartContext) => string)} [emptyText]
 */
/**
 * A run chart: the SeriesChart of a RunChartSpec with its card.
 * @typedef {import("./charts.js").SeriesChart & { spec: RunChartSpec, card: HTMLElement }} RunChart
 */
/** A user's panel: a run chart of the keys the user chose. @typedef {RunChart & { panelKeys: string[] }} UserChart */

/** What an empty chart says: when its data will come, or, once the run has ended, that this
 * run never logged it (a finished run's "Appears when ... starts" promised what cannot come).
 * @param {string} pending
 * @returns {(ctx: RunChartContext) => string}
 */
const until = (pending) => (ctx) => (ctx.finished ? "Not logged by this run." : pending);

/** @type {Record<string, string>} */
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

/** @type {Record<string, string>} */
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

/** The latent action of a per-latent key (`latent/usage/3` -> 3). @param {string} key */
const zOf = (key) => Number(key.split("/").pop());

/** A right axis over the left one. @param {string} title @param {[number, number]} [range] */
function y2(title, range) {
  return {
    overlaying: "y",
    tickmode: "auto", // its own ticks, not the left axis' positions (plotly 4's "sync")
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

/** @type {Record<string, string>} */
const SIGNAL_LABELS = {
  "latent/perplexity": "perplexity exp(H)/|Z|",
  "latent/agreement": "choice = L_min winner",
  "latent/choice_winner_gap": "choice vs winner gap (TV)",
  "latent/mutual_information": "MI proxy (nats)",
  "latent/probe_nmi": "probe NMI (expert actions)",
  "latent/dead_latents": "dead latents",
  "latent/mode_separation": "mode separation of G",
};

const DEAD = "latent/dead_latents";
const SEP = "latent/mode_separation";
/** @type {Record<string, string>} */
let signalAxis = {}; // the signals chart's axes of its last draw (signalAxes)

/** The collapse signals' layout (signalAxes): whole-number ticks from 0 for the dead latents,
 * never below 0 for the mode separation (issue 29 item 14).
 * @param {RunChartContext} ctx
 * @param {string[]} keys
 * @returns {PlotlyObject}
 */
export function signalsLayout(ctx, keys) {
  const axes = signalAxes(keys);
  /** @type {PlotlyObject} */
  const out = { legend: SIGNALS_LEGEND, yaxis: { rangemode: "tozero" } };
  const right = Object.values(axes).filter((a) => a !== "y");
  if (!axes[DEAD] && !axes[SEP]) return out;
  /** @param {string} a  an axis ("y", "y2"...) */
  const name = (a) => (a === "y" ? "yaxis" : `yaxis${a.slice(1)}`);
  /** @param {string} a @param {string} title @param {PlotlyObject} extra */
  const axis = (a, title, extra) =>
    a === "y"
      ? { title, ...extra }
      : { ...y2(title), ...(a === "y3" ? { anchor: "free", position: 1, shift: 44 } : {}), ...extra };
  if (axes[DEAD]) out[name(axes[DEAD])] = axis(axes[DEAD], "dead latents", countAxis(ctx.Z));
  if (axes[SEP]) out[name(axes[SEP])] = axis(axes[SEP], "separation of G", { rangemode: "nonnegative" });
  if (right.length) out.margin = { l: 56, r: right.length > 1 ? 104 : 56, t: 30, b: 44 };
  return out;
}

/** @returns {RunChartSpec[]} */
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
        yaxis: {
          range: [0, (ctx.Z || 2) + 0.6],
          dtick: countTickStep(ctx.Z || 2),
          rangemode: "tozero",
        },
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
        until(
          ctx.method === "ilpo" || !ctx.method
            ? "Appears when latent policy learning starts."
            : "Appears when latent policy learning starts (after clustering and pre-training).",
        )(ctx),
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
      emptyText: until("Appears when action remapping starts (after latent learning)."),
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
      emptyText: until("Appears when latent policy learning starts."),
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
      emptyText: until("Appears when latent policy learning starts."),
    },
    {
      id: "signals",
      title: "Collapse signals",
      zoom: true,
      log: false,
      caption:
        "Per logging window (docs/diagnostics.md): normalized perplexity of latent usage exp(H)/|Z| (1 uniform, 1/|Z| collapsed), how often the policy's choice is the L_min winner (agreement), the total-variation gap between the two, the mutual-information proxy H(mean π) − mean H(π) in nats (at most log |Z|), and the expert-action probe's NMI (datasets with actions; diagnostics only). Dead latents (a whole number from 0) and the generator's mode separation (a distance) have axes of their own on the right.",
      match: (k) => Object.hasOwn(SIGNAL_LABELS, k),
      order: (a, b) => Object.keys(SIGNAL_LABELS).indexOf(a) - Object.keys(SIGNAL_LABELS).indexOf(b),
      // dead latents (a count) and the generator's mode separation (a distance) on axes of
      // their own: signalAxes
      prepare: (keys) => {
        signalAxis = signalAxes(keys);
      },
      style: (k) => ({
        name: SIGNAL_LABELS[k],
        yaxis: signalAxis[k] === "y" ? undefined : signalAxis[k],
        dash: k === DEAD || k === SEP ? "dot" : undefined,
      }),
      yTitle: "fraction · nats",
      xTitle: "latent learning step",
      layout: (ctx, keys) => signalsLayout(ctx, keys),
      emptyText: until("Appears when latent policy learning starts."),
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
      emptyText: until("Appears when latent policy learning starts."),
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
          : until("Appears after clustering.")(ctx),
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
      emptyText: until("Appears when action remapping starts."),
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
      emptyText: until("Appears when action remapping starts."),
    },
  ];
}

/** A panel of any keys: a namespace's keys that ILPO's panels do not draw, or the user's own.
 *  Keys far smaller than the others (a learning rate beside a loss) go on the right axis.
 * @param {{ id: string, title: string, caption: string, match: (key: string) => boolean, ns?: string | null, store: SeriesStore }} opts
 *   `ns`: the namespace the keys' labels leave out (none: the user's panels)
 * @returns {RunChartSpec}
 */
function genericSpec({ id, title, caption, match, ns = null, store }) {
  let right = new Set();
  return {
    id,
    title,
    caption,
    zoom: true,
    generic: true,
    match,
    prepare: (keys) => {
      right = rightAxisKeys(Object.fromEntries(keys.map((k) => [k, store.get(k)?.values || []])));
    },
    style: (k) => ({
      name: keyLabel(k, ns ?? ""),
      yaxis: right.has(k) ? "y2" : undefined,
      dash: right.has(k) ? "dot" : undefined,
    }),
    yTitle: "value",
    xTitle: "step",
    layout: (_ctx, keys) => {
      const names = keys.filter((k) => right.has(k)).map((k) => keyLabel(k, ns ?? ""));
      // plain numbers (0.0003), not SI prefixes ("300µ") nobody expects of a learning rate
      const plain = { tickformat: "~g" };
      return names.length
        ? {
            yaxis: plain,
            yaxis2: { ...y2(`${names.join(" · ")} (dotted)`), ...plain },
            margin: { l: 56, r: 56, t: 30, b: 44 },
          }
        : { yaxis: plain };
    },
    emptyText: "No points of these keys yet.",
  };
}

/** The run page's charts: ILPO's (one card and SeriesChart per spec), then the user's panels,
 * then one per namespace of the keys ILPO's do not draw, all drawn with one shared context.
 * A full draw goes through a DrawQueue: the charts on screen first, the others one per task. */
export class RunCharts {
  /**
   * Appends the cards to `grid`; the usage chart gets the kind select.
   * @param {HTMLElement} grid
   * @param {SeriesStore} store
   * @param {HTMLElement} usageSel
   * @param {{run?: () => Run | PanelRun, panels?: string[][], onPanels?: (panels: string[][]) => void}} [opts]
   *   the run now (which panels lead, whether it is ILPO's), the user's panels (from the URL)
   *   and what to do when they change (write the URL)
   */
  constructor(grid, store, usageSel, { run = () => ({}), panels = [], onPanels = () => {} } = {}) {
    this.grid = grid;
    this.store = store;
    this.run = run;
    this.onPanels = onPanels;
    this.ilpoList = chartSpecs().map((spec) => this._card(spec, spec.id === "usage" ? [usageSel] : []));
    this.list = [...this.ilpoList];
    this.byId = Object.fromEntries(this.list.map((c) => [c.spec.id, c]));
    /** @type {UserChart[]} the user's panels */
    this.user = [];
    /** @type {RunChart[]} the namespaces' panels */
    this.ns = [];
    this.userSeq = 0;
    this.order = "";
    this.now = h("p.chart-now", { hidden: true, "aria-live": "polite" });
    this.queue = new DrawQueue(
      (c) => c.card.getBoundingClientRect(),
      (c) => c.render(),
    );
    for (const keys of panels) this._addUser(keys);
    this.arrange();
  }

  /**
   * A card and its chart for `spec`, appended to the grid.
   * @param {RunChartSpec} spec
   * @param {HTMLElement[]} [controls]  in the card's head
   * @returns {RunChart}
   */
  _card(spec, controls = []) {
    const { card, plot, empty } = chartCard({
      id: spec.id,
      title: spec.title,
      caption: spec.caption,
      fig: spec.fig,
      figNote: spec.figNote,
      controls,
    });
    if (spec.generic) card.classList.add("chart-card-generic");
    this.grid.append(card);
    // `spec` set again (the same object) types it as the RunChartSpec it is, not a ChartSpec
    const chart = Object.assign(new SeriesChart(plot, empty, this.store, spec), { spec, card });
    // a chart made after the controls were set draws as the others do
    const first = this.ilpoList?.[0];
    if (first) {
      chart.smoothing = first.smoothing;
      chart.logY = first.logY;
      chart.ctx = { ...first.ctx };
    }
    return chart;
  }

  /** Whether an ILPO panel draws `key` (under either usage measure of the usage chart).
   * @param {string} key
   */
  drawnByIlpo(key) {
    return this.ilpoList.some((c) =>
      c.spec.id === "usage"
        ? c.spec.match(key, { usageKind: "usage" }) || c.spec.match(key, { usageKind: "min_wins" })
        : c.spec.match(key, c.ctx),
    );
  }

  /** The user's panels: each one's keys (what the URL keeps). */
  userPanels() {
    return this.user.map((c) => c.panelKeys);
  }

  /** Adds a panel of `keys` (the user's choice), draws it and reports the panels.
   * @param {string[]} keys
   * @returns {UserChart | null}  its chart (the same keys': that one), null for no keys
   */
  addUser(keys) {
    const chart = this._addUser(keys);
    if (!chart) return null;
    this.arrange();
    this.onPanels(this.userPanels());
    chart.render();
    return chart;
  }

  /** @param {string[]} keys @returns {UserChart | null} */
  _addUser(keys) {
    keys = [...new Set(keys)].filter(Boolean);
    if (!keys.length) return null;
    const same = this.user.find((c) => JSON.stringify(c.panelKeys) === JSON.stringify(keys));
    if (same) return same;
    const id = `user-${(this.userSeq += 1)}`;
    const remove = h(
      "button.btn.btn-ghost.btn-small",
      { type: "button", "data-action": "remove-panel", title: "Remove this panel (and from the page's address)" },
      "Remove",
    );
    const spec = genericSpec({
      id,
      title: userPanelTitle(keys),
      caption: "Your panel: kept in this page's address, so a reload or a shared link shows it again.",
      match: (k) => keys.includes(k),
      store: this.store,
    });
    spec.order = (a, b) => keys.indexOf(a) - keys.indexOf(b);
    const chart = Object.assign(this._card(spec, [remove]), { panelKeys: keys });
    chart.card.dataset.user = "1";
    remove.addEventListener("click", () => this.removeUser(chart));
    this.user.push(chart);
    this.list.push(chart);
    this.byId[id] = chart;
    return chart;
  }

  /** @param {UserChart} chart */
  removeUser(chart) {
    this.user = this.user.filter((c) => c !== chart);
    // in place: the controls (run-controls.js) hold this very list
    this.list.splice(this.list.indexOf(chart), 1);
    delete this.byId[chart.spec.id];
    this.queue.pending?.delete?.(chart);
    chart.destroy();
    chart.card.remove();
    this.onPanels(this.userPanels());
  }

  /** Makes the namespace panels the store's keys call for; returns the new charts. */
  sync() {
    const run = this.run();
    const ilpo = isIlpoRun(run, this.store.keys());
    const made = [];
    for (const p of namespacePanels(this.store.keys(), (k) => this.drawnByIlpo(k))) {
      if (this.byId[p.id]) continue;
      const ns = p.ns;
      const spec = genericSpec({
        id: p.id,
        title: nsPanelTitle(ns, ilpo),
        caption:
          ilpo && ["pretrain", "latent", "remap", "eval"].includes(ns)
            ? `What the run logged under ${ns}/ that the panels above do not draw: bookkeeping (epochs, progress), flags and extra signals.`
            : `Every key the run logged under ${ns ? `${ns}/` : "no namespace"}, as logged. “Add panel” draws any keys together.`,
        match: (k) => namespaceOf(k) === ns && !this.drawnByIlpo(k),
        ns,
        store: this.store,
      });
      const chart = this._card(spec);
      chart.card.dataset.namespace = ns;
      this.ns.push(chart);
      this.list.push(chart);
      this.byId[p.id] = chart;
      made.push(chart);
    }
    if (made.length) this.arrange();
    return made;
  }

  /**
   * Puts the cards in page order: ILPO's (the leading one first while ILPO-MP clusters and
   * pre-trains), the user's, the namespaces'. An external run of another method shows no
   * empty ILPO card. Also writes the leading chart's "now" line.
   */
  arrange() {
    const run = this.run();
    const keys = this.store.keys();
    const ilpo = isIlpoRun(run, keys);
    for (const c of this.ilpoList) c.card.hidden = !ilpo && !c.keys().length;
    const lead = leadChart(run, keys);
    const ids = chartOrder(
      this.ilpoList.map((c) => c.spec.id),
      lead,
    );
    const cards = [...ids.map((id) => this.byId[id]), ...this.user, ...this.ns];
    const order = cards.map((c) => c.spec.id).join(" ");
    if (order !== this.order) {
      this.order = order;
      for (const c of cards) this.grid.append(c.card);
    }
    this.grid.dataset.lead = lead || "";
    this.tick();
    return lead;
  }

  /** The leading pre-training chart's line: the phase now and the last loss (item 6). */
  tick() {
    const text = phaseNow(this.run(), this.store);
    const card = this.byId["pretrain-loss"]?.card;
    if (!text || !card) {
      this.now.hidden = true;
      return;
    }
    if (this.now.parentElement !== card) card.querySelector(".card-head")?.after(this.now);
    this.now.hidden = false;
    this.now.textContent = text;
  }

  /** Pixels across the first chart on the page (how many points to read per series). */
  width() {
    const shown = this.list.find((c) => !c.card.hidden && c.el.clientWidth);
    return shown ? shown.el.clientWidth : this.grid.clientWidth / 2;
  }

  /** @param {RunChartContext} ctx  merged into every chart's */
  setContext(ctx) {
    for (const c of this.list) c.ctx = { ...c.ctx, ...ctx };
  }

  /**
   * Draws the charts (every one, or those of `ids`) again from the store.
   * @param {ChartContext} ctx
   * @param {string[] | null} [ids]
   */
  render(ctx, ids = null) {
    this.sync();
    this.arrange();
    this.setContext(ctx);
    this.queue.add(ids ? this.list.filter((c) => ids.includes(c.spec.id)) : this.list);
  }

  /** Adds a batch of new points; true when |Z| changed with it and every chart was redrawn.
   * @param {Added} batch  the points just added to the store
   * @param {ChartContext} ctx
   * @returns {boolean}
   */
  extend(batch, ctx) {
    const zBefore = this.list[0].ctx.Z; // |Z| known only from the usage keys: rescale when it appears
    const made = this.sync(); // a key of a namespace not drawn yet: its panel
    const hidden = this.ilpoList.filter((c) => c.card.hidden);
    this.arrange();
    this.setContext(ctx);
    if (this.list[0].ctx.Z !== zBefore) {
      this.queue.add(this.list);
      return true;
    }
    // new cards and ILPO cards shown by these points are drawn whole (a card hidden so far)
    const fresh = [...made, ...hidden.filter((c) => !c.card.hidden)];
    if (fresh.length) this.queue.add(fresh);
    // a chart waiting in the queue draws these points from the store when its turn comes
    for (const c of this.list) if (!this.queue.has(c) && !c.card.hidden) c.extend(batch);
    return false;
  }

  destroy() {
    this.queue.stop();
    for (const c of this.list) c.destroy();
  }
}
