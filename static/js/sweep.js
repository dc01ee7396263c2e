// Sweeps: the paper's protocol as one object (docs/api.md, /api/sweeps).
//
// - #/sweeps: the list; #/sweeps/new: the form (environment, methods, experts with noise,
//   seeds, remaps, |Z| per method, and the run budgets every member shares);
// - #/sweeps/{id}: live aggregated curves (mean ± std band per (method, expert) and one thin
//   line per seed) of unique latent actions per batch and of the return against environment
//   steps, the table of final returns with the expert and random references and "k of n seeds
//   collapsed", and the members. The members' points come over the one all-jobs stream
//   (`/api/stream?follow=<member ids>&keys=...`); after every (re)connect each curve reads only
//   what is new (`/metrics?after=<last step held>`). The aggregates table is the server's
//   (`GET /api/sweeps/{id}`), re-read when a member's status changes.
import { api } from "./api.js";
import { RunFollower } from "./follow.js";
import { SeriesStore } from "./store.js";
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
import { ACTIVE, badge, fmtAgo, fmtReturn, h, methodLabel, replace, throttle } from "./dom.js";
import { aggregate } from "./series.js";
import { notify, notifyError, confirmAction } from "./ui.js";
import { plotPurge, plotReact } from "./plots.js";
import { seedStatsCard } from "./seed-stats.js";
import { fromSweep } from "./seed-stats-data.js";
import { budgetLine, fewSeedsWarning, sweepConfirmText, sweepRunCount } from "./sweep-notes.js";

const KEYS = ["eval/return", "latent/unique_latents"];
const METHODS = ["ilpo", "ilpo-mp", "guided"];

export const sweepApi = {
  list: (query) => api.get("/api/sweeps", query),
  get: (id) => api.get(`/api/sweeps/${id}`),
  create: (body) => api.post("/api/sweeps", body),
  cancel: (id) => api.post(`/api/sweeps/${id}/cancel`),
  resume: (id) => api.post(`/api/sweeps/${id}/resume`),
  del: (id) => api.del(`/api/sweeps/${id}`),
};

const groupColor = (g, i) => GROUP_COLORS[`${g.method}|${g.expert_kind}`] || COLORS[i % COLORS.length];
const groupName = (g) =>
  `${methodLabel(g.method)} · ${g.expert}${g.group.includes("-z") ? ` · ${g.group.split("-z").pop()}` : ""}`;

// ----------------------------------------------------------------------------- list

export async function sweepsPage(view) {
  const page = await sweepApi.list({ limit: 200 });
  window.__studio.page = { name: "sweeps" };
  const rows = page.items.map((s) =>
    h(
      "tr",
      { "data-sweep-id": s.id },
      h("td", h("a", { href: `#/sweeps/${s.id}` }, `#${s.id}`), s.name ? h("span.run-name", s.name) : null),
      h("td", badge(s.status)),
      h("td", s.env),
      h("td", s.methods.map(methodLabel).join(", ")),
      h("td", s.experts.join(", ")),
      h("td.num", String(s.seeds)),
      h("td.num", String(s.remaps)),
      h("td.num", `${s.counts.succeeded}/${s.counts.total}`),
      h("td.muted", fmtAgo(s.created_at)),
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
          h("h1", "Sweeps"),
          h(
            "p.lede",
            "The paper's protocol as one object: methods × expert kinds × seeds, with remaps per latent policy, aggregated as in Figs. 5 and 8.",
          ),
        ),
        h("div.page-actions", h("a.btn.btn-primary", { href: "#/sweeps/new" }, "New sweep")),
      ),
      page.items.length
        ? h(
            "div.table-wrap",
            h(
              "table.table.sweeps-table",
              h(
                "thead",
                h(
                  "tr",
                  ["Sweep", "Status", "Env", "Methods", "Experts", "Seeds", "Remaps", "Succeeded", "Created"].map((t) =>
                    h("th", t),
                  ),
                ),
              ),
              h("tbody", rows),
            ),
          )
        : h(
            "div.empty-state",
            h("h2", "No sweep yet"),
            h(
              "p",
              "Start one from ",
              h("a", { href: "#/sweeps/new" }, "New sweep"),
              " or with ",
              h("code", "ilpo sweep"),
              ".",
            ),
          ),
    ),
  );
  return null;
}

// ----------------------------------------------------------------------------- form

// The run budgets a sweep's members share (the run form's main fields); empty: the default.
const RUN_FIELDS = [
  ["dataset_size", "Dataset size (transitions)"],
  ["pretrain.epochs", "Pre-training epochs (ILPO-MP, guided)"],
  ["latent.epochs", "Latent learning epochs"],
  ["remap.steps", "Remapping steps"],
  ["remap.eval_every", "Evaluate every (env steps)"],
  ["remap.final_episodes", "Final greedy episodes"],
  ["log_every", "Log every (training steps)"],
];

const fieldId = (path) => `sw-${path.replace(/[._]/g, "-")}`;

export async function newSweepPage(view, { query }) {
  const envs = await api.envs().catch(() => []);
  window.__studio.page = { name: "new-sweep" };
  const err = h("p.callout.callout-bad", { hidden: true, id: "sw-error" });
  const runCount = h("span.muted.sweep-run-count", { id: "sw-run-count", "aria-live": "polite" });
  const check = (name, value, checked, text) =>
    h("label.check", h("input", { type: "checkbox", name, value, checked, id: `sw-${name}-${value}` }), ` ${text}`);
  const input = (id, attrs = {}) => h("input.input", { id, ...attrs });
  const field = (id, text, control, help) =>
    h(
      "div.field",
      { "data-field": id },
      h("label", { for: id }, text),
      control,
      help ? h("p.help", help) : null,
      h("p.field-error", { hidden: true }),
    );
  const envSelect = h(
    "select.input",
    { id: "sw-env" },
    (envs.length ? envs.map((e) => e.env_id) : ["CartPole-v1"]).map((e) =>
      h("option", { value: e, selected: e === (query.env || "CartPole-v1") }, e),
    ),
  );
  const form = h(
    "form.form.card",
    field("sw-name", "Name", input("sw-name", { placeholder: "optional" })),
    field("sw-env", "Environment", envSelect),
    h(
      "fieldset.field",
      { "data-field": "methods" },
      h("legend", "Methods"),
      METHODS.map((m) => check("method", m, m !== "guided", methodLabel(m))),
      h("p.field-error", { hidden: true }),
    ),
    h(
      "fieldset.field",
      { "data-field": "experts" },
      h("legend", "Experts"),
      check("expert", "deterministic", true, "deterministic"),
      check("expert", "noisy", true, "noisy, noise "),
      input("sw-noise", { type: "number", step: "0.05", min: "0", max: "1", value: "0.2", style: { width: "6em" } }),
      h("p.field-error", { hidden: true }),
    ),
    field(
      "sw-seeds",
      "Seeds",
      input("sw-seeds", { value: "12" }),
      "A count (seeds 0 … n−1; the paper ran 12) or a comma-separated list.",
    ),
    field(
      "sw-remaps",
      "Remaps per latent policy",
      input("sw-remaps", { type: "number", min: "1", value: "25" }),
      "Independent remappings of each latent policy (the paper ran 25).",
    ),
    h(
      "fieldset.field",
      { "data-field": "latents" },
      h("legend", "|Z| per method"),
      METHODS.map((m) =>
        h(
          "label.inline",
          `${methodLabel(m)} `,
          input(`sw-latents-${m}`, {
            placeholder: m === "ilpo" ? "number of actions" : "auto",
            style: { width: "10em" },
          }),
        ),
      ),
      h("p.help", "Empty: the paper's choice (ILPO: the number of actions; ILPO-MP and guided: the selected k)."),
    ),
    h(
      "fieldset.field",
      h("legend", "Run budgets shared by every member (empty: the default)"),
      RUN_FIELDS.map(([path, text]) => field(fieldId(path), text, input(fieldId(path), { inputmode: "numeric" }))),
    ),
    err,
    h("div.form-actions", h("button.btn.btn-primary", { type: "submit", id: "sw-submit" }, "Start sweep"), runCount),
  );
  // the budgets' defaults shown in their empty fields, the runs counted as the form changes
  const schema = await api.runSchema().catch(() => ({ defaults: {} }));
  const defaultOf = (path) => path.split(".").reduce((o, k) => (o == null ? undefined : o[k]), schema.defaults);
  for (const [path] of RUN_FIELDS) {
    const d = defaultOf(path);
    if (d !== undefined) form.querySelector(`#${fieldId(path)}`).placeholder = `default ${d}`;
  }
  const formBody = () => ({
    methods: [...form.querySelectorAll("input[name=method]:checked")].map((x) => x.value),
    experts: [...form.querySelectorAll("input[name=expert]:checked")],
    seeds: form.querySelector("#sw-seeds").value,
    latents: Object.fromEntries(
      [...form.querySelectorAll("[id^=sw-latents-]")].map((el) => [el.id.replace("sw-latents-", ""), el.value.trim()]),
    ),
  });
  const countRuns = () => {
    const n = sweepRunCount(formBody());
    runCount.textContent = `${n} run${n === 1 ? "" : "s"}`;
  };
  form.addEventListener("input", countRuns);
  form.addEventListener("change", countRuns);
  countRuns();
  replace(
    view,
    h(
      "section.page",
      h(
        "header.page-head",
        h(
          "div",
          h("h1", "New sweep"),
          h(
            "p.lede",
            "Every method × expert × seed as runs of the studio, trained group by group (one worker per method and expert), aggregated on the sweep's page.",
          ),
        ),
      ),
      form,
    ),
  );

  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    for (const el of form.querySelectorAll(".field-error")) {
      el.hidden = true;
      el.textContent = "";
    }
    err.hidden = true;
    const val = (id) => form.querySelector(`#${id}`).value.trim();
    const run = {};
    for (const [path] of RUN_FIELDS) {
      const v = val(fieldId(path));
      if (!v) continue;
      const [a, b] = path.split(".");
      if (b) {
        run[a] = run[a] || {};
        run[a][b] = v;
      } else run[a] = v;
    }
    const noise = Number(val("sw-noise") || "0.2");
    const latents = {};
    const methods = [...form.querySelectorAll("input[name=method]:checked")].map((x) => x.value);
    for (const m of methods) {
      const v = val(`sw-latents-${m}`);
      if (v) latents[m] = v;
    }
    const body = {
      name: val("sw-name") || null,
      env: val("sw-env"),
      methods,
      experts: [...form.querySelectorAll("input[name=expert]:checked")].map((x) =>
        x.value === "noisy" ? { kind: "noisy", noise } : { kind: x.value },
      ),
      seeds: val("sw-seeds"),
      remaps: val("sw-remaps"),
      latents,
      run,
    };
    const ask = sweepConfirmText(body, schema.defaults);
    if (ask && !(await confirmAction(ask))) return;
    try {
      const sweep = await sweepApi.create(body);
      notify(`Sweep #${sweep.id}: ${sweep.counts.total} runs queued`, "ok");
      location.hash = `#/sweeps/${sweep.id}`;
    } catch (error) {
      const shown = [];
      for (const fe of error.fieldErrors || []) {
        const key = fe.loc[0] === "run" ? fieldId(fe.loc.slice(1).join(".")) : fe.loc[0] ? `sw-${fe.loc[0]}` : null;
        const box =
          key &&
          (form.querySelector(`[data-field='${key}'] .field-error`) ||
            form.querySelector(`[data-field='${fe.loc[0]}'] .field-error`));
        if (box) {
          box.hidden = false;
          box.textContent = fe.msg;
          shown.push(fe);
        }
      }
      err.hidden = false;
      err.textContent = error.message;
      window.__studio.page.lastError = error.message;
    }
  });
  return null;
}

// ----------------------------------------------------------------------------- one sweep

export async function sweepPage(view, { params }) {
  const id = Number(params.id);
  let sweep = await sweepApi.get(id);
  const stores = new Map();
  const runs = new Map(); // run id -> {status, group, seed}
  const page = { name: "sweep", id, stores, stats: { metrics: 0, status: 0, fills: 0, refreshes: 0 }, sweep };
  window.__studio.page = page;

  const uniqPlot = h("div.plot", { "data-chart": "sweep-unique", "data-points": "0" });
  const retPlot = h("div.plot", { "data-chart": "sweep-return", "data-points": "0" });
  const head = h("div");
  const actions = h("div.page-actions");
  const groupBody = h("tbody");
  const memberBody = h("tbody");
  const seedStats = seedStatsCard(); // per-seed strips, IQM, profiles, P(X > Y) (seed-stats.js)
  page.seedStats = seedStats;
  const fewSeeds = h("p.callout.callout-warn.small", { "data-warning": "few-seeds", hidden: true });
  let runDefaults = {};
  api
    .runSchema()
    .then((s) => {
      runDefaults = s.defaults || {};
      renderHead();
    })
    .catch(() => {});
  const card = (title, plot, caption) =>
    h(
      "section.card.chart-card",
      h("header.card-head", h("h3.card-title", title)),
      h("div.plot-wrap", plot),
      h("p.caption", caption),
    );
  replace(
    view,
    h(
      "section.page.page-wide.sweep-page",
      h("header.page-head", head, actions),
      h(
        "div.chart-grid",
        card(
          "Unique latent actions per batch (mean ± std across seeds)",
          uniqPlot,
          "Each (method, expert): the mean over its seeds with a ±1 std band, and one thin line per seed. Curves that fall to the red line at 1 and stay there are collapsed seeds (Fig. 1b).",
        ),
        card(
          "Return against environment steps (mean ± std across seeds)",
          retPlot,
          "Greedy evaluation return during remapping (Figs. 5, 8): band = ±1 std across seeds, thin lines = seeds. Dashed: expert, dotted: random policy.",
        ),
      ),
      h(
        "section.card",
        h("h2.card-title", "Final returns per method and expert"),
        h(
          "div.table-wrap",
          h(
            "table.table.sweep-groups",
            h(
              "thead",
              h(
                "tr",
                [
                  "Group",
                  "|Z|",
                  "Seeds done",
                  "Final return (mean ± std)",
                  "95% interval",
                  "Normalized score",
                  "Expert",
                  "Random",
                  "Collapsed",
                ].map((t) => h("th", t)),
              ),
            ),
            groupBody,
          ),
        ),
        fewSeeds,
      ),
      seedStats.el,
      h(
        "section.card",
        h("h2.card-title", "Members"),
        h(
          "div.table-wrap",
          h(
            "table.table.sweep-members",
            h(
              "thead",
              h(
                "tr",
                ["Run", "Group", "Seed", "Status", "Final return", "Final returns per remap", "Collapse"].map((t) =>
                  h("th", t),
                ),
              ),
            ),
            memberBody,
          ),
        ),
      ),
    ),
  );
  if (!plotlyReady()) view.querySelector(".chart-grid").prepend(plotlyMissing());

  function renderHead() {
    const c = sweep.counts;
    replace(
      head,
      h("h1", sweep.name || `Sweep #${sweep.id}`, " ", badge(sweep.status)),
      h(
        "p.lede",
        `${sweep.env} · ${sweep.methods.map(methodLabel).join(", ")} · experts ${sweep.experts.join(", ")} · ${sweep.seeds} seeds · ${sweep.remaps} remaps per latent policy · ${c.succeeded}/${c.total} runs succeeded${c.running ? `, ${c.running} running` : ""}${c.queued ? `, ${c.queued} queued` : ""}`,
      ),
      h("p.muted.small", { "data-budgets": "" }, budgetLine(sweep.config?.run || {}, runDefaults)),
    );
    const active = ACTIVE.has(sweep.status);
    replace(
      actions,
      h("a.btn.btn-ghost", { href: `#/compare?sweep=${sweep.id}`, id: "sweep-compare" }, "Open in compare"),
      active
        ? h("button.btn.btn-danger", { type: "button", id: "sweep-cancel", onclick: onCancel }, "Cancel sweep")
        : null,
      !active && sweep.status !== "succeeded"
        ? h("button.btn.btn-primary", { type: "button", id: "sweep-resume", onclick: onResume }, "Resume")
        : null,
      !active ? h("button.btn.btn-ghost", { type: "button", id: "sweep-delete", onclick: onDelete }, "Delete") : null,
    );
  }

  function renderTables() {
    seedStats.update(fromSweep(sweep, groupName, groupColor));
    fewSeeds.textContent = fewSeedsWarning(sweep.groups);
    fewSeeds.hidden = !fewSeeds.textContent;
    replace(
      groupBody,
      sweep.groups.map((g, i) => {
        const f = g.final_return;
        return h(
          "tr",
          { "data-group": g.group },
          h("td", h("span.swatch", { style: { background: groupColor(g, i) } }), groupName(g)),
          h("td.num", g.latents.length ? g.latents.join(", ") : "–"),
          h("td.num", `${g.finished}/${g.seeds}`),
          h("td.num.col-return", f ? `${fmtReturn(f.mean)}${f.std !== null ? ` ± ${fmtReturn(f.std)}` : ""}` : "–"),
          h("td.num", f?.ci95 ? `${fmtReturn(f.ci95[0])} … ${fmtReturn(f.ci95[1])}` : "–"),
          h("td.num", g.normalized_score === null ? "–" : g.normalized_score.toFixed(2)),
          h("td.num", fmtReturn(g.expert_return)),
          h("td.num", fmtReturn(g.random_return)),
          h("td.collapsed-cell", `${g.seeds_collapsed} of ${g.seeds} seeds collapsed`),
        );
      }),
    );
    replace(
      memberBody,
      sweep.members.map((m) =>
        h(
          "tr",
          { "data-run-id": m.run_id || "" },
          h("td", m.run_id ? h("a", { href: `#/runs/${m.run_id}` }, `#${m.run_id}`) : "–"),
          h("td", m.group),
          h("td.num", String(m.seed)),
          h("td", badge(m.status)),
          h("td.num.col-return", fmtReturn(m.final_return)),
          h("td.small", m.final_returns.length ? m.final_returns.map(fmtReturn).join(", ") : "–"),
          h("td", m.collapse ? (m.collapse.collapsed ? "collapsed" : m.collapse.state) : m.error || "–"),
        ),
      ),
    );
  }

  // ------------------------------------------------------------------ data

  function syncMembers() {
    for (const m of sweep.members) {
      if (!m.run_id) continue;
      runs.set(m.run_id, { status: m.status, group: m.group, seed: m.seed });
      if (!stores.has(m.run_id)) stores.set(m.run_id, new SeriesStore(m.run_id, { maxPoints: 1000 }));
    }
  }

  /** Reads what a member logged after the last step held for each key. */
  async function readNew(rid) {
    await stores.get(rid).readNew(KEYS, 2000);
  }

  const draw = throttle(() => {
    if (!plotlyReady()) return;
    const uniq = [],
      ret = [];
    let uPoints = 0,
      rPoints = 0;
    sweep.groups.forEach((g, gi) => {
      const color = groupColor(g, gi);
      const name = groupName(g);
      const members = sweep.members.filter((m) => m.group === g.group && m.run_id && stores.has(m.run_id));
      for (const [key, traces, add] of [
        [
          "latent/unique_latents",
          uniq,
          (n) => {
            uPoints += n;
          },
        ],
        [
          "eval/return",
          ret,
          (n) => {
            rPoints += n;
          },
        ],
      ]) {
        const curves = members.map((m) => stores.get(m.run_id).get(key)).filter((s) => s?.steps.length);
        members.forEach((m) => {
          const s = stores.get(m.run_id).get(key);
          if (!s || !s.steps.length) return;
          traces.push({
            type: "scatter",
            mode: "lines",
            x: s.steps,
            y: s.values,
            name,
            legendgroup: g.group,
            showlegend: false,
            line: { width: 1, color },
            opacity: 0.35,
            hovertemplate: `#${m.run_id} seed ${m.seed}: %{y:.2f}<extra>${name}</extra>`,
          });
          add(s.steps.length);
        });
        const agg = aggregate(curves);
        if (!agg.steps.length) continue;
        traces.push({
          type: "scatter",
          mode: "lines",
          x: agg.steps,
          y: agg.mean.map((v, i) => v - agg.std[i]),
          line: { width: 0, color },
          hoverinfo: "skip",
          showlegend: false,
          legendgroup: g.group,
        });
        traces.push({
          type: "scatter",
          mode: "lines",
          x: agg.steps,
          y: agg.mean.map((v, i) => v + agg.std[i]),
          line: { width: 0, color },
          fill: "tonexty",
          fillcolor: rgba(color, 0.18),
          hoverinfo: "skip",
          showlegend: false,
          legendgroup: g.group,
        });
        traces.push({
          type: "scatter",
          mode: "lines",
          x: agg.steps,
          y: agg.mean,
          line: { width: 2.5, color },
          name: `${name} (n=${curves.length})`,
          legendgroup: g.group,
          customdata: agg.n,
          hovertemplate: `${name}: %{y:.2f} (n=%{customdata})<extra></extra>`,
        });
      }
    });
    const refs = references();
    const maxZ = Math.max(2, ...sweep.members.map((m) => m.latents || 0));
    plotReact(uniqPlot, uniq, uniqueLatentsLayout(maxZ, "unique z per batch"), PLOT_CONFIG);
    plotReact(
      retPlot,
      ret,
      baseLayout({
        xaxis: { title: "environment steps of remapping" },
        yaxis: { title: "episode return" },
        hovermode: "closest",
        shapes: refs.shapes,
        annotations: refs.annotations,
      }),
      PLOT_CONFIG,
    );
    uniqPlot.dataset.points = String(uPoints);
    retPlot.dataset.points = String(rPoints);
  }, 500);

  function references() {
    const shapes = [],
      annotations = [];
    const seen = new Set();
    let random = null;
    for (const g of sweep.groups) {
      if (g.expert_return !== null && !seen.has(g.expert)) {
        seen.add(g.expert);
        const color = g.expert_kind === "noisy" ? "#ff7f0e" : "#1f77b4";
        shapes.push(hline(g.expert_return, color, "dash", 1.5));
        annotations.push(label(1, g.expert_return, `${g.expert} expert ${fmtReturn(g.expert_return)}`, color));
      }
      if (g.random_return !== null) random = g.random_return;
    }
    if (random !== null) {
      shapes.push(hline(random, "#64748b", "dot", 1.5));
      annotations.push(label(1, random, `random ${fmtReturn(random)}`, "#475569", { yanchor: "top" }));
    }
    return { shapes, annotations };
  }

  let disposed = false;
  const refresh = throttle(async () => {
    if (disposed) return;
    page.stats.refreshes += 1;
    try {
      sweep = await sweepApi.get(id);
      page.sweep = sweep;
      syncMembers();
      renderHead();
      renderTables();
      draw();
    } catch (err) {
      if (!disposed) notifyError(err, `Sweep #${id}`);
    }
  }, 1000);

  async function onCancel() {
    if (!(await confirmAction(`Cancel every queued and running run of sweep #${id}?`))) return;
    try {
      sweep = await sweepApi.cancel(id);
      renderHead();
      notify("Cancelling the sweep", "ok");
    } catch (err) {
      notifyError(err, "Cancel");
    }
  }
  async function onResume() {
    try {
      await sweepApi.resume(id);
      notify("Resumed: the unfinished members are queued again", "ok");
      window.__studio.router.go(`#/sweeps/${id}`);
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
  renderHead();
  renderTables();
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
      runs.get(job.id).status = job.status;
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
    for (const p of [uniqPlot, retPlot]) if (plotlyReady()) plotPurge(p);
    seedStats.dispose();
  };
}
