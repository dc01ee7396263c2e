// Compare: the selected runs, one environment per axis (runs are grouped by environment
// first, then by method and expert kind as in the paper's Figs. 5 and 8, or by any config
// field), seeds counted as distinct seeds, a config diff of the compared runs, smoothing, a
// choice of x axis and a CSV export of exactly what the page draws. The runs come in one
// read (`/api/runs?ids=`); running ones are followed over the one all-jobs stream
// (`/api/stream?follow=<ids>&keys=<the curves' keys>`), so 20 live runs cost one SSE
// connection and no polling. After every (re)connect the gap is read with `?after=`.
// The data work is pure and unit-tested (compare-data.js); this module draws and wires.
import { api } from "./api.js";
import {
  COLORS,
  GROUP_COLORS,
  GL_MIN_POINTS,
  baseLayout,
  hasWebGL,
  hline,
  label,
  PLOT_CONFIG,
  plotlyMissing,
  plotlyReady,
  rgba,
  uniqueLatentsLayout,
} from "./charts.js";
import {
  compareRows,
  configDiff,
  curveOf,
  groupCurve,
  groupRuns,
  PAPER_GROUP,
  paperKey,
  reducedBudgets,
  seedsOf,
  X_MODES,
} from "./compare-data.js";
import { leaves } from "./columns.js";
import { ACTIVE, fmtAgo, fmtReturn, figLink, h, methodLabel, replace, throttle, statusBadge } from "./dom.js";
import { toCSV } from "./format.js";
import { applyEvent, applyProgress, collapseState, fmtScore, latentsOf, outcomeOf } from "./outcome.js";
import { SeriesStore } from "./store.js";
import { RunFollower } from "./follow.js";
import { notifyError } from "./ui.js";
import { plotPurge, plotReact } from "./plots.js";
import { seedStatsCard } from "./seed-stats.js";
import { fromCompareView } from "./seed-stats-data.js";

// Kept for callers of the old module (the helper lives in series.js now).
export { aggregate } from "./series.js";

const KEYS = ["eval/return", "eval/final_return", "latent/unique_latents"];
const MAX_IDS = 500; // what /api/runs?ids= accepts
const SMOOTH_KEY = "ilpoStudioCompareSmoothing";

function initialSmoothing(query) {
  const v = Number(
    query.smooth ??
      (() => {
        try {
          return localStorage.getItem(SMOOTH_KEY);
        } catch {
          return 0;
        }
      })(),
  );
  return Number.isFinite(v) ? Math.max(0, Math.min(0.99, v)) : 0;
}

export async function comparePage(view, { query }) {
  if (query.sweep) {
    // a sweep opens as its members (the newest run per group and seed)
    const sweep = await api.get(`/api/sweeps/${Number(query.sweep)}`);
    query = {
      ...query,
      ids: sweep.members
        .map((m) => m.run_id)
        .filter(Boolean)
        .join(","),
    };
  }
  const asked = [
    ...new Set(
      (query.ids || "")
        .split(",")
        .map((s) => Number(s.trim()))
        .filter((n) => Number.isInteger(n) && n > 0),
    ),
  ];
  if (!asked.length) return pickerPage(view);
  const ids = asked.slice(0, MAX_IDS);

  const runs = new Map();
  const stores = new Map();
  const missing = [];
  try {
    const found = await api.runs({ ids, limit: ids.length });
    for (const r of found.items.sort((a, b) => a.id - b.id)) runs.set(r.id, r);
    for (const id of ids) if (!runs.has(id)) missing.push(`#${id}: not found`);
  } catch (err) {
    missing.push(err.message);
  }
  if (asked.length > ids.length) missing.push(`only the first ${MAX_IDS} of ${asked.length} runs are compared`);
  const opts = {
    group: query.group || PAPER_GROUP,
    x: X_MODES[query.x] ? query.x : "env",
    smoothing: initialSmoothing(query),
  };
  const page = {
    name: "compare",
    ids,
    runs,
    stores,
    opts,
    view: null,
    stats: { metrics: 0, status: 0, progress: 0, event: 0, fills: 0 },
  };
  window.__studio.page = page;
  let defaults = null;

  // ------------------------------------------------------------------ controls

  const groupSel = h(
    "select.input",
    { name: "group", "aria-label": "Group runs by" },
    h("option", { value: PAPER_GROUP }, "method & expert (paper)"),
  );
  const xSel = h(
    "select.input",
    { name: "x", "aria-label": "x axis" },
    Object.entries(X_MODES).map(([k, m]) => h("option", { value: k }, m.label)),
  );
  const smoothInput = h("input", {
    type: "range",
    min: 0,
    max: 0.99,
    step: 0.01,
    value: opts.smoothing,
    "aria-label": "Smoothing (EMA)",
    name: "smooth",
  });
  const smoothValue = h("span.mono", opts.smoothing ? opts.smoothing.toFixed(2) : "off");
  const exportBtn = h(
    "button.btn.btn-ghost",
    { type: "button", "data-action": "export-csv", title: "The curves this page draws, as CSV" },
    "Export CSV",
  );
  const envsEl = h("div.compare-envs");
  const groupBody = h("tbody");
  const seedStats = seedStatsCard(); // per-seed strips, IQM, profiles, P(X > Y) (seed-stats.js)
  page.seedStats = seedStats;
  const tableBody = h("tbody");
  const diffEl = h("div.config-diff");
  const note = h("p.muted.small.compare-note");

  function fillGroupOptions() {
    const diff = configDiff([...runs.values()])
      .map((d) => d.path)
      .filter((p) => p !== "seed");
    const all = new Set();
    for (const r of runs.values()) for (const [p] of leaves(r.config)) all.add(p);
    const rest = [...all].filter((p) => !diff.includes(p) && p !== "seed").sort();
    replace(
      groupSel,
      h("option", { value: PAPER_GROUP }, "method & expert (paper)"),
      diff.length
        ? h(
            "optgroup",
            { label: "Fields that differ" },
            diff.map((p) => h("option", { value: p }, p)),
          )
        : null,
      rest.length
        ? h(
            "optgroup",
            { label: "Other config fields" },
            rest.map((p) => h("option", { value: p }, p)),
          )
        : null,
    );
    if (![...groupSel.options].some((o) => o.value === opts.group))
      groupSel.append(h("option", { value: opts.group }, opts.group));
    groupSel.value = opts.group;
  }
  xSel.value = opts.x;

  function persist() {
    const q = new URLSearchParams({ ids: ids.join(",") });
    if (opts.group !== PAPER_GROUP) q.set("group", opts.group);
    if (opts.x !== "env") q.set("x", opts.x);
    if (opts.smoothing) q.set("smooth", String(opts.smoothing));
    history.replaceState(null, "", `#/compare?${q.toString().replace(/%2C/g, ",")}`);
  }
  groupSel.addEventListener("change", () => {
    opts.group = groupSel.value;
    persist();
    draw();
  });
  xSel.addEventListener("change", () => {
    opts.x = xSel.value;
    persist();
    draw();
  });
  smoothInput.addEventListener("input", () => {
    opts.smoothing = Number(smoothInput.value);
    smoothValue.textContent = opts.smoothing ? opts.smoothing.toFixed(2) : "off";
    try {
      localStorage.setItem(SMOOTH_KEY, String(opts.smoothing));
    } catch {
      /* the URL keeps it */
    }
    persist();
    draw();
  });
  exportBtn.addEventListener("click", () => {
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
  });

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
            "One environment per axis. Within it, runs are grouped by method and expert kind in the paper's colours (ILPO blue/orange, ILPO-MP green/red for deterministic/noisy experts), or by any config field. Several seeds per group give the mean and its spread; single seeds show how much initialisation matters (Sec. 6.4).",
          ),
        ),
        h(
          "div.page-actions",
          exportBtn,
          h("a.btn.btn-ghost", { href: `#/runs?select=${ids.join(",")}` }, "Change selection"),
        ),
      ),
      missing.length ? h("p.callout.callout-warn", `Not found: ${missing.join("; ")}`) : null,
      h(
        "div.toolbar.compare-toolbar",
        h("label.control", h("span", "Group by"), groupSel),
        h("label.control", h("span", "x axis"), xSel),
        h("label.control", h("span", "Smoothing (EMA)"), smoothInput, smoothValue),
      ),
      note,
      envsEl,
      h(
        "div.stack",
        h(
          "section.card",
          h("h2.card-title", "Groups"),
          h(
            "div.table-wrap",
            h(
              "table.table.groups-table",
              h(
                "thead",
                h(
                  "tr",
                  [
                    "Environment",
                    "Group",
                    "Runs",
                    "Seeds",
                    "Score (mean)",
                    "Final return (mean ± std)",
                    "Collapsed",
                    "Min / max",
                  ].map((t) => h("th", t)),
                ),
              ),
              groupBody,
            ),
          ),
        ),
        seedStats.el,
        h("section.card", { "data-card": "config-diff" }, h("h2.card-title", "Config diff"), diffEl),
        h(
          "section.card",
          h("h2.card-title", "Runs"),
          h(
            "div.table-wrap",
            h(
              "table.table.final-table",
              h(
                "thead",
                h(
                  "tr",
                  ["Run", "Status", "Env", "Group", "Seed", "Latent actions", "Outcome", "Collapse"].map((t) =>
                    h("th", t),
                  ),
                ),
              ),
              tableBody,
            ),
          ),
        ),
      ),
    ),
  );
  fillGroupOptions();
  if (!plotlyReady()) envsEl.prepend(plotlyMissing());

  // ------------------------------------------------------------------ data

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

  /** Reads what a run logged after the last step held for each key (gaps, the end of a run). */
  async function readNew(id) {
    await stores.get(id)?.readNew(KEYS, 5000);
  }

  // ------------------------------------------------------------------ drawing

  const envCards = new Map(); // env -> {section, plots}

  function envSection(env) {
    if (envCards.has(env)) return envCards.get(env);
    const plot = (chart) =>
      h("div.plot", {
        "data-chart": chart,
        "data-env": env,
        "data-points": "0",
        role: "img",
        "aria-label": `Chart: ${chart.replace("cmp-", "")} for ${env}`,
      });
    const plots = {
      mean: plot("cmp-mean"),
      seeds: plot("cmp-seeds"),
      unique: plot("cmp-unique"),
      final: plot("cmp-final"),
    };
    const card = (title, fig, el, caption) =>
      h(
        "section.card.chart-card",
        h(
          "header.card-head",
          h(
            "div",
            h("h3.card-title", title),
            fig ? h("span.figref", "mirrors ", figLink(fig), " of Struckmeier & Kyrki") : null,
          ),
        ),
        h("div.plot-wrap", el),
        h("p.caption", caption),
      );
    const section = h(
      "section.compare-env",
      { "data-env": env },
      h("h2.env-title", env),
      h(
        "div.chart-grid",
        card(
          "Return by group (mean ± std across seeds)",
          "Fig. 5",
          plots.mean,
          "Greedy remapping return, averaged over each group's runs with a ±1 standard deviation band; each run counts only within its own range. Dashed: the expert, dotted: a random policy, for this environment.",
        ),
        card(
          "Return per run",
          "Fig. 8",
          plots.seeds,
          "One line per run. ILPO from deterministic experts typically succeeds for a few lucky seeds only; ILPO-MP should remove the catastrophic failures.",
        ),
        card(
          "Unique latent actions per batch",
          "Fig. 1b",
          plots.unique,
          "Every run's mode-collapse signal: curves that fall to the red line at 1 and stay there are collapsed runs.",
        ),
        card(
          "Final return per run",
          null,
          plots.final,
          "Each dot is one run's final return; the box shows the group's spread across seeds. Hover a dot for the run.",
        ),
      ),
    );
    envsEl.append(section);
    const entry = { section, plots };
    envCards.set(env, entry);
    return entry;
  }

  function references(list) {
    const shapes = [];
    const annotations = [];
    const mean = (xs) => (xs.length ? xs.reduce((a, b) => a + b, 0) / xs.length : null);
    const byKind = new Map();
    const randoms = [];
    for (const r of list) {
      const s = r.summary || {};
      if (typeof s.random_return === "number") randoms.push(s.random_return);
      if (typeof s.expert_return !== "number") continue;
      const kind = r.config?.expert || "?";
      if (!byKind.has(kind)) byKind.set(kind, []);
      byKind.get(kind).push(s.expert_return);
    }
    for (const [kind, es] of byKind) {
      const e = mean(es);
      const color = kind === "noisy" ? "#c2410c" : "#1d4ed8";
      shapes.push(hline(e, color, "dash", 1.5));
      annotations.push(label(1, e, `${kind} expert ${fmtReturn(e)}`, color));
    }
    const rnd = mean(randoms);
    if (rnd !== null) {
      shapes.push(hline(rnd, "#64748b", "dot", 1.5));
      annotations.push(label(1, rnd, `random ${fmtReturn(rnd)}`, "#475569", { yanchor: "top" }));
    }
    return { shapes, annotations };
  }

  const draw = throttle(() => {
    const grouped = groupRuns([...runs.values()], opts.group);
    const viewData = { envs: [] };
    let gi = 0;
    for (const [env, groups] of grouped) {
      const { plots } = envSection(env);
      const list = [...groups.values()].flat();
      const refs = references(list);
      const meanTraces = [];
      const seedTraces = [];
      const uniqTraces = [];
      const finalTraces = [];
      const envView = { env, groups: [] };
      for (const [label_, members] of groups) {
        const color =
          opts.group === PAPER_GROUP
            ? GROUP_COLORS[paperKey(members[0])] || COLORS[gi % COLORS.length]
            : COLORS[gi % COLORS.length];
        gi += 1;
        const seeds = seedsOf(members);
        const runCurves = members.map((r) => ({
          id: r.id,
          seed: r.config?.seed,
          curve: curveOf(r, stores.get(r.id)?.get("eval/return"), { xMode: opts.x, smoothing: opts.smoothing }),
        }));
        const mean = groupCurve(runCurves.map((c) => c.curve));
        const n = `n=${members.length}${seeds.repeats ? ` runs, ${seeds.n} seed${seeds.n === 1 ? "" : "s"}` : ""}`;
        envView.groups.push({
          label: label_,
          mean: mean.steps.length ? mean : null,
          runs: runCurves,
          seeds,
          members,
          color,
        });
        if (mean.steps.length) {
          const lo = mean.mean.map((m, i) => m - mean.std[i]);
          const hi = mean.mean.map((m, i) => m + mean.std[i]);
          meanTraces.push({
            type: "scatter",
            mode: "lines",
            x: mean.steps,
            y: lo,
            line: { width: 0, color },
            hoverinfo: "skip",
            showlegend: false,
            legendgroup: label_,
          });
          meanTraces.push({
            type: "scatter",
            mode: "lines",
            x: mean.steps,
            y: hi,
            line: { width: 0, color },
            fill: "tonexty",
            fillcolor: rgba(color, 0.16),
            hoverinfo: "skip",
            showlegend: false,
            legendgroup: label_,
          });
          meanTraces.push({
            type: "scatter",
            mode: "lines",
            x: mean.steps,
            y: mean.mean,
            line: { width: 2.5, color },
            name: `${label_} (${n})`,
            legendgroup: label_,
            customdata: mean.n,
            hovertemplate: `${label_}: %{y:.1f} (n=%{customdata})<extra></extra>`,
          });
        }
        runCurves.forEach((c, j) => {
          if (c.curve)
            seedTraces.push({
              type: "scatter",
              mode: "lines",
              x: c.curve.x,
              y: c.curve.y,
              name: label_,
              legendgroup: label_,
              showlegend: j === 0,
              line: { width: 1.5, color },
              opacity: 0.85,
              hovertemplate: `#${c.id} seed ${c.seed}: %{y:.1f}<extra>${label_}</extra>`,
            });
          const u = stores.get(c.id)?.get("latent/unique_latents");
          if (u?.steps.length) {
            const type = hasWebGL && u.steps.length > GL_MIN_POINTS ? "scattergl" : "scatter";
            uniqTraces.push({
              type,
              mode: "lines",
              x: u.steps,
              y: u.values,
              name: label_,
              legendgroup: label_,
              showlegend: j === 0,
              line: { width: 1.5, color },
              opacity: 0.8,
              hovertemplate: `#${c.id} seed ${c.seed}: %{y:.2f}<extra>${label_}</extra>`,
            });
          }
        });
        const done = members.filter((r) => typeof r.final_return === "number");
        if (done.length)
          finalTraces.push({
            type: "box",
            name: label_,
            y: done.map((r) => r.final_return),
            text: done.map((r) => `#${r.id} seed ${r.config?.seed}`),
            boxpoints: "all",
            jitter: 0.35,
            pointpos: 0,
            marker: { color, size: 8, opacity: 0.85 },
            line: { color },
            fillcolor: rgba(color, 0.12),
            hovertemplate: "%{text}: %{y:.1f}<extra></extra>",
            showlegend: false,
          });
      }
      viewData.envs.push(envView);
      if (!plotlyReady()) continue;
      const xTitle = X_MODES[opts.x].label;
      const retLayout = baseLayout({
        xaxis: { title: xTitle },
        yaxis: { title: "episode return" },
        hovermode: "x unified",
        shapes: refs.shapes,
        annotations: refs.annotations,
      });
      plotReact(plots.mean, meanTraces, retLayout, PLOT_CONFIG);
      plotReact(plots.seeds, seedTraces, { ...retLayout, hovermode: "closest" }, PLOT_CONFIG);
      const maxZ = Math.max(2, ...list.map((r) => latentsOf(r).n || 0));
      const uniqLayout = uniqueLatentsLayout(maxZ, "unique latent actions per batch");
      plotReact(plots.unique, uniqTraces, uniqLayout, PLOT_CONFIG);
      plotReact(
        plots.final,
        finalTraces,
        baseLayout({
          xaxis: { title: "" },
          yaxis: { title: "final return" },
          hovermode: "closest",
          showlegend: false,
          shapes: refs.shapes,
          annotations: refs.annotations,
        }),
        PLOT_CONFIG,
      );
      plots.mean.dataset.points = String(meanTraces.reduce((a, t, i) => a + (i % 3 === 2 ? t.x.length : 0), 0));
      plots.seeds.dataset.points = String(seedTraces.reduce((a, t) => a + t.x.length, 0));
      plots.unique.dataset.points = String(uniqTraces.reduce((a, t) => a + t.x.length, 0));
      plots.final.dataset.points = String(finalTraces.reduce((a, t) => a + t.y.length, 0));
      plots.mean.dataset.refs = String(refs.shapes.length);
    }
    page.view = viewData;
    renderTables(viewData);
  }, 500);

  function renderTables(viewData) {
    const grows = [];
    const rows = [];
    for (const env of viewData.envs) {
      for (const g of env.groups) {
        const finals = g.members.map((r) => r.final_return).filter((v) => typeof v === "number");
        const m = finals.length ? finals.reduce((a, b) => a + b, 0) / finals.length : null;
        const sd =
          finals.length > 1 ? Math.sqrt(finals.reduce((a, b) => a + (b - m) ** 2, 0) / (finals.length - 1)) : null;
        const scores = g.members.map((r) => outcomeOf(r).score).filter((v) => v !== null);
        const collapsed = g.members.filter((r) => r.summary?.collapse?.state === "collapsed").length;
        grows.push(
          h(
            "tr",
            { "data-env": env.env },
            h("td", env.env),
            h("td", h("span.swatch", { style: { background: g.color } }), g.label),
            h("td.num", `${finals.length}/${g.members.length}`),
            h(
              "td.num",
              {
                title: g.seeds.repeats ? `${g.seeds.repeats} run(s) repeat a seed: they are not independent seeds` : "",
              },
              `${g.seeds.n}${g.seeds.repeats ? ` (${g.seeds.runs} runs)` : ""}`,
            ),
            h("td.num", scores.length ? fmtScore(scores.reduce((a, b) => a + b, 0) / scores.length) : "–"),
            h("td.num.col-return", m === null ? "–" : `${fmtReturn(m)}${sd !== null ? ` ± ${fmtReturn(sd)}` : ""}`),
            h("td.num", g.members.some((r) => r.summary) ? `${collapsed}` : "–"),
            h("td.num", finals.length ? `${fmtReturn(Math.min(...finals))} / ${fmtReturn(Math.max(...finals))}` : "–"),
          ),
        );
        for (const r of g.members) {
          const c = collapseState(r);
          const o = outcomeOf(r);
          rows.push(
            h(
              "tr",
              { "data-run-id": r.id },
              h("td", h("a", { href: `#/runs/${r.id}` }, `#${r.id}`), r.name ? h("span.run-name", r.name) : null),
              h("td", statusBadge(r.status)),
              h("td", r.env),
              h("td", h("span.swatch", { style: { background: g.color } }), g.label),
              h("td.num", r.config?.seed ?? "–"),
              h("td.num", latentsOf(r).text),
              h("td.num", h(`span.flag.flag-${o.level}`, { title: o.title }, o.text)),
              h("td", h(`span.flag.flag-${c.level}`, { title: c.title }, c.text)),
            ),
          );
        }
      }
    }
    replace(groupBody, grows);
    seedStats.update(fromCompareView(viewData, (r) => outcomeOf(r).score));
    replace(tableBody, rows);
    renderDiff();
    const list = [...runs.values()];
    const envN = viewData.envs.length;
    const active = list.filter((r) => ACTIVE.has(r.status)).length;
    note.textContent = `${list.length} runs in ${envN} environment${envN === 1 ? "" : "s"} (one axis each)${active ? ` · ${active} still training: the curves extend as they learn` : ""}.`;
  }

  function renderDiff() {
    const list = [...runs.values()].sort((a, b) => a.id - b.id);
    const diff = configDiff(list);
    const reduced = new Map(list.map((r) => [r.id, reducedBudgets(r, defaults)]));
    const anyReduced = [...reduced.values()].some((x) => x.length);
    replace(
      diffEl,
      anyReduced
        ? h(
            "p.callout.callout-warn",
            "Reduced budgets: ",
            list
              .filter((r) => reduced.get(r.id).length)
              .map(
                (r) =>
                  `#${r.id} (${reduced
                    .get(r.id)
                    .map((x) => `${x.path} ${x.value} < paper ${x.paper}`)
                    .join(", ")})`,
              )
              .join("; "),
            ". These runs are not paper runs: compare them with runs of the same budget.",
          )
        : null,
      diff.length
        ? h(
            "div.table-wrap",
            h(
              "table.table.diff-table",
              h(
                "thead",
                h(
                  "tr",
                  h("th", "Config field"),
                  list.map((r) => h("th.num", `#${r.id}`)),
                ),
              ),
              h(
                "tbody",
                diff.map((d) =>
                  h(
                    "tr",
                    { "data-path": d.path },
                    h("th.mono", d.path),
                    d.values.map((v, i) => {
                      const red = reduced.get(list[i].id).some((x) => x.path === d.path);
                      return h(`td.num.mono${red ? ".reduced" : ""}`, v === undefined || v === null ? "–" : String(v));
                    }),
                  ),
                ),
              ),
            ),
          )
        : h("p.muted", "The compared runs share every config field."),
    );
  }

  api
    .runSchema()
    .then((s) => {
      defaults = s.defaults;
      renderDiff();
    })
    .catch(() => {});
  draw();

  // ------------------------------------------------------------------ live

  // The runs still queued or running when the page opened are followed; finished runs do
  // not change, so a page of finished runs opens no stream at all.
  const followed = [...runs.values()].filter((r) => ACTIVE.has(r.status)).map((r) => r.id);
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
    if (plotlyReady()) for (const { plots } of envCards.values()) for (const p of Object.values(plots)) plotPurge(p);
    seedStats.dispose();
  };
}

async function pickerPage(view) {
  const pageData = await api.runs({ limit: 200 });
  const selected = new Set();
  const btn = h("button.btn.btn-primary", { type: "button", disabled: true }, "Compare selected");
  const rows = pageData.items.map((r) => {
    const box = h("input", { type: "checkbox", "aria-label": `Select run ${r.id}` });
    box.addEventListener("change", () => {
      if (box.checked) selected.add(r.id);
      else selected.delete(r.id);
      btn.disabled = !selected.size;
      btn.textContent = selected.size ? `Compare ${selected.size} selected` : "Compare selected";
    });
    return h(
      "tr",
      h("td.col-check", box),
      h("td", h("a", { href: `#/runs/${r.id}` }, `#${r.id}`), r.name ? h("span.run-name", r.name) : null),
      h("td", statusBadge(r.status)),
      h("td", r.env),
      h("td", methodLabel(r.method)),
      h("td", r.config?.expert || "–"),
      h("td.num", r.config?.seed ?? "–"),
      h("td.num.col-return", fmtReturn(r.final_return)),
      h("td.muted", fmtAgo(r.created_at)),
    );
  });
  const sameEnv = (env) => {
    const ids = pageData.items.filter((r) => r.env === env).map((r) => r.id);
    location.hash = `#/compare?ids=${ids.join(",")}`;
  };
  const envs = [...new Set(pageData.items.map((r) => r.env))].filter(Boolean);
  btn.addEventListener("click", () => {
    location.hash = `#/compare?ids=${[...selected].sort((a, b) => a - b).join(",")}`;
  });
  replace(
    view,
    h(
      "section.page.page-wide",
      h(
        "header.page-head",
        h(
          "div",
          h("h1", "Compare runs"),
          h(
            "p.lede",
            "Pick the runs to compare: their returns grouped by method and expert kind with mean ± std across seeds (paper Fig. 5), one line per seed (Fig. 8) and their unique-latent curves.",
          ),
        ),
      ),
      pageData.items.length
        ? [
            h(
              "div.toolbar",
              envs.length ? h("span.muted", "All runs of:") : null,
              envs.map((e) => h("button.chip", { type: "button", onclick: () => sameEnv(e) }, e)),
              h("span.spacer"),
              btn,
            ),
            h(
              "div.table-wrap",
              h(
                "table.table",
                h(
                  "thead",
                  h(
                    "tr",
                    ["", "Run", "Status", "Env", "Method", "Expert", "Seed", "Final return", "Created"].map((t) =>
                      h("th", t),
                    ),
                  ),
                ),
                h("tbody", rows),
              ),
            ),
          ]
        : h(
            "div.empty-state",
            h("h2", "Nothing to compare yet"),
            h("p", "Start runs from ", h("a", { href: "#/new" }, "New run"), " (several seeds at once: 0-4)."),
          ),
    ),
  );
  window.__studio.page = { name: "compare-picker" };
  return null;
}
