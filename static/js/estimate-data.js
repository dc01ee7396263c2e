// @ts-check
// What a run or sweep will cost, in words (POST /api/estimate's reply, app/estimate.py). Pure:
// node-tested in tests/js/estimate.test.js.

/** Milliseconds after the last edit before the forms ask for a new estimate. */
export const DEBOUNCE_MS = 400;

/** @typedef {import("../types/api").CostEstimate} CostEstimate */
/** @typedef {import("../types/api").PhaseEstimate} PhaseEstimate */
/** @typedef {{phase: PhaseEstimate["phase"], label: string, seconds: number, text: string, basis: string}} PhaseRow */

/** @type {Record<PhaseEstimate["phase"], string>} */
export const PHASE_LABELS = {
  dataset: "recording",
  clustering: "clustering",
  pretrain: "pre-training",
  latent: "latent learning",
  remap: "remapping",
  eval: "evaluation",
  overhead: "worker start",
};

/** `45 s`, `12 min`, `2.4 h` (as the server's summary words it).
 * @param {number} seconds
 */
export function fmtSeconds(seconds) {
  if (!Number.isFinite(seconds)) return "–";
  if (seconds < 90) return `${Math.max(1, Math.round(seconds))} s`;
  if (seconds < 90 * 60) return `${Math.round(seconds / 60)} min`;
  return `${(seconds / 3600).toFixed(1)} h`;
}

/** Where a phase's rate came from, in a few words.
 * @param {Pick<PhaseEstimate, "runs" | "basis"> & { engine?: string }} phase
 */
export function basisText(phase) {
  const runs = `${phase.runs} run${phase.runs === 1 ? "" : "s"}`;
  switch (phase.basis) {
    case "measured":
      return `measured: ${runs}`;
    case "other-methods":
      return `measured: ${runs} of other methods`;
    case "other-engine":
      return `measured: ${runs} trained ${phase.engine === "batched" ? "alone" : "batched"}`;
    case "default":
      return "default calibration";
    default:
      return "";
  }
}

/** The phases with work, largest first: [{phase, label, seconds, text, basis}].
 * @param {Pick<CostEstimate, "phases"> & { job_estimates?: CostEstimate["job_estimates"] }} estimate
 * @returns {PhaseRow[]}
 */
export function phaseRows(estimate) {
  const engine = estimate.job_estimates?.[0]?.engine;
  return (estimate.phases || [])
    .filter((p) => p.work > 0)
    .sort((a, b) => b.seconds - a.seconds)
    .map((p) => ({
      phase: p.phase,
      label: PHASE_LABELS[p.phase] || p.phase,
      seconds: p.seconds,
      text: fmtSeconds(p.seconds),
      basis: basisText({ ...p, engine }),
    }));
}

/** The estimate's headline: the server's sentence.
 * @param {{ summary?: string } | null | undefined} estimate
 */
export function headline(estimate) {
  return estimate?.summary || "";
}

/** Why there is no estimate, from the request's error.
 * @param {{ status?: number, message: string } | null | undefined} error  an ApiError
 */
export function unavailableText(error) {
  if (!error) return "";
  if (error.status === 401) return "No estimate yet: the server needs its token (asked when you start).";
  if (error.status === 422) return `No estimate until the form is valid: ${error.message}`;
  return `No estimate: ${error.message}`;
}

/** The New-run form's question above the threshold, or "" below it (or without estimate).
 * @param {CostEstimate | null | undefined} estimate
 */
export function runConfirmText(estimate) {
  if (!estimate?.confirm) return "";
  const runs = `${estimate.members} run${estimate.members === 1 ? "" : "s"}`;
  return `This starts ${runs}: ${costWords(estimate)}. Start ${estimate.members === 1 ? "it" : "them"}?`;
}

/** "about 3.5 h of worker time (3.5 worker-hours), 1.8 h on 2 workers, from ..."
 * @param {{ summary: string }} estimate
 */
export function costWords(estimate) {
  return estimate.summary.replace(/^[^:]*: /, "").replace(/\.$/, "");
}

/** Two request bodies are the same request (key order aside).
 * @param {unknown} a
 * @param {unknown} b
 */
export function sameRequest(a, b) {
  return canonical(a) === canonical(b);
}

/**
 * @param {unknown} value
 * @returns {string}
 */
function canonical(value) {
  if (Array.isArray(value)) return `[${value.map(canonical).join(",")}]`;
  if (value && typeof value === "object")
    return `{${Object.keys(value)
      .sort()
      .map((k) => `${JSON.stringify(k)}:${canonical(/** @type {Record<string, unknown>} */ (value)[k])}`)
      .join(",")}}`;
  return JSON.stringify(value ?? null);
}
