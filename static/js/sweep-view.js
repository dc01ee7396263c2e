// @ts-check
// #/sweeps/{id}: one sweep, live. Aggregated curves (mean ± std band per (method, expert) and
// one thin line per seed) of unique latent actions per batch and of the return against
// environment steps, the table of final returns with the expert and random references and
// "k of n seeds collapsed", and the members. The members' points come over the one all-jobs
// stream (`/api/stream?follow=<member ids>&keys=...`); after every (re)connect each curve reads
// only what is new (`/metrics?after=<last step held>`). The aggregates table is the server's
// (`GET /api/sweeps/{id}`), re-read when a member's status changes.
import { api } from "./api.js";
import {
  COLORS,
  GROUP_COLORS,
  PLOT_CONFIG,
  baseLayout,
  hline,
  label,
  plotlyMissing,
  plotlyReady,
  rgba,
  uniqueLatentsLayout,
} from "./charts.js";
import { ACTIVE, fmtReturn, replace, throttle } from "./dom.js";
import { RunFollower } from "./follow.js";
import { plotPurge, plotReact } from "./plots.js";
import { seedStatsCard } from "./seed-stats.js";
import { fromSweep } from "./seed-stats-data.js";
import { SeriesStore } from "./store.js";
import { KEYS, groupName, groupTraces, referenceLines } from "./sweep-data.js";
import { sweepApi } from "./sweep-form.js";
import { renderHead, renderTables, sweepSkeleton } from "./sweep-tables.js";
import { confirmAction, notify, notifyError } from "./ui.js";

/** @typedef {import("../types/api").GroupAggregate} GroupAggregate */

/** @param {Pick<GroupAggregate, "method" | "expert_kind">} g @param {number} i */
const groupColor = (g, i) => GROUP_COLORS[`${g.method}|${g.expert_kind}`] || COLORS[i % COLORS.length];

/**
 * @param {HTMLElement} view
 * @param {{ params: Record<string, string> }} route
 */
export async function sweepPage(view, { params }) {
  const id = Number(params.id);
  let sweep = await sweepApi.get(id);
  /** @type {Map<number, SeriesStore>} */
  const stores = new Map();
  /** @type {Map<number, { status: string, group: string, seed: number }>} */
  const runs = new Map(); // run id -> {status, group, seed}
  const seedStats = seedStatsCard(); // per-seed strips, IQM, profiles, P(X > Y) (seed-stats.js)
  const page = {
    name: "sweep",
    id,
    stores,
    stats: { metrics: 0, status: 0, fills: 0, refreshes: 0 },
    sweep,
    /** @type {ReturnType<typeof seedStatsCard> | undefined} */
    seedStats: undefined,
    /** @type {RunFollower["stream"] | undefined} */
    stream: undefined,
  };
  window.__studio.page = page;
  page.seedStats = seedStats;
  const el = sweepSkeleton(seedStats.el);
  const handlers = { onCancel, onResume, onDelete };
  /** @type {Record<string, any>} */
  let runDefaults = {};
  const head = () => renderHead(el, sweep, runDefaults, handlers);
  api
    .runSchema()
    .then((s) => {
      runDefaults = s.defaults || {};
      head();
    })
    .catch(() => {});
  replace(view, el.root);
  if (!plotlyReady()) view.querySelector(".chart-grid")?.prepend(plotlyMissing());

  function tables() {
    seedStats.update(fromSweep(sweep, groupName, groupColor));
    renderTables(el, sweep, groupColor);
  }

  // ------------------------------------------------------------------ data

  function syncMembers() {
    for (const m of sweep.members) {
      if (!m.run_id) continue;
      runs.set(m.run_id, { status: m.status, group: m.group, seed: m.seed });
      if (!stores.has(m.run_id)) stores.set(m.run_id, new SeriesStore(m.run_id, { maxPoints: 1000 }));
    }
  }

  /** Reads what a member logged after the last step held for each key.
   * @param {number} rid
   */
  async function readNew(rid) {
    await stores.get(rid)?.readNew(KEYS, 2000);
  }

  /** One key's traces of every group, and how many points they hold.
   * @param {string} key
   */
  function traces(key) {
    /** @type {PlotlyObject[]} */
    const out = [];
    let points = 0;
    sweep.groups.forEach((g, gi) => {
      const color = groupColor(g, gi);
      const curves = sweep.members
        .filter((m) => m.group === g.group && m.run_id && stores.has(m.run_id))
        .map((m) => ({ runId: m.run_id ?? 0, seed: m.seed, ...stores.get(m.run_id ?? 0)?.get(key) }))
        .filter((c) => c.steps?.length);
      // held series all have their steps and values (SeriesStore)
      const drawn = groupTraces(/** @type {import("./sweep-data.js").MemberCurve[]} */ (curves), {
        color,
        fill: rgba(color, 0.18),
        name: groupName(g),
        group: g.group,
      });
      out.push(...drawn.traces);
      points += drawn.points;
    });
    return { traces: out, points };
  }

  const draw = throttle(() => {
    if (!plotlyReady()) return;
    const uniq = traces("latent/unique_latents");
    const ret = traces("eval/return");
    const lines = referenceLines(sweep.groups);
    const maxZ = Math.max(2, ...sweep.members.map((m) => m.latents || 0));
    plotReact(el.uniqPlot, uniq.traces, uniqueLatentsLayout(maxZ, "unique z per batch"), PLOT_CONFIG);
    plotReact(
      el.retPlot,
      ret.traces,
      baseLayout({
        xaxis: { title: "environment steps of remapping" },
        yaxis: { title: "episode return" },
        hovermode: "closest",
        shapes: lines.map((r) => hline(r.y, r.color, r.dash, 1.5)),
        annotations: lines.map((r) =>
          label(1, r.y, `${r.label} ${fmtReturn(r.y)}`, r.textColor, r.below ? { yanchor: "top" } : undefined),
        ),
      }),
      PLOT_CONFIG,
    );
    el.uniqPlot.dataset.points = String(uniq.points);
    el.retPlot.dataset.points = String(ret.points);
  }, 500);

  let disposed = false;
  const refresh = throttle(async () => {
    if (disposed) return;
    page.stats.refreshes += 1;
    try {
      sweep = await sweepApi.get(id);
      page.sweep = sweep;
      syncMembers();
      head();
      tables();
      draw();
    } catch (err) {
      if (!disposed) notifyError(err, `Sweep #${id}`);
    }
  }, 1000);

  async function onCancel() {
    if (!(await confirmAction(`Cancel every queued and running run of sweep #${id}?`))) return;
    try {
      sweep = await sweepApi.cancel(id);
      head();
      notify("Cancelling the sweep", "ok");
    } catch (err) {
      notifyError(err, "Cancel");
    }
  }
  async function onResume() {
    try {
      await sweepApi.resume(id);
      notify("Resumed: the unfinished members are queued again", "ok");
      window.__studio.router?.go(`#/sweeps/${id}`);
    } catch (err) {
      notifyError(err, "Resume");
    }
  }
  async function onDelete() {
    if (!(await confirmAction(`Delete sweep #${id} and all of its runs?`))) return;
    try {
      await sweepApi.del(id);
      location.hash = "#/sweeps";
    } catch (err) {
      notifyError(err, "Delete");
    }
  }

  syncMembers();
  head();
  tables();
  await Promise.all(
    [...stores.keys()].map((rid) => readNew(rid).catch((err) => notifyError(err, `Metrics of run #${rid}`))),
  );
  draw();

  // ------------------------------------------------------------------ live

  const followed = [...runs.entries()].filter(([, r]) => ACTIVE.has(r.status)).map(([rid]) => rid);
  const follower = new RunFollower(followed, KEYS, stores, {
    readNew,
    draw,
    stats: page.stats,
    status: (job) => {
      const r = runs.get(job.id);
      if (r) r.status = job.status;
      refresh();
    },
    resume: () => refresh(),
  }).start();
  page.stream = follower.stream;

  return () => {
    disposed = true;
    draw.cancel();
    refresh.cancel();
    follower.stop();
    for (const p of [el.uniqPlot, el.retPlot]) if (plotlyReady()) plotPurge(p);
    seedStats.dispose();
  };
}
