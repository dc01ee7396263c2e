// @ts-check
// Pure helpers shared by every page: formatting, job states, progress. No DOM, no fetch:
// unit-tested with node's built-in test runner (tests/js/).

/**
 * A job as the progress helpers read it: its status, times, progress and config's method.
 * @typedef {{ status: string, started_at?: number | null, finished_at?: number | null, progress?: { phase?: string | null, step?: number | null, total?: number | null, fraction?: number | null } | null, config?: { method?: unknown } | null }} JobLike
 */

/**
 * @param {unknown} value
 * @param {number} [digits]
 */
export function fmtNum(value, digits = 3) {
  if (value === null || value === undefined || Number.isNaN(value)) return "–";
  if (typeof value !== "number") return String(value);
  if (Number.isInteger(value) && Math.abs(value) < 1e6) return value.toLocaleString("en-US");
  const abs = Math.abs(value);
  if (abs !== 0 && (abs < 1e-3 || abs >= 1e6)) return value.toExponential(2);
  return Number(value.toPrecision(digits + 1)).toLocaleString("en-US", { maximumFractionDigits: 4 });
}

/** @param {number | null | undefined} value */
export function fmtReturn(value) {
  if (value === null || value === undefined) return "–";
  return value.toLocaleString("en-US", { maximumFractionDigits: 1, minimumFractionDigits: 1 });
}

/** @param {number | null | undefined} n */
export function fmtBytes(n) {
  if (n === null || n === undefined) return "–";
  const units = ["B", "KiB", "MiB", "GiB"];
  let i = 0;
  while (n >= 1024 && i < units.length - 1) {
    n /= 1024;
    i += 1;
  }
  return `${n.toFixed(i ? 1 : 0)} ${units[i]}`;
}

/** @param {number | null | undefined} seconds */
export function fmtDuration(seconds) {
  if (seconds === null || seconds === undefined || seconds < 0) return "–";
  if (seconds < 60) return `${seconds.toFixed(seconds < 10 ? 1 : 0)} s`;
  const m = Math.floor(seconds / 60),
    s = Math.round(seconds % 60);
  if (m < 60) return `${m} min ${s} s`;
  return `${Math.floor(m / 60)} h ${m % 60} min`;
}

/**
 * @param {number | null | undefined} t  unix seconds
 * @param {number} [now]
 */
export function fmtAgo(t, now = Date.now() / 1000) {
  if (!t) return "–";
  const s = now - t;
  if (s < 5) return "just now";
  if (s < 60) return `${Math.round(s)} s ago`;
  if (s < 3600) return `${Math.round(s / 60)} min ago`;
  if (s < 86400) return `${Math.round(s / 3600)} h ago`;
  return new Date(t * 1000).toLocaleDateString();
}

/** @param {number | null | undefined} t */
export function fmtTime(t) {
  return t ? new Date(t * 1000).toLocaleString() : "–";
}

/** @type {Record<string, string>} */
export const METHOD_LABEL = { ilpo: "ILPO", "ilpo-mp": "ILPO-MP", guided: "Guided ILPO-MP" };
export const PHASES = ["dataset", "clustering", "pretrain", "latent", "remap", "eval"];
/** @type {Record<string, string>} */
export const PHASE_LABEL = {
  dataset: "dataset",
  clustering: "clustering",
  pretrain: "pre-training",
  latent: "latent learning",
  remap: "remapping",
  eval: "evaluation",
  analysis: "analysis",
};
/** @type {Set<string>} */
export const TERMINAL = new Set(["succeeded", "failed", "cancelled", "crashed"]);
/** @type {Set<string>} */
export const ACTIVE = new Set(["queued", "running"]);

/** @param {string | null | undefined} m */
export function methodLabel(m) {
  return (m && METHOD_LABEL[m]) || m || "–";
}

/** @param {JobLike} job */
export function jobProgressText(job) {
  const p = job.progress || {};
  if (job.status === "queued") return "queued";
  if (job.status === "succeeded") {
    return job.finished_at && job.started_at ? `done in ${fmtDuration(job.finished_at - job.started_at)}` : "done";
  }
  if (job.status !== "running") return p.phase ? `${job.status} in ${PHASE_LABEL[p.phase] || p.phase}` : job.status;
  if (!p.phase) return job.status === "running" ? "starting" : "";
  const name = PHASE_LABEL[p.phase] || p.phase;
  if (p.total) return `${name} ${fmtNum(p.step ?? 0)}/${fmtNum(p.total)}`;
  return name;
}

/**
 * Overall fraction of a run across its phases (approximate: equal weight per phase).
 * @param {JobLike} job
 * @returns {number | null}
 */
export function overallFraction(job) {
  if (job.status === "succeeded") return 1;
  const p = job.progress || {};
  if (!p.phase) return job.status === "running" ? 0 : null;
  const cfg = job.config || {};
  const phases = PHASES.filter((ph) => (cfg.method === "ilpo" ? ph !== "clustering" && ph !== "pretrain" : true));
  const i = phases.indexOf(p.phase);
  if (i < 0) return p.fraction ?? null;
  return (i + (p.fraction ?? 0)) / phases.length;
}

/**
 * @template {unknown[]} A
 * @param {(...args: A) => void} fn
 * @param {number} ms
 */
export function debounce(fn, ms) {
  /** @type {ReturnType<typeof setTimeout> | undefined} */
  let t;
  const wrapped = (/** @type {A} */ ...args) => {
    clearTimeout(t);
    t = setTimeout(() => fn(...args), ms);
  };
  wrapped.cancel = () => clearTimeout(t);
  return wrapped;
}

/**
 * Calls fn at most every `ms` (trailing call guaranteed). Works in background tabs.
 * @param {() => void} fn
 * @param {number} ms
 * @returns {(() => void) & { cancel: () => void }}
 */
export function throttle(fn, ms) {
  /** @type {ReturnType<typeof setTimeout> | null} */
  let timer = null;
  let pending = false;
  const run = () => {
    timer = null;
    if (pending) {
      pending = false;
      fn();
      timer = setTimeout(run, ms);
    }
  };
  const wrapped = () => {
    pending = true;
    if (!timer) run();
  };
  wrapped.cancel = () => {
    if (timer !== null) clearTimeout(timer);
    timer = null;
    pending = false;
  };
  return wrapped;
}

/**
 * @param {string | undefined} qs
 * @returns {Record<string, string>}
 */
export function parseQuery(qs) {
  /** @type {Record<string, string>} */
  const out = {};
  for (const [k, v] of new URLSearchParams(qs || "")) out[k] = v;
  return out;
}

/**
 * Time a job has been running (running rows) or ran (finished ones); "–" before it starts.
 * @param {JobLike} job
 * @param {number} [now]
 */
export function fmtElapsed(job, now = Date.now() / 1000) {
  if (!job.started_at) return "–";
  const end = job.finished_at || (job.status === "running" ? now : null);
  return end ? fmtDuration(Math.max(0, end - job.started_at)) : "–";
}

/**
 * What the bar beside it shows, said in words: the whole run's share and the phase's step.
 * @param {JobLike} job
 */
export function progressLabel(job) {
  if (job.status === "queued") return "waiting for a worker";
  const overall = overallFraction(job);
  const pct = overall === null || overall === undefined ? null : `${Math.round(overall * 100)}% of the run`;
  if (job.status !== "running") return [pct, jobProgressText(job)].filter(Boolean).join(" · ");
  const p = job.progress || {};
  const phase = p.phase
    ? `${PHASE_LABEL[p.phase] || p.phase}${p.total ? ` step ${fmtNum(p.step ?? 0)} of ${fmtNum(p.total)}` : ""}`
    : "starting the worker";
  return [pct, phase].filter(Boolean).join(" · ");
}

/**
 * A status word that says what it means: "succeeded" is only the process's clean exit.
 * @type {Record<string, string>}
 */
export const STATUS_TEXT = {
  queued: "queued",
  running: "running",
  succeeded: "finished",
  failed: "failed",
  cancelled: "cancelled",
  crashed: "crashed",
};
/** @type {Record<string, string>} */
export const STATUS_TITLE = {
  succeeded:
    "The worker finished every phase and exited cleanly; the outcome (score, collapse) says whether imitation worked.",
  failed: "The worker stopped with an error.",
  crashed: "The worker died or went silent.",
  cancelled: "Stopped on request.",
  queued: "Waiting for a free worker slot.",
  running: "Training now.",
};

/** Rows (arrays of cells) as RFC 4180 CSV: cells with commas, quotes or newlines are quoted. */
/** @param {unknown[][]} rows */
export function toCSV(rows) {
  /** @param {unknown} v */
  const cell = (v) => {
    if (v === null || v === undefined) return "";
    const s = typeof v === "number" ? (Number.isFinite(v) ? String(v) : "") : String(v);
    return /[",\n\r]/.test(s) ? `"${s.replace(/"/g, '""')}"` : s;
  };
  return rows.map((r) => r.map(cell).join(",")).join("\r\n") + "\r\n";
}

/**
 * The live stream's state in words (LiveStream's onState).
 * @param {string} state
 * @param {{ delay?: number } | null} [info]
 */
export function connText(state, info) {
  if (state === "live") return "live";
  if (state === "reconnecting")
    return info?.delay ? `reconnecting in ${Math.ceil(info.delay / 1000)} s…` : "reconnecting…";
  if (state === "ended") return "finished";
  if (state === "connecting") return "connecting…";
  return state;
}

/** The step of whole-number ticks for a count up to maxZ, about 5 of them or fewer (a |Z| of
 * 20 with a tick per latent stacked its labels into one smear on the sweep page).
 * @param {number} maxZ
 */
export function countTickStep(maxZ) {
  return Math.max(1, Math.ceil(maxZ / 5));
}
