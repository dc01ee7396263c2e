// @ts-check
// Hash router: #/runs, #/runs/7, #/new?env=..., #/compare?ids=1,2, #/datasets, #/analyses/9,
// #/paper, #/guide. A page is `mount(view, {params, query}) -> cleanup`; the previous page's cleanup
// (closing its streams and timers) runs before the next page mounts.
import { h, parseQuery, replace } from "./dom.js";
import { notifyError } from "./ui.js";

/**
 * A page's cleanup (closing its streams and timers), or nothing to clean.
 * @typedef {(() => unknown) | null | undefined | void} Cleanup
 */
/**
 * A page: it draws into `view` and returns its cleanup.
 * @typedef {(view: HTMLElement, route: { params: Record<string, string>, query: Record<string, string>, path: string }) => Promise<Cleanup> | Cleanup} PageFn
 */
/** [pattern ("/runs/:id"), page, the nav item it highlights] @typedef {[string, PageFn, string]} RouteSpec */

export class Router {
  /**
   * @param {HTMLElement} view
   * @param {RouteSpec[]} routes
   * @param {{ onRoute?: (nav: string | null) => void }} [opts]
   */
  constructor(view, routes, { onRoute } = {}) {
    this.view = view;
    this.routes = routes.map(([pattern, page, nav]) => ({ ...compile(pattern), page, nav }));
    /** @type {(() => unknown) | null} */
    this.cleanup = null;
    this.onRoute = onRoute || (() => {});
    this.seq = 0;
    window.addEventListener("hashchange", () => this.resolve());
  }

  start() {
    if (!location.hash || location.hash === "#" || location.hash === "#/") {
      history.replaceState(null, "", "#/runs");
    }
    this.resolve();
  }

  /** @param {string} hash */
  go(hash) {
    if (location.hash === hash) this.resolve();
    else location.hash = hash;
  }

  async resolve() {
    const seq = ++this.seq;
    const raw = location.hash.replace(/^#/, "") || "/runs";
    const [path, qs] = raw.split("?");
    const query = parseQuery(qs);
    let match = null;
    for (const route of this.routes) {
      const m = route.re.exec(path);
      if (m) {
        /** @type {Record<string, string>} */
        const params = {};
        route.keys.forEach((k, i) => {
          params[k] = decodeURIComponent(m[i + 1]);
        });
        match = { route, params };
        break;
      }
    }
    if (this.cleanup) {
      try {
        await this.cleanup();
      } catch (err) {
        console.error("page cleanup", err);
      }
      this.cleanup = null;
    }
    if (seq !== this.seq) return;
    const view = this.view;
    replace(view);
    view.className = "view";
    window.scrollTo(0, 0);
    if (!match) {
      this.onRoute(null);
      replace(
        view,
        h(
          "section.page",
          h("h1", "Not found"),
          h("p", "There is no page at ", h("code", path), ". ", h("a", { href: "#/runs" }, "Back to the runs"), "."),
        ),
      );
      return;
    }
    this.onRoute(match.route.nav);
    try {
      const cleanup = await match.route.page(view, { params: match.params, query, path });
      if (seq !== this.seq) {
        if (typeof cleanup === "function") cleanup();
        return;
      }
      this.cleanup = typeof cleanup === "function" ? cleanup : null;
    } catch (err) {
      notifyError(err, "Could not open the page");
      replace(
        view,
        h(
          "section.page",
          h("h1", "Something went wrong"),
          h("p.callout.callout-bad", (err instanceof Error && err.message) || String(err)),
        ),
      );
    }
  }
}

/** @param {string} pattern */
function compile(pattern) {
  /** @type {string[]} */
  const keys = [];
  const re = new RegExp(
    "^" +
      pattern.replace(/:(\w+)/g, (_, k) => {
        keys.push(k);
        return "([^/]+)";
      }) +
      "/?$",
  );
  return { re, keys };
}
