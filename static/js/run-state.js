// @ts-check
// Pure: what the run page derives from a run and its series (no DOM, no fetch; unit-tested).
import { TERMINAL } from "./format.js";
import { latentsOf } from "./outcome.js";

const USAGE_KEY = /^latent\/usage\/\d+$/;
const FLIPS = new Set(["collapse", "recovered"]);

/** @typedef {import("./api.js").Run} Run */
/** @typedef {import("../types/api").EventPublic} EventPublic */
/** An event as the page holds it: the stored ones, or live ones without an id yet.
 *  @typedef {Omit<EventPublic, "id"> & { id?: number }} RunEvent */
/**
 * @typedef {object} ChartContext
 * @property {number | null} Z
 * @property {string | null | undefined} method
 * @property {number} threshold
 * @property {number | undefined} finalEpisodes
 * @property {number | null} [expert]
 * @property {string} [expertNote]
 * @property {number | null} [random]
 * @property {boolean} [finished]  the run has ended: an empty chart will stay empty
 */

/**
 * The context every run chart draws with: |Z| (from the summary or config, else from the
 * per-latent usage keys held), the collapse threshold, and the expert / random reference
 * returns (the run's own, else the shipped expert's for this env).
 * @param {Run} run
 * @param {string[]} [keys]  the metric keys held
 * @param {number | null} [shippedExpert]
 * @returns {ChartContext}
 */
export function chartContext(run, keys = [], shippedExpert = undefined) {
  const cfg = run.config || {};
  /** @type {Partial<import("../types/api").RunSummary>} */
  const s = run.summary || {};
  let Z = latentsOf(run).n;
  if (!Z) {
    const zs = keys.filter((k) => USAGE_KEY.test(k));
    if (zs.length) Z = zs.length;
  }
  /** @type {ChartContext} */
  const ctx = {
    Z,
    method: run.method,
    threshold: cfg.collapse?.threshold ?? 1,
    finalEpisodes: cfg.remap?.final_episodes,
    finished: TERMINAL.has(run.status),
  };
  if (s.expert_return !== undefined) {
    ctx.expert = s.expert_return;
    ctx.expertNote = cfg.expert === "noisy" ? `noisy expert, ${cfg.remap?.final_episodes ?? "?"} episodes` : "";
    ctx.random = s.random_return;
  } else if (shippedExpert !== undefined) {
    ctx.expert = shippedExpert;
    ctx.expertNote = "shipped PPO, deterministic";
  }
  return ctx;
}

/** @param {{values: (number | null)[]} | undefined} s */
const last = (s) => (s?.values.length ? s.values[s.values.length - 1] : null);

/**
 * What the verdict card adds to the stored summary while a run trains: the last
 * `latent/unique_latents` value and whether the run is flagged collapsed now (the last
 * `latent/collapsed` point, or the last collapse / recovered event).
 * @param {{get(key: string): {values: (number | null)[]} | undefined}} series  the SeriesStore (or a Map)
 * @param {RunEvent[]} events
 */
export function verdictSignals(series, events) {
  /** @type {RunEvent | null} */
  let lastFlip = null;
  for (const e of events) if (FLIPS.has(e.kind)) lastFlip = e;
  return {
    lastUnique: last(series.get("latent/unique_latents")),
    flagged: last(series.get("latent/collapsed")) === 1 || lastFlip?.kind === "collapse",
  };
}

/** @param {{ kind: string }} ev */
export function isFlip(ev) {
  return FLIPS.has(ev.kind);
}

/** Adds an event to the time-sorted list unless it is already there; false when it was.
 * @param {RunEvent[]} events
 * @param {RunEvent} ev
 */
export function addEventTo(events, ev) {
  if (events.some((e) => e.time === ev.time && e.message === ev.message)) return false;
  events.push(ev);
  events.sort((a, b) => a.time - b.time);
  return true;
}

/** The log text kept in the page: the last `lines` lines of what was read so far.
 * @param {string} held
 * @param {string} more
 */
export function logTail(held, more, lines = 400) {
  return (held + more).split("\n").slice(-lines).join("\n");
}
