// @ts-check
// Sweeps: the paper's protocol as one object (docs/api.md, /api/sweeps). This module is the
// list (#/sweeps) and the routes' entry: the form is sweep-form.js (#/sweeps/new: counts the
// runs, estimates their cost, asks before a large sweep), one sweep's live page sweep-view.js
// (#/sweeps/{id}) with its tables in sweep-tables.js; their pure parts are sweep-data.js and
// sweep-notes.js.
import { badge, fmtAgo, h, methodLabel, replace } from "./dom.js";
import { sweepApi } from "./sweep-form.js";

export { newSweepPage, sweepApi } from "./sweep-form.js";
export { sweepPage } from "./sweep-view.js";

// ----------------------------------------------------------------------------- list

/** @param {HTMLElement} view */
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
