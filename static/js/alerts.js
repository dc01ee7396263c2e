// @ts-check
// Collapse alerts on the run page: a browser notification when a live "collapse" event
// arrives, and an alert card with what to do about it: stop the run, or try the mode prior
// (the New-run form filled in for ILPO-MP or guided ILPO-MP, |Z| = k from the cluster-count
// selection of the run's dataset; docs/diagnostics.md).
import { api } from "./api.js";
import { ACTIVE, h, replace } from "./dom.js";
import { kSource } from "./k-verdict.js";
import { collapseAlertSentence, evidenceLines } from "./outcome.js";

/** @typedef {import("./api.js").Run} Run */
/** The mode prior's k and where it came from (kSource's, or the run's own selection).
 *  @typedef {{ k: number | string, source: string, low?: boolean }} ModePriorK */
/** What the alerts read of an analysis (its config and summary are the worker's, any JSON).
 *  @typedef {{ recording?: { env?: string, expert?: string, size?: number, seed?: number, noise?: number }, dataset_path?: string }} AnalysisConfigLike */
/** @typedef {{ selection?: Parameters<typeof kSource>[1] }} AnalysisSummaryLike */

/** Shows a system notification (asks for the permission once); false when the browser has none.
 * @param {string} title
 * @param {string} body
 * @param {string} tag
 */
export async function browserNotify(title, body, tag) {
  if (typeof window.Notification !== "function") return false;
  let permission = window.Notification.permission;
  if (permission === "default") {
    try {
      permission = await window.Notification.requestPermission();
    } catch {
      permission = "denied";
    }
  }
  if (permission !== "granted") return false;
  try {
    new window.Notification(title, { body, tag });
    return true;
  } catch {
    return false; // e.g. a browser that only allows notifications from a service worker
  }
}

/** What the header offers for collapse notifications: "ask" (a button: browsers grant the
 *  permission on a click), "blocked" (a hint: the user blocked them, only the browser's site
 *  settings can allow them again), or null (granted, no Notification API, or nothing left to
 *  notify about: the run has collapsed). Pure: unit-tested.
 * @param {NotificationPermission | null | undefined} permission
 * @param {{ collapsed?: boolean }} [opts]
 * @returns {"ask" | "blocked" | null}
 */
export function notifyOffer(permission, { collapsed = false } = {}) {
  if (collapsed || !permission) return null;
  if (permission === "default") return "ask";
  if (permission === "denied") return "blocked";
  return null;
}

/** "Notify me on collapse" while the permission is still to be asked, a hint when the
 *  browser blocks notifications (the button used to vanish without a word), null otherwise.
 * @param {() => void} onDone  called once the browser answered
 * @param {{ collapsed?: boolean }} [opts]
 */
export function notifyPermissionButton(onDone, { collapsed = false } = {}) {
  const permission = typeof window.Notification === "function" ? window.Notification.permission : null;
  const offer = notifyOffer(permission, { collapsed });
  if (offer === "blocked")
    return h(
      "span.notify-blocked.muted.small",
      {
        "data-notify": "blocked",
        title:
          "Allow notifications for this site in the browser's settings (the padlock or site icon beside the address), then reload",
      },
      "Collapse notifications are blocked in this browser's settings",
    );
  if (offer !== "ask") return null;
  return h(
    "button.btn.btn-ghost",
    {
      type: "button",
      "data-action": "notify-permission",
      title: "A system notification when this run collapses",
      onclick: () => window.Notification.requestPermission().finally(onDone),
    },
    "Notify me on collapse",
  );
}

/** |Z| for the mode prior: a finished analysis of this dataset's chosen k, else "auto" (the run
 *  does the same cluster-count selection, Sec. 6.3, on its own data).
 * @param {Run} run
 * @returns {Promise<ModePriorK>}
 */
export async function modePriorK(run) {
  const fallback = { k: "auto", source: "the run's own cluster-count selection (latents = auto)" };
  const c = run.config || {};
  /** @param {unknown} p */
  const base = (p) =>
    String(p || "")
      .split("/")
      .pop();
  const path = c.dataset || run.summary?.dataset?.path;
  // An analysis is of this run's data when it read the same file or made the same recording.
  /** @param {{ config: AnalysisConfigLike }} a */
  const same = (a) => {
    const rec = a.config?.recording;
    if (rec && !c.dataset)
      return (
        rec.env === (c.env || run.env) &&
        rec.expert === (c.expert ?? "deterministic") &&
        rec.size === (c.dataset_size ?? 50000) &&
        rec.seed === (c.dataset_seed ?? 0) &&
        (rec.expert !== "noisy" || rec.noise === (c.noise ?? 0.2))
      );
    return Boolean(path && a.config?.dataset_path && base(a.config.dataset_path) === base(path));
  };
  try {
    const list = await api.analyses({ status: "succeeded", env: run.env || undefined, limit: 200 });
    for (const a of list.items || []) {
      const sel = /** @type {AnalysisSummaryLike | null} */ (a.summary)?.selection;
      if (sel?.chosen_k && same(a)) return kSource(a.id, sel);
    }
  } catch {
    // no analyses readable: the run's own selection
  }
  return fallback;
}

/** The New-run form for `method` with |Z| = k, filled from the collapsed run itself (`from`):
 *  its data, seed and every budget, so the two runs differ in the method alone (like for
 *  like, never 5x the compute of the paper defaults).
 * @param {{ id: number }} run
 * @param {string} method
 * @param {number | string} k
 */
export function modePriorLink(run, method, k) {
  const q = new URLSearchParams({ from: String(run.id), method, latents: String(k) });
  return `#/new?${q}`;
}

/** The alert's sentence after its bold "Mode collapse": the event's message without its own
 *  leading "mode collapse" ("Mode collapse mode collapse at step 560" read it twice).
 * @param {string} message
 */
export function collapseAlertText(message) {
  return collapseAlertSentence({}, message);
}

/** The alert card: the collapse (the verdict's onset once there is one), the evidence, the
 *  actions.
 * @param {HTMLElement} el
 * @param {Run} run
 * @param {{ message: string } | null | undefined} alert  the live collapse event, none: no alert
 * @param {{ onStop: () => void, k?: ModePriorK | null }} opts
 */
export function renderCollapseAlert(el, run, alert, { onStop, k }) {
  if (!alert) {
    el.hidden = true;
    replace(el);
    return;
  }
  el.hidden = false;
  const evidence = evidenceLines(run.summary?.collapse);
  /** @type {HTMLElement[]} */
  const actions = [];
  if (ACTIVE.has(run.status) && !run.external)
    actions.push(
      h(
        "button.btn.btn-danger",
        { type: "button", "data-action": "stop-on-collapse", disabled: run.cancel_requested, onclick: onStop },
        run.cancel_requested ? "Stopping…" : "Stop the run",
      ),
    );
  if (!run.external && run.config?.method === "ilpo") {
    const kText = k?.k ?? "auto";
    actions.push(
      h(
        "a.btn.btn-primary",
        { href: modePriorLink(run, "ilpo-mp", kText), "data-action": "try-mode-prior", title: k?.source || "" },
        `Try the mode prior (ILPO-MP, k = ${kText}${k?.low ? ", uncertain" : ""})`,
      ),
      h(
        "a.btn.btn-ghost",
        { href: modePriorLink(run, "guided", kText), "data-action": "try-guided" },
        "Guided ILPO-MP",
      ),
    );
  }
  replace(
    el,
    h("strong", "Mode collapse"),
    h("span.collapse-alert-text", collapseAlertSentence(run, alert.message)),
    evidence.length
      ? h(
          "details.collapse-evidence",
          h(
            "summary",
            `Evidence: ${evidence.length} signal${evidence.length === 1 ? "" : "s"} flagged at the end of latent learning`,
          ),
          h(
            "ul",
            evidence.map((line) => h("li", line)),
          ),
        )
      : null,
    actions.length ? h("div.page-actions.collapse-actions", actions) : null,
    k?.source && actions.some((a) => a.dataset.action === "try-mode-prior")
      ? h("p.muted.small", `k from ${k.source}.`)
      : null,
  );
}
