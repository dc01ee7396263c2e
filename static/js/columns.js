// @ts-check
// The runs table's columns: built-in ones, then any config field (`config:latent.epochs`), any
// final metric of the summary (`summary:latent.loss_min`) and any other top-level field of a
// run (`run:sweep_id` once the server sends it). Pure: the page draws the cells; this module
// says what each column holds, how it reads and sorts. Unit-tested in tests/js/.
import { fmtAgo, fmtElapsed, fmtNum, methodLabel, overallFraction } from "./format.js";
import { collapseRank, collapseState, latentsOf, outcomeOf } from "./outcome.js";

/** @typedef {import("./api.js").Run} Run */
/**
 * A column of the runs table.
 * @typedef {object} Column
 * @property {string} id
 * @property {string} label
 * @property {string} [title]
 * @property {(r: Run) => unknown} value  what it sorts by (null: no value, sorted last)
 * @property {(r: Run) => string} [text]  what the cell shows (else the value)
 * @property {boolean} [num]  right-aligned
 * @property {string} [cell]  a renderer of the page (id, status, method, progress, outcome, collapse, tags)
 * @property {boolean} [fixed]  always shown (not in the picker)
 * @property {boolean} [live]  a clock: its text changes with time
 * @property {"config" | "summary" | "run"} [dynamic]  a field column: where it reads
 */

/** @param {Run} r */
const cfg = (r) => r.config || {};

/**
 * `cell` names a special renderer of the page; the others are plain text.
 * @type {Column[]}
 */
export const BUILTIN = [
  { id: "id", label: "Run", value: (r) => r.id, num: true, cell: "id", fixed: true },
  { id: "status", label: "Status", value: (r) => r.status, cell: "status" },
  { id: "env", label: "Env", value: (r) => r.env || "" },
  { id: "method", label: "Method", value: (r) => r.method || "", text: (r) => methodLabel(r.method), cell: "method" },
  {
    id: "expert",
    label: "Expert",
    value: (r) => cfg(r).expert || "",
    text: (r) => (cfg(r).expert ? (cfg(r).expert === "noisy" ? `noisy ${cfg(r).noise ?? ""}` : "deterministic") : "–"),
  },
  { id: "seed", label: "Seed", value: (r) => cfg(r).seed ?? null, num: true },
  {
    id: "latents",
    label: "|Z|",
    title: "Number of latent actions |Z|",
    value: (r) => latentsOf(r).n,
    text: (r) => latentsOf(r).text,
    num: true,
  },
  { id: "progress", label: "Phase & progress", value: (r) => overallFraction(r), cell: "progress" },
  {
    id: "outcome",
    label: "Outcome",
    title: "Normalized score (return − random) / (expert − random) and the final return",
    value: (r) =>
      outcomeOf(r).score ?? (r.final_return === null || r.final_return === undefined ? null : -1e9 + r.final_return),
    text: (r) => outcomeOf(r).text,
    num: true,
    cell: "outcome",
  },
  {
    id: "final_return",
    label: "Final return",
    value: (r) => r.final_return ?? null,
    text: (r) => fmtNum(r.final_return ?? null),
    num: true,
  },
  {
    id: "collapse",
    label: "Collapse",
    title: "Collapse verdict of the whole latent phase (paper Fig. 1b)",
    value: (r) => collapseRank(r),
    text: (r) => collapseState(r).text,
    cell: "collapse",
  },
  {
    id: "elapsed",
    label: "Elapsed",
    title: "How long it has been running, or ran",
    value: (r) => (r.started_at ? (r.finished_at || Date.now() / 1000) - r.started_at : null),
    text: (r) => fmtElapsed(r),
    num: true,
    live: true,
  },
  { id: "tags", label: "Tags", value: (r) => (r.tags || []).join(" "), cell: "tags" },
  {
    id: "created_at",
    label: "Created",
    value: (r) => r.created_at,
    text: (r) => fmtAgo(r.created_at),
    num: true,
    live: true,
  },
];

export const DEFAULT_COLUMNS = [
  "id",
  "status",
  "env",
  "method",
  "expert",
  "seed",
  "latents",
  "progress",
  "outcome",
  "collapse",
  "elapsed",
  "created_at",
];

/** Top-level run fields that are not columns of their own (shown otherwise or internal). */
const SKIP_FIELDS = new Set([
  "id",
  "kind",
  "name",
  "status",
  "config",
  "summary",
  "progress",
  "live",
  "log_tail",
  "error",
  "worker_ref",
  "executor",
  "last_heartbeat",
  "attempt",
  "updated_at",
  "created_at",
  "started_at",
  "finished_at",
  "cancel_requested",
  "tags",
  "env",
  "method",
  "final_return",
  "external",
]);

/**
 * Leaves of a nested object as [path, value] (arrays count as leaves).
 * @param {unknown} obj
 * @param {string} [prefix]
 * @returns {[string, unknown][]}
 */
export function leaves(obj, prefix = "") {
  /** @type {[string, unknown][]} */
  const out = [];
  for (const [k, v] of Object.entries(obj || {})) {
    const path = prefix + k;
    if (v && typeof v === "object" && !Array.isArray(v)) out.push(...leaves(v, `${path}.`));
    else out.push([path, v]);
  }
  return out;
}

/**
 * The value at a dotted path ("remap.steps"), undefined where the path leaves the object.
 * @param {unknown} obj
 * @param {string} path
 * @returns {unknown}
 */
export function getPath(obj, path) {
  let o = obj;
  for (const p of path.split(".")) {
    if (o === null || o === undefined || typeof o !== "object") return undefined;
    o = /** @type {Record<string, unknown>} */ (o)[p];
  }
  return o;
}

/** @param {unknown} v */
function scalarText(v) {
  if (v === null || v === undefined) return "–";
  if (typeof v === "number") return fmtNum(v);
  if (Array.isArray(v)) return v.join(", ");
  return String(v);
}

/**
 * A column for `config:<path>`, `summary:<path>` or `run:<field>`; null if malformed.
 * @param {string} id
 * @returns {Column | null}
 */
export function dynamicColumn(id) {
  const m = /^(config|summary|run):(.+)$/.exec(id);
  if (!m) return null;
  const where = /** @type {"config" | "summary" | "run"} */ (m[1]);
  const path = m[2];
  /** @type {(r: Run) => unknown} */
  const read =
    where === "config"
      ? (r) => getPath(cfg(r), path)
      : where === "summary"
        ? (r) => getPath(r.summary || {}, path)
        : (r) => /** @type {Record<string, unknown>} */ (r)[path];
  return {
    id,
    label: path,
    title: `${where === "config" ? "config field" : where === "summary" ? "final metric" : "run field"} ${path}`,
    value: (r) => {
      const v = read(r);
      return v === undefined ? null : v;
    },
    text: (r) => scalarText(read(r)),
    num: true,
    dynamic: where,
  };
}

/**
 * @param {string} id
 * @returns {Column | null}
 */
export function columnById(id) {
  return BUILTIN.find((c) => c.id === id) || dynamicColumn(id);
}

/**
 * Every column the runs offer: built-ins, then config fields, final metrics, other fields.
 * @param {Run[]} runs
 * @returns {Column[]}
 */
export function availableColumns(runs) {
  const config = new Set();
  const summary = new Set();
  const fields = new Set();
  for (const r of runs) {
    for (const [p, v] of leaves(r.config)) if (!Array.isArray(v)) config.add(p);
    for (const [p, v] of leaves(r.summary))
      if (typeof v === "number" && !p.startsWith("timings.") && p !== "version") summary.add(p);
    for (const [k, v] of Object.entries(r))
      if (!SKIP_FIELDS.has(k) && (v === null || typeof v !== "object")) fields.add(k);
  }
  /** @param {Set<string>} s */
  const sorted = (s) => [...s].sort();
  /** @param {string} id */
  const column = (id) => /** @type {Column} */ (dynamicColumn(id)); // well-formed: never null
  return [
    ...BUILTIN,
    ...sorted(fields).map((f) => column(`run:${f}`)),
    ...sorted(config).map((p) => column(`config:${p}`)),
    ...sorted(summary).map((p) => column(`summary:${p}`)),
  ];
}

/**
 * Column ids from a URL / localStorage value: known or well-formed ones, `id` always first.
 * @param {string | null | undefined} text
 * @returns {string[]}
 */
export function parseColumns(text) {
  const ids = String(text || "")
    .split(",")
    .map((s) => s.trim())
    .filter((s) => s && columnById(s));
  const unique = [...new Set(ids)];
  if (!unique.length) return [...DEFAULT_COLUMNS];
  return ["id", ...unique.filter((c) => c !== "id")];
}

/**
 * A comparator for a column: nulls last whichever the direction, ties by newest id.
 * @param {Column} col
 * @param {"asc" | "desc"} [dir]
 * @returns {(a: Run, b: Run) => number}
 */
export function comparator(col, dir = "asc") {
  const sign = dir === "asc" ? 1 : -1;
  return (a, b) => {
    const x = /** @type {any} */ (col.value(a)); // numbers or strings, compared as JS does
    const y = /** @type {any} */ (col.value(b));
    const xn = x === null || x === undefined || x === "";
    const yn = y === null || y === undefined || y === "";
    if (xn !== yn) return xn ? 1 : -1;
    if (!xn && x !== y) return (x < y ? -1 : 1) * sign;
    return b.id - a.id;
  };
}

/**
 * What the runs page's search box matches: id, name, tags, env, method (id and label), the
 * expert, the status and the collapse verdict ("collapsed", "collapsing", "no collapse").
 * @param {Run} r
 */
export function searchText(r) {
  const c = cfg(r);
  const expert = c.expert ? (c.expert === "noisy" ? "noisy" : "deterministic") : "";
  return [
    `#${r.id}`,
    r.name || "",
    (r.tags || []).join(" "),
    r.env || "",
    r.method || "",
    r.method ? methodLabel(r.method) : "",
    expert,
    r.status || "",
    collapseState(r).text || "",
  ]
    .join(" ")
    .toLowerCase();
}
