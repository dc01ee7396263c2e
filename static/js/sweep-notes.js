// @ts-check
// What the sweep page states beside its numbers (issue 29 item 13): the budgets every member
// trained with, and a warning where an interval rests on too few seeds. Pure: unit-tested.

/** Fewer finished seeds than this: the 95 % interval is flagged as unreliable. */
export const FEW_SEEDS = 5;

/**
 * @param {unknown} obj
 * @param {string} path
 * @returns {unknown}
 */
const get = (obj, path) => path.split(".").reduce((/** @type {any} */ o, k) => (o == null ? undefined : o[k]), obj);

/**
 * The members' budgets: the sweep's own `run` settings over the run defaults.
 * @param {object} [run]  the sweep config's `run` (what it sets)
 * @param {object} [defaults]  RunConfig's defaults (/api/schema/run)
 */
export function budgetLine(run = {}, defaults = {}) {
  /** @param {string} path */
  const v = (path) => get(run, path) ?? get(defaults, path);
  /** @type {[unknown, (n: any) => string][]} */
  const parts = [
    [v("dataset_size"), (n) => `${Number(n).toLocaleString("en")} transitions`],
    [v("pretrain.epochs"), (n) => `pre-training ${n} epoch${n === 1 ? "" : "s"} (ILPO-MP, guided)`],
    [v("latent.epochs"), (n) => `latent learning ${n} epoch${n === 1 ? "" : "s"}`],
    [v("remap.steps"), (n) => `remapping ${Number(n).toLocaleString("en")} steps`],
  ];
  const shown = parts.filter(([n]) => n !== undefined && n !== null).map(([n, f]) => f(n));
  return shown.length ? `Budgets of every member: ${shown.join(" · ")}.` : "";
}

/**
 * The warning under the groups table when a group's interval rests on few seeds; "" if none.
 * @param {{ finished: number, final_return?: { ci95?: unknown } | null }[]} [groups]
 */
export function fewSeedsWarning(groups = []) {
  const few = groups.filter((g) => g.final_return?.ci95 && g.finished < FEW_SEEDS);
  if (!few.length) return "";
  const ns = [...new Set(few.map((g) => g.finished))].sort((a, b) => a - b).join(", ");
  return `95% intervals from n = ${ns} finished seeds are very wide and unreliable (a t-interval with n − 1 degrees of freedom): read them as rough until at least ${FEW_SEEDS} seeds have finished.`;
}

/** Above this many runs the sweep form asks before it queues them (issue 29 item 8). */
export const CONFIRM_RUNS = 12;

/**
 * What the sweep form sends, as far as the count and the confirmation read it.
 * @typedef {{ seeds?: unknown, methods?: string[], experts?: unknown[], latents?: Record<string, unknown> | null, run?: object }} SweepBody
 */

/**
 * How many runs a sweep request queues: methods × experts × |Z| values × seeds.
 * @param {SweepBody} body
 */
export function sweepRunCount(body) {
  const seeds = String(body.seeds ?? "").trim();
  const nSeeds = /^\d+$/.test(seeds) ? Number(seeds) : seeds.split(",").filter((s) => s.trim()).length;
  let groups = 0;
  for (const m of body.methods || []) {
    const z = body.latents?.[m];
    groups +=
      z === undefined || z === null || z === ""
        ? 1
        : String(z)
            .split(",")
            .filter((s) => s.trim()).length;
  }
  return groups * (body.experts || []).length * nSeeds;
}

/**
 * The form's confirmation for a large sweep, or "" below the threshold: more than
 * CONFIRM_RUNS runs, or an `estimate` (POST /api/estimate) above its own threshold (worker-hours
 * or runs), whose cost the question then states.
 * @param {SweepBody} body
 * @param {object} [defaults]
 * @param {{confirm?: boolean, summary?: string} | null} [estimate]
 */
export function sweepConfirmText(body, defaults = {}, estimate = null) {
  const n = sweepRunCount(body);
  if (n <= CONFIRM_RUNS && !estimate?.confirm) return "";
  const budgets = budgetLine(body.run || {}, defaults).replace("Budgets of every member: ", "");
  const cost = estimate?.summary ? `: ${estimate.summary.replace(/^[^:]*: /, "").replace(/\.$/, "")}` : "";
  return `This sweep queues ${n} run${n === 1 ? "" : "s"} (${budgets.replace(/\.$/, "")})${cost}. Start them?`;
}
