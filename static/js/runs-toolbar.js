// @ts-check
// The runs table's toolbar: status chips, environment and method filters, the search box and
// the column picker (built-ins, then every config field, final metric and run field seen).
// It edits the page's view (runs-data.js RunsView) and tells the page what changed.
import { availableColumns, DEFAULT_COLUMNS } from "./columns.js";
import { h, methodLabel, replace } from "./dom.js";
import { STATUS_FILTERS } from "./runs-data.js";

/** @typedef {import("./api.js").Run} Run */
/** @typedef {import("./runs-data.js").RunsView} RunsView */

/**
 * @param {RunsView} view  edited in place
 * @param {{ changed: () => void, setColumns: (cols: string[]) => void, runs: () => Run[] }} on
 *   changed: a filter changed (persist, redraw); setColumns: the chosen columns; runs: those held
 */
export function runsToolbar(view, on) {
  const envSel = h(
    "select.input",
    { "aria-label": "Environment filter", name: "env" },
    h("option", { value: "" }, "All environments"),
  );
  const methodSel = h(
    "select.input",
    { "aria-label": "Method filter", name: "method" },
    h("option", { value: "" }, "All methods"),
    ...["ilpo", "ilpo-mp", "guided"].map((m) => h("option", { value: m }, methodLabel(m))),
  );
  methodSel.value = view.method;
  const search = h("input.input", {
    type: "search",
    placeholder: "Search name, tag or #id",
    value: view.text,
    "aria-label": "Search runs",
  });
  const statusChips = h(
    "div.chips",
    { role: "group", "aria-label": "Status filter" },
    STATUS_FILTERS.map(([value, label]) =>
      h(
        "button.chip",
        {
          type: "button",
          "data-status-filter": value,
          "aria-pressed": String(view.status === value),
          onclick: () => {
            view.status = value;
            syncChips();
            on.changed();
          },
        },
        label,
      ),
    ),
  );
  function syncChips() {
    for (const b of statusChips.children)
      if (b instanceof HTMLElement) b.setAttribute("aria-pressed", String(b.dataset.statusFilter === view.status));
  }
  envSel.addEventListener("change", () => {
    view.env = envSel.value;
    on.changed();
  });
  methodSel.addEventListener("change", () => {
    view.method = methodSel.value;
    on.changed();
  });
  search.addEventListener("input", () => {
    view.text = search.value;
    on.changed();
  });

  const colSearch = h("input.input.input-small", {
    type: "search",
    placeholder: "Filter fields",
    "aria-label": "Filter columns",
  });
  const colList = h("div.colpicker-list");
  const colReset = h("button.btn.btn-ghost.btn-small", { type: "button" }, "Default columns");
  const colPicker = h(
    "details.colpicker",
    h("summary.btn.btn-ghost", { "data-action": "columns" }, "Columns"),
    h("div.colpicker-pop", h("div.colpicker-head", colSearch, colReset), colList),
  );
  colSearch.addEventListener("input", () => renderPicker());
  colReset.addEventListener("click", () => on.setColumns([...DEFAULT_COLUMNS]));

  /** The picker's columns, for the fields the held runs have. */
  function renderPicker() {
    const text = colSearch.value.trim().toLowerCase();
    const groups = [
      ["", "Run"],
      ["run", "Other fields"],
      ["config", "Config"],
      ["summary", "Final metrics"],
    ];
    const all = availableColumns(on.runs());
    replace(
      colList,
      groups.map(([where, title]) => {
        const cols = all.filter(
          (c) => (c.dynamic || "") === where && !c.fixed && (!text || c.id.toLowerCase().includes(text)),
        );
        if (!cols.length) return null;
        return h(
          "fieldset.colpicker-group",
          h("legend", title),
          cols.map((c) => {
            const box = h("input", { type: "checkbox", checked: view.cols.includes(c.id), "data-col-option": c.id });
            box.addEventListener("change", () =>
              on.setColumns(box.checked ? [...view.cols, c.id] : view.cols.filter((x) => x !== c.id)),
            );
            return h("label.colpicker-item", { title: c.title || null }, box, h("span", c.label));
          }),
        );
      }),
    );
  }

  /**
   * The environment filter's choices: the runs' environments (and the chosen one).
   * @param {Run[]} runs
   */
  function setEnvs(runs) {
    const envs = [...new Set(runs.map((r) => r.env).filter((e) => typeof e === "string" && e))].sort();
    const current = view.env;
    replace(
      envSel,
      h("option", { value: "" }, "All environments"),
      envs.map((e) => h("option", { value: e }, e)),
    );
    if (current && !envs.includes(current)) envSel.append(h("option", { value: current }, current));
    envSel.value = current;
  }

  const el = h("div.toolbar", statusChips, envSel, methodSel, search, colPicker);
  return { el, renderPicker, setEnvs };
}
