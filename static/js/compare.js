// @ts-check
// Compare page controller: the selected runs, one environment per axis, grouped like for like
// (every config field that differs makes its own group, the seed aside; or the paper's method
// and expert kind, or any config field, each mixed group flagged), seeds counted as distinct
// seeds, a config diff, smoothing, a choice of x axis and a CSV export of exactly what the page
// draws. The runs come in one read (`/api/runs?ids=`); running ones are followed over the one
// all-jobs stream (`/api/stream?follow=<ids>&keys=<the curves' keys>`), so 20 live runs cost
// one SSE connection and no polling. After every (re)connect the gap is read with `?after=`.
// This module wires the pieces: the toolbar (compare-controls.js), the charts
// (compare-charts.js), the tables (compare-tables.js), the picker without runs
// (compare-picker.js); what is drawn is computed in compare-data.js (pure, unit-tested).
import { api } from "./api.js";
import { COLORS, GROUP_COLORS, plotlyMissing, plotlyReady } from "./charts.js";
import { CompareCharts } from "./compare-charts.js";
import { compareControls, initialSmoothing } from "./compare-controls.js";
import { compareHash, compareRows, compareView, LIKE_GROUP, X_MODES } from "./compare-data.js";
import { pickerPage } from "./compare-picker.js";
import { CompareTables } from "./compare-tables.js";
import { ACTIVE, h, replace, throttle } from "./dom.js";
import { RunFollower } from "./follow.js";
import { toCSV } from "./format.js";
import { applyEvent, applyProgress } from "./outcome.js";
import { seedStatsCard } from "./seed-stats.js";
import { fromCompareView } from "./seed-stats-data.js";
import { outcomeOf } from "./outcome.js";
import { SeriesStore } from "./store.js";
import { notifyError } from "./ui.js";

/** @typedef {import("./api.js").Run} Run */
/** @typedef {import("./compare-data.js").CompareView} CompareView */
/** @typedef {import("./compare-data.js").CompareOptions} CompareOptions */

// Kept for callers of the old module (the helper lives in series.js now).
export { aggregate } from "./series.js";

const KEYS = ["eval/return", "eval/final_return", "latent/unique_latents"];
const MAX_IDS = 500; // what /api/runs?ids= accepts

/** @param {string | undefined} text */
const parseIds = (text) => [
  ...new Set(
    (text || "")
      .split(",")
      .map((s) => Number(s.trim()))
      .filter((n) => Number.isInteger(n) && n > 0),
  ),
];

/**
 * @param {HTMLElement} view
 * @param {{ query: Record<string, string | undefined> }} route
 */
export async function comparePage(view, { query }) {
  if (query.sweep) {
    // a sweep opens as its members (the newest run per group and seed)
    const sweep = await api.sweep(Number(query.sweep));
    query = {
      ...query,
      ids: sweep.members
        .map((m) => m.run_id)
        .filter(Boolean)
        .join(","),
    };
  }
  const asked = parseIds(query.ids);
  if (!asked.length) return pickerPage(view);
  const ids = asked.slice(0, MAX_IDS);

  /** @type {Map<number, Run>} */
  const runs = new Map();
  /** @type {Map<number, SeriesStore>} */
  const stores = new Map();
  const missing = [];
  try {
    const found = await api.runs({ ids, limit: ids.length });
    for (const r of found.items.sort((a, b) => a.id - b.id)) runs.set(r.id, r);
    for (const id of ids) if (!runs.has(id)) missing.push(`#${id}: not found`);
  } catch (err) {
    missing.push(err instanceof Error ? err.message : String(err));
  }
  if (asked.length > ids.length) missing.push(`only the first ${MAX_IDS} of ${asked.length} runs are compared`);
  /** @type {CompareOptions} */
  const opts = {
    group: query.group || LIKE_GROUP,
    x: query.x && X_MODES[query.x] ? query.x : "env",
    smoothing: initialSmoothing(query),
  };
  const seedStats = seedStatsCard(); // per-seed strips, IQM, profiles, P(X > Y) (seed-stats.js)
  const page = {
    name: "compare",
    ids,
    runs,
    stores,
    opts,
    /** @type {CompareView | null} */
    view: null,
    /** @type {string | null} */
    lastCsv: null,
    seedStats,
    stats: { metrics: 0, status: 0, progress: 0, event: 0, fills: 0 },
    /** @type {import("./sse.js").LiveStream | null} */
    stream: null,
    /** @type {number[]} */
    followed: [],
  };
  window.__studio.page = page;
  /** @type {Record<string, unknown> | null} */
  let defaults = null;
  const list = () => [...runs.values()].sort((a, b) => a.id - b.id);

  const controls = compareControls(opts, {
    onChange: () => {
      history.replaceState(null, "", compareHash(ids, opts));
      draw();
    },
    onExport: () => {
      const csv = toCSV(compareRows(page.view || { envs: [] }));
      const a = h("a", {
        href: URL.createObjectURL(new Blob([csv], { type: "text/csv" })),
        download: `compare-${ids.join("-")}.csv`,
      });
      page.lastCsv = csv;
      document.body.append(a);
      a.click();
      setTimeout(() => {
        URL.revokeObjectURL(a.href);
        a.remove();
      }, 1000);
    },
  });
  const envsEl = h("div.compare-envs");
  const charts = new CompareCharts(envsEl);
  const tables = new CompareTables();
  const note = h("p.muted.small.compare-note");

  replace(
    view,
    h(
      "section.page.page-wide.compare-page",
      h(
        "header.page-head",
        h(
          "div",
          h("h1", `Compare ${runs.size} run${runs.size === 1 ? "" : "s"}`),
          h(
            "p.lede",
            "One environment per axis. Within it, runs are grouped like for like: runs whose configs differ in anything but the seed are never averaged together (Group by: the paper's method and expert kind in its colours, ILPO blue/orange, ILPO-MP green/red for deterministic/noisy experts, or any config field; a group that then mixes configs is flagged). Several seeds per group give the mean and its spread; single seeds show how much initialisation matters (Sec. 6.4).",
          ),
        ),
        h(
          "div.page-actions",
          controls.exportBtn,
          h("a.btn.btn-ghost", { href: `#/runs?select=${ids.join(",")}` }, "Change selection"),
        ),
      ),
      missing.length ? h("p.callout.callout-warn", `Not found: ${missing.join("; ")}`) : null,
      controls.toolbar,
      note,
      tables.mixedNote,
      envsEl,
      h("div.stack", tables.groupsCard, seedStats.el, tables.diffCard, tables.runsCard),
    ),
  );
  controls.fillGroupOptions(list());
  if (!plotlyReady()) envsEl.prepend(plotlyMissing());

  // ------------------------------------------------------------------ data

  /** @param {number} id */
  async function loadRun(id) {
    const store = new SeriesStore(id, { maxPoints: 1000 });
    stores.set(id, store);
    const resp = await api.metrics(id, { keys: KEYS, max_points: 1000 });
    store.replaceFrom(resp);
    store.loaded = true;
  }
  await Promise.all(
    [...runs.keys()].map((id) => loadRun(id).catch((err) => notifyError(err, `Metrics of run #${id}`))),
  );

  /**
   * Reads what a run logged after the last step held for each key (gaps, the end of a run).
   * @param {number} id
   */
  async function readNew(id) {
    await stores.get(id)?.readNew(KEYS, 5000);
  }

  // ------------------------------------------------------------------ drawing

  /** @param {number} id @param {string} key */
  const seriesOf = (id, key) => stores.get(id)?.get(key);
  const draw = throttle(() => {
    const viewData = compareView(list(), (id) => seriesOf(id, "eval/return"), opts, {
      palette: COLORS,
      paper: GROUP_COLORS,
    });
    for (const env of viewData.envs) charts.draw(env, opts, (id) => seriesOf(id, "latent/unique_latents"));
    page.view = viewData;
    tables.render(viewData);
    seedStats.update(fromCompareView(viewData, (r) => outcomeOf(r).score));
    tables.renderDiff(list(), defaults);
    const envN = viewData.envs.length;
    const active = list().filter((r) => ACTIVE.has(r.status)).length;
    note.textContent = `${runs.size} runs in ${envN} environment${envN === 1 ? "" : "s"} (one axis each)${active ? ` · ${active} still training: the curves extend as they learn` : ""}.`;
  }, 500);

  api
    .runSchema()
    .then((s) => {
      defaults = s.defaults;
      tables.renderDiff(list(), defaults);
    })
    .catch(() => {});
  draw();

  // ------------------------------------------------------------------ live

  // The runs still queued or running when the page opened are followed; finished runs do
  // not change, so a page of finished runs opens no stream at all.
  const followed = list()
    .filter((r) => ACTIVE.has(r.status))
    .map((r) => r.id);
  const follower = new RunFollower(followed, KEYS, stores, {
    readNew,
    draw,
    stats: page.stats,
    status: (job) => {
      if (!runs.has(job.id)) return;
      runs.set(job.id, job);
      draw();
    },
    // the runs' state in one read, before the gap of each curve
    resume: async () => {
      try {
        const fresh = await api.runs({ ids: followed, limit: followed.length });
        for (const r of fresh.items) {
          const held = runs.get(r.id);
          if (!held || r.updated_at >= held.updated_at) runs.set(r.id, r);
        }
      } catch (err) {
        notifyError(err, "Following the runs");
      }
    },
    handlers: {
      progress: (d) => {
        const run = runs.get(d.job_id);
        if (run) {
          page.stats.progress += 1;
          if (applyProgress(run, d)) draw();
        }
      },
      event: (d) => {
        const run = runs.get(d.job_id);
        if (run) {
          page.stats.event += 1;
          if (applyEvent(run, d)) draw();
        }
      },
    },
  }).start();
  page.stream = follower.stream;
  page.followed = followed;

  return () => {
    draw.cancel();
    follower.stop();
    charts.dispose();
    seedStats.dispose();
  };
}
