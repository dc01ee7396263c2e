// @ts-check
// Paper: every claim of Struckmeier & Kyrki with our verdict, the sweeps behind it, and
// Table 1 / Table 2 beside the paper's values with the measured reasons they differ.
//
// The data is what `experiments/reproduce.py` writes (GET /api/paper, docs/reproduce.md). A
// claim's sweep links to the service's sweep of the same config when there is one
// (#/sweeps/{id}), otherwise to the committed result drawn on this page (#/paper?sweep=key).
import { api } from "./api.js";
import { COLORS, GROUP_COLORS, PLOT_CONFIG, baseLayout, plotlyMissing, plotlyReady, rgba } from "./charts.js";
import { fmtReturn, h, methodLabel, replace } from "./dom.js";
import { plotPurge, plotReact } from "./plots.js";

/** @typedef {import("../types/api").Reproduction} Reproduction */
/** @typedef {import("../types/api").ClaimResult} ClaimResult */
/** @typedef {import("../types/api").PaperSweep} PaperSweep */
/** @typedef {import("../types/api").SweepRef} SweepRef */
/** @typedef {import("../types/api").GroupNumbers} GroupNumbers */
/** @typedef {import("../types/api").Ablation} Ablation */
/** @typedef {Map<string, PaperSweep>} SweepsByKey */
/** @typedef {Record<string, unknown>} Trace */

/** @type {Record<string, string>} */
const VERDICT_CLASS = {
  reproduced: "ok",
  partly: "warn",
  "not reproduced": "bad",
  "not run": "none",
};

/**
 * @param {number | null | undefined} v
 * @param {number} [digits]
 */
const num = (v, digits = 3) => (v === null || v === undefined ? "–" : Number(v).toFixed(digits));

/** @param {string} verdict */
function verdictChip(verdict) {
  return h("span.verdict-chip", { "data-verdict": VERDICT_CLASS[verdict] || "none" }, verdict);
}

/**
 * @param {ClaimResult} claim
 * @param {SweepsByKey} byKey
 */
function sweepLinks(claim, byKey) {
  return claim.sweeps.map((key) => {
    const s = byKey.get(key);
    if (s?.sweep_id)
      return h(
        "a.paper-sweep-link",
        { href: `#/sweeps/${s.sweep_id}`, "data-sweep-id": s.sweep_id },
        `sweep #${s.sweep_id}`,
      );
    return h(
      "a.paper-sweep-link",
      { href: `#/paper?sweep=${encodeURIComponent(key)}`, "data-key": key },
      s ? s.path : key,
    );
  });
}

/**
 * @param {Reproduction} rep
 * @param {SweepsByKey} byKey
 */
function claimsTable(rep, byKey) {
  const a = rep.ablation;
  // "as most likely run": the claim judged on the setup the factor ablation favours
  // with what it rests on there (its check on that setup, or why it is as written)
  const likely = a?.favoured
    ? (/** @type {string} */ id) => {
        const v = a.as_likely_run?.[id];
        if (v === undefined) return "–";
        if (!(v in VERDICT_CLASS)) return v;
        const why = a.as_likely_reasons?.[id];
        return why ? [verdictChip(v), h("div.small.muted.paper-likely-why", why)] : verdictChip(v);
      }
    : null;
  return h(
    "table.table.paper-claims",
    h(
      "thead",
      h(
        "tr",
        h("th", "Claim"),
        h("th", "The paper says"),
        h("th", "Where"),
        h("th", "Verdict"),
        likely ? h("th", "As most likely run") : null,
        h("th", "Protocol"),
        h("th", "What was checked"),
        h("th", "Sweep"),
      ),
    ),
    h(
      "tbody",
      rep.claims.map((c) =>
        h(
          "tr",
          { "data-claim": c.id, "data-verdict": c.verdict },
          // data-label: a phone shows each claim as a card of labelled lines (style.css)
          h("td", { "data-label": "Claim" }, h("strong", c.id)),
          h("td", { "data-label": "The paper says" }, h("div", c.title), h("div.small.muted", c.statement)),
          h("td.small", { "data-label": "Where" }, c.where),
          h("td", { "data-label": "Verdict" }, verdictChip(c.verdict)),
          likely ? h("td.small.paper-likely", { "data-label": "As most likely run" }, likely(c.id)) : null,
          h("td.small", { "data-label": "Protocol" }, c.protocol || "–"),
          h("td.small", { "data-label": "What was checked" }, c.reason),
          h("td.small", { "data-label": "Sweep" }, sweepLinks(c, byKey)),
        ),
      ),
    ),
  );
}

/** @param {Reproduction} rep */
function table1(rep) {
  /** @param {string} env */
  const paperRow = (env) => rep.tables.find((r) => r.env === env && r.variant === "paper");
  return h(
    "table.table.paper-table1",
    h(
      "thead",
      h(
        "tr",
        h("th", "Environment"),
        h("th.num", "Paper state-action"),
        h("th.num", "Ours"),
        h("th.num", "Paper transition-action"),
        h("th.num", "Ours"),
        h("th", "Why they differ (measured)"),
      ),
    ),
    h(
      "tbody",
      Object.entries(rep.paper_table1 || {}).map(([env, [sa, ta]]) => {
        const r = paperRow(env);
        return h(
          "tr",
          { "data-env": env },
          h("td", env),
          h("td.num", String(sa)),
          h("td.num", r ? num(r.state_action) : "–"),
          h("td.num", String(ta)),
          h("td.num", r ? num(r.transition_action) : "–"),
          h("td.small", rep.table_reasons[env] || "not measured yet"),
        );
      }),
    ),
  );
}

/** @param {Reproduction} rep */
function table2(rep) {
  /**
   * @param {string} env
   * @param {string} expert
   * @param {string[]} variants
   */
  const find = (env, expert, variants) =>
    rep.tables.find((r) => r.env === env && r.expert === expert && variants.includes(r.variant));
  return h(
    "table.table.paper-table2",
    h(
      "thead",
      h(
        "tr",
        h("th", "Environment"),
        h("th", "Expert"),
        h("th.num", "Paper k"),
        h("th.num", "Ours, all 50,000"),
        h("th.num", "Ours, 5,000"),
      ),
    ),
    h(
      "tbody",
      (rep.paper_table2 || []).map(([env, expert, k]) => {
        const full = find(env, expert, ["samples-50k", "noisy-50k"]);
        const sub = find(env, expert, ["paper", "noisy"]);
        return h(
          "tr",
          { "data-env": env, "data-expert": expert },
          h("td", env),
          h("td", expert),
          h("td.num", String(k)),
          h("td.num", full ? String(full.chosen_k) : "–"),
          h("td.num", sub ? String(sub.chosen_k) : "–"),
        );
      }),
    ),
  );
}

/** @param {Reproduction} rep */
function variantsTable(rep) {
  return h(
    "details.paper-variants",
    h("summary", `All ${rep.tables.length} measured analysis rows (experiments/results/tables)`),
    h(
      "table.table",
      h(
        "thead",
        h(
          "tr",
          h("th", "Environment"),
          h("th", "Setting"),
          h("th.num", "Samples"),
          h("th.num", "State-action"),
          h("th.num", "Transition-action"),
          h("th.num", "k"),
          h("th.num", "Min trans-clusters"),
          h("th.num", "Expert return"),
        ),
      ),
      h(
        "tbody",
        rep.tables.map((r) =>
          h(
            "tr",
            { "data-variant": `${r.env}|${r.variant}` },
            h("td", r.env),
            h("td", r.label),
            h("td.num", `${r.samples} of ${r.of}`),
            h("td.num", num(r.state_action)),
            h("td.num", num(r.transition_action)),
            h("td.num", String(r.chosen_k)),
            h("td.num", num(r.min_transitions_vs_clusters, 2)),
            h("td.num", fmtReturn(r.expert_return)),
          ),
        ),
      ),
    ),
  );
}

/** @param {number | null | undefined} v */
const signed = (v) => (v === null || v === undefined ? "–" : `${v >= 0 ? "+" : ""}${v.toFixed(1)}`);

/**
 * The factor ablation (experiments/fidelity.py): what each difference from the paper's likely
 * setup does to a group's return and to the claims, beside the baseline.
 * @param {Ablation} a
 */
function ablationCard(a) {
  /** @param {string} before @param {string | undefined} after */
  const verdict = (before, after) =>
    after === undefined ? "(unfinished)" : after === before ? before : `${before} → ${after}`;
  /** @param {import("../types/api").FactorRun} f */
  const setting = (f) => [h("code", f.setting), f.protocol ? ` (${f.protocol})` : null];
  /** @param {import("../types/api").FactorRun} f */
  const factorRows = (f) => {
    const rows = a.rows.filter((r) => r.factor === f.name);
    if (!rows.length) {
      return [h("tr", { "data-factor": f.name }, h("td", setting(f)), h("td.muted", "not run yet"))];
    }
    const out = rows.map((r) => {
      const ci = r.change?.ci95;
      const change = `${signed(r.change?.value)}${ci ? ` [${signed(ci[0])}, ${signed(ci[1])}]` : ""}`;
      return h(
        "tr",
        { "data-factor": r.factor, "data-group": r.group },
        h("td", setting(f)),
        h("td", r.group),
        h("td.num", `${r.finished}/${r.seeds}`),
        h("td.num", signed(r.final_return)),
        h("td.num", signed(r.baseline_return)),
        h("td.num", r.change ? change : "–"),
        h("td.num", num(r.welch_p)),
        a.claims.map((c) => h("td", verdict(a.baseline_verdicts[c], r.verdicts?.[c]))),
      );
    });
    // a setup of several groups: the claims judged with all of them in place
    const whole = f.verdicts ?? {};
    if (Object.keys(whole).length) {
      out.push(
        h(
          "tr.paper-ablation-whole",
          { "data-factor": f.name, "data-group": "all" },
          h("td", setting(f)),
          h("td", `all ${rows.length} groups`),
          h("td", { colspan: 5 }),
          a.claims.map((c) => h("td", verdict(a.baseline_verdicts[c], whole[c]))),
        ),
      );
    }
    return out;
  };
  return h(
    "section.card.paper-ablation",
    h("h2.card-title", `Factor ablation (${a.env})`),
    h(
      "p.small.muted",
      `Baseline: ${a.baseline}. Each factor: ${a.screening}. Change: mean(factor) − mean(baseline) ` +
        "with its 95 % stratified bootstrap interval and Welch's p; the claims judged again with " +
        "that one group in place of the baseline's (a setup of several groups: once more with " +
        "all of them in place). Baseline: " +
        Object.entries(a.baseline_verdicts)
          .map(([k, v]) => `${k} ${v}`)
          .join(", ") +
        ".",
    ),
    h(
      "div.table-wrap",
      h(
        "table.table",
        h(
          "thead",
          h(
            "tr",
            h("th", "Factor"),
            h("th", "Group"),
            h("th.num", "Seeds"),
            h("th.num", "Return"),
            h("th.num", "Baseline"),
            h("th.num", "Change [95 %]"),
            h("th.num", "Welch p"),
            a.claims.map((c) => h("th", c)),
          ),
        ),
        h("tbody", a.factors.map(factorRows)),
      ),
    ),
  );
}

/**
 * @param {GroupNumbers} g
 * @param {number} i
 */
function groupColor(g, i) {
  return GROUP_COLORS[`${g.method}|${g.expert}`] || COLORS[i % COLORS.length];
}

/**
 * The two figures of a sweep: what each draws from the reproduction data.
 * @type {{ id: string, bands: "return_curves" | "unique_latents", label: string, xaxis: string, yaxis: string, empty: string, caption: string }[]}
 */
const FIGURES = [
  {
    id: "return",
    bands: "return_curves",
    label: "Return against remapping steps",
    xaxis: "remapping environment steps",
    yaxis: "return",
    empty: "No return curves yet.",
    caption: "Mean ± std over seeds of the greedy return against environment steps of the remapping (Figs. 1a, 5).",
  },
  {
    id: "unique",
    bands: "unique_latents",
    label: "Unique latent actions per batch",
    xaxis: "latent learning step",
    yaxis: "unique latent actions",
    empty: "No unique-latent curves yet.",
    caption: "Mean ± std over seeds of the unique latent actions per batch (Fig. 1b): 1 is a collapsed policy.",
  },
];

/**
 * @param {SweepRef} ref
 * @param {PaperSweep | undefined} link  the service's sweep of the same config, if any
 */
function sweepSection(ref, link) {
  const plots = FIGURES.map((fig) => ({
    fig,
    plot: h("div.plot", {
      "data-chart": `paper-${fig.id}-${ref.key}`,
      "data-points": "0",
      role: "img",
      "aria-label": `${fig.label}, ${ref.env}`,
    }),
  }));
  const section = h(
    "section.card.paper-sweep",
    { id: `paper-sweep-${ref.key}`, "data-key": ref.key },
    h(
      "header.card-head",
      h(
        "div",
        h("h3.card-title", `${ref.env} · ${ref.protocol} protocol`),
        h("span.figref", h("code", ref.path), ` · ${ref.finished} of ${ref.members} members finished`),
      ),
      link?.sweep_id
        ? h("a.btn.btn-small", { href: `#/sweeps/${link.sweep_id}` }, `Open sweep #${link.sweep_id}`)
        : null,
    ),
    h(
      "table.table",
      h(
        "thead",
        h(
          "tr",
          h("th", "Method"),
          h("th", "Expert"),
          h("th.num", "Seeds done"),
          h("th.num", "Final return"),
          h("th.num", "95% interval"),
          h("th.num", "Normalized"),
          h("th.num", "Collapsed"),
          h("th.num", "Expert / random"),
        ),
      ),
      h(
        "tbody",
        ref.groups.map((g) =>
          h(
            "tr",
            { "data-group": g.group },
            h("td", methodLabel(g.method)),
            h("td", g.expert),
            h("td.num", `${g.finished}/${g.seeds}`),
            h("td.num", g.mean === null ? "–" : `${fmtReturn(g.mean)} ± ${fmtReturn(g.std ?? 0)}`),
            h("td.num", g.ci95 ? `${fmtReturn(g.ci95[0])} … ${fmtReturn(g.ci95[1])}` : "–"),
            h("td.num", num(g.normalized_score, 2)),
            h("td.num", `${g.seeds_collapsed} of ${g.finished}`),
            h("td.num", `${fmtReturn(g.expert_return)} / ${fmtReturn(g.random_return)}`),
          ),
        ),
      ),
    ),
    plots.map(({ fig, plot }) => [h("div.plot-wrap", plot), h("p.caption", fig.caption)]),
  );
  return { section, plots };
}

/**
 * @param {HTMLElement} plot
 * @param {SweepRef} ref
 * @param {(typeof FIGURES)[number]} fig
 */
function drawBands(plot, ref, fig) {
  /** @type {Trace[]} */
  const traces = [];
  let points = 0;
  ref.groups.forEach((g, i) => {
    const band = ref[fig.bands]?.[g.group];
    if (!band || !band.steps.length) return;
    const color = groupColor(g, i);
    const name = `${methodLabel(g.method)} · ${g.expert}`;
    const upper = band.mean.map((m, j) => m + band.std[j]);
    const lower = band.mean.map((m, j) => m - band.std[j]);
    traces.push({
      x: band.steps,
      y: upper,
      mode: "lines",
      line: { width: 0 },
      hoverinfo: "skip",
      showlegend: false,
      legendgroup: name,
    });
    traces.push({
      x: band.steps,
      y: lower,
      mode: "lines",
      line: { width: 0 },
      fill: "tonexty",
      fillcolor: rgba(color, 0.15),
      hoverinfo: "skip",
      showlegend: false,
      legendgroup: name,
    });
    traces.push({ x: band.steps, y: band.mean, mode: "lines", name, legendgroup: name, line: { color, width: 2 } });
    points += band.steps.length;
  });
  plot.dataset.points = String(points);
  if (!points) {
    plot.closest(".plot-wrap")?.replaceWith(h("p.muted", fig.empty));
    return;
  }
  plotReact(
    plot,
    traces,
    baseLayout({ xaxis: { title: fig.xaxis }, yaxis: { title: fig.yaxis }, height: 300 }),
    PLOT_CONFIG,
  );
}

/**
 * @param {HTMLElement} view
 * @param {{ query: Record<string, string | undefined> }} route
 */
export async function paperPage(view, { query }) {
  const data = await api.paper();
  const rep = data.reproduction;
  /** @type {SweepsByKey} */
  const byKey = new Map(data.sweeps.map((s) => [s.key, s]));
  /** @type {Record<string, number>} */
  const counts = {};
  for (const c of rep.claims) counts[c.verdict] = (counts[c.verdict] || 0) + 1;
  window.__studio.page = { name: "paper", claims: rep.claims.length, verdicts: counts, sweeps: data.sweeps };
  const sections = rep.sweeps.map((ref) => ({ ref, ...sweepSection(ref, byKey.get(ref.key)) }));
  replace(
    view,
    h(
      "section.page.paper",
      h(
        "header.page-head",
        h(
          "div",
          h("h1", "The paper, reproduced"),
          h(
            "p.lede",
            "Every claim of Struckmeier & Kyrki, ",
            h("em", "ILPO-MP: Mode Priors Prevent Mode Collapse when Imitating Latent Policies from Observations"),
            ", re-run by ",
            h("code", "python experiments/reproduce.py"),
            " and judged by the checks listed with it. ",
            Object.entries(counts)
              .map(([v, n]) => `${n} ${v}`)
              .join(" · "),
            ".",
          ),
          h(
            "ul.small.muted.paper-protocols",
            Object.entries(rep.protocols).map(([name, text]) => h("li", h("strong", name), `: ${text}`)),
          ),
          h("p.small.muted", "Data: ", h("code", data.source), " (", h("code", rep.command), ")"),
        ),
      ),
      h("section.card", h("h2.card-title", "Claims"), h("div.table-wrap", claimsTable(rep, byKey))),
      h(
        "section.card",
        h("h2.card-title", "Table 1: Procrustes disparities (5,000 states, deterministic expert)"),
        h("div.table-wrap", table1(rep)),
        h("h2.card-title", "Table 2: latent actions ILPO-MP uses"),
        h("div.table-wrap", table2(rep)),
        variantsTable(rep),
      ),
      rep.ablation ? ablationCard(rep.ablation) : null,
      sections.map((s) => s.section),
    ),
  );
  if (!plotlyReady()) {
    for (const s of sections) for (const { plot } of s.plots) replace(plot, plotlyMissing());
  } else {
    for (const s of sections) for (const { fig, plot } of s.plots) drawBands(plot, s.ref, fig);
  }
  if (query.sweep) {
    const target = document.getElementById(`paper-sweep-${query.sweep}`);
    if (target) {
      target.classList.add("highlight");
      target.scrollIntoView({ block: "start" });
    }
  }
  return () => {
    // each section holds its figures in `plots` (issue 29 item 7: `s.plot` threw here)
    if (plotlyReady()) for (const s of sections) for (const { plot } of s.plots) plotPurge(plot);
  };
}
