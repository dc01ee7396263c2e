// @ts-check
// One sweep's page without its data: the skeleton (charts, tables, cards), the header with
// its actions and the tables of groups and members, each redrawn from `GET /api/sweeps/{id}`.
import { ACTIVE, badge, fmtReturn, h, methodLabel, replace } from "./dom.js";
import { groupName } from "./sweep-data.js";
import { budgetLine, fewSeedsWarning } from "./sweep-notes.js";

/** @typedef {import("../types/api").SweepPublic} SweepPublic */
/** @typedef {import("../types/api").GroupAggregate} GroupAggregate */
/** @typedef {ReturnType<typeof sweepSkeleton>} SweepElements */

/**
 * @param {string} title
 * @param {HTMLElement} plot
 * @param {string} caption
 */
const card = (title, plot, caption) =>
  h(
    "section.card.chart-card",
    h("header.card-head", h("h3.card-title", title)),
    h("div.plot-wrap", plot),
    h("p.caption", caption),
  );

/**
 * @param {string} cls
 * @param {string[]} columns
 * @param {HTMLElement} body
 */
const table = (cls, columns, body) =>
  h(
    "div.table-wrap",
    h(
      `table.table.${cls}`,
      h(
        "thead",
        h(
          "tr",
          columns.map((t) => h("th", t)),
        ),
      ),
      body,
    ),
  );

/** The page's elements; `seedStats`: the seed-level card's element (seed-stats.js).
 * @param {DomChild} seedStats
 */
export function sweepSkeleton(seedStats) {
  const parts = {
    uniqPlot: h("div.plot", { "data-chart": "sweep-unique", "data-points": "0" }),
    retPlot: h("div.plot", { "data-chart": "sweep-return", "data-points": "0" }),
    head: h("div"),
    actions: h("div.page-actions"),
    groupBody: h("tbody"),
    memberBody: h("tbody"),
    fewSeeds: h("p.callout.callout-warn.small", { "data-warning": "few-seeds", hidden: true }),
  };
  const root = h(
    "section.page.page-wide.sweep-page",
    h("header.page-head", parts.head, parts.actions),
    h(
      "div.chart-grid",
      card(
        "Unique latent actions per batch (mean ± std across seeds)",
        parts.uniqPlot,
        "Each (method, expert): the mean over its seeds with a ±1 std band, and one thin line per seed. Curves that fall to the red line at 1 and stay there are collapsed seeds (Fig. 1b).",
      ),
      card(
        "Return against environment steps (mean ± std across seeds)",
        parts.retPlot,
        "Greedy evaluation return during remapping (Figs. 5, 8): band = ±1 std across seeds, thin lines = seeds. Dashed: expert, dotted: random policy.",
      ),
    ),
    h(
      "section.card",
      h("h2.card-title", "Final returns per method and expert"),
      table(
        "sweep-groups",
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
        ],
        parts.groupBody,
      ),
      parts.fewSeeds,
    ),
    seedStats,
    h(
      "section.card",
      h("h2.card-title", "Members"),
      table(
        "sweep-members",
        ["Run", "Group", "Seed", "Status", "Final return", "Final returns per remap", "Collapse"],
        parts.memberBody,
      ),
    ),
  );
  return { ...parts, root };
}

/** Title, status, counts and budgets; the actions a sweep in its state offers.
 * @param {SweepElements} el
 * @param {SweepPublic} sweep
 * @param {Parameters<typeof budgetLine>[1]} runDefaults
 * @param {{ onCancel: () => void, onResume: () => void, onDelete: () => void }} on
 */
export function renderHead(el, sweep, runDefaults, { onCancel, onResume, onDelete }) {
  const c = sweep.counts;
  replace(
    el.head,
    h("h1", sweep.name || `Sweep #${sweep.id}`, " ", badge(sweep.status)),
    h(
      "p.lede",
      `${sweep.env} · ${sweep.methods.map(methodLabel).join(", ")} · experts ${sweep.experts.join(", ")} · ${sweep.seeds} seeds · ${sweep.remaps} remaps per latent policy · ${c.succeeded}/${c.total} runs succeeded${c.running ? `, ${c.running} running` : ""}${c.queued ? `, ${c.queued} queued` : ""}`,
    ),
    h("p.muted.small", { "data-budgets": "" }, budgetLine(sweep.config?.run || {}, runDefaults)),
  );
  const active = ACTIVE.has(sweep.status);
  replace(
    el.actions,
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

/** The groups' final returns (with the few-seeds warning) and the members.
 * @param {SweepElements} el
 * @param {SweepPublic} sweep
 * @param {(g: GroupAggregate, i: number) => string} colorOf
 */
export function renderTables(el, sweep, colorOf) {
  el.fewSeeds.textContent = fewSeedsWarning(sweep.groups);
  el.fewSeeds.hidden = !el.fewSeeds.textContent;
  replace(
    el.groupBody,
    sweep.groups.map((g, i) => {
      const f = g.final_return;
      return h(
        "tr",
        { "data-group": g.group },
        h("td", h("span.swatch", { style: { background: colorOf(g, i) } }), groupName(g)),
        h("td.num", g.latents.length ? g.latents.join(", ") : "–"),
        h("td.num", `${g.finished}/${g.seeds}`),
        h("td.num.col-return", f ? `${fmtReturn(f.mean)}${f.std !== null ? ` ± ${fmtReturn(f.std)}` : ""}` : "–"),
        h("td.num", f?.ci95 ? `${fmtReturn(f.ci95[0])} … ${fmtReturn(f.ci95[1])}` : "–"),
        h("td.num", typeof g.normalized_score !== "number" ? "–" : g.normalized_score.toFixed(2)),
        h("td.num", fmtReturn(g.expert_return)),
        h("td.num", fmtReturn(g.random_return)),
        h("td.collapsed-cell", `${g.seeds_collapsed} of ${g.seeds} seeds collapsed`),
      );
    }),
  );
  replace(
    el.memberBody,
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
