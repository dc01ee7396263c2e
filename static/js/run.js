// @ts-check
// Run page controller: wires the pieces together. The skeleton and cards: run-details.js;
// the charts: run-charts.js; the header: run-header.js; the live points: run-live.js; the
// chart controls: run-controls.js; log, events, files: run-log.js; what is derived from the
// run and its series: run-state.js (pure).
import { modePriorK, renderCollapseAlert } from "./alerts.js";
import { api } from "./api.js";
import { plotlyMissing, plotlyReady } from "./charts.js";
import { h, replace, TERMINAL } from "./dom.js";
import { runVerdict } from "./outcome.js";
import { RunCharts } from "./run-charts.js";
import { bindControls } from "./run-controls.js";
import { renderConfig, renderDetails, renderVerdict, runSkeleton } from "./run-details.js";
import { cancel, renderConn, renderHead, renderProgress, tickHead } from "./run-header.js";
import { RunLive } from "./run-live.js";
import { RunLog } from "./run-log.js";
import { bindPanelPicker } from "./run-panels.js";
import { isIlpoRun, parsePanels } from "./run-panels-data.js";
import { chartContext, verdictSignals } from "./run-state.js";
import { SeriesStore } from "./store.js";
import { notifyError } from "./ui.js";

/** @typedef {import("./api.js").Run} Run */

/**
 * @param {HTMLElement} view
 * @param {{ params: Record<string, string>, query?: Record<string, string | undefined> }} route
 */
export async function runPage(view, { params, query = {} }) {
  const id = Number(params.id);
  if (!Number.isInteger(id)) throw new Error(`"${params.id}" is not a run id`);
  const first = await loadRun(view, id, params.id);
  if (!first) return null;
  let run = first;
  const store = new SeriesStore(id);
  const els = runSkeleton(view, id);
  if (!plotlyReady()) els.grid.append(plotlyMissing());
  // ILPO's panels, the user's (from the address) and one per namespace of the other keys
  const charts = new RunCharts(els.grid, store, els.usageSel, {
    run: () => run,
    panels: parsePanels(query.panels),
    onPanels: () => controls.writeUrl(),
  });
  const page = {
    name: "run",
    id,
    store,
    charts: charts.byId,
    run,
    /** @type {number | undefined} the shipped expert's return on this env */
    shippedExpert: undefined,
    /** @type {boolean | undefined} */
    ilpo: undefined,
  };
  window.__studio.page = page;
  /** @type {Record<string, any> | null} */
  let defaults = null;
  // a run finished before the page opened: its log and files are read once, at the start
  let finished = TERMINAL.has(run.status);

  const ctx = () => chartContext(run, store.keys(), page.shippedExpert);
  // Draws every chart from the store, which already holds every queued point: drop the queue.
  const renderAll = () => {
    live.discardPending();
    charts.render(ctx());
  };
  let collapsedSeen = false; // the alert has been shown: nothing left to notify about
  const head = () =>
    renderHead(els, run, ctx().Z, applyRun, { collapsed: collapsedSeen, ilpo: isIlpoRun(run, store.keys()) });
  const progress = () => renderProgress(els, run, store.keys());
  const verdict = () =>
    renderVerdict(
      els.verdictEl,
      runVerdict(run, {
        ...verdictSignals(store, log.events),
        alerted: !els.alertEl.hidden,
        ilpo: isIlpoRun(run, store.keys()),
      }),
    );
  // The collapse alert: the last collapse event not followed by a recovery, or the verdict.
  /** @type {import("./alerts.js").ModePriorK | null} */
  let kChoice = null; // |Z| for "Try the mode prior", once looked up
  const alert = () => {
    const flips = log.events.filter((e) => e.kind === "collapse" || e.kind === "recovered");
    const last = flips.at(-1);
    const state = run.summary?.collapse;
    // the verdict of the whole latent phase, once there is one, has the last word (its onset
    // is the one the page quotes); before it, the last live flip
    const shown = state
      ? state.state === "collapsed"
        ? { message: state.verdict }
        : null
      : last?.kind === "collapse"
        ? last
        : null;
    if ((shown || state?.ever_collapsed) && !collapsedSeen) {
      collapsedSeen = true;
      head();
    }
    if (shown && kChoice === null && run.config?.method === "ilpo") {
      kChoice = { k: "auto", source: "" };
      modePriorK(run).then((k) => {
        kChoice = k;
        alert();
      });
    }
    const wasHidden = els.alertEl.hidden;
    renderCollapseAlert(els.alertEl, run, shown, { onStop: () => cancel(id, applyRun), k: kChoice });
    if (els.alertEl.hidden !== wasHidden) verdict(); // one red box: the verdict defers to the alert
  };
  const cards = () => {
    head();
    progress();
    renderDetails(els, run, defaults);
    verdict();
    alert();
  };

  /** @param {Run | null | undefined} next */
  function applyRun(next) {
    if (!next || next.id !== id) return;
    const prevStatus = run.status;
    const prevCtx = JSON.stringify(ctx());
    run = next;
    page.run = run;
    cards();
    charts.arrange();
    // the charts draw from the store and the context (|Z|, reference returns): a new copy
    // of the run redraws them only when it changes what they show
    if (live.ready && JSON.stringify(ctx()) !== prevCtx) renderAll();
    if (TERMINAL.has(run.status) && !TERMINAL.has(prevStatus)) finish();
  }

  async function finish() {
    if (finished || live.stopped) return;
    finished = true;
    try {
      const fresh = await api.run(id);
      if (fresh.status !== run.status || JSON.stringify(fresh.summary) !== JSON.stringify(run.summary)) applyRun(fresh);
    } catch (err) {
      notifyError(err, "Reading the finished run");
    }
    log.read();
    log.files();
  }

  const log = new RunLog(
    id,
    { ...els, view },
    {
      run: () => run,
      onFlip: () => {
        verdict();
        alert();
      },
    },
  );
  /** @type {import("./run-live.js").RunLiveHandlers} */
  const on = {
    points: (batch) => {
      const ilpo = isIlpoRun(run, store.keys());
      if (charts.extend(batch, ctx()) || ilpo !== page.ilpo) head(); // |Z| appeared: the meta line shows it
      page.ilpo = ilpo;
      if (run.external) progress(); // the phases an external run has reported
      verdict();
    },
    redraw: () => {
      renderAll();
      verdict();
    },
    // the run stream's jobs are this run's records
    run: (job) => applyRun(/** @type {Run} */ (job)),
    progress: (d) => {
      run = { ...run, progress: { phase: d.phase, step: d.step, total: d.total, fraction: d.fraction } };
      progress();
      charts.arrange(); // pre-training leads until latent learning starts
    },
    event: (d) => log.addEvent(d, true),
    end: finish,
    conn: (state, info) => renderConn(els.connEl, state, info),
  };
  const live = new RunLive(id, store, on, { chartWidth: () => charts.width(), status: () => run.status });
  Object.assign(page, { live: live.batches, stream: live.stream });
  const controls = bindControls(els, charts.list, {
    id,
    query,
    redraw: renderAll,
    panels: () => charts.userPanels(),
  });
  bindPanelPicker(els, {
    keys: () => store.keys(),
    add: (keys) => charts.addUser(keys)?.card.scrollIntoView({ block: "nearest" }),
  });
  optional(api.runSchema(), (s) => {
    defaults = s.defaults;
    renderConfig(els.configEl, run, defaults);
  });
  optional(shippedExpertReturn(run.env), (r) => {
    const before = ctx().expert;
    page.shippedExpert = r;
    // only the return chart draws the expert's line, and only without the run's own
    if (live.ready && ctx().expert !== before) charts.render(ctx(), ["return"]);
  });
  // a finished run logs nothing more: its series are read at once, beside the stream's hello
  live.start({ preload: TERMINAL.has(run.status) });
  log.start();
  cards();
  log.render();
  const tickTimer = setInterval(() => {
    tickHead(els, run, store.keys());
    charts.tick();
  }, 1000);

  return () => {
    live.stop();
    log.stop();
    clearInterval(tickTimer);
    charts.destroy();
    document.title = "ILPO Studio";
  };
}

/** Extras the page works without (the paper defaults, the shipped expert): errors stay quiet. */
/**
 * @template T
 * @param {Promise<T>} promise
 * @param {(value: T) => void} then
 */
function optional(promise, then) {
  promise.then(then).catch(() => {});
}

/** The shipped expert's deterministic return on this env, when there is one. */
/**
 * @param {string | null} env
 * @returns {Promise<number | undefined>}
 */
async function shippedExpertReturn(env) {
  const e = (await api.experts()).find((x) => x.env_id === env);
  // GET /api/experts is any JSON per expert: {env_id, deterministic_return: {mean, ...}, ...}
  return /** @type {{ deterministic_return?: { mean?: number } } | undefined} */ (e)?.deterministic_return?.mean;
}

/** The run record, or null after showing why it could not be read. */
/**
 * @param {HTMLElement} view
 * @param {number} id
 * @param {string} rawId
 */
async function loadRun(view, id, rawId) {
  try {
    return await api.run(id);
  } catch (err) {
    replace(view, loadError(rawId, err));
    return null;
  }
}

/**
 * @param {string} rawId
 * @param {unknown} err  an ApiError, or what fetch threw
 */
function loadError(rawId, err) {
  const { status, message } = /** @type {{ status?: number, message?: string }} */ (err);
  return h(
    "section.page",
    h("h1", `Run #${rawId}`),
    h(
      "p.callout.callout-bad",
      status === 404 ? `There is no run #${rawId} (${message}).` : `Could not load run #${rawId}: ${message}`,
    ),
    h("p", h("a", { href: "#/runs" }, "← All runs")),
  );
}
