// @ts-check
// The run page's header: title, status badge, meta line, the action buttons (and what they
// do), the phase stepper and the overall progress bar.
import { notifyPermissionButton } from "./alerts.js";
import { api } from "./api.js";
import { ACTIVE, fmtAgo, h, overallFraction, replace, setProgress, statusBadge, TERMINAL } from "./dom.js";
import { connText, fmtElapsed, progressLabel, STATUS_TEXT } from "./format.js";
import { renderMeta, renderStepper } from "./run-details.js";
import { confirmAction, notify, notifyError } from "./ui.js";

/** @typedef {import("./api.js").Run} Run */
/** runSkeleton's elements. @typedef {ReturnType<typeof import("./run-details.js").runSkeleton>} RunElements */

/**
 * @param {Pick<RunElements, "titleEl" | "badgeSlot" | "metaEl" | "actionsEl">} els  runSkeleton's elements
 * @param {Run} run
 * @param {number|null} Z  |Z| as the charts know it
 * @param {(run: Run) => void} onRun  takes the run a button's request returned
 * @param {{collapsed?: boolean, ilpo?: boolean}} opts  collapsed: the run has collapsed (no
 *   "Notify me on collapse" for a collapse that has already happened); ilpo: false for an
 *   external run of another method (no |Z| chip, nothing to notify about)
 */
export function renderHead(els, run, Z, onRun, opts = {}) {
  const id = run.id;
  els.titleEl.textContent = run.name ? `${run.name}` : `Run #${id}`;
  document.title = `${run.name || `Run #${id}`} · ${STATUS_TEXT[run.status] || run.status} · ILPO Studio`;
  replace(
    els.badgeSlot,
    statusBadge(run.status),
    run.cancel_requested && ACTIVE.has(run.status) ? h("span.tag", "cancel requested") : null,
  );
  const ilpo = opts.ilpo !== false;
  renderMeta(els.metaEl, run, Z, ilpo);
  /** @type {HTMLElement[]} */
  const buttons = [];
  if (ACTIVE.has(run.status)) {
    buttons.push(
      h(
        "button.btn.btn-ghost",
        { type: "button", "data-action": "cancel", disabled: run.cancel_requested, onclick: () => cancel(id, onRun) },
        run.cancel_requested ? "Cancelling…" : "Cancel run",
      ),
    );
    const ask = ilpo
      ? notifyPermissionButton(() => renderHead(els, run, Z, onRun, opts), { collapsed: opts.collapsed })
      : null;
    if (ask) buttons.push(ask);
  }
  if (!run.external)
    buttons.push(
      h(
        "a.btn.btn-ghost",
        { href: `#/new?from=${id}`, title: "Open the New-run form with this run's config" },
        "New run from this",
      ),
    );
  buttons.push(
    h(
      "a.btn.btn-ghost",
      {
        href: `#/runs?select=${id}${run.env ? `&env=${encodeURIComponent(run.env)}` : ""}`,
        "data-action": "compare",
        title: "Pick the runs to compare this one with (this run is selected)",
      },
      "Compare with…",
    ),
  );
  if (TERMINAL.has(run.status))
    buttons.push(
      h(
        "button.btn.btn-ghost.btn-danger",
        { type: "button", "data-action": "delete", onclick: () => remove(id) },
        "Delete",
      ),
    );
  replace(els.actionsEl, buttons);
}

/** The phase checklist and the progress bar; `keys`: the run's metric keys (which phases an
 *  external run reported).
 * @param {Pick<RunElements, "stepper" | "overallBar" | "progressText">} els
 * @param {Run} run
 * @param {string[]} [keys]
 */
export function renderProgress(els, run, keys = []) {
  const { stepper, overallBar, progressText } = els;
  renderStepper(stepper, run, keys);
  setProgress(overallBar, run.status === "queued" ? 0 : overallFraction(run));
  overallBar.className = `progress progress-large progress-${run.status}${overallBar.classList.contains("indeterminate") ? " indeterminate" : ""}`;
  // an external run of another method: no ILPO phases to count (the stepper is hidden)
  const phases = !stepper.hidden || run.progress?.phase;
  overallBar.hidden = !phases && !TERMINAL.has(run.status);
  let text = phases ? progressLabel(run) : run.status === "queued" ? "waiting" : "external run";
  if (run.status === "running" && run.started_at) text += ` · running for ${fmtElapsed(run)}`;
  else if (TERMINAL.has(run.status) && run.finished_at && run.started_at)
    text = `${STATUS_TEXT[run.status]} after ${fmtElapsed(run)}`;
  progressText.textContent = text;
}

/** Once a second: the running clock and the "created ... ago" chip.
 * @param {Pick<RunElements, "stepper" | "overallBar" | "progressText" | "metaEl">} els
 * @param {Run} run
 * @param {string[]} [keys]
 */
export function tickHead(els, run, keys = []) {
  if (run.status === "running") renderProgress(els, run, keys);
  const ago = els.metaEl.querySelector(".created-ago");
  if (ago) ago.textContent = `created ${fmtAgo(run.created_at)}`;
}

/**
 * @param {number} id
 * @param {(run: Run) => void} onRun
 */
export async function cancel(id, onRun) {
  if (!confirmAction(`Cancel run #${id}? Its training stops; what it logged stays.`)) return;
  try {
    onRun(await api.cancelRun(id));
    notify(`Run #${id}: cancel requested`, "ok");
  } catch (err) {
    notifyError(err, "Cancel");
  }
}

/** @param {number} id */
async function remove(id) {
  if (!confirmAction(`Delete run #${id}, its metrics, logs and files?`)) return;
  try {
    await api.deleteRun(id);
    notify(`Run #${id} deleted`, "ok");
    location.hash = "#/runs";
  } catch (err) {
    notifyError(err, "Delete");
  }
}

/** The stream's state chip ("live", "reconnecting in 4 s", ...).
 * @param {HTMLElement} el
 * @param {import("./sse.js").StreamState} state
 * @param {unknown} [info]  LiveStream's: `{ delay }` while it reconnects
 */
export function renderConn(el, state, info) {
  el.dataset.conn = state;
  el.textContent = connText(state, /** @type {{ delay?: number } | null | undefined} */ (info));
  el.title = state === "live" ? "New points arrive over Server-Sent Events" : "";
}
