// @ts-check
// A run's actions from its row of the runs table: rename and tag it (PATCH /api/runs/{id}),
// cancel it or delete it, each asked first; the server's reply goes back to the page.
import { api } from "./api.js";
import { confirmAction, labelModal, notify, notifyError } from "./ui.js";

/** @typedef {import("./api.js").Run} Run */

/** @param {Run} run */
const named = (run) => `#${run.id}${run.name ? ` (${run.name})` : ""}`;

/**
 * @param {{ upsert: (run: Run) => void, removed: (id: number) => void }} page
 *   upsert: the run's new record; removed: the run is gone
 */
export function runActions(page) {
  /** @param {Run} run */
  async function label(run) {
    const value = await labelModal({ name: run.name || "", tags: run.tags || [] });
    if (!value) return;
    try {
      page.upsert(await api.labelRun(run.id, value));
      notify(`Run #${run.id} saved`, "ok");
    } catch (err) {
      notifyError(err, `Label run #${run.id}`);
    }
  }

  /** @param {Run} run */
  async function cancel(run) {
    if (!confirmAction(`Cancel run ${named(run)}? Its training stops; what it logged stays.`)) return;
    try {
      page.upsert(await api.cancelRun(run.id));
      notify(`Run #${run.id}: cancel requested`, "ok");
    } catch (err) {
      notifyError(err, `Cancel run #${run.id}`);
    }
  }

  /** @param {Run} run */
  async function remove(run) {
    if (!confirmAction(`Delete run ${named(run)}, its metrics, logs and files?`)) return;
    try {
      await api.deleteRun(run.id);
      page.removed(run.id);
      notify(`Run #${run.id} deleted`, "ok");
    } catch (err) {
      notifyError(err, `Delete run #${run.id}`);
    }
  }

  return { label, cancel, remove };
}
