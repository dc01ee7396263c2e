// Run page controller: wires the skeleton, the live stream and the store to the charts
// (run-charts.js says what each chart draws) and to the cards (run-details.js renders them).
// Outcome and collapse words come from outcome.js, formatting from format.js.
import { browserNotify, modePriorK, notifyPermissionButton, renderCollapseAlert } from "./alerts.js";
import { api } from "./api.js";
import { chartCard, plotlyMissing, plotlyReady, SeriesChart } from "./charts.js";
import { ACTIVE, fmtAgo, fmtBytes, h, overallFraction, replace, setProgress, TERMINAL, statusBadge } from "./dom.js";
import { connText, fmtElapsed, progressLabel, STATUS_TEXT } from "./format.js";
import { latentsOf, runVerdict } from "./outcome.js";
import { chartSpecs } from "./run-charts.js";
import {
  renderConfig as renderConfigCard,
  renderDownloads as renderDownloadsCard,
  renderError,
  renderEvents as renderEventsCard,
  renderMeta,
  renderStepper,
  renderSummary as renderSummaryCard,
  renderVerdict,
  runSkeleton,
} from "./run-details.js";
import { pointsFor } from "./series.js";
import { LiveStream } from "./sse.js";
import { SeriesStore } from "./store.js";
import { confirmAction, notify, notifyError } from "./ui.js";

export async function runPage(view, { params, query = {} }) {
  const id = Number(params.id);
  if (!Number.isInteger(id)) throw new Error(`"${params.id}" is not a run id`);
  let run;
  try {
    run = await api.run(id);
  } catch (err) {
    replace(
      view,
      h(
        "section.page",
        h("h1", `Run #${params.id}`),
        h(
          "p.callout.callout-bad",
          err.status === 404
            ? `There is no run #${params.id} (${err.message}).`
            : `Could not load run #${params.id}: ${err.message}`,
        ),
        h("p", h("a", { href: "#/runs" }, "← All runs")),
      ),
    );
    return null;
  }
  const abort = new AbortController();
  const store = new SeriesStore(id);
  const page = { name: "run", id, store, live: [], charts: {}, stream: null, run };
  window.__studio.page = page;
  let disposed = false;
  const events = [];
  let collapseEvent = null; // the last live or logged "collapse" event not followed by "recovered"
  let kChoice = null; // |Z| for "Try the mode prior", once looked up
  let defaults = null;
  api
    .runSchema()
    .then((s) => {
      defaults = s.defaults;
      renderConfig();
    })
    .catch(() => {});

  // ------------------------------------------------------------------ skeleton

  const {
    titleEl,
    badgeSlot,
    metaEl,
    actionsEl,
    stepper,
    overallBar,
    progressText,
    verdictEl,
    alertEl,
    connEl,
    smoothInput,
    smoothValue,
    logInput,
    resetZoom,
    usageSel,
    grid,
    summaryEl,
    configEl,
    eventsEl,
    logEl,
    downloadsEl,
    errorEl,
  } = runSkeleton(view, id);

  if (!plotlyReady()) grid.append(plotlyMissing());

  // ------------------------------------------------------------------ charts

  const charts = [];
  for (const spec of chartSpecs()) {
    const controls = [];
    if (spec.id === "usage") controls.push(usageSel);
    const { card, plot, empty } = chartCard({
      id: spec.id,
      title: spec.title,
      caption: spec.caption,
      fig: spec.fig,
      figNote: spec.figNote,
      controls,
    });
    grid.append(card);
    const chart = new SeriesChart(plot, empty, store, spec);
    chart.card = card;
    charts.push(chart);
    page.charts[spec.id] = chart;
  }
  const chartCtx = () => {
    const cfg = run.config || {};
    const s = run.summary || {};
    let Z = latentsOf(run).n;
    if (!Z) {
      const zs = store.keys().filter((k) => /^latent\/usage\/\d+$/.test(k));
      if (zs.length) Z = zs.length;
    }
    const ctx = {
      Z,
      method: run.method,
      threshold: cfg.collapse?.threshold ?? 1,
      finalEpisodes: cfg.remap?.final_episodes,
    };
    if (s.expert_return !== undefined) {
      ctx.expert = s.expert_return;
      ctx.expertNote = cfg.expert === "noisy" ? `noisy expert, ${cfg.remap?.final_episodes ?? "?"} episodes` : "";
      ctx.random = s.random_return;
    } else if (page.shippedExpert !== undefined) {
      ctx.expert = page.shippedExpert;
      ctx.expertNote = "shipped PPO, deterministic";
    }
    return ctx;
  };
  const setCtx = () => {
    const ctx = chartCtx();
    for (const c of charts) c.ctx = { ...c.ctx, ...ctx };
  };
  // Draws every chart from the store, which already holds every queued point: drop the queue.
  const renderAll = () => {
    pending = {};
    setCtx();
    for (const c of charts) c.render();
  };

  api
    .experts()
    .then((list) => {
      const e = list.find((x) => x.env_id === run.env);
      if (e?.deterministic_return) {
        page.shippedExpert = e.deterministic_return.mean;
        if (ready) renderAll();
      }
    })
    .catch(() => {});

  // Smoothing is kept in the URL (?smooth=0.6, shareable) and in this browser across reloads.
  const setSmoothing = (a, save) => {
    smoothInput.value = String(a);
    smoothValue.textContent = a ? a.toFixed(2) : "off";
    for (const c of charts) if (!c.spec.stack) c.smoothing = a;
    if (!save) return;
    saveSmoothing(a);
    history.replaceState(null, "", `#/runs/${id}${a ? `?smooth=${a}` : ""}`);
  };
  setSmoothing(initialSmoothing(query), false);
  smoothInput.addEventListener("input", () => {
    setSmoothing(Number(smoothInput.value), true);
    renderAll();
  });
  logInput.addEventListener("change", () => {
    for (const c of charts) if (c.spec.log !== false) c.logY = logInput.checked;
    renderAll();
  });
  resetZoom.addEventListener("click", () => {
    for (const c of charts) c.resetZoom();
  });
  usageSel.addEventListener("change", () => {
    page.charts.usage.setContext({ usageKind: usageSel.value });
  });

  // ------------------------------------------------------------------ live data

  let ready = false; // history loaded and charts drawn
  let filling = 0; // fetches in flight: live points wait so they never jump a gap
  const buffered = [];
  let pending = {};

  function queue(added) {
    for (const [key, pts] of Object.entries(added)) {
      const p = pending[key] || (pending[key] = { steps: [], values: [] });
      p.steps.push(...pts.steps);
      p.values.push(...pts.values);
      if (pts.fresh) p.fresh = true;
    }
    flush();
  }

  // Live points are drawn in batches: at most every 250 ms, and never more than ~20% of the
  // time (an interval of 4x what the last batch cost), so long series on slow machines and
  // many open charts stay responsive.
  let flushTimer = null;
  let flushCost = 0;
  const flush = () => {
    if (flushTimer || disposed) return;
    flushTimer = setTimeout(
      () => {
        flushTimer = null;
        const t0 = performance.now();
        flushNow();
        flushCost = performance.now() - t0;
      },
      Math.max(250, Math.min(4000, flushCost * 4)),
    );
  };
  flush.cancel = () => {
    clearTimeout(flushTimer);
    flushTimer = null;
  };

  function flushNow() {
    if (!ready || disposed) return;
    const added = pending;
    pending = {};
    const n = Object.values(added).reduce((a, p) => a + p.steps.length, 0);
    if (!Object.keys(added).length) return;
    const zBefore = charts[0].ctx.Z; // |Z| known only from the usage keys: rescale when it appears
    setCtx();
    if (charts[0].ctx.Z !== zBefore) {
      renderAll();
      renderHead();
    } else {
      for (const c of charts) c.extend(added);
    }
    page.live.push({ t: Date.now(), status: run.status, points: n, keys: Object.keys(added).length });
    if (page.live.length > 500) page.live.splice(0, page.live.length - 500);
    const over = store.overCap();
    if (over.length) {
      filling += 1;
      store
        .reload(over, abort.signal)
        .then(renderAll)
        .catch((err) => console.warn(err))
        .finally(() => {
          filling -= 1;
          drain();
        });
    }
    updateVerdict();
  }

  function drain() {
    if (filling) return;
    while (buffered.length) queue(store.append(buffered.shift()));
  }

  async function guarded(fn) {
    filling += 1;
    try {
      return await fn();
    } finally {
      filling -= 1;
      drain();
    }
  }

  function onMetrics(d) {
    if (filling) {
      buffered.push(d.series);
      return;
    }
    queue(store.append(d.series));
  }

  async function onHello(d) {
    applyRun(d.job);
    try {
      if (!store.loaded) {
        // About one point per pixel of a chart: a finished paper run reads ~10x less JSON.
        store.maxPoints = pointsFor(charts[0]?.el.clientWidth);
        await guarded(() => store.load(abort.signal));
        ready = true;
        renderAll();
        updateVerdict();
      } else {
        const added = await guarded(() => store.fillGaps(d.series, abort.signal));
        queue(added);
      }
    } catch (err) {
      if (err.name !== "AbortError") notifyError(err, `Reading the metrics of run #${id}`);
    }
  }

  const stream = new LiveStream(
    `/api/runs/${id}/stream`,
    {
      hello: onHello,
      metrics: onMetrics,
      progress: (d) => {
        run = { ...run, progress: { phase: d.phase, step: d.step, total: d.total, fraction: d.fraction } };
        renderProgress();
      },
      event: (d) => addEvent(d, true),
      status: (d) => applyRun(d),
      resync: () =>
        guarded(() => store.fillGaps(null, abort.signal))
          .then(queue)
          .catch((err) => notifyError(err, "Resync")),
      end: () => finish(),
    },
    (state, info) => {
      connEl.dataset.conn = state;
      connEl.textContent = connText(state, info);
      connEl.title = state === "live" ? "New points arrive over Server-Sent Events" : "";
    },
  );
  page.stream = stream;
  stream.start();

  // ------------------------------------------------------------------ header, progress

  function applyRun(next) {
    if (!next || next.id !== id) return;
    const prevStatus = run.status;
    run = next;
    page.run = run;
    renderHead();
    renderProgress();
    renderSummary();
    renderConfig();
    updateVerdict();
    renderAlert();
    if (ready && (prevStatus !== run.status || run.summary)) renderAll();
    if (TERMINAL.has(run.status) && !TERMINAL.has(prevStatus)) finish();
  }

  function renderHead() {
    titleEl.textContent = run.name ? `${run.name}` : `Run #${id}`;
    document.title = `${run.name || `Run #${id}`} · ${STATUS_TEXT[run.status] || run.status} · ILPO Studio`;
    replace(
      badgeSlot,
      statusBadge(run.status),
      run.cancel_requested && ACTIVE.has(run.status) ? h("span.tag", "cancel requested") : null,
    );
    renderMeta(metaEl, run, chartCtx().Z);
    const buttons = [];
    if (ACTIVE.has(run.status)) {
      buttons.push(
        h(
          "button.btn.btn-ghost",
          { type: "button", "data-action": "cancel", disabled: run.cancel_requested, onclick: cancel },
          run.cancel_requested ? "Cancelling…" : "Cancel run",
        ),
      );
      const ask = notifyPermissionButton(renderHead);
      if (ask) buttons.push(ask);
    }
    if (!run.external)
      buttons.push(
        h(
          "a.btn.btn-ghost",
          { href: `#/new?from=${id}`, title: "Open the New-run form with this run's config" },
          "New run from this",
        ),
      );
    buttons.push(
      h(
        "a.btn.btn-ghost",
        {
          href: `#/runs?select=${id}${run.env ? `&env=${encodeURIComponent(run.env)}` : ""}`,
          "data-action": "compare",
          title: "Pick the runs to compare this one with (this run is selected)",
        },
        "Compare with…",
      ),
    );
    if (TERMINAL.has(run.status))
      buttons.push(
        h("button.btn.btn-ghost.btn-danger", { type: "button", "data-action": "delete", onclick: remove }, "Delete"),
      );
    replace(actionsEl, buttons);
  }

  function renderProgress() {
    renderStepper(stepper, run);
    setProgress(overallBar, run.status === "queued" ? 0 : overallFraction(run));
    overallBar.className = `progress progress-large progress-${run.status}${overallBar.classList.contains("indeterminate") ? " indeterminate" : ""}`;
    let text = progressLabel(run);
    if (run.status === "running" && run.started_at) text += ` · running for ${fmtElapsed(run)}`;
    else if (TERMINAL.has(run.status) && run.finished_at && run.started_at)
      text = `${STATUS_TEXT[run.status]} after ${fmtElapsed(run)}`;
    progressText.textContent = text;
  }

  function updateVerdict() {
    const u = store.get("latent/unique_latents");
    const f = store.get("latent/collapsed");
    const lastFlip = events.filter((e) => e.kind === "collapse" || e.kind === "recovered").pop();
    renderVerdict(
      verdictEl,
      runVerdict(run, {
        lastUnique: u?.values.length ? u.values[u.values.length - 1] : null,
        flagged: (f?.values.length ? f.values[f.values.length - 1] === 1 : false) || lastFlip?.kind === "collapse",
      }),
    );
  }

  // ------------------------------------------------------------------ details

  function renderSummary() {
    renderError(errorEl, run);
    renderSummaryCard(summaryEl, run);
  }

  function renderConfig() {
    renderConfigCard(configEl, run, defaults);
  }

  function addEvent(ev, live = false) {
    if (events.some((e) => e.time === ev.time && e.message === ev.message)) return;
    events.push(ev);
    events.sort((a, b) => a.time - b.time);
    renderEvents();
    // One toast per run, replaced by the next flip and gone after a while: the verdict card
    // above the charts keeps the state.
    if (live && (ev.kind === "collapse" || ev.kind === "recovered"))
      notify(`Run #${id}: ${ev.message}`, ev.kind === "collapse" ? "error" : "ok", {
        key: `collapse-${id}`,
        timeout: 8000,
      });
    if (ev.kind === "collapse" || ev.kind === "recovered") {
      const last = events.filter((e) => e.kind === "collapse" || e.kind === "recovered").pop();
      collapseEvent = last?.kind === "collapse" ? last : null;
      if (live && ev.kind === "collapse")
        browserNotify(`ILPO Studio: run #${id} collapsed`, ev.message, `collapse-${id}`);
      updateVerdict();
      renderAlert();
    }
  }

  function renderAlert() {
    const verdict = run.summary?.collapse;
    const alert = collapseEvent || (verdict?.state === "collapsed" ? { message: verdict.verdict } : null);
    if (alert && kChoice === null && run.config?.method === "ilpo") {
      kChoice = { k: "auto", source: "" };
      modePriorK(run).then((k) => {
        kChoice = k;
        renderAlert();
      });
    }
    renderCollapseAlert(alertEl, run, alert, { onStop: cancel, k: kChoice });
  }

  function renderEvents() {
    renderEventsCard(eventsEl, events);
  }

  // log: the tail once, then follow with offsets while the run is active
  let logOffset = null;
  let logText = "";
  async function readLog() {
    try {
      const resp = await api.logs(id, logOffset === null ? { limit: 32768 } : { offset: logOffset, limit: 65536 });
      if (logOffset === null) for (const e of resp.events || []) addEvent(e);
      logText = (logText + resp.text).split("\n").slice(-400).join("\n");
      logOffset = resp.next_offset;
      logEl.textContent = logText || run.log_tail || "(no output yet)";
      logEl.scrollTop = logEl.scrollHeight;
      const size = view.querySelector(".log-size");
      if (size) size.textContent = resp.size ? fmtBytes(resp.size) : ""; // gone if the page was left
    } catch (err) {
      if (err.name !== "AbortError") notifyError(err, "Reading the log");
    }
  }
  readLog();
  const logTimer = setInterval(() => {
    if (ACTIVE.has(run.status)) readLog();
  }, 2000);

  async function renderDownloads() {
    let files = [];
    try {
      files = await api.artifacts(id);
    } catch (err) {
      notifyError(err, "Listing the run's files");
    }
    renderDownloadsCard(downloadsEl, id, files, ACTIVE.has(run.status));
  }
  renderDownloads();

  let finished = false;
  async function finish() {
    if (finished || disposed) return;
    finished = true;
    try {
      const fresh = await api.run(id);
      if (fresh.status !== run.status || fresh.summary !== run.summary) applyRun(fresh);
    } catch (err) {
      notifyError(err, "Reading the finished run");
    }
    readLog();
    renderDownloads();
  }

  async function cancel() {
    if (!confirmAction(`Cancel run #${id}? Its training stops; what it logged stays.`)) return;
    try {
      applyRun(await api.cancelRun(id));
      notify(`Run #${id}: cancel requested`, "ok");
    } catch (err) {
      notifyError(err, "Cancel");
    }
  }

  async function remove() {
    if (!confirmAction(`Delete run #${id}, its metrics, logs and files?`)) return;
    try {
      await api.deleteRun(id);
      notify(`Run #${id} deleted`, "ok");
      location.hash = "#/runs";
    } catch (err) {
      notifyError(err, "Delete");
    }
  }

  renderHead();
  renderProgress();
  renderSummary();
  renderConfig();
  updateVerdict();
  renderEvents();
  const tickTimer = setInterval(() => {
    if (run.status === "running") renderProgress();
    const ago = metaEl.querySelector(".created-ago");
    if (ago) ago.textContent = `created ${fmtAgo(run.created_at)}`;
  }, 1000);

  return () => {
    disposed = true;
    abort.abort();
    stream.stop();
    flush.cancel();
    clearInterval(logTimer);
    clearInterval(tickTimer);
    for (const c of charts) c.destroy();
    document.title = "ILPO Studio";
  };
}

const SMOOTH_KEY = "ilpoStudioSmoothing";

function initialSmoothing(query) {
  const fromUrl = Number(query.smooth);
  if (query.smooth !== undefined && Number.isFinite(fromUrl)) return Math.max(0, Math.min(0.99, fromUrl));
  try {
    const stored = Number(localStorage.getItem(SMOOTH_KEY));
    return Number.isFinite(stored) ? Math.max(0, Math.min(0.99, stored)) : 0;
  } catch {
    return 0;
  }
}

function saveSmoothing(a) {
  try {
    localStorage.setItem(SMOOTH_KEY, String(a));
  } catch {
    /* private mode: the URL keeps it */
  }
}
