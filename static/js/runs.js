// Runs page: a live table of every run with chosen columns (any config field or final metric),
// names and tags, filters and sorting, selection for Compare, cancel / delete on the row.
// Nothing is polled: status, progress and collapse events of every job come over the one
// /api/stream connection; the list is read once the stream is open and again on reconnects.
// What a column holds lives in columns.js; outcome and collapse words in outcome.js.
import { api } from "./api.js";
import { availableColumns, columnById, comparator, DEFAULT_COLUMNS, parseColumns, searchText } from "./columns.js";
import { ACTIVE, append, clear, h, methodLabel, progressBar, replace, setProgress, TERMINAL, throttle } from "./dom.js";
import { flag, jobProgressText, overallFraction, statusBadge } from "./dom.js";
import { collapseState, mergeRuns, outcomeOf } from "./outcome.js";
import { LiveStream } from "./sse.js";
import { confirmAction, labelModal, notify, notifyError } from "./ui.js";

// Kept for modules written against the old layout (the helpers live in outcome.js and dom.js).
export { statusBadge } from "./dom.js";
export { applyEvent, applyProgress, collapseState, latentsOf, mergeRuns } from "./outcome.js";

const STATUS_FILTERS = [
  ["", "All"],
  ["active", "Active"],
  ["succeeded", "Finished"],
  ["failed", "Failed"],
  ["crashed", "Crashed"],
  ["cancelled", "Cancelled"],
];
const COLS_KEY = "ilpoStudioRunColumns";

function storedColumns() {
  try {
    return localStorage.getItem(COLS_KEY) || "";
  } catch {
    return "";
  }
}

export async function runsPage(view, { query }) {
  const state = {
    runs: new Map(),
    selected: new Set((query.select || "").split(",").filter(Boolean).map(Number)),
    status: query.status || "",
    env: query.env || "",
    method: query.method || "",
    text: query.q || "",
    sort: query.sort || "id",
    dir: query.dir || "desc",
    cols: parseColumns(query.cols || storedColumns()),
    total: 0,
    rows: new Map(),
    dirty: new Set(), // run ids whose row waits for the next (throttled) redraw
    stats: { status: 0, progress: 0, event: 0, lists: 0 },
  };
  let disposed = false;

  const tbody = h("tbody");
  const thead = h("thead");
  const countEl = h("span.muted");
  const liveEl = h("span.live-dot", { title: "Live status updates" }, "live");
  const compareBtn = h(
    "button.btn",
    { type: "button", disabled: true, "data-action": "compare", title: "Select runs in the table to compare them" },
    "Compare selected",
  );
  const clearSel = h("button.btn.btn-ghost", { type: "button", hidden: true }, "Clear selection");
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
  methodSel.value = state.method;
  const search = h("input.input", {
    type: "search",
    placeholder: "Search name, tag or #id",
    value: state.text,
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
          "aria-pressed": String(state.status === value),
          onclick: () => {
            state.status = value;
            syncChips();
            persist();
            renderBody();
          },
        },
        label,
      ),
    ),
  );
  function syncChips() {
    for (const b of statusChips.children)
      b.setAttribute("aria-pressed", String(b.dataset.statusFilter === state.status));
  }

  // column picker: built-ins, then every config field, final metric and run field seen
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
  colSearch.addEventListener("input", renderPicker);
  colReset.addEventListener("click", () => setColumns([...DEFAULT_COLUMNS]));

  const table = h("table.table.runs-table", thead, tbody);
  const empty = h(
    "div.empty-state",
    { hidden: true },
    h("h2", "No runs yet"),
    h(
      "p",
      "Start one from ",
      h("a", { href: "#/new" }, "New run"),
      ". The smoke-test preset trains a tiny CartPole run in seconds; the paper's budgets take minutes to hours.",
    ),
  );

  replace(
    view,
    h(
      "section.page.page-wide",
      h(
        "header.page-head",
        h(
          "div",
          h("h1", "Runs"),
          h(
            "p.lede",
            "Every training run of this studio, outcome first: the normalized score (0 = random policy, 1 = expert) with the return, and the collapse verdict of the whole latent phase. Select runs to compare them (paper Figs. 5 and 8).",
          ),
        ),
        h("div.page-actions", clearSel, compareBtn, h("a.btn.btn-primary", { href: "#/new" }, "New run")),
      ),
      h("div.toolbar", statusChips, envSel, methodSel, search, colPicker),
      h("div.table-wrap", table, empty),
      h("footer.table-foot", countEl, liveEl),
    ),
  );

  function persist() {
    const q = new URLSearchParams();
    if (state.status) q.set("status", state.status);
    if (state.env) q.set("env", state.env);
    if (state.method) q.set("method", state.method);
    if (state.text) q.set("q", state.text);
    if (state.sort !== "id") q.set("sort", state.sort);
    if (state.dir !== "desc") q.set("dir", state.dir);
    if (state.cols.join(",") !== DEFAULT_COLUMNS.join(",")) q.set("cols", state.cols.join(","));
    const qs = q.toString().replace(/%2C/g, ",").replace(/%3A/g, ":"); // readable, still valid
    history.replaceState(null, "", `#/runs${qs ? `?${qs}` : ""}`);
  }

  function setColumns(cols) {
    state.cols = parseColumns(cols.join(","));
    try {
      localStorage.setItem(COLS_KEY, state.cols.join(","));
    } catch {
      /* private mode: the URL keeps them */
    }
    persist();
    renderPicker();
    renderHead();
    renderBody();
  }

  function renderPicker() {
    const text = colSearch.value.trim().toLowerCase();
    const groups = [
      ["", "Run"],
      ["run", "Other fields"],
      ["config", "Config"],
      ["summary", "Final metrics"],
    ];
    const all = availableColumns([...state.runs.values()]);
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
            const box = h("input", { type: "checkbox", checked: state.cols.includes(c.id), "data-col-option": c.id });
            box.addEventListener("change", () =>
              setColumns(box.checked ? [...state.cols, c.id] : state.cols.filter((x) => x !== c.id)),
            );
            return h("label.colpicker-item", { title: c.title || null }, box, h("span", c.label));
          }),
        );
      }),
    );
  }

  function columns() {
    return state.cols.map(columnById).filter(Boolean);
  }

  function renderHead() {
    const row = h(
      "tr",
      h(
        "th.col-check",
        h("input", {
          type: "checkbox",
          "aria-label": "Select all shown",
          onchange: (e) => {
            for (const r of visible()) {
              if (e.target.checked) state.selected.add(r.id);
              else state.selected.delete(r.id);
            }
            renderBody();
          },
        }),
      ),
      columns().map((c) =>
        h(
          `th${c.num ? ".num" : ""}`,
          { "data-col": c.id, title: c.title || null },
          h("button.sort", { type: "button", onclick: () => sortBy(c.id) }, c.label, h("span.sort-mark")),
        ),
      ),
      h("th.col-actions", h("span.sr-only", "Actions")),
    );
    replace(thead, row);
  }

  function sortBy(col) {
    if (state.sort === col) state.dir = state.dir === "asc" ? "desc" : "asc";
    else {
      state.sort = col;
      state.dir = ["id", "created_at", "final_return", "outcome"].includes(col) ? "desc" : "asc";
    }
    persist();
    renderBody();
  }

  function visible() {
    const text = state.text.trim().toLowerCase();
    const list = [...state.runs.values()].filter((r) => {
      if (state.status === "active" && !ACTIVE.has(r.status)) return false;
      if (state.status && state.status !== "active" && r.status !== state.status) return false;
      if (state.env && r.env !== state.env) return false;
      if (state.method && r.method !== state.method) return false;
      if (text && !searchText(r).includes(text)) return false;
      return true;
    });
    const col = columnById(state.sort) || columnById("id");
    return list.sort(comparator(col, state.dir));
  }

  function renderBody() {
    const list = visible();
    clear(tbody);
    state.rows.clear();
    for (const run of list) {
      const row = renderRow(run);
      state.rows.set(run.id, row);
      tbody.append(row);
    }
    for (const th of thead.querySelectorAll("th[data-col]")) {
      const on = th.dataset.col === state.sort;
      th.setAttribute("aria-sort", on ? (state.dir === "asc" ? "ascending" : "descending") : "none");
      th.querySelector(".sort-mark").textContent = on ? (state.dir === "asc" ? " ▲" : " ▼") : "";
    }
    empty.hidden = state.runs.size > 0;
    table.hidden = state.runs.size === 0;
    const shown = list.length;
    countEl.textContent = state.runs.size
      ? `${shown} of ${state.runs.size} run${state.runs.size === 1 ? "" : "s"} shown${state.total > state.runs.size ? ` (newest ${state.runs.size} of ${state.total})` : ""}`
      : "";
    updateSelection();
  }

  function updateSelection() {
    const n = state.selected.size;
    compareBtn.disabled = n === 0;
    compareBtn.classList.toggle("btn-primary", n > 0);
    compareBtn.textContent = n ? `Compare ${n} selected` : "Compare selected";
    clearSel.hidden = n === 0;
  }

  function cell(col, run) {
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
        td.append(
          h("div.phase-line", h("span.phase-name", jobProgressText(run) || (run.status === "succeeded" ? "done" : ""))),
          bar,
        );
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

  function renderRow(run) {
    const check = h("input", {
      type: "checkbox",
      "aria-label": `Select run ${run.id}`,
      checked: state.selected.has(run.id),
    });
    check.addEventListener("change", () => {
      if (check.checked) state.selected.add(run.id);
      else state.selected.delete(run.id);
      updateSelection();
    });
    const actions = h(
      "td.col-actions",
      h(
        "button.btn.btn-small.btn-ghost",
        {
          type: "button",
          "data-action": "label",
          title: "Rename or tag this run",
          "aria-label": `Rename or tag run ${run.id}`,
          onclick: (e) => {
            e.stopPropagation();
            label(run);
          },
        },
        "✎",
      ),
    );
    if (ACTIVE.has(run.status)) {
      actions.append(
        h(
          "button.btn.btn-small.btn-ghost",
          {
            type: "button",
            "data-action": "cancel",
            disabled: run.cancel_requested,
            title: "Stop this run",
            onclick: (e) => {
              e.stopPropagation();
              cancel(run);
            },
          },
          run.cancel_requested ? "Cancelling…" : "Cancel",
        ),
      );
    } else if (TERMINAL.has(run.status)) {
      actions.append(
        h(
          "button.btn.btn-small.btn-ghost.btn-danger",
          {
            type: "button",
            "data-action": "delete",
            title: "Delete this run, its metrics and files",
            onclick: (e) => {
              e.stopPropagation();
              remove(run);
            },
          },
          "Delete",
        ),
      );
    }
    const row = h(
      "tr",
      {
        "data-run-id": run.id,
        "data-status": run.status,
        class: state.selected.has(run.id) ? "selected" : "",
      },
      h("td.col-check", check),
      columns().map((c) => cell(c, run)),
      actions,
    );
    row.addEventListener("click", (e) => {
      if (e.target.closest("a,button,input")) return;
      location.hash = `#/runs/${run.id}`;
    });
    return row;
  }

  function upsert(run, rerender = true) {
    if (run.kind && run.kind !== "run") return;
    const old = state.runs.get(run.id);
    state.runs.set(run.id, run);
    if (!rerender) return;
    const row = state.rows.get(run.id);
    if (row && old && old.status === run.status && !["status", "final_return", "outcome"].includes(state.sort)) {
      const fresh = renderRow(run);
      row.replaceWith(fresh);
      state.rows.set(run.id, fresh);
    } else {
      renderBody();
    }
  }

  async function label(run) {
    const value = await labelModal({ name: run.name || "", tags: run.tags || [] });
    if (!value) return;
    try {
      upsert(await api.labelRun(run.id, value));
      notify(`Run #${run.id} saved`, "ok");
    } catch (err) {
      notifyError(err, `Label run #${run.id}`);
    }
  }

  async function cancel(run) {
    if (
      !confirmAction(
        `Cancel run #${run.id}${run.name ? ` (${run.name})` : ""}? Its training stops; what it logged stays.`,
      )
    )
      return;
    try {
      upsert(await api.cancelRun(run.id));
      notify(`Run #${run.id}: cancel requested`, "ok");
    } catch (err) {
      notifyError(err, `Cancel run #${run.id}`);
    }
  }

  async function remove(run) {
    if (!confirmAction(`Delete run #${run.id}${run.name ? ` (${run.name})` : ""}, its metrics, logs and files?`))
      return;
    try {
      await api.deleteRun(run.id);
      state.runs.delete(run.id);
      state.selected.delete(run.id);
      renderBody();
      notify(`Run #${run.id} deleted`, "ok");
    } catch (err) {
      notifyError(err, `Delete run #${run.id}`);
    }
  }

  async function loadAll() {
    const page = await api.runs({ limit: 500 });
    state.stats.lists += 1;
    state.total = page.total;
    state.runs = mergeRuns(state.runs, page.items);
    state.dirty.clear();
    const envs = [...new Set(page.items.map((r) => r.env).filter(Boolean))].sort();
    const current = state.env;
    replace(
      envSel,
      h("option", { value: "" }, "All environments"),
      envs.map((e) => h("option", { value: e }, e)),
    );
    if (current && !envs.includes(current)) envSel.append(h("option", { value: current }, current));
    envSel.value = current;
    renderPicker();
    renderBody();
  }

  envSel.addEventListener("change", () => {
    state.env = envSel.value;
    persist();
    renderBody();
  });
  methodSel.addEventListener("change", () => {
    state.method = methodSel.value;
    persist();
    renderBody();
  });
  search.addEventListener("input", () => {
    state.text = search.value;
    persist();
    renderBody();
  });
  compareBtn.addEventListener("click", () => {
    location.hash = `#/compare?ids=${[...state.selected].sort((a, b) => a - b).join(",")}`;
  });
  clearSel.addEventListener("click", () => {
    state.selected.clear();
    renderBody();
  });

  renderHead();

  // Progress and collapse messages patch the cells of their rows in place (buttons and
  // checkboxes stay the same elements), at most 4 times a second; the whole body is drawn
  // again only when the table is sorted by progress.
  function patchRow(row, run) {
    const name = row.querySelector(".phase-name");
    if (name) name.textContent = jobProgressText(run) || (run.status === "succeeded" ? "done" : "");
    const bar = row.querySelector(".col-progress .progress");
    if (bar) setProgress(bar, overallFraction(run));
    const c = row.querySelector("td.col-collapse");
    if (c) replace(c, flag(collapseState(run)));
  }
  const redraw = throttle(() => {
    if (disposed) return;
    const ids = [...state.dirty];
    state.dirty.clear();
    if (state.sort === "progress") {
      renderBody();
      return;
    }
    for (const id of ids) {
      const row = state.rows.get(id);
      const run = state.runs.get(id);
      if (row && run) patchRow(row, run);
    }
  }, 250);
  const touched = (id) => {
    state.dirty.add(id);
    redraw();
  };

  // One list read at a time; a reconnect or resync during a read reads once more after it.
  let listing = null;
  let relist = false;
  let listed = null; // the first read: once the stream is open (or after 1.5 s without it)
  const reload = () => {
    if (listing) {
      relist = true;
      return listing;
    }
    listing = loadAll()
      .catch((err) => {
        notifyError(err, "Could not list the runs");
        if (!view.querySelector(".list-error"))
          view
            .querySelector(".table-wrap")
            .prepend(h("p.callout.callout-bad.list-error", `Could not list the runs: ${err.message}`));
      })
      .finally(() => {
        listing = null;
        if (relist && !disposed) {
          relist = false;
          reload();
        }
      });
    return listing;
  };
  let openedNow = null;
  const opened = new Promise((resolve) => {
    openedNow = resolve;
  });
  const firstList = () => {
    if (!listed) listed = reload();
    return listed;
  };

  // Live: status, progress and events of every job, over one SSE connection. The list is
  // read once the stream is open (nothing falls between the read and the stream) and again
  // after every reconnect: it fills what changed while no stream was open.
  const stream = new LiveStream(
    "/api/stream",
    {
      status: (job) => {
        state.stats.status += 1;
        upsert(job);
      },
      progress: (d) => {
        state.stats.progress += 1;
        const run = state.runs.get(d.job_id);
        if (run && !TERMINAL.has(run.status)) {
          run.progress = { phase: d.phase, step: d.step, total: d.total, fraction: d.fraction };
          if (d.live) run.live = { ...(run.live || {}), ...d.live };
          touched(d.job_id);
        }
      },
      event: (d) => {
        state.stats.event += 1;
        const run = state.runs.get(d.job_id);
        if (run && !TERMINAL.has(run.status) && (d.kind === "collapse" || d.kind === "recovered")) {
          run.live = { ...(run.live || {}), collapsed: d.kind === "collapse" };
          touched(d.job_id);
        }
      },
      resync: () => reload(),
    },
    (s) => {
      liveEl.className = `live-dot live-${s}`;
      liveEl.textContent = s === "live" ? "live" : s === "reconnecting" ? "reconnecting…" : s;
      if (s !== "live") return;
      if (!listed) openedNow();
      else reload();
    },
  ).start();
  await Promise.race([opened, new Promise((r) => setTimeout(r, 1500))]);
  await firstList();

  // The clock columns (elapsed, created) tick; they are found by column, not by position.
  const ago = setInterval(() => {
    const live = columns().filter((c) => c.live);
    if (!live.length) return;
    for (const row of tbody.children) {
      const run = state.runs.get(Number(row.dataset.runId));
      if (!run) continue;
      for (const c of live) {
        const td = row.querySelector(`td[data-col="${c.id}"]`);
        if (td) td.textContent = c.text(run);
      }
    }
  }, 5000);

  window.__studio.page = { name: "runs", state, stream };
  return () => {
    disposed = true;
    redraw.cancel();
    clearInterval(ago);
    stream.stop();
  };
}
