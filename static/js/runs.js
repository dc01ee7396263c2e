// Runs page: a live table of every run, filters and sorting, selection for Compare, cancel /
// delete on the row. Nothing is polled: status, progress (at most ~2 per second per run) and
// the collapse events of every job come over the one /api/stream connection; the list
// (with each run's `live` collapse flags) is read again on every (re)connect.
import { api } from "./api.js";
import { LiveStream } from "./sse.js";
import {
  ACTIVE,
  TERMINAL,
  badge,
  clear,
  fmtAgo,
  fmtReturn,
  h,
  jobProgressText,
  methodLabel,
  overallFraction,
  progressBar,
  replace,
  setProgress,
  throttle,
} from "./dom.js";
import { confirmAction, notify, notifyError } from "./ui.js";

const STATUS_FILTERS = [
  ["", "All"],
  ["active", "Active"],
  ["succeeded", "Succeeded"],
  ["failed", "Failed"],
  ["crashed", "Crashed"],
  ["cancelled", "Cancelled"],
];

const COLUMNS = [
  { id: "id", label: "Run", sort: (r) => r.id },
  { id: "status", label: "Status", sort: (r) => r.status },
  { id: "env", label: "Env", sort: (r) => r.env || "" },
  { id: "method", label: "Method", sort: (r) => r.method || "" },
  { id: "expert", label: "Expert", sort: (r) => cfg(r).expert || "" },
  { id: "seed", label: "Seed", sort: (r) => cfg(r).seed ?? -1, num: true },
  { id: "latents", label: "|Z|", sort: (r) => latentsOf(r).n ?? -1, num: true, title: "Number of latent actions" },
  { id: "progress", label: "Phase & progress", sort: (r) => overallFraction(r) ?? -1 },
  { id: "final_return", label: "Final return", sort: (r) => r.final_return ?? -Infinity, num: true },
  { id: "collapse", label: "Collapse", sort: (r) => collapseRank(r), title: "Mode collapse (paper Fig. 1b)" },
  { id: "created_at", label: "Created", sort: (r) => r.created_at, num: true },
];

function cfg(run) {
  return run.config || {};
}

export function latentsOf(run) {
  const s = run.summary || {};
  if (Number.isInteger(s.latents))
    return { n: s.latents, text: String(s.latents), title: s.latents_source ? `from ${s.latents_source}` : "" };
  const z = cfg(run).latents;
  if (Number.isInteger(z)) return { n: z, text: String(z), title: "" };
  if (z === "auto") return { n: null, text: "auto", title: "chosen by the cluster-count selection (Sec. 6.3)" };
  return { n: null, text: "|A|", title: "the number of real actions (ILPO's default)" };
}

/** {level: ok|warn|bad|none, text, title}; `live` defaults to the run's own `live` flags
 *  ({unique_latents, collapsed}: the last points of those series). */
export function collapseState(run, live = run.live) {
  const c = run.summary?.collapse;
  if (c) {
    if (c.collapsed) return { level: "bad", text: "collapsed", title: c.verdict };
    if (c.ever_collapsed) return { level: "warn", text: "recovered", title: c.verdict };
    return { level: "ok", text: "no collapse", title: c.verdict };
  }
  if (live && run.status === "running") {
    if (live.collapsed)
      return { level: "bad", text: "collapsing", title: "the collapse detector flags the latent policy now" };
    const unique = live.unique_latents;
    if (unique !== undefined && unique !== null) {
      const level = unique <= (cfg(run).collapse?.threshold ?? 1) ? "warn" : "ok";
      return { level, text: `${unique.toFixed(1)} z/batch`, title: "unique latent actions per batch (last point)" };
    }
  }
  return { level: "none", text: "–", title: "" };
}

/** Applies an all-jobs stream `progress` message to a run; false when it does not apply. */
export function applyProgress(run, d) {
  if (!run || TERMINAL.has(run.status)) return false; // the final status has the last word
  run.progress = { phase: d.phase, step: d.step, total: d.total, fraction: d.fraction };
  if (d.live) run.live = { ...(run.live || {}), ...d.live };
  return true;
}

/** Applies an all-jobs stream `event` message (collapse / recovered set the live flag). */
export function applyEvent(run, d) {
  if (!run || TERMINAL.has(run.status) || (d.kind !== "collapse" && d.kind !== "recovered")) return false;
  run.live = { ...(run.live || {}), collapsed: d.kind === "collapse" };
  return true;
}

/** The list read again, merged with what the stream brought meanwhile: a run the stream
 *  updated after the list was read keeps the stream's version; runs newer than the list
 *  (created meanwhile) stay. */
export function mergeRuns(held, items) {
  const out = new Map();
  for (const r of items) {
    const mine = held.get(r.id);
    out.set(r.id, mine && mine.updated_at > r.updated_at ? mine : r);
  }
  const newest = items.reduce((m, r) => Math.max(m, r.id), 0);
  for (const [id, r] of held) if (id > newest && !out.has(id)) out.set(id, r);
  return out;
}

function collapseFlag(col) {
  return h(`span.flag.flag-${col.level}`, { title: col.title || "" }, col.text);
}

function collapseRank(run) {
  const c = run.summary?.collapse;
  if (!c) return 0;
  return c.collapsed ? 3 : c.ever_collapsed ? 2 : 1;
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
    total: 0,
    rows: new Map(),
    dirty: new Set(), // run ids whose row waits for the next (throttled) redraw
    stats: { status: 0, progress: 0, event: 0, lists: 0 },
  };
  let disposed = false;

  const tbody = h("tbody");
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
    placeholder: "Search name or #id",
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

  const headRow = h(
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
    COLUMNS.map((c) =>
      h(
        `th${c.num ? ".num" : ""}`,
        { "data-col": c.id, title: c.title || null },
        h("button.sort", { type: "button", onclick: () => sortBy(c.id) }, c.label, h("span.sort-mark")),
      ),
    ),
    h("th.col-actions", h("span.sr-only", "Actions")),
  );
  const table = h("table.table.runs-table", h("thead", headRow), tbody);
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
            "Every training run of this studio. Status, phase and the collapse flag update live; select runs to compare them (paper Figs. 5 and 8).",
          ),
        ),
        h("div.page-actions", clearSel, compareBtn, h("a.btn.btn-primary", { href: "#/new" }, "New run")),
      ),
      h("div.toolbar", statusChips, envSel, methodSel, search),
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
    const qs = q.toString();
    history.replaceState(null, "", `#/runs${qs ? "?" + qs : ""}`);
  }

  function sortBy(col) {
    if (state.sort === col) state.dir = state.dir === "asc" ? "desc" : "asc";
    else {
      state.sort = col;
      state.dir = ["id", "created_at", "final_return"].includes(col) ? "desc" : "asc";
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
      if (text) {
        const hay = `#${r.id} ${r.name || ""} ${r.env || ""} ${r.method || ""}`.toLowerCase();
        if (!hay.includes(text)) return false;
      }
      return true;
    });
    const col = COLUMNS.find((c) => c.id === state.sort) || COLUMNS[0];
    const sign = state.dir === "asc" ? 1 : -1;
    list.sort((a, b) => {
      const x = col.sort(a),
        y = col.sort(b);
      if (x < y) return -sign;
      if (x > y) return sign;
      return b.id - a.id;
    });
    return list;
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
    for (const th of headRow.querySelectorAll("th[data-col]")) {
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

  function renderRow(run) {
    const c = cfg(run);
    const z = latentsOf(run);
    const col = collapseState(run);
    const bar = progressBar(overallFraction(run));
    bar.classList.add(`progress-${run.status}`);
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
    const actions = h("td.col-actions");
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
      { "data-run-id": run.id, "data-status": run.status, class: state.selected.has(run.id) ? "selected" : "" },
      h("td.col-check", check),
      h(
        "td.col-id",
        h("a", { href: `#/runs/${run.id}` }, `#${run.id}`),
        run.name ? h("span.run-name", run.name) : null,
        run.external ? h("span.tag", { title: "trained by an external script" }, "external") : null,
      ),
      h("td", badge(run.status)),
      h("td", run.env || "–"),
      h("td", h(`span.method.method-${run.method || "none"}`, methodLabel(run.method))),
      h("td", c.expert ? (c.expert === "noisy" ? `noisy ${c.noise ?? ""}` : "deterministic") : "–"),
      h("td.num", c.seed ?? "–"),
      h("td.num", { title: z.title }, z.text),
      h(
        "td.col-progress",
        h("div.phase-line", h("span.phase-name", jobProgressText(run) || (run.status === "succeeded" ? "done" : ""))),
        bar,
      ),
      h("td.num.col-return", fmtReturn(run.final_return)),
      h("td.col-collapse", collapseFlag(col)),
      h("td.muted", { title: new Date(run.created_at * 1000).toLocaleString() }, fmtAgo(run.created_at)),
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
    if (row && old && old.status === run.status && state.sort !== "status" && state.sort !== "final_return") {
      const fresh = renderRow(run);
      row.replaceWith(fresh);
      state.rows.set(run.id, fresh);
    } else {
      renderBody();
    }
  }

  async function cancel(run) {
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

  try {
    await loadAll();
  } catch (err) {
    notifyError(err, "Could not list the runs");
    view.querySelector(".table-wrap").prepend(h("p.callout.callout-bad", `Could not list the runs: ${err.message}`));
  }

  // Progress and collapse messages patch the cells of their rows in place (buttons and
  // checkboxes stay the same elements), at most 4 times a second; the whole body is drawn
  // again only when the table is sorted by progress.
  function patchRow(row, run) {
    const name = row.querySelector(".phase-name");
    if (name) name.textContent = jobProgressText(run) || (run.status === "succeeded" ? "done" : "");
    const bar = row.querySelector(".col-progress .progress");
    if (bar) setProgress(bar, overallFraction(run));
    const cell = row.querySelector(".col-collapse");
    if (cell) replace(cell, collapseFlag(collapseState(run)));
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
      const row = state.rows.get(id),
        run = state.runs.get(id);
      if (row && run) patchRow(row, run);
    }
  }, 250);
  const touched = (id) => {
    state.dirty.add(id);
    redraw();
  };

  // One list read at a time; a reconnect or resync during a read reads once more after it.
  let listing = null,
    relist = false;
  const reload = () => {
    if (listing) {
      relist = true;
      return listing;
    }
    listing = loadAll()
      .catch((err) => notifyError(err, "Reload runs"))
      .finally(() => {
        listing = null;
        if (relist && !disposed) {
          relist = false;
          reload();
        }
      });
    return listing;
  };

  // Live: status, progress and events of every job, over one SSE connection. After every
  // (re)connect the list is read again: it fills what changed while no stream was open.
  const stream = new LiveStream(
    "/api/stream",
    {
      status: (job) => {
        state.stats.status += 1;
        upsert(job);
      },
      progress: (d) => {
        state.stats.progress += 1;
        if (applyProgress(state.runs.get(d.job_id), d)) touched(d.job_id);
      },
      event: (d) => {
        state.stats.event += 1;
        if (applyEvent(state.runs.get(d.job_id), d)) touched(d.job_id);
      },
      resync: () => reload(),
    },
    (s) => {
      liveEl.className = `live-dot live-${s}`;
      liveEl.textContent = s === "live" ? "live" : s === "reconnecting" ? "reconnecting…" : s;
      if (s === "live") reload();
    },
  ).start();

  const ago = setInterval(() => {
    for (const row of tbody.children) {
      const run = state.runs.get(Number(row.dataset.runId));
      const cell = row.children[12];
      if (run && cell) cell.textContent = fmtAgo(run.created_at);
    }
  }, 30000);

  window.__studio.page = { name: "runs", state, stream };
  return () => {
    disposed = true;
    redraw.cancel();
    clearInterval(ago);
    stream.stop();
  };
}
