// @ts-check
// Pure: which panels the run page shows beyond ILPO's own, in which order, and what the phase
// checklist may claim (issue 29 items 5 and 6). No DOM, no fetch; unit-tested in tests/js/.
//
// - Every logged key is drawn: the keys ILPO's panels do not draw get one panel per namespace
//   (the part of the key before its first "/"), after ILPO's panels.
// - The user adds panels of chosen keys; they are kept in the URL (`?panels=a/b,a/c;d/e`).
// - While ILPO-MP clusters and pre-trains, the pre-training panel leads the page; latent
//   learning's diagnostics lead again once it starts.
// - An external run that is not ILPO shows no ILPO placeholders and no phase checklist, and
//   an external ILPO run ticks only the phases it reported.
import { countTickStep, PHASE_LABEL, PHASES, TERMINAL, fmtNum } from "./format.js";

/** @typedef {import("./outcome.js").RunLike} RunLike */
/** @typedef {RunLike & { external?: boolean, started_at?: number | null }} PanelRun */
/** @typedef {{ steps: number[], values: (number | null)[] }} HeldSeries */

/** The methods whose runs have ILPO's phases and panels. */
export const ILPO_METHODS = new Set(["ilpo", "ilpo-mp", "guided"]);

/** The namespaces ILPO's phases log under, in the order the phases run. */
export const ILPO_NAMESPACES = ["pretrain", "latent", "remap", "eval"];

/** The metric namespace of a key: the part before its first "/" ("" for a key without one).
 * @param {string} key
 */
export function namespaceOf(key) {
  const i = String(key).indexOf("/");
  return i < 0 ? "" : key.slice(0, i);
}

/** The namespaces only ILPO's phases log under (`eval/` is anyone's). */
const ILPO_OWN = new Set(["pretrain", "latent", "remap"]);

/** Whether a run has ILPO's phases: every managed run, an external run of an ILPO method, or
 *  one that logs under ILPO's own namespaces (pretrain/, latent/, remap/).
 * @param {PanelRun} run
 * @param {string[]} [keys]
 */
export function isIlpoRun(run, keys = []) {
  if (!run.external) return true;
  if (ILPO_METHODS.has(run.method ?? "")) return true;
  return keys.some((k) => ILPO_OWN.has(namespaceOf(k)));
}

const NS_RANK = (/** @type {string} */ ns) => {
  const i = ILPO_NAMESPACES.indexOf(ns);
  return i < 0 ? ILPO_NAMESPACES.length : i;
};

/**
 * One panel per namespace of the keys that `drawn` says no ILPO panel draws: ILPO's own
 * namespaces in phase order first, then the others by name.
 * @param {string[]} keys
 * @param {(key: string) => boolean} drawn
 * @returns {{id: string, ns: string, keys: string[]}[]}
 */
export function namespacePanels(keys, drawn) {
  /** @type {Map<string, string[]>} */
  const by = new Map();
  for (const k of keys) {
    if (drawn(k)) continue;
    const ns = namespaceOf(k);
    const ks = by.get(ns) ?? [];
    by.set(ns, ks);
    ks.push(k);
  }
  return [...by.entries()]
    .sort(([a], [b]) => NS_RANK(a) - NS_RANK(b) || a.localeCompare(b))
    .map(([ns, ks]) => ({ id: nsPanelId(ns), ns, keys: ks.sort(naturalOrder) }));
}

/** @param {string} ns */
export function nsPanelId(ns) {
  return `ns-${ns || "none"}`;
}

/** A namespace panel's title: the run's own names for its own namespaces.
 * @param {string} ns
 * @param {boolean} ilpo
 */
export function nsPanelTitle(ns, ilpo) {
  if (ilpo && ILPO_NAMESPACES.includes(ns)) return `Other ${PHASE_WORD[ns]} metrics (${ns}/…)`;
  return ns ? `${ns}/… metrics` : "Metrics without a namespace";
}

/** @type {Record<string, string>} */
const PHASE_WORD = { pretrain: "pre-training", latent: "latent learning", remap: "remapping", eval: "evaluation" };

/** What ILPO's bookkeeping keys mean, for the legends of the namespace panels. */
/** @type {Record<string, string>} */
const KEY_LABELS = {
  "pretrain/epoch": "epoch",
  "pretrain/progress": "share of pre-training done",
  "latent/epoch": "epoch",
  "latent/progress": "share of latent learning done",
  "latent/collapsed": "collapse flag (1 = unique latents at the line)",
  "latent/alarm": "collapse alarm (1 = raised)",
  "latent/probe_purity": "probe purity (expert actions)",
  "remap/progress": "share of remapping done",
  "eval/mean_return": "mean greedy return",
};

/** A key's name in a panel's legend: ILPO's own keys in words, others without the namespace
 *  the panel's title already names (`train/loss` → `loss`).
 * @param {string} key
 * @param {string} [ns]
 */
export function keyLabel(key, ns = namespaceOf(key)) {
  if (KEY_LABELS[key]) return KEY_LABELS[key];
  const idle = /^latent\/idle\/(\d+)$/.exec(key);
  if (idle) return `steps since z = ${idle[1]} was chosen`;
  return ns && key.startsWith(`${ns}/`) ? key.slice(ns.length + 1) : key;
}

/**
 * The keys to draw on a second (right) axis: those whose largest magnitude is below a
 * hundredth of the panel's largest (a learning rate beside a loss), when some stay left.
 * @param {Record<string, (number | null)[]>} values  each key's values (null: not finite, as stored)
 * @returns {Set<string>}
 */
export function rightAxisKeys(values, ratio = 100) {
  /** @param {number | null} v @returns {v is number} */
  const finite = (v) => Number.isFinite(v);
  /** @type {[string, number][]} */
  const mag = Object.entries(values).map(([k, vs]) => [k, Math.max(0, ...vs.filter(finite).map(Math.abs))]);
  const top = Math.max(0, ...mag.map(([, m]) => m));
  const small = mag.filter(([, m]) => m > 0 && m * ratio < top).map(([k]) => k);
  return new Set(small.length && small.length < mag.length ? small : []);
}

// ------------------------------------------------------------------ user-added panels (URL)

/** @type {Record<string, string>} */
const ESC = { "%": "%25", ",": "%2C", ";": "%3B" };

/** @param {string} key */
function escapeKey(key) {
  return key.replace(/[%,;]/g, (c) => ESC[c]);
}

/** @param {string} text */
function unescapeKey(text) {
  return text.replace(/%(25|2C|3B)/gi, (m) => decodeURIComponent(m));
}

/** The `panels` URL parameter: panels separated by ";", their keys by "," (each escaped).
 * @param {string[][]} panels
 */
export function serializePanels(panels) {
  return panels
    .filter((keys) => keys.length)
    .map((keys) => keys.map(escapeKey).join(","))
    .join(";");
}

/** The user's panels from the `panels` URL parameter (empty and repeated panels dropped).
 * @param {string | null | undefined} text
 * @returns {string[][]}
 */
export function parsePanels(text) {
  if (!text) return [];
  /** @type {string[][]} */
  const out = [];
  const seen = new Set();
  for (const part of String(text).split(";")) {
    const keys = [
      ...new Set(
        part
          .split(",")
          .map((k) => unescapeKey(k).trim())
          .filter(Boolean),
      ),
    ];
    const id = JSON.stringify(keys);
    if (keys.length && !seen.has(id)) {
      seen.add(id);
      out.push(keys);
    }
  }
  return out;
}

/** The value as it goes into the page's address: readable ("/" and the separators kept).
 * @param {string[][]} panels
 */
export function panelsParam(panels) {
  return encodeURIComponent(serializePanels(panels)).replace(/%2F/gi, "/").replace(/%2C/gi, ",").replace(/%3B/gi, ";");
}

/** A user panel's title: its keys.
 * @param {string[]} keys
 */
export function userPanelTitle(keys) {
  return keys.join(" · ");
}

// ------------------------------------------------------------------ what leads the page

const EARLY = new Set(["dataset", "clustering", "pretrain"]);

/** The chart that leads the page now: pre-training while a mode-prior run has not reached
 *  latent learning (item 6), else none (ILPO's order: latent learning's diagnostics first).
 * @param {PanelRun} run
 * @param {string[]} [keys]
 * @returns {string | null}
 */
export function leadChart(run, keys = []) {
  if (run.method === "ilpo" || !ILPO_METHODS.has(run.method ?? "")) return null;
  if (TERMINAL.has(run.status ?? "") || keys.some((k) => namespaceOf(k) === "latent")) return null;
  const phase = run.progress?.phase;
  if (run.status === "queued" || !phase) return run.status === "running" ? "pretrain-loss" : null;
  return EARLY.has(phase) ? "pretrain-loss" : null;
}

/** The ids in page order with `lead` moved first.
 * @param {string[]} ids
 * @param {string | null | undefined} lead
 */
export function chartOrder(ids, lead) {
  if (!lead || !ids.includes(lead)) return ids.slice();
  return [lead, ...ids.filter((id) => id !== lead)];
}

/** @param {HeldSeries | undefined} s */
const lastOf = (s) => (s?.values.length ? s.values[s.values.length - 1] : null);
/** @param {number | null} v */
const fmtLoss = (v) =>
  v === null || !Number.isFinite(v) ? "–" : Math.abs(v) >= 0.01 ? v.toFixed(3) : v.toPrecision(3);

/**
 * The line above the leading pre-training chart: the phase now, its progress and the last
 * pre-training loss (item 6). Null once the chart no longer leads.
 * @param {PanelRun} run
 * @param {{get(key: string): HeldSeries | undefined, keys?: () => Iterable<string>}} series
 * @param {number} [now]  seconds since the epoch
 */
export function phaseNow(run, series, now = Date.now() / 1000) {
  if (leadChart(run, [...(series.keys?.() || [])]) !== "pretrain-loss") return null;
  /** @type {import("../types/api").Progress} */
  const p = run.progress || {};
  const phase = p.phase || "starting";
  const loss = lastOf(series.get("pretrain/loss_total"));
  const acc = lastOf(series.get("pretrain/label_accuracy"));
  const lossStep = series.get("pretrain/loss_total")?.steps.at(-1);
  const parts = [];
  if (phase === "pretrain") {
    const of = p.total ? ` step ${fmtNum(p.step ?? 0)} of ${fmtNum(p.total)}` : "";
    const pct = p.fraction !== null && p.fraction !== undefined ? ` (${Math.round(p.fraction * 100)}%)` : "";
    parts.push(`Now: pre-training${of}${pct}`);
  } else if (phase === "clustering") {
    parts.push("Now: clustering the expert transitions (Ward on Δ = s' − s, Sec. 4.2): no step count");
  } else if (phase === "dataset") {
    const of = p.total ? ` ${fmtNum(p.step ?? 0)} of ${fmtNum(p.total)}` : "";
    parts.push(`Now: preparing the demonstrations${of}`);
  } else parts.push(`Now: ${PHASE_LABEL[phase] || phase}`);
  if (loss !== null)
    parts.push(`L_pretrain ${fmtLoss(loss)}${lossStep !== undefined ? ` at step ${fmtNum(lossStep)}` : ""}`);
  if (acc !== null) parts.push(`label accuracy ${(acc * 100).toFixed(0)}%`);
  if (run.started_at && run.status === "running")
    parts.push(`running for ${fmtSeconds(Math.max(0, now - run.started_at))}`);
  return parts.join(" · ");
}

/** @param {number} s */
function fmtSeconds(s) {
  if (s < 60) return `${Math.round(s)} s`;
  const m = Math.floor(s / 60);
  return `${m} min ${String(Math.round(s - 60 * m)).padStart(2, "0")} s`;
}

// ------------------------------------------------------------------ the phase checklist

/** @type {Record<string, string>} */
const PHASE_KEYS = { pretrain: "pretrain", latent: "latent", remap: "remap", eval: "eval" };

/**
 * The stepper's phases and their states (done, current, stopped, pending, unreported), or
 * null for a run without ILPO's phases (an external run of another method: no checklist).
 * A managed run's phases before the current one (every one, once it succeeded) are done; an
 * external run's phase is done only when it reported it: points under the phase's namespace
 * (dataset and clustering: the summary's dataset and cluster sizes).
 * @param {PanelRun} run
 * @param {string[]} [keys]
 * @returns {{ phase: string, label: string, state: string, fraction: number | null }[] | null}
 */
export function phaseSteps(run, keys = []) {
  if (!isIlpoRun(run, keys)) return null;
  const method = run.method ?? run.config?.method;
  const phases = PHASES.filter((p) => (method === "ilpo" ? p !== "clustering" && p !== "pretrain" : true));
  /** @type {import("../types/api").Progress} */
  const p = run.progress || {};
  const current = phases.indexOf(/** @type {string} */ (p.phase));
  const namespaces = new Set(keys.map((k) => namespaceOf(k)));
  /** @type {Partial<import("../types/api").RunSummary>} */
  const s = run.summary || {};
  const reported = (/** @type {string} */ ph) =>
    ph === "dataset"
      ? Boolean(s.dataset)
      : ph === "clustering"
        ? Boolean(s.cluster_sizes)
        : namespaces.has(PHASE_KEYS[ph]);
  return phases.map((ph, i) => {
    let state = "pending";
    if (run.external) {
      if (i === current && !TERMINAL.has(run.status ?? "")) state = "current";
      else if (reported(ph)) state = "done";
      else if (TERMINAL.has(run.status ?? "")) state = "unreported";
    } else if (run.status === "succeeded" || (current >= 0 && i < current)) state = "done";
    else if (i === current) state = run.status === "running" || run.status === "queued" ? "current" : "stopped";
    const fraction =
      state === "current" && typeof p.fraction === "number" && Number.isFinite(p.fraction) ? p.fraction : null;
    return { phase: ph, label: PHASE_LABEL[ph], state, fraction };
  });
}

/** @param {string} a @param {string} b */
function naturalOrder(a, b) {
  return a.localeCompare(b, "en", { numeric: true });
}

/**
 * The right axis of a count (dead latents, at most |Z|): never below 0, whole-number ticks
 * ("0.5 dead latents" and "-1" read as nonsense; issue 29 item 14).
 * @param {number | null | undefined} Z  |Z| when known
 */
export function countAxis(Z) {
  const base = { rangemode: "nonnegative", tickmode: "linear", tick0: 0, tickformat: "d" };
  if (typeof Z !== "number" || !Number.isInteger(Z) || Z < 1) return { ...base, dtick: 1 };
  return { ...base, range: [0, Z + 0.3], dtick: countTickStep(Z) };
}

/** The picker's keys grouped by namespace (ILPO's in phase order first, then by name).
 * @param {string[]} keys
 */
export function pickerGroups(keys) {
  return namespacePanels(keys, () => false).map(({ ns, keys: ks }) => ({ ns, keys: ks }));
}

/** Which axis each collapse signal goes on: fractions and nats left; dead latents (a count)
 * right, or left when nothing else is (plotly drops the first overlay's trace over an empty
 * main axis); the generator's mode separation (a distance) on the next axis.
 * @param {string[]} keys
 * @returns {Record<string, string>}
 */
export function signalAxes(keys) {
  const DEAD = "latent/dead_latents";
  const SEP = "latent/mode_separation";
  const left = keys.some((k) => k !== DEAD && k !== SEP);
  const dead = keys.includes(DEAD);
  const next = (/** @type {number} */ n) => (n === 0 ? "y" : `y${n + 1}`);
  /** @type {Record<string, string>} */
  const axes = {};
  let n = left ? 1 : 0;
  if (dead) axes[DEAD] = next(n++);
  if (keys.includes(SEP)) axes[SEP] = next(n++);
  return axes;
}
