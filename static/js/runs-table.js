// @ts-check
// The runs table: its head (sortable chosen columns, select-all), its rows (one cell per
// chosen column, the row's actions: rename/tag, cancel or delete), the selection for Compare,
// and the in-place patches of live progress and collapse flags. What a column holds is
// columns.js's; which runs show, in what order, runs-data.js's.
import { columnById } from "./columns.js";
import {
  ACTIVE,
  append,
  clear,
  flag,
  h,
  jobProgressText,
  methodLabel,
  overallFraction,
  progressBar,
  replace,
  setProgress,
  statusBadge,
  TERMINAL,
} from "./dom.js";
import { collapseState, outcomeOf } from "./outcome.js";

/** @typedef {import("./api.js").Run} Run */
/** @typedef {import("./columns.js").Column} Column */
/** @typedef {import("./runs-data.js").RunsView} RunsView */
/**
 * What the table asks of its page.
 * @typedef {object} RowActions
 * @property {(run: Run) => void} label
 * @property {(run: Run) => void} cancel
 * @property {(run: Run) => void} remove
 * @property {(col: string) => void} sortBy
 * @property {() => Run[]} visible  the runs shown now
 * @property {() => void} selectionChanged  a row's checkbox changed
 * @property {() => void} rerender  every row to draw again (select all)
 */

/** @param {Run} run */
const phaseText = (run) => jobProgressText(run) || (run.status === "succeeded" ? "done" : "");

/**
 * One cell of a run's row.
 * @param {Column} col
 * @param {Run} run
 */
export function cell(col, run) {
  const td = h(`td${col.num ? ".num" : ""}`, { "data-col": col.id });
  switch (col.cell) {
    case "id":
      td.classList.add("col-id");
      append(td, [
        h("a", { href: `#/runs/${run.id}` }, `#${run.id}`),
        run.name ? h("span.run-name", run.name) : null,
        (run.tags || []).map((t) => h("span.tag.tag-user", t)),
        run.external ? h("span.tag", { title: "trained by an external script" }, "external") : null,
      ]);
      break;
    case "status":
      td.append(statusBadge(run.status));
      break;
    case "method":
      td.append(h(`span.method.method-${run.method || "none"}`, methodLabel(run.method)));
      break;
    case "progress": {
      td.classList.add("col-progress");
      const bar = progressBar(overallFraction(run));
      bar.classList.add(`progress-${run.status}`);
      td.append(h("div.phase-line", h("span.phase-name", phaseText(run))), bar);
      break;
    }
    case "outcome": {
      td.classList.add("col-outcome");
      const o = outcomeOf(run);
      td.append(h(`span.flag.flag-${o.level}`, { title: o.title }, o.text));
      break;
    }
    case "collapse":
      td.classList.add("col-collapse");
      td.append(flag(collapseState(run)));
      break;
    case "tags":
      td.append(...(run.tags || []).map((t) => h("span.tag.tag-user", t)));
      break;
    default:
      td.textContent = col.text ? col.text(run) : String(col.value(run) ?? "–");
      if (col.id === "created_at") {
        td.classList.add("muted");
        td.title = new Date(run.created_at * 1000).toLocaleString();
      }
  }
  return td;
}

/**
 * A row's action button.
 * @param {string} action
 * @param {string} text
 * @param {() => void} onClick
 * @param {Record<string, unknown>} [attrs]
 * @param {string} [extra]  more classes
 */
function actionButton(action, text, onClick, attrs = {}, extra = "") {
  return h(
    `button.btn.btn-small.btn-ghost${extra}`,
    {
      type: "button",
      "data-action": action,
      ...attrs,
      onclick: (/** @type {Event} */ e) => {
        e.stopPropagation();
        onClick();
      },
    },
    text,
  );
}

export class RunsTable {
  /**
   * @param {{ view: RunsView, selected: Set<number> }} state  the page's (read, never replaced)
   * @param {RowActions} actions
   */
  constructor(state, actions) {
    this.state = state;
    this.actions = actions;
    this.thead = h("thead");
    this.tbody = h("tbody");
    this.table = h("table.table.runs-table", this.thead, this.tbody);
    /** @type {Map<number, HTMLTableRowElement>} run id -> its row, as drawn */
    this.rows = new Map();
  }

  /** @returns {Column[]} */
  columns() {
    return this.state.view.cols.map(columnById).filter((c) => c !== null);
  }

  renderHead() {
    const selectAll = h("input", { type: "checkbox", "aria-label": "Select all shown" });
    selectAll.addEventListener("change", () => {
      for (const r of this.actions.visible()) {
        if (selectAll.checked) this.state.selected.add(r.id);
        else this.state.selected.delete(r.id);
      }
      this.actions.rerender();
    });
    const row = h(
      "tr",
      h("th.col-check", selectAll),
      this.columns().map((c) =>
        h(
          `th${c.num ? ".num" : ""}`,
          { "data-col": c.id, title: c.title || null },
          h("button.sort", { type: "button", onclick: () => this.actions.sortBy(c.id) }, c.label, h("span.sort-mark")),
        ),
      ),
      h("th.col-actions", h("span.sr-only", "Actions")),
    );
    replace(this.thead, row);
  }

  /** @param {Run[]} list  the runs to show, in order */
  renderBody(list) {
    clear(this.tbody);
    this.rows.clear();
    for (const run of list) {
      const row = this.renderRow(run);
      this.rows.set(run.id, row);
      this.tbody.append(row);
    }
    const { sort, dir } = this.state.view;
    for (const th of this.thead.querySelectorAll("th[data-col]")) {
      if (!(th instanceof HTMLElement)) continue;
      const on = th.dataset.col === sort;
      th.setAttribute("aria-sort", on ? (dir === "asc" ? "ascending" : "descending") : "none");
      const mark = th.querySelector(".sort-mark");
      if (mark) mark.textContent = on ? (dir === "asc" ? " ▲" : " ▼") : "";
    }
  }

  /** @param {Run} run */
  renderRow(run) {
    const { selected } = this.state;
    const check = h("input", { type: "checkbox", "aria-label": `Select run ${run.id}`, checked: selected.has(run.id) });
    check.addEventListener("change", () => {
      if (check.checked) selected.add(run.id);
      else selected.delete(run.id);
      this.actions.selectionChanged();
    });
    const actions = h(
      "td.col-actions",
      actionButton("label", "✎", () => this.actions.label(run), {
        title: "Rename or tag this run",
        "aria-label": `Rename or tag run ${run.id}`,
      }),
    );
    if (ACTIVE.has(run.status))
      actions.append(
        actionButton("cancel", run.cancel_requested ? "Cancelling…" : "Cancel", () => this.actions.cancel(run), {
          disabled: run.cancel_requested,
          title: "Stop this run",
        }),
      );
    else if (TERMINAL.has(run.status))
      actions.append(
        actionButton(
          "delete",
          "Delete",
          () => this.actions.remove(run),
          { title: "Delete this run, its metrics and files" },
          ".btn-danger",
        ),
      );
    const row = h(
      "tr",
      { "data-run-id": run.id, "data-status": run.status, class: selected.has(run.id) ? "selected" : "" },
      h("td.col-check", check),
      this.columns().map((c) => cell(c, run)),
      actions,
    );
    row.addEventListener("click", (e) => {
      if (e.target instanceof Element && e.target.closest("a,button,input")) return;
      location.hash = `#/runs/${run.id}`;
    });
    return row;
  }

  /**
   * Redraws one run's row in place; false when it has none.
   * @param {Run} run
   */
  replaceRow(run) {
    const row = this.rows.get(run.id);
    if (!row) return false;
    const fresh = this.renderRow(run);
    row.replaceWith(fresh);
    this.rows.set(run.id, fresh);
    return true;
  }

  /**
   * Progress and collapse patched into the row's cells (its buttons and checkbox stay).
   * @param {Run} run
   */
  patchRow(run) {
    const row = this.rows.get(run.id);
    if (!row) return;
    const name = row.querySelector(".phase-name");
    if (name) name.textContent = phaseText(run);
    const bar = row.querySelector(".col-progress .progress");
    if (bar instanceof HTMLElement) setProgress(bar, overallFraction(run));
    const c = row.querySelector("td.col-collapse");
    if (c instanceof HTMLElement) replace(c, flag(collapseState(run)));
  }

  /**
   * The clock columns (elapsed, created) of every row, by column, not by position.
   * @param {Map<number, Run>} runs
   */
  tick(runs) {
    const live = this.columns().filter((c) => c.live);
    if (!live.length) return;
    for (const row of this.tbody.children) {
      if (!(row instanceof HTMLElement)) continue;
      const run = runs.get(Number(row.dataset.runId));
      if (!run) continue;
      for (const c of live) {
        const td = row.querySelector(`td[data-col="${c.id}"]`);
        if (td && c.text) td.textContent = c.text(run);
      }
    }
  }
}
