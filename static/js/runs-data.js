// @ts-check
// The runs table's state, pure: what the URL holds (filters, sort, columns), which runs a
// filter shows and in what order, the live messages applied to a held run, the footer's count.
// The page (runs.js) draws it; unit-tested in tests/js/runs-data.test.js.
import { columnById, comparator, DEFAULT_COLUMNS, parseColumns, searchText } from "./columns.js";
import { ACTIVE, TERMINAL } from "./format.js";

/** @typedef {import("./api.js").Run} Run */
/** @template {import("./sse.js").SseEventName} E @typedef {import("./sse.js").SseData<E>} SseData */

/** The status chips: [value, label]; "active" is queued or running. */
export const STATUS_FILTERS = [
  ["", "All"],
  ["active", "Active"],
  ["succeeded", "Finished"],
  ["failed", "Failed"],
  ["crashed", "Crashed"],
  ["cancelled", "Cancelled"],
];

/** Columns sorted newest / largest first when first chosen. */
const DESCENDING = new Set(["id", "created_at", "final_return", "outcome"]);

/**
 * What the URL (and the stored columns) say the table shows.
 * @typedef {object} RunsView
 * @property {string} status  "" (all), "active" or a status
 * @property {string} env
 * @property {string} method
 * @property {string} text  the search box
 * @property {string} sort  a column id
 * @property {"asc" | "desc"} dir
 * @property {string[]} cols  column ids
 */

/**
 * @param {Record<string, string | undefined>} query  the hash's query
 * @param {string} storedCols  the columns kept in localStorage ("" if none)
 * @returns {RunsView}
 */
export function viewFromQuery(query, storedCols = "") {
  return {
    status: query.status || "",
    env: query.env || "",
    method: query.method || "",
    text: query.q || "",
    sort: query.sort || "id",
    dir: query.dir === "asc" ? "asc" : "desc",
    cols: parseColumns(query.cols || storedCols),
  };
}

/**
 * The hash of a view, its defaults left out (readable: commas and colons unescaped).
 * @param {RunsView} v
 */
export function runsHash(v) {
  const q = new URLSearchParams();
  if (v.status) q.set("status", v.status);
  if (v.env) q.set("env", v.env);
  if (v.method) q.set("method", v.method);
  if (v.text) q.set("q", v.text);
  if (v.sort !== "id") q.set("sort", v.sort);
  if (v.dir !== "desc") q.set("dir", v.dir);
  if (v.cols.join(",") !== DEFAULT_COLUMNS.join(",")) q.set("cols", v.cols.join(","));
  const qs = q.toString().replace(/%2C/g, ",").replace(/%3A/g, ":");
  return `#/runs${qs ? `?${qs}` : ""}`;
}

/**
 * Sorting by `col`: the same column flips the direction, another starts in its own.
 * @param {RunsView} v
 * @param {string} col
 * @returns {Pick<RunsView, "sort" | "dir">}
 */
export function sortedBy(v, col) {
  if (v.sort === col) return { sort: col, dir: v.dir === "asc" ? "desc" : "asc" };
  return { sort: col, dir: DESCENDING.has(col) ? "desc" : "asc" };
}

/**
 * The runs the filters let through, sorted.
 * @param {Iterable<Run>} runs
 * @param {RunsView} v
 * @returns {Run[]}
 */
export function visibleRuns(runs, v) {
  const text = v.text.trim().toLowerCase();
  const list = [...runs].filter((r) => {
    if (v.status === "active" && !ACTIVE.has(r.status)) return false;
    if (v.status && v.status !== "active" && r.status !== v.status) return false;
    if (v.env && r.env !== v.env) return false;
    if (v.method && r.method !== v.method) return false;
    if (text && !searchText(r).includes(text)) return false;
    return true;
  });
  const col = columnById(v.sort) || columnById("id");
  return col ? list.sort(comparator(col, v.dir)) : list;
}

/**
 * A `progress` message of the all-jobs stream applied to its run; false when it changes
 * nothing shown (a finished run keeps its record).
 * @param {Run} run
 * @param {SseData<"progress">} d
 */
export function applyLiveProgress(run, d) {
  if (TERMINAL.has(run.status)) return false;
  run.progress = { phase: d.phase, step: d.step, total: d.total, fraction: d.fraction };
  if ("live" in d && d.live) run.live = { ...(run.live || {}), ...d.live };
  return true;
}

/**
 * A collapse / recovered `event` applied to its run's live flag; false for any other.
 * @param {Run} run
 * @param {SseData<"event">} d
 */
export function applyLiveEvent(run, d) {
  if (TERMINAL.has(run.status) || (d.kind !== "collapse" && d.kind !== "recovered")) return false;
  run.live = { ...(run.live || {}), collapsed: d.kind === "collapse" };
  return true;
}

/**
 * The footer: "3 of 10 runs shown (newest 10 of 12)"; "" without runs.
 * @param {number} shown
 * @param {number} held  runs in the page
 * @param {number} total  runs on the server
 */
export function countText(shown, held, total) {
  if (!held) return "";
  return `${shown} of ${held} run${held === 1 ? "" : "s"} shown${total > held ? ` (newest ${held} of ${total})` : ""}`;
}
