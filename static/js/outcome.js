// @ts-check
// What a run achieved, outcome before process: the normalized score (return − random) /
// (expert − random) with the raw return, then the collapse verdict the server computed once
// from the whole latent phase (ilpo.summary.CollapseVerdict). Pure: no DOM, unit-tested.
import { TERMINAL, fmtNum, fmtReturn } from "./format.js";
import { fieldLabel } from "./labels.js";

/** @typedef {import("./api.js").Run} Run */
/** @typedef {import("./api.js").RunConfigLike} RunConfigLike */
/** @typedef {import("../types/api").CollapseVerdict} CollapseVerdict */
/** @typedef {import("../types/api").CollapseEvidence} CollapseEvidence */
/** @typedef {import("../types/api").LiveFlags} LiveFlags */
/** A run, or as much of one as a caller has (the stream's and the tests' partial runs).
 *  @typedef {Partial<Pick<Run, "id" | "status" | "config" | "summary" | "final_return" | "live" | "method" | "progress" | "updated_at">>} RunLike */
/** A collapse verdict as summaries hold it: older ones lack fields (`state`, `onset_step`...).
 *  @typedef {Partial<CollapseVerdict>} CollapseLike */
/** @typedef {"ok" | "warn" | "bad" | "none"} Level */
/**
 * @typedef {object} Outcome
 * @property {Level} level
 * @property {number | null} score
 * @property {number | null} ret
 * @property {string} text
 * @property {string} title
 * @property {string} [words]
 */

/** @param {RunLike} run @returns {RunConfigLike} */
const cfg = (run) => run.config || {};

/** Scores at or above GOOD imitate the expert; at or below POOR they are no better than random. */
export const GOOD = 0.8;
export const POOR = 0.2;

/**
 * @param {RunLike} run
 * @returns {{ n: number | null, text: string, title: string }}
 */
export function latentsOf(run) {
  /** @type {Partial<import("../types/api").RunSummary>} */
  const s = run.summary || {};
  if (typeof s.latents === "number" && Number.isInteger(s.latents))
    return { n: s.latents, text: String(s.latents), title: s.latents_source ? `from ${s.latents_source}` : "" };
  const z = cfg(run).latents;
  if (typeof z === "number" && Number.isInteger(z)) return { n: z, text: String(z), title: "" };
  if (z === "auto") return { n: null, text: "auto", title: "chosen by the cluster-count selection (Sec. 6.3)" };
  if (z === "paper") return { n: null, text: "paper", title: "the |Z| of the paper's Table 2" };
  return { n: null, text: "= actions", title: "as many latent actions as real actions (ILPO's default)" };
}

/** The normalized score of a run: the server's, else computed from the summary's returns.
 * @param {RunLike} run
 * @returns {number | null}
 */
export function scoreOf(run) {
  /** @type {Partial<import("../types/api").RunSummary>} */
  const s = run.summary || {};
  if (typeof s.normalized_score === "number") return s.normalized_score;
  const ret = s.final_return ?? run.final_return;
  const e = s.expert_return;
  const r = s.random_return;
  if (typeof ret === "number" && typeof e === "number" && typeof r === "number" && e !== r) return (ret - r) / (e - r);
  return null;
}

/** {level: ok|warn|bad|none, score, ret, text (short), title (one sentence)}.
 * @param {RunLike} run
 * @returns {Outcome}
 */
export function outcomeOf(run) {
  /** @type {Partial<import("../types/api").RunSummary>} */
  const s = run.summary || {};
  const ret = s.final_return ?? run.final_return ?? null;
  const score = scoreOf(run);
  if (score === null) {
    if (ret !== null && ret !== undefined)
      return { level: "none", score, ret, text: `return ${fmtReturn(ret)}`, title: "no expert/random reference" };
    const text = TERMINAL.has(run.status ?? "") ? "no result" : "pending";
    return { level: "none", score, ret, text, title: "the outcome appears when the run is evaluated" };
  }
  /** @type {Level} */
  const level = score >= GOOD ? "ok" : score > POOR ? "warn" : "bad";
  const words =
    level === "ok"
      ? "imitates the expert"
      : level === "warn"
        ? "partly imitates the expert"
        : "no better than a random policy";
  const refs = `expert ${fmtReturn(s.expert_return)}, random ${fmtReturn(s.random_return)}`;
  return {
    level,
    score,
    ret,
    text: `${fmtScore(score)} · ${fmtReturn(ret)}`,
    title: `normalized score ${fmtScore(score)} (0 = random, 1 = expert): return ${fmtReturn(ret)}, ${refs}: ${words}`,
    words,
  };
}

/** @param {number | null | undefined} score */
export function fmtScore(score) {
  if (score === null || score === undefined || !Number.isFinite(score)) return "–";
  return score.toFixed(2);
}

/** @type {Record<string, [Level, string]>} */
const STATE_FLAG = {
  healthy: ["ok", "no collapse"],
  intermittent: ["warn", "intermittent"],
  recovered: ["warn", "recovered"],
  collapsed: ["bad", "collapsed"],
  uninformative: ["warn", "diverse but useless"],
  "not-run": ["none", "not run"],
};

/** {level: ok|warn|bad|none, text, title, state}; `live` defaults to the run's own `live` flags
 *  ({unique_latents, collapsed}: the last points of those series) while it runs. A healthy
 *  latent phase is shown neutral, not green, when the outcome is no better than random.
 * @param {RunLike} run
 * @param {LiveFlags | null | undefined} [live]
 * @returns {{ level: Level, text: string, title: string, state: string | null }}
 */
export function collapseState(run, live = run.live) {
  const c = run.summary?.collapse;
  if (c) {
    const state = c.state || (c.collapsed ? "collapsed" : c.ever_collapsed ? "recovered" : "healthy");
    let [level, text] = STATE_FLAG[state] || ["none", state];
    if (level === "ok" && outcomeOf(run).level === "bad") level = "none";
    const share =
      typeof c.collapsed_fraction === "number"
        ? ` (${Math.round(c.collapsed_fraction * 100)}% of batches at the line)`
        : "";
    return { level, text, title: `${c.verdict}${state === "healthy" ? "" : share}`, state };
  }
  if (live && run.status === "running") {
    if (live.collapsed)
      return {
        level: "bad",
        text: "collapsing",
        title: "the collapse detector flags the latent policy now",
        state: "live",
      };
    const unique = live.unique_latents;
    if (unique !== undefined && unique !== null) {
      const level = unique <= (cfg(run).collapse?.threshold ?? 1) ? "warn" : "none";
      return {
        level,
        text: `${unique.toFixed(1)} z/batch`,
        title: "unique latent actions per batch (last point); the verdict comes from the whole phase at the end",
        state: "live",
      };
    }
  }
  return { level: "none", text: "–", title: "", state: null };
}

/** Number.isFinite, narrowing: a number, not NaN or infinite.
 * @param {unknown} v
 * @returns {v is number}
 */
const finite = (v) => Number.isFinite(v);

/**
 * The one collapse onset step the run page quotes: the step the verdict's own sentence names
 * (ilpo.diagnostics.collapse.CollapseDetector.verdict), as the server sends it
 * (`onset_step`). Older summaries without that field: a collapsed run: the start of its
 * current streak at the line (the unique latents' `since`) or, collapsed by a quorum of
 * signals, the earliest `since` of the flagged voting signals; a recovered run: its first
 * collapse (`first_collapse_step`, else `alarm_step`). Summaries without those fields: the
 * step in the verdict's sentence. Null without a collapse. The other steps a summary holds
 * (each signal's `since` and `first_flagged_step`, `alarm_step`) are evidence, not onsets.
 * @param {CollapseLike | null | undefined} c  `summary.collapse`
 * @returns {number | null}
 */
export function collapseOnset(c) {
  if (!c || (c.state !== "collapsed" && c.state !== "recovered")) return null;
  // The server's own onset (CollapseVerdict.onset_step). What follows derives the same step
  // for summaries written before the field existed; keep it only for those.
  if (finite(c.onset_step)) return c.onset_step;
  const ev = c.evidence || [];
  if (c.state === "collapsed") {
    const unique = ev.find((e) => e.signal === "unique_latents");
    if (unique?.flagged && finite(unique.since)) return unique.since;
    const since = ev
      .filter((e) => e.signal !== "unique_latents" && e.votes && e.flagged && finite(e.since))
      .map((e) => /** @type {number} */ (e.since));
    if (since.length) return Math.min(...since);
  } else {
    const first = c.first_collapse_step || c.alarm_step;
    if (finite(first)) return first;
  }
  const m = /(?:since|from) step (\d+)/.exec(c.verdict || "");
  return m ? Number(m[1]) : null;
}

/** The collapse detector's signal identifiers, as the server's sentences name them. */
const SIGNALS = [
  "unique_latents",
  "perplexity",
  "dead_latents",
  "mutual_information",
  "mode_separation",
  "choice_winner_gap",
  "probe_nmi",
];
const SIGNAL_RE = new RegExp(`\\b(${SIGNALS.join("|")})\\b`, "g");

/** A signal's name in words ("mutual_information" → "Mutual information").
 * @param {string} id
 */
export function signalLabel(id) {
  return fieldLabel(id);
}

/** A server sentence with the signals' identifiers in words (issue 29 item 14).
 * @param {unknown} text
 */
export function inWords(text) {
  return String(text ?? "").replace(SIGNAL_RE, (id) => {
    const label = signalLabel(id);
    return label[0].toLowerCase() + label.slice(1);
  });
}

/** The summary's collapse rows: [label, value, title]; the onset is the verdict's one step,
 *  never `first_collapse_step` or `alarm_step` beside it (issue 29 item 10).
 * @param {CollapseLike | null | undefined} c
 * @returns {[string, string, string][]}
 */
export function collapseRows(c) {
  if (!c) return [];
  /** @type {[string, string, string][]} */
  const rows = [["Collapse", `${c.state}: ${inWords(c.verdict)}`, "the collapse verdict of the whole latent phase"]];
  const onset = collapseOnset(c);
  if (onset !== null)
    rows.push([
      "Collapse onset",
      `step ${onset}`,
      c.state === "recovered"
        ? "the first collapse (it recovered after)"
        : "the start of the collapse the run ended in",
    ]);
  rows.push([
    "Batches at the line",
    `${Math.round((c.collapsed_fraction ?? 0) * 100)}% of ${fmtNum(c.steps)}`,
    "share of latent batches with at most the threshold of unique latent actions",
  ]);
  return rows;
}

/** The alert's sentence after its bold "Mode collapse": the verdict's onset once the run has
 *  a verdict, else the live event's message (without its own "mode collapse").
 * @param {RunLike} run
 * @param {string} message
 */
export function collapseAlertSentence(run, message) {
  const c = run.summary?.collapse;
  const onset = collapseOnset(c);
  if (c?.state === "collapsed" && onset !== null) {
    const share =
      typeof c.flagged_fraction === "number"
        ? `; ${Math.round(c.flagged_fraction * 100)}% of the latent batches were in a collapse`
        : "";
    return ` since step ${onset}${share} (the verdict of the whole latent phase).`;
  }
  const text = inWords(message)
    .replace(/^\s*mode collapse\b[:,]?\s*/i, "")
    .trim();
  return text ? ` ${text}` : "";
}

/** The alert's evidence: each flagged signal with its own streak, labelled as evidence (the
 *  onset is the verdict's, above).
 * @param {CollapseLike | null | undefined} c
 * @returns {string[]}
 */
export function evidenceLines(c) {
  return (c?.evidence || [])
    .filter((e) => e.flagged)
    .map((e) => {
      const value = e.value === null || e.value === undefined ? "–" : Number(e.value).toPrecision(3);
      const since = Number.isFinite(e.since) ? `; evidence: flagged since step ${e.since}` : "";
      return `${signalLabel(e.signal)} ${value} (rule ${e.rule}${since})`;
    });
}

/** An event as the events card lists it: a collapse event is the live alarm (its step is when
 *  the alarm fired, not the collapse's onset, which is the verdict's).
 * @param {{ kind: string, message: string }} ev
 */
export function eventWords(ev) {
  if (ev.kind === "collapse")
    return {
      kind: "alarm",
      message: inWords(ev.message).replace(/^\s*mode collapse at\b/i, "alarm raised at"),
    };
  if (ev.kind === "recovered") return { kind: ev.kind, message: inWords(ev.message) };
  return { kind: ev.kind, message: ev.message };
}

/** @param {RunLike} run */
export function collapseRank(run) {
  const state = collapseState(run).state;
  /** @type {Record<string, number>} */
  const rank = { collapsed: 5, uninformative: 4, recovered: 3, intermittent: 2, healthy: 1 };
  return (state !== null && rank[state]) || 0;
}

/** The run page's verdict card: outcome first, then the collapse verdict of the whole phase.
 * @param {RunLike} run
 * @param {{ lastUnique?: number | null, flagged?: boolean, alerted?: boolean, ilpo?: boolean }} [opts]
 * @returns {{ level: Level, head: string, text: string, plain?: boolean }}
 */
export function runVerdict(run, { lastUnique = null, flagged = false, alerted = false, ilpo = true } = {}) {
  const out = outcomeOf(run);
  const col = collapseState(run);
  const c = run.summary?.collapse;
  /** @param {string} t */
  const cap = (t) => (t ? t[0].toUpperCase() + t.slice(1) : t);
  if (!ilpo && out.score === null && !c) {
    // an external run of another method: no ILPO outcome or collapse verdict to wait for
    return {
      level: "none",
      head: "External run",
      text: `${run.method ? `Method ${run.method}, logged` : "Logged"} by its own script: its metrics are drawn below, one panel per namespace. A normalized score appears if its summary reports its final, expert and random returns.`,
      plain: true,
    };
  }
  if (out.score !== null) {
    const head =
      out.level === "ok"
        ? "Imitation succeeded"
        : out.level === "warn"
          ? "Imitation partly succeeded"
          : "Imitation failed";
    let why = "";
    if (c?.state === "collapsed") why = " Mode collapse explains it:";
    else if (c?.state === "recovered") why = " The latent policy collapsed for a while:";
    else if (out.level === "bad")
      why =
        " The latent phase did not collapse, so the failure lies elsewhere (e.g. transitions that do not cluster by action, Sec. 6.2, or too small a budget):";
    const level = out.level === "ok" && (col.level === "bad" || col.level === "warn") ? "warn" : out.level;
    return {
      level,
      head: `${head}: score ${fmtScore(out.score)}`,
      text: `Return ${fmtReturn(out.ret)} against the expert's ${fmtReturn(run.summary?.expert_return)} and a random policy's ${fmtReturn(run.summary?.random_return)} (score 1 = expert, 0 = random).${why}${c ? ` ${cap(verdictWords(c, why))}.` : ""}`,
    };
  }
  if (c) return { level: col.level, head: cap(col.text), text: `${cap(inWords(c.verdict))}.` };
  if (flagged && alerted) {
    // the red collapse alert above says it (one red box, not two: issue 29 item 10)
    return {
      level: "warn",
      head: "Outcome pending",
      text: "The collapse alert above has the live verdict; the score and the collapse verdict of the whole phase appear when the run is evaluated.",
    };
  }
  if (flagged) {
    return {
      level: "bad",
      head: "Mode collapse detected",
      text: "The latent policy has picked one latent action per batch for a whole detector window; the verdict for the whole phase comes when it ends.",
    };
  }
  if (lastUnique !== null && run.status === "running") {
    return {
      level: lastUnique <= (cfg(run).collapse?.threshold ?? 1) ? "warn" : "none",
      head: "Training",
      text: `The latent policy uses ${fmtNum(lastUnique)} latent action(s) per batch right now. The outcome and the collapse verdict of the whole phase appear when the run is evaluated.`,
    };
  }
  if (TERMINAL.has(run.status ?? ""))
    return { level: "none", head: "No result", text: `The run ${run.status} before it was evaluated.` };
  return {
    level: "none",
    head: "Outcome pending",
    text: "The score (return against expert and random) and the collapse verdict appear when the run is evaluated.",
  };
}

/** The verdict's sentence in words, without a leading "mode collapse:" after "Mode collapse
 *  explains it:" (it read "Mode collapse explains it: Mode collapse: the latent ...").
 * @param {CollapseLike} c
 * @param {string} why
 */
function verdictWords(c, why) {
  const text = inWords(c.verdict);
  return /mode collapse/i.test(why) ? text.replace(/^\s*mode collapse\b[:,]?\s*/i, "") : text;
}

/** Applies an all-jobs stream `progress` message to a run; false when it does not apply.
 * @param {RunLike | null | undefined} run
 * @param {import("../types/api").Progress & { live?: LiveFlags | null }} d
 */
export function applyProgress(run, d) {
  if (!run || TERMINAL.has(run.status ?? "")) return false; // the final status has the last word
  run.progress = { phase: d.phase, step: d.step, total: d.total, fraction: d.fraction };
  if (d.live) run.live = { ...(run.live || {}), ...d.live };
  return true;
}

/** Applies an all-jobs stream `event` message (collapse / recovered set the live flag).
 * @param {RunLike | null | undefined} run
 * @param {{ kind: string }} d
 */
export function applyEvent(run, d) {
  if (!run || TERMINAL.has(run.status ?? "") || (d.kind !== "collapse" && d.kind !== "recovered")) return false;
  run.live = { ...(run.live || {}), collapsed: d.kind === "collapse" };
  return true;
}

/** The list read again, merged with what the stream brought meanwhile: a run the stream
 *  updated after the list was read keeps the stream's version; runs newer than the list
 *  (created meanwhile) stay.
 * @template {{ id: number, updated_at: number }} R
 * @param {Map<number, R>} held
 * @param {R[]} items
 * @returns {Map<number, R>}
 */
export function mergeRuns(held, items) {
  /** @type {Map<number, R>} */
  const out = new Map();
  for (const r of items) {
    const mine = held.get(r.id);
    out.set(r.id, mine && mine.updated_at > r.updated_at ? mine : r);
  }
  const newest = items.reduce((m, r) => Math.max(m, r.id), 0);
  for (const [id, r] of held) if (id > newest && !out.has(id)) out.set(id, r);
  return out;
}
