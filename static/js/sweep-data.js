// @ts-check
// The sweep pages' pure parts (no DOM, no fetch; node-tested in tests/js/sweep-data.test.js):
// the form's fields and the request they make, a group's name, its aggregated curve traces
// and the reference lines.
import { methodLabel } from "./format.js";
import { aggregate } from "./series.js";

/** @typedef {import("../types/api").GroupAggregate} GroupAggregate */
/** A member's curve for a key. @typedef {import("./series.js").Series & { runId: number, seed: number | string }} MemberCurve */
/** A reference line of the return chart. @typedef {{ y: number, color: string, dash: string, label: string, textColor: string, below?: boolean }} RefLine */
/**
 * The sweep form's values (sweep-form.js reads them).
 * @typedef {object} SweepFormValues
 * @property {string} [name]
 * @property {string} env
 * @property {string[]} methods
 * @property {string[]} experts  the checked kinds
 * @property {string} [noise]
 * @property {string} [seeds]
 * @property {string} [remaps]
 * @property {Record<string, string | undefined>} [latents]  |Z| by method
 * @property {Record<string, string | number | null | undefined>} [run]  budgets by dotted path
 */

/** The series a sweep page follows. */
export const KEYS = ["eval/return", "latent/unique_latents"];
export const METHODS = ["ilpo", "ilpo-mp", "guided"];

/** The run budgets a sweep's members share (the run form's main fields); empty: the default. */
export const RUN_FIELDS = [
  ["dataset_size", "Dataset size (transitions)"],
  ["pretrain.epochs", "Pre-training epochs (ILPO-MP, guided)"],
  ["latent.epochs", "Latent learning epochs"],
  ["remap.steps", "Remapping steps"],
  ["remap.eval_every", "Evaluate every (env steps)"],
  ["remap.final_episodes", "Final greedy episodes"],
  ["log_every", "Log every (training steps)"],
];

/** The form control of a run budget: `latent.epochs` -> `sw-latent-epochs`. */
export const fieldId = (/** @type {string} */ path) => `sw-${path.replace(/[._]/g, "-")}`;

/**
 * A value at a dotted path of a nested object.
 * @param {unknown} obj
 * @param {string} path
 * @returns {unknown}
 */
export const getPath = (obj, path) =>
  path.split(".").reduce((/** @type {any} */ o, k) => (o == null ? undefined : o[k]), obj);

/** "ILPO-MP · noisy" (with its |Z| when the sweep has several).
 * @param {{ method: string, expert: string, group: string }} g
 */
export function groupName(g) {
  return `${methodLabel(g.method)} · ${g.expert}${g.group.includes("-z") ? ` · ${g.group.split("-z").pop()}` : ""}`;
}

/**
 * The POST /api/sweeps body of the form's values: {name, env, methods, experts (checked
 * kinds), noise, seeds, remaps, latents: {method: text}, run: {path: text}}. Empty budgets
 * and |Z| are left to the server's defaults; the server parses the numbers.
 * @param {SweepFormValues} values
 */
export function sweepRequest(values) {
  /** @type {Record<string, string | Record<string, string>>} */
  const run = {};
  for (const [path, v] of Object.entries(values.run || {})) {
    const text = String(v ?? "").trim();
    if (!text) continue;
    const [a, b] = path.split(".");
    if (b) {
      const nested = /** @type {Record<string, string>} */ (run[a] || {});
      run[a] = nested;
      nested[b] = text;
    } else run[a] = text;
  }
  const noise = Number(String(values.noise ?? "").trim() || "0.2");
  /** @type {Record<string, string>} */
  const latents = {};
  for (const m of values.methods) {
    const v = String(values.latents?.[m] ?? "").trim();
    if (v) latents[m] = v;
  }
  return {
    name: String(values.name ?? "").trim() || null,
    env: values.env,
    methods: values.methods,
    experts: values.experts.map((kind) => (kind === "noisy" ? { kind: "noisy", noise } : { kind })),
    seeds: String(values.seeds ?? "").trim(),
    remaps: String(values.remaps ?? "").trim(),
    latents,
    run,
  };
}

/**
 * One group's traces for a key: a thin line per seed, the ±1 std band and the mean.
 * `curves`: [{runId, seed, steps, values}] of its members with points; `style`: {color,
 * fill (the band's colour), name, group}. Returns {traces, points}.
 * @param {MemberCurve[]} curves
 * @param {{ color: string, fill: string, name: string, group: string }} style
 * @returns {{ traces: PlotlyObject[], points: number }}
 */
export function groupTraces(curves, { color, fill, name, group }) {
  /** @type {PlotlyObject[]} */
  const traces = [];
  let points = 0;
  for (const c of curves) {
    traces.push({
      type: "scatter",
      mode: "lines",
      x: c.steps,
      y: c.values,
      name,
      legendgroup: group,
      showlegend: false,
      line: { width: 1, color },
      opacity: 0.35,
      hovertemplate: `#${c.runId} seed ${c.seed}: %{y:.2f}<extra>${name}</extra>`,
    });
    points += c.steps.length;
  }
  const agg = aggregate(curves);
  if (!agg.steps.length) return { traces, points };
  const edge = (/** @type {number} */ sign) => agg.mean.map((v, i) => v + sign * agg.std[i]);
  const band = {
    type: "scatter",
    mode: "lines",
    x: agg.steps,
    hoverinfo: "skip",
    showlegend: false,
    legendgroup: group,
  };
  traces.push({ ...band, y: edge(-1), line: { width: 0, color } });
  traces.push({ ...band, y: edge(1), line: { width: 0, color }, fill: "tonexty", fillcolor: fill });
  traces.push({
    type: "scatter",
    mode: "lines",
    x: agg.steps,
    y: agg.mean,
    line: { width: 2.5, color },
    name: `${name} (n=${curves.length})`,
    legendgroup: group,
    customdata: agg.n,
    hovertemplate: `${name}: %{y:.2f} (n=%{customdata})<extra></extra>`,
  });
  return { traces, points };
}

/** The return chart's references: each expert once (dashed), the random policy (dotted).
 * @param {Pick<GroupAggregate, "expert" | "expert_kind" | "expert_return" | "random_return">[]} groups
 * @returns {RefLine[]}
 */
export function referenceLines(groups) {
  /** @type {RefLine[]} */
  const lines = [];
  const seen = new Set();
  /** @type {number | null} */
  let random = null;
  for (const g of groups) {
    if (g.expert_return !== null && g.expert_return !== undefined && !seen.has(g.expert)) {
      seen.add(g.expert);
      const color = g.expert_kind === "noisy" ? "#ff7f0e" : "#1f77b4";
      lines.push({ y: g.expert_return, color, dash: "dash", label: `${g.expert} expert`, textColor: color });
    }
    if (g.random_return !== null && g.random_return !== undefined) random = g.random_return;
  }
  if (random !== null)
    lines.push({ y: random, color: "#64748b", dash: "dot", label: "random", textColor: "#475569", below: true });
  return lines;
}
