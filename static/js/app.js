// @ts-check
// Entry point: routes, header (navigation, server health, token) and global error display.
import { api, getToken, setToken } from "./api.js";
import { Router } from "./router.js";
import { dismissMatching, notify, notifyError, promptModal } from "./ui.js";
import { runsPage } from "./runs.js";
import { newRunPage } from "./newrun.js";
import { runPage } from "./run.js";
import { comparePage } from "./compare.js";
import { analysisPage } from "./analysis.js";
import { datasetsPage } from "./datasets.js";
import { guidePage } from "./guide.js";
import { newSweepPage, sweepPage, sweepsPage } from "./sweep.js";
import { paperPage } from "./paper.js";

/**
 * An element of index.html's shell (the header, the view): there, or the page cannot start.
 * @param {string} id
 */
function shell(id) {
  const el = document.getElementById(id);
  if (!el) throw new Error(`index.html has no #${id}`);
  return el;
}

// Hooks for debugging and the browser test (the current page registers itself here).
window.__studio = window.__studio || { page: null, errors: [] };

window.addEventListener("error", (e) => {
  window.__studio.errors.push(String(e.message));
  notify(`Page error: ${e.message}`, "error");
});
window.addEventListener("unhandledrejection", (e) => {
  const msg = e.reason?.message ? e.reason.message : String(e.reason);
  if (e.reason && e.reason.name === "AbortError") return;
  window.__studio.errors.push(msg);
  notify(msg, "error");
});

/** @type {import("./router.js").RouteSpec[]} */
const routes = [
  ["/runs", runsPage, "runs"],
  ["/runs/:id", runPage, "runs"],
  ["/new", newRunPage, "new"],
  ["/compare", comparePage, "compare"],
  ["/sweeps", sweepsPage, "sweeps"],
  ["/sweeps/new", newSweepPage, "sweeps"],
  ["/sweeps/:id", sweepPage, "sweeps"],
  ["/datasets", datasetsPage, "datasets"],
  ["/analyses/:id", analysisPage, "datasets"],
  ["/paper", paperPage, "paper"],
  ["/guide", guidePage, "guide"],
];

/** @param {string | null} nav */
function highlight(nav) {
  for (const a of document.querySelectorAll(".mainnav a")) {
    if (!(a instanceof HTMLElement)) continue;
    a.classList.toggle("active", a.dataset.nav === nav);
    if (a.dataset.nav === nav) a.setAttribute("aria-current", "page");
    else a.removeAttribute("aria-current");
  }
}

// Phones: the nav is a menu behind a toggle; choosing a page closes it.
const topbar = /** @type {HTMLElement} */ (document.querySelector(".topbar"));
const navToggle = shell("nav-toggle");
navToggle.addEventListener("click", () => {
  const open = !topbar.classList.contains("nav-open");
  topbar.classList.toggle("nav-open", open);
  navToggle.setAttribute("aria-expanded", String(open));
});
window.addEventListener("hashchange", () => {
  topbar.classList.remove("nav-open");
  navToggle.setAttribute("aria-expanded", "false");
});

const router = new Router(shell("view"), routes, { onRoute: highlight });
window.__studio.router = router;

// ----------------------------------------------------------------------------- health

const healthEl = shell("health");
let healthFailures = 0;
async function pollHealth() {
  try {
    const h = await api.health();
    if (healthFailures >= 2) {
      dismissMatching("unreachable");
      notify("The server is back", "ok");
    }
    healthFailures = 0;
    healthEl.className = "health ok";
    healthEl.textContent = `${h.running} running · ${h.queued} queued`;
    healthEl.title = `ILPO Studio ${h.version} · ${h.executor} executor, ${h.max_workers} workers · ${h.database}`;
  } catch (err) {
    healthFailures += 1;
    healthEl.className = "health bad";
    healthEl.textContent = "server unreachable";
    healthEl.title = err instanceof Error ? err.message : String(err);
    if (healthFailures === 2) notifyError(err, "Lost the server");
  }
}
pollHealth();
setInterval(pollHealth, 5000);

// ----------------------------------------------------------------------------- token

const tokenButton = shell("token-button");
function showToken() {
  tokenButton.hidden = !getToken();
  tokenButton.textContent = "Token ✓";
  tokenButton.title = "A studio token is stored in this browser: click to change or forget it";
}
tokenButton.addEventListener("click", async () => {
  const value = await promptModal({
    title: "Studio token",
    text: "Sent as a Bearer token on POST and DELETE. Leave empty to forget it.",
    label: "Token",
    type: "password",
    submit: "Save",
  });
  if (value === null) return;
  setToken(value.trim());
  notify(value.trim() ? "Token saved" : "Token forgotten", "ok");
});
document.addEventListener("studio-token", showToken);
showToken();

if (typeof window.Plotly === "undefined") {
  notify("plotly.js did not load from /vendor/plotly.min.js: charts cannot be drawn", "error");
}

router.start();
