// @ts-check
// Compare's tables: the groups (runs, distinct seeds, score, final return mean ± std, a mixed
// group flagged with what its runs differ in), the per-run table, the config diff of the
// compared runs (reduced budgets called out) and the note on mixed groups above the charts.
import { configDiff, finalStats, mixedText, reducedBudgets } from "./compare-data.js";
import { fmtReturn, h, replace, statusBadge } from "./dom.js";
import { collapseState, fmtScore, latentsOf, outcomeOf } from "./outcome.js";

/** @typedef {import("./compare-data.js").CompareView} CompareView */
/** @typedef {import("./compare-data.js").GroupView} GroupView */
/** @typedef {import("./api.js").Run} Run */

/** @param {string[]} titles */
const head = (titles) =>
  h(
    "thead",
    h(
      "tr",
      titles.map((t) => h("th", t)),
    ),
  );

/**
 * A group's name with its colour, and a "mixed" flag when its runs differ in config.
 * @param {GroupView} g
 */
export function groupName(g) {
  return [
    h("span.swatch", { style: { background: g.color } }),
    g.label,
    g.mixed.length
      ? h(
          "span.flag.flag-warn.mixed-flag",
          { title: `Its runs differ in config: ${mixedText(g.mixed)}. Their mean mixes them.`, "data-mixed": "" },
          "mixed",
        )
      : null,
  ];
}

/** @param {GroupView} g */
function groupRow(g, env = "") {
  const f = finalStats(g.members);
  const scores = /** @type {number[]} */ (g.members.map((r) => outcomeOf(r).score).filter((v) => v !== null));
  const collapsed = g.members.filter((r) => r.summary?.collapse?.state === "collapsed").length;
  const { seeds } = g;
  return h(
    g.mixed.length ? "tr.group-mixed" : "tr",
    { "data-env": env },
    h("td", env),
    h("td", groupName(g)),
    h("td.num", `${f.n}/${g.members.length}`),
    h(
      "td.num",
      { title: seeds.repeats ? `${seeds.repeats} run(s) repeat a seed: they are not independent seeds` : "" },
      `${seeds.n}${seeds.repeats ? ` (${seeds.runs} runs)` : ""}`,
    ),
    h("td.num", scores.length ? fmtScore(scores.reduce((a, b) => a + b, 0) / scores.length) : "–"),
    h(
      "td.num.col-return",
      f.mean === null ? "–" : `${fmtReturn(f.mean)}${f.std !== null ? ` ± ${fmtReturn(f.std)}` : ""}`,
    ),
    h("td.num", g.members.some((r) => r.summary) ? `${collapsed}` : "–"),
    h("td.num", f.min !== null && f.max !== null ? `${fmtReturn(f.min)} / ${fmtReturn(f.max)}` : "–"),
  );
}

/**
 * @param {Run} r
 * @param {GroupView} g
 */
function runRow(r, g) {
  const c = collapseState(r);
  const o = outcomeOf(r);
  return h(
    "tr",
    { "data-run-id": r.id },
    h("td", h("a", { href: `#/runs/${r.id}` }, `#${r.id}`), r.name ? h("span.run-name", r.name) : null),
    h("td", statusBadge(r.status)),
    h("td", r.env),
    h("td", groupName(g)),
    h("td.num", r.config?.seed ?? "–"),
    h("td.num", latentsOf(r).text),
    h("td.num", h(`span.flag.flag-${o.level}`, { title: o.title }, o.text)),
    h("td", h(`span.flag.flag-${c.level}`, { title: c.title }, c.text)),
  );
}

/** The tables' elements, filled by `render` and `renderDiff`. */
export class CompareTables {
  constructor() {
    this.groupBody = h("tbody");
    this.runBody = h("tbody");
    this.diffEl = h("div.config-diff");
    /** Above the charts: which groups mix configs (hidden when none does). */
    this.mixedNote = h("p.callout.callout-warn.mixed-note", { hidden: true, "data-mixed-groups": "0" });
    const groupTitles = [
      "Environment",
      "Group",
      "Runs",
      "Seeds",
      "Score (mean)",
      "Final return (mean ± std)",
      "Collapsed",
      "Min / max",
    ];
    const runTitles = ["Run", "Status", "Env", "Group", "Seed", "Latent actions", "Outcome", "Collapse"];
    this.groupsCard = h(
      "section.card",
      h("h2.card-title", "Groups"),
      h("div.table-wrap", h("table.table.groups-table", head(groupTitles), this.groupBody)),
    );
    this.diffCard = h("section.card", { "data-card": "config-diff" }, h("h2.card-title", "Config diff"), this.diffEl);
    this.runsCard = h(
      "section.card",
      h("h2.card-title", "Runs"),
      h("div.table-wrap", h("table.table.final-table", head(runTitles), this.runBody)),
    );
  }

  /** @param {CompareView} view */
  render(view) {
    const groups = [];
    const runs = [];
    const mixed = [];
    for (const env of view.envs)
      for (const g of env.groups) {
        groups.push(groupRow(g, env.env));
        for (const r of g.members) runs.push(runRow(r, g));
        if (g.mixed.length) mixed.push(`${g.label} (${mixedText(g.mixed)})`);
      }
    replace(this.groupBody, groups);
    replace(this.runBody, runs);
    this.mixedNote.hidden = !mixed.length;
    this.mixedNote.dataset.mixedGroups = String(mixed.length);
    replace(
      this.mixedNote,
      mixed.length
        ? [
            h("strong", `${mixed.length === 1 ? "A group mixes" : `${mixed.length} groups mix`} configs: `),
            mixed.join("; "),
            ". Their mean averages runs that trained differently; group by config to compare like for like.",
          ]
        : null,
    );
  }

  /**
   * The config fields that differ between the runs, and the budgets below the paper's.
   * @param {Run[]} list  ascending id
   * @param {Record<string, unknown> | null} defaults  the paper's (RunConfig's defaults)
   */
  renderDiff(list, defaults) {
    const diff = configDiff(list);
    const reduced = new Map(list.map((r) => [r.id, reducedBudgets(r, defaults)]));
    /** @param {Run} r */
    const reducedOf = (r) => reduced.get(r.id) || [];
    const anyReduced = list.some((r) => reducedOf(r).length);
    const callout = anyReduced
      ? h(
          "p.callout.callout-warn",
          "Reduced budgets: ",
          list
            .filter((r) => reducedOf(r).length)
            .map(
              (r) =>
                `#${r.id} (${reducedOf(r)
                  .map((x) => `${x.path} ${x.value} < paper ${x.paper}`)
                  .join(", ")})`,
            )
            .join("; "),
          ". These runs are not paper runs: compare them with runs of the same budget.",
        )
      : null;
    const table = h(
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
                const red = reducedOf(list[i]).some((x) => x.path === d.path);
                return h(`td.num.mono${red ? ".reduced" : ""}`, v === undefined || v === null ? "–" : String(v));
              }),
            ),
          ),
        ),
      ),
    );
    replace(this.diffEl, callout, diff.length ? table : h("p.muted", "The compared runs share every config field."));
  }
}
