// @ts-check
// Guide: the pages, the terms, and what each chart means and which figure of the paper it
// mirrors (figures.js holds the texts, shared with the charts' captions).
import { h, replace } from "./dom.js";
import { FIGURES, PAGES, PAPER, TERMS } from "./figures.js";

/**
 * @param {HTMLElement} view
 * @param {{ query: Record<string, string | undefined> }} route
 */
export async function guidePage(view, { query }) {
  /** @param {string} id */
  const slug = (id) => id.toLowerCase().replace(/[^a-z0-9]+/g, "-");
  replace(
    view,
    h(
      "section.page.guide",
      h(
        "header.page-head",
        h(
          "div",
          h("h1", "Reading the dashboard"),
          h(
            "p.lede",
            "ILPO learns a latent policy π(z|s) and a latent forward model G(s' | s, z) from expert state observations alone, then maps latent to real actions with a few environment steps. It fails when the model collapses to a single latent action — mode collapse. ILPO-MP prevents it with a mode prior: clusters of the expert transitions used to pre-train both networks.",
          ),
          h("p.muted", "The charts mirror the figures of ", h("em", PAPER), "."),
        ),
      ),
      h(
        "section.card.guide-pages",
        h("h2.card-title", "Pages"),
        h(
          "dl",
          PAGES.map(([href, name, text]) => [h("dt", h("a", { href }, name)), h("dd", text)]),
        ),
      ),
      h(
        "section.card.guide-terms",
        h("h2.card-title", "Terms"),
        h(
          "dl",
          TERMS.map(([t, d]) => [h("dt", t), h("dd", d)]),
        ),
      ),
      h(
        "div.guide-figs",
        FIGURES.map((f) =>
          h(
            "section.card.guide-fig",
            { id: `guide-${slug(f.id)}`, "data-fig": f.id },
            h("h2.card-title", h("span.fig-id", f.id), " ", f.title),
            h("h3.sub", "In the paper"),
            h("p", f.paper),
            h("h3.sub", "In ILPO Studio"),
            h("p", f.dashboard),
            h("p", h("a", { href: f.where }, "Go there →")),
          ),
        ),
      ),
    ),
  );
  if (query.fig) {
    const el = document.getElementById(`guide-${slug(query.fig)}`);
    if (el) {
      el.classList.add("highlight");
      el.scrollIntoView({ block: "start" });
    }
  }
  window.__studio.page = { name: "guide" };
  return null;
}
