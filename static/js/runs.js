// @ts-check
// Runs page controller: a live table of every run with chosen columns (any config field or
// final metric), names and tags, filters and sorting, selection for Compare, cancel / delete
// on the row. Nothing is polled: status, progress and collapse events of every job come over
// the one /api/stream connection; the list is read once the stream is open and again on
// reconnects. The pieces: the toolbar (runs-toolbar.js), the table (runs-table.js), its state
// and live updates (runs-data.js, pure); what a column holds lives in columns.js, outcome and
// collapse words in outcome.js.
import { api } from "./api.js";
import { parseColumns } from "./columns.js";
import { h, replace, throttle } from "./dom.js";
import { isRun } from "./follow.js";
import { mergeRuns } from "./outcome.js";
import {
  applyLiveEvent,
  applyLiveProgress,
  countText,
  runsHash,
  sortedBy,
  viewFromQuery,
  visibleRuns,
} from "./runs-data.js";
import { runActions } from "./runs-actions.js";
import { RunsTable } from "./runs-table.js";
import { runsToolbar } from "./runs-toolbar.js";
import { LiveStream } from "./sse.js";
import { notifyError } from "./ui.js";

/** @typedef {import("./api.js").Run} Run */

// Kept for modules written against the old layout (the helpers live in outcome.js and dom.js).
export { statusBadge } from "./dom.js";
export { applyEvent, applyProgress, collapseState, latentsOf, mergeRuns } from "./outcome.js";

const COLS_KEY = "ilpoStudioRunColumns";

function storedColumns() {
  try {
    return localStorage.getItem(COLS_KEY) || "";
  } catch {
    return "";
  }
}

/**
 * @param {HTMLElement} view
 * @param {{ query: Record<string, string | undefined> }} route
 */
export async function runsPage(view, { query }) {
  const state = {
    /** @type {Map<number, Run>} */
    runs: new Map(),
    selected: new Set((query.select || "").split(",").filter(Boolean).map(Number)),
    view: viewFromQuery(query, storedColumns()),
    total: 0,
    /** @type {Set<number>} run ids whose row waits for the next (throttled) redraw */
    dirty: new Set(),
    stats: { status: 0, progress: 0, event: 0, lists: 0 },
  };
  let disposed = false;
  const held = () => [...state.runs.values()];

  const countEl = h("span.muted");
  const liveEl = h("span.live-dot", { title: "Live status updates" }, "live");
  const compareBtn = h(
    "button.btn",
    { type: "button", disabled: true, "data-action": "compare", title: "Select runs in the table to compare them" },
    "Compare selected",
  );
  const clearSel = h("button.btn.btn-ghost", { type: "button", hidden: true }, "Clear selection");
  const toolbar = runsToolbar(state.view, {
    changed: () => {
      persist();
      renderBody();
    },
    setColumns,
    runs: held,
  });
  const actions = runActions({
    upsert: (run) => upsert(run),
    removed: (id) => {
      state.runs.delete(id);
      state.selected.delete(id);
      renderBody();
    },
  });
  const table = new RunsTable(state, {
    ...actions,
    sortBy: (col) => {
      Object.assign(state.view, sortedBy(state.view, col));
      persist();
      renderBody();
    },
    visible: () => visibleRuns(held(), state.view),
    selectionChanged: updateSelection,
    rerender: () => renderBody(),
  });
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
  const tableWrap = h("div.table-wrap", table.table, empty);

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
      toolbar.el,
      tableWrap,
      h("footer.table-foot", countEl, liveEl),
    ),
  );

  function persist() {
    history.replaceState(null, "", runsHash(state.view));
  }

  /** @param {string[]} cols */
  function setColumns(cols) {
    state.view.cols = parseColumns(cols.join(","));
    try {
      localStorage.setItem(COLS_KEY, state.view.cols.join(","));
    } catch {
      /* private mode: the URL keeps them */
    }
    persist();
    toolbar.renderPicker();
    table.renderHead();
    renderBody();
  }

  function renderBody() {
    const list = visibleRuns(held(), state.view);
    table.renderBody(list);
    empty.hidden = state.runs.size > 0;
    table.table.hidden = state.runs.size === 0;
    countEl.textContent = countText(list.length, state.runs.size, state.total);
    updateSelection();
  }

  function updateSelection() {
    const n = state.selected.size;
    compareBtn.disabled = n === 0;
    compareBtn.classList.toggle("btn-primary", n > 0);
    compareBtn.textContent = n ? `Compare ${n} selected` : "Compare selected";
    clearSel.hidden = n === 0;
  }

  /**
   * A run's new record: its row redrawn in place, or the body when its place may change.
   * @param {Run} run
   */
  function upsert(run) {
    if (run.kind && run.kind !== "run") return;
    const old = state.runs.get(run.id);
    state.runs.set(run.id, run);
    const inPlace =
      old && old.status === run.status && !["status", "final_return", "outcome"].includes(state.view.sort);
    if (!inPlace || !table.replaceRow(run)) renderBody();
  }

  async function loadAll() {
    const page = await api.runs({ limit: 500 });
    state.stats.lists += 1;
    state.total = page.total;
    state.runs = mergeRuns(state.runs, page.items);
    state.dirty.clear();
    toolbar.setEnvs(page.items);
    toolbar.renderPicker();
    renderBody();
  }

  compareBtn.addEventListener("click", () => {
    location.hash = `#/compare?ids=${[...state.selected].sort((a, b) => a - b).join(",")}`;
  });
  clearSel.addEventListener("click", () => {
    state.selected.clear();
    renderBody();
  });

  table.renderHead();

  // Progress and collapse messages patch the cells of their rows in place (buttons and
  // checkboxes stay the same elements), at most 4 times a second; the whole body is drawn
  // again only when the table is sorted by progress.
  const redraw = throttle(() => {
    if (disposed) return;
    const ids = [...state.dirty];
    state.dirty.clear();
    if (state.view.sort === "progress") {
      renderBody();
      return;
    }
    for (const id of ids) {
      const run = state.runs.get(id);
      if (run) table.patchRow(run);
    }
  }, 250);
  /** @param {number} id */
  const touched = (id) => {
    state.dirty.add(id);
    redraw();
  };

  // One list read at a time; a reconnect or resync during a read reads once more after it.
  /** @type {Promise<void> | null} */
  let listing = null;
  let relist = false;
  /** @type {Promise<void> | null} the first read: once the stream is open (or after 1.5 s without it) */
  let listed = null;
  /** @returns {Promise<void>} */
  const reload = () => {
    if (listing) {
      relist = true;
      return listing;
    }
    listing = loadAll()
      .catch((err) => {
        notifyError(err, "Could not list the runs");
        if (!view.querySelector(".list-error"))
          tableWrap.prepend(
            h(
              "p.callout.callout-bad.list-error",
              `Could not list the runs: ${err instanceof Error ? err.message : err}`,
            ),
          );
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
  /** @type {() => void} */
  let openedNow = () => {};
  /** @type {Promise<void>} */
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
        if (isRun(job)) upsert(job);
      },
      progress: (d) => {
        state.stats.progress += 1;
        const run = state.runs.get(d.job_id);
        if (run && applyLiveProgress(run, d)) touched(d.job_id);
      },
      event: (d) => {
        state.stats.event += 1;
        const run = state.runs.get(d.job_id);
        if (run && applyLiveEvent(run, d)) touched(d.job_id);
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

  // The clock columns (elapsed, created) tick.
  const ago = setInterval(() => table.tick(state.runs), 5000);

  window.__studio.page = { name: "runs", state, stream };
  return () => {
    disposed = true;
    redraw.cancel();
    clearInterval(ago);
    stream.stop();
  };
}
