// Compare: the selected runs' return curves grouped by method and expert kind (mean ± std
// across seeds, paper Fig. 5; one line per seed, Fig. 8), unique-latent curves overlaid and a
// table of final returns. The runs come in one read (`/api/runs?ids=`); running runs are
// followed over the one all-jobs stream (`/api/stream?follow=<ids>&keys=<the curves' keys>`:
// their status, progress, collapse events and new points), so 20 live runs cost one SSE
// connection and no polling. After every (re)connect the gap is read with `?after=`.
import { api, url } from "./api.js";
import { LiveStream } from "./sse.js";
import { SeriesStore } from "./store.js";
import {
  GROUP_COLORS,
  COLORS,
  PLOT_CONFIG,
  baseLayout,
  hline,
  label,
  plotlyMissing,
  plotlyReady,
  rgba,
  hasWebGL,
  GL_MIN_POINTS,
} from "./charts.js";
import { ACTIVE, TERMINAL, badge, fmtAgo, fmtReturn, h, methodLabel, replace, throttle, figLink } from "./dom.js";
import { applyEvent, applyProgress, collapseState, latentsOf } from "./runs.js";
import { notifyError } from "./ui.js";

const KEYS = ["eval/return", "eval/final_return", "latent/unique_latents"];
const MAX_IDS = 500; // what /api/runs?ids= accepts

export async function comparePage(view, { query }) {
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
  const page = {
    name: "compare",
    ids,
    runs,
    stores,
    stats: { metrics: 0, status: 0, progress: 0, event: 0, fills: 0 },
  };
  window.__studio.page = page;

  const retPlot = h("div.plot", { "data-chart": "cmp-mean", "data-points": "0" });
  const seedPlot = h("div.plot", { "data-chart": "cmp-seeds", "data-points": "0" });
  const uniqPlot = h("div.plot", { "data-chart": "cmp-unique", "data-points": "0" });
  const finalPlot = h("div.plot", { "data-chart": "cmp-final", "data-points": "0" });
  const tableBody = h("tbody");
  const groupBody = h("tbody");
  const note = h("p.muted.small");

  const card = (title, fig, plot, caption) =>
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
      h("div.plot-wrap", plot),
      h("p.caption", caption),
    );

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
            "Runs grouped by method and expert kind, in the paper's colours (ILPO blue/orange, ILPO-MP green/red for deterministic/noisy experts). Several seeds per group give the mean and its spread; single seeds show how much initialisation matters (Sec. 6.4).",
          ),
        ),
        h("div.page-actions", h("a.btn.btn-ghost", { href: `#/runs?select=${ids.join(",")}` }, "Change selection")),
      ),
      missing.length ? h("p.callout.callout-warn", `Not found: ${missing.join("; ")}`) : null,
      note,
      h(
        "div.chart-grid",
        card(
          "Return by method (mean ± std across seeds)",
          "Fig. 5",
          retPlot,
          "Greedy remapping return against environment steps, averaged over the runs of each group (seeds), with a ±1 standard deviation band; each run is interpolated onto the group's steps within its own range. Dashed: expert, dotted: random policy.",
        ),
        card(
          "Return per seed",
          "Fig. 8",
          seedPlot,
          "One line per run. ILPO from deterministic experts typically succeeds for a few lucky seeds only; ILPO-MP should remove the catastrophic failures.",
        ),
        card(
          "Unique latent actions per batch",
          "Fig. 1b",
          uniqPlot,
          "Every run's mode-collapse signal overlaid: curves that fall to the red line at 1 and stay there are collapsed runs.",
        ),
        card(
          "Final return per run",
          null,
          finalPlot,
          "Each dot is one run's final return (mean of its final greedy episodes); the box shows the group's spread across seeds. Hover a dot for the run.",
        ),
      ),
      h(
        "div.stack",
        h(
          "section.card",
          h("h2.card-title", "Groups"),
          h(
            "table.table.groups-table",
            h(
              "thead",
              h(
                "tr",
                ["Group", "Runs", "Final return (mean ± std)", "Collapsed", "Min / max"].map((t) => h("th", t)),
              ),
            ),
            groupBody,
          ),
        ),
        h(
          "section.card",
          h("h2.card-title", "Final returns"),
          h(
            "div.table-wrap",
            h(
              "table.table.final-table",
              h(
                "thead",
                h(
                  "tr",
                  ["Run", "Status", "Env", "Group", "Seed", "|Z|", "Final return", "Collapse"].map((t) => h("th", t)),
                ),
              ),
              tableBody,
            ),
          ),
        ),
      ),
    ),
  );

  if (!plotlyReady()) view.querySelector(".chart-grid").prepend(plotlyMissing());

  // ------------------------------------------------------------------ data

  const groupOf = (run) => `${run.method || "?"}|${run.config?.expert || "?"}`;
  const envs = () => [...new Set([...runs.values()].map((r) => r.env))];
  const groupLabel = (g, env) => {
    const [m, e] = g.split("|");
    return `${envs().length > 1 && env ? `${env} · ` : ""}${methodLabel(m)} · ${e}`;
  };
  const colorOf = (g, i) => GROUP_COLORS[g] || COLORS[i % COLORS.length];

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
    const store = stores.get(id);
    if (!store) return;
    const groups = new Map();
    for (const key of KEYS) {
      const last = store.lastStep(key);
      const k = String(last);
      if (!groups.has(k)) groups.set(k, []);
      groups.get(k).push(key);
    }
    for (const [after, keys] of groups) {
      const q = { keys, max_points: 5000 };
      if (after !== "-Infinity") q.after = Number(after);
      const resp = await api.metrics(id, q);
      store.append(resp.series, "gap");
    }
    const over = store.overCap();
    if (over.length) await store.reload(over);
  }

  // ------------------------------------------------------------------ drawing

  const draw = throttle(() => {
    if (!plotlyReady()) return;
    const list = [...runs.values()].sort((a, b) => a.id - b.id);
    const groups = new Map();
    for (const r of list) {
      const g = `${envs().length > 1 ? r.env + "#" : ""}${groupOf(r)}`;
      if (!groups.has(g)) groups.set(g, []);
      groups.get(g).push(r);
    }
    const gKeys = [...groups.keys()];
    const meanTraces = [],
      seedTraces = [],
      uniqTraces = [],
      finalTraces = [];
    let meanPoints = 0,
      seedPoints = 0,
      uniqPoints = 0;
    gKeys.forEach((gk, gi) => {
      const members = groups.get(gk);
      const g = gk.includes("#") ? gk.split("#")[1] : gk;
      const env = gk.includes("#") ? gk.split("#")[0] : members[0].env;
      const color = colorOf(g, gi);
      const name = groupLabel(g, env);
      const curves = members.map((r) => stores.get(r.id)?.get("eval/return")).filter((s) => s?.steps.length);
      const agg = aggregate(curves);
      if (agg.steps.length) {
        const lo = agg.mean.map((m, i) => m - agg.std[i]);
        const hi = agg.mean.map((m, i) => m + agg.std[i]);
        meanTraces.push({
          type: "scatter",
          mode: "lines",
          x: agg.steps,
          y: lo,
          line: { width: 0, color },
          hoverinfo: "skip",
          showlegend: false,
          legendgroup: gk,
        });
        meanTraces.push({
          type: "scatter",
          mode: "lines",
          x: agg.steps,
          y: hi,
          line: { width: 0, color },
          fill: "tonexty",
          fillcolor: rgba(color, 0.16),
          hoverinfo: "skip",
          showlegend: false,
          legendgroup: gk,
        });
        meanTraces.push({
          type: "scatter",
          mode: "lines",
          x: agg.steps,
          y: agg.mean,
          line: { width: 2.5, color },
          name: `${name} (n=${curves.length})`,
          legendgroup: gk,
          customdata: agg.n,
          hovertemplate: `${name}: %{y:.1f} (n=%{customdata})<extra></extra>`,
        });
        meanPoints += agg.steps.length;
      }
      const done = members.filter((r) => r.final_return !== null && r.final_return !== undefined);
      if (done.length) {
        finalTraces.push({
          type: "box",
          name,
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
      members.forEach((r, j) => {
        const st = stores.get(r.id);
        const ret = st?.get("eval/return");
        const seed = r.config?.seed;
        if (ret?.steps.length) {
          seedTraces.push({
            type: "scatter",
            mode: "lines",
            x: ret.steps,
            y: ret.values,
            name: `${name}`,
            legendgroup: gk,
            showlegend: j === 0,
            line: { width: 1.5, color },
            opacity: 0.85,
            hovertemplate: `#${r.id} seed ${seed}: %{y:.1f}<extra>${name}</extra>`,
          });
          seedPoints += ret.steps.length;
        }
        const u = st?.get("latent/unique_latents");
        if (u?.steps.length) {
          const type = hasWebGL && u.steps.length > GL_MIN_POINTS ? "scattergl" : "scatter";
          uniqTraces.push({
            type,
            mode: "lines",
            x: u.steps,
            y: u.values,
            name,
            legendgroup: gk,
            showlegend: j === 0,
            line: { width: 1.5, color },
            opacity: 0.8,
            hovertemplate: `#${r.id} seed ${seed}: %{y:.2f}<extra>${name}</extra>`,
          });
          uniqPoints += u.steps.length;
        }
      });
    });
    const refs = references(list);
    const retLayout = () =>
      baseLayout({
        xaxis: { title: "environment steps of remapping" },
        yaxis: { title: "episode return" },
        hovermode: "x unified",
        shapes: refs.shapes,
        annotations: refs.annotations,
      });
    window.Plotly.react(retPlot, meanTraces, retLayout(), PLOT_CONFIG);
    window.Plotly.react(seedPlot, seedTraces, { ...retLayout(), hovermode: "closest" }, PLOT_CONFIG);
    const maxZ = Math.max(2, ...list.map((r) => latentsOf(r).n || 0));
    window.Plotly.react(
      uniqPlot,
      uniqTraces,
      baseLayout({
        xaxis: { title: "latent learning step" },
        yaxis: { title: "unique z per batch", range: [0, maxZ + 0.6], dtick: 1 },
        hovermode: "closest",
        shapes: [hline(1, "#dc2626", "dash", 2)],
        annotations: [label(1, 1, "collapse line", "#b91c1c")],
      }),
      PLOT_CONFIG,
    );
    window.Plotly.react(
      finalPlot,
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
    finalPlot.dataset.points = String(finalTraces.reduce((a, t) => a + t.y.length, 0));
    retPlot.dataset.points = String(meanPoints);
    seedPlot.dataset.points = String(seedPoints);
    uniqPlot.dataset.points = String(uniqPoints);
    renderTables(groups);
  }, 1000);

  function references(list) {
    const shapes = [],
      annotations = [];
    if (envs().length !== 1) return { shapes, annotations };
    const mean = (xs) => (xs.length ? xs.reduce((a, b) => a + b, 0) / xs.length : null);
    const byKind = new Map();
    for (const r of list) {
      const s = r.summary || {};
      if (s.expert_return === undefined) continue;
      const kind = r.config?.expert || "?";
      if (!byKind.has(kind)) byKind.set(kind, { e: [], r: [] });
      byKind.get(kind).e.push(s.expert_return);
      if (s.random_return !== undefined && s.random_return !== null) byKind.get(kind).r.push(s.random_return);
    }
    const randoms = [];
    for (const [kind, v] of byKind) {
      const e = mean(v.e);
      const color = kind === "noisy" ? "#ff7f0e" : "#1f77b4";
      shapes.push(hline(e, color, "dash", 1.5));
      annotations.push(label(1, e, `${kind} expert ${fmtReturn(e)}`, color));
      randoms.push(...v.r);
    }
    const rnd = mean(randoms);
    if (rnd !== null) {
      shapes.push(hline(rnd, "#64748b", "dot", 1.5));
      annotations.push(label(1, rnd, `random ${fmtReturn(rnd)}`, "#475569", { yanchor: "top" }));
    }
    return { shapes, annotations };
  }

  function renderTables(groups) {
    const rows = [];
    const list = [...runs.values()].sort((a, b) => a.id - b.id);
    for (const r of list) {
      const c = collapseState(r);
      const g = groupOf(r);
      rows.push(
        h(
          "tr",
          { "data-run-id": r.id },
          h("td", h("a", { href: `#/runs/${r.id}` }, `#${r.id}`), r.name ? h("span.run-name", r.name) : null),
          h("td", badge(r.status)),
          h("td", r.env),
          h("td", h("span.swatch", { style: { background: GROUP_COLORS[g] || "#64748b" } }), groupLabel(g)),
          h("td.num", r.config?.seed ?? "–"),
          h("td.num", latentsOf(r).text),
          h("td.num.col-return", fmtReturn(r.final_return)),
          h("td", h(`span.flag.flag-${c.level}`, { title: c.title }, c.text)),
        ),
      );
    }
    replace(tableBody, rows);
    const grows = [];
    for (const [gk, members] of groups) {
      const g = gk.includes("#") ? gk.split("#")[1] : gk;
      const env = gk.includes("#") ? gk.split("#")[0] : null;
      const finals = members.map((r) => r.final_return).filter((v) => v !== null && v !== undefined);
      const m = finals.length ? finals.reduce((a, b) => a + b, 0) / finals.length : null;
      const sd =
        finals.length > 1 ? Math.sqrt(finals.reduce((a, b) => a + (b - m) ** 2, 0) / (finals.length - 1)) : null;
      const collapsed = members.filter((r) => r.summary?.collapse?.collapsed).length;
      grows.push(
        h(
          "tr",
          h("td", h("span.swatch", { style: { background: GROUP_COLORS[g] || "#64748b" } }), groupLabel(g, env)),
          h("td.num", `${finals.length}/${members.length}`),
          h("td.num.col-return", m === null ? "–" : `${fmtReturn(m)}${sd !== null ? ` ± ${fmtReturn(sd)}` : ""}`),
          h("td.num", members.some((r) => r.summary) ? `${collapsed}` : "–"),
          h("td.num", finals.length ? `${fmtReturn(Math.min(...finals))} / ${fmtReturn(Math.max(...finals))}` : "–"),
        ),
      );
    }
    replace(groupBody, grows);
    const active = list.filter((r) => ACTIVE.has(r.status)).length;
    note.textContent = `${list.length} runs in ${groups.size} group${groups.size === 1 ? "" : "s"}${envs().length > 1 ? ` across ${envs().length} environments (grouped per environment)` : ""}${active ? ` · ${active} still training: the curves extend as they learn` : ""}.`;
  }

  draw();

  // ------------------------------------------------------------------ live

  // The runs still queued or running when the page opened are followed; finished runs do
  // not change, so a page of finished runs opens no stream at all.
  const followed = [...runs.values()].filter((r) => ACTIVE.has(r.status)).map((r) => r.id);
  let disposed = false;
  // While a run's gap is read, its live points wait here (then appended: no gap, no duplicate).
  const filling = new Map();
  const refill = new Set();
  async function fill(id) {
    if (filling.has(id)) {
      refill.add(id);
      return;
    }
    filling.set(id, []);
    page.stats.fills += 1;
    try {
      await readNew(id);
    } catch (err) {
      if (!disposed) notifyError(err, `Metrics of run #${id}`);
    } finally {
      const held = filling.get(id);
      filling.delete(id);
      const store = stores.get(id);
      if (store) for (const series of held) store.append(series, "live");
      if (refill.delete(id) && !disposed) fill(id);
      else draw();
    }
  }
  const reloading = new Set();
  async function capped(id) {
    const store = stores.get(id);
    const over = store ? store.overCap() : [];
    if (!over.length || reloading.has(id)) return;
    reloading.add(id);
    try {
      await store.reload(over);
      draw();
    } catch (err) {
      notifyError(err, `Metrics of run #${id}`);
    } finally {
      reloading.delete(id);
    }
  }
  // After every (re)connect: the runs' state in one read, then the gap of each curve.
  async function resume() {
    if (disposed) return;
    try {
      const fresh = await api.runs({ ids: followed, limit: followed.length });
      for (const r of fresh.items) {
        const held = runs.get(r.id);
        if (!held || r.updated_at >= held.updated_at) runs.set(r.id, r);
      }
    } catch (err) {
      notifyError(err, "Following the runs");
    }
    await Promise.all(followed.map(fill));
  }
  const mine = (d) => runs.get(d.job_id);
  const stream = followed.length
    ? new LiveStream(
        url("/api/stream", { follow: followed, keys: KEYS }),
        {
          metrics: (d) => {
            const store = stores.get(d.job_id);
            if (!store) return;
            page.stats.metrics += 1;
            if (filling.has(d.job_id)) {
              filling.get(d.job_id).push(d.series);
              return;
            }
            store.append(d.series, "live");
            capped(d.job_id);
            draw();
          },
          status: (job) => {
            if (!runs.has(job.id)) return;
            page.stats.status += 1;
            runs.set(job.id, job);
            if (TERMINAL.has(job.status)) fill(job.id); // whatever the last batch held
            draw();
          },
          progress: (d) => {
            if (mine(d)) {
              page.stats.progress += 1;
              if (applyProgress(mine(d), d)) draw();
            }
          },
          event: (d) => {
            if (mine(d)) {
              page.stats.event += 1;
              if (applyEvent(mine(d), d)) draw();
            }
          },
          resync: () => resume(),
        },
        (s) => {
          if (s === "live") resume();
        },
      ).start()
    : null;
  page.stream = stream;
  page.followed = followed;

  return () => {
    disposed = true;
    draw.cancel();
    if (stream) stream.stop();
    for (const p of [retPlot, seedPlot, uniqPlot, finalPlot]) if (plotlyReady()) window.Plotly.purge(p);
  };
}

/** Mean and std of several step curves on the union of their steps (interpolated, no extrapolation). */
export function aggregate(curves) {
  const all = new Set();
  for (const c of curves) for (const s of c.steps) all.add(s);
  const steps = [...all].sort((a, b) => a - b);
  const mean = [],
    std = [],
    n = [],
    outSteps = [];
  for (const x of steps) {
    const ys = [];
    for (const c of curves) {
      const y = interp(c.steps, c.values, x);
      if (y !== null) ys.push(y);
    }
    if (!ys.length) continue;
    const m = ys.reduce((a, b) => a + b, 0) / ys.length;
    const v = ys.length > 1 ? ys.reduce((a, b) => a + (b - m) ** 2, 0) / (ys.length - 1) : 0;
    outSteps.push(x);
    mean.push(m);
    std.push(Math.sqrt(v));
    n.push(ys.length);
  }
  return { steps: outSteps, mean, std, n };
}

function interp(xs, ys, x) {
  if (!xs.length || x < xs[0] || x > xs[xs.length - 1]) return null;
  let lo = 0,
    hi = xs.length - 1;
  while (hi - lo > 1) {
    const mid = (lo + hi) >> 1;
    if (xs[mid] <= x) lo = mid;
    else hi = mid;
  }
  if (xs[lo] === x) return ys[lo];
  if (xs[hi] === x) return ys[hi];
  const a = ys[lo],
    b = ys[hi];
  if (a === null || b === null) return null;
  return a + ((b - a) * (x - xs[lo])) / (xs[hi] - xs[lo]);
}

// ----------------------------------------------------------------------------- picker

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
      h("td", badge(r.status)),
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
