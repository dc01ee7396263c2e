// @ts-check
// Compare without runs: a picker of the newest runs (select some, or all runs of one
// environment) that opens the Compare page of those.
import { api } from "./api.js";
import { fmtAgo, fmtReturn, h, methodLabel, replace, statusBadge } from "./dom.js";

/**
 * @param {HTMLElement} view
 * @returns {Promise<null>}
 */
export async function pickerPage(view) {
  const pageData = await api.runs({ limit: 200 });
  /** @type {Set<number>} */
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
  /** @param {string} env */
  const sameEnv = (env) => {
    const ids = pageData.items.filter((r) => r.env === env).map((r) => r.id);
    location.hash = `#/compare?ids=${ids.join(",")}`;
  };
  const envs = /** @type {string[]} */ ([...new Set(pageData.items.map((r) => r.env))].filter(Boolean));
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
