// @ts-check
// The run page's chart controls: EMA smoothing, log scale, reset zoom, the usage chart's
// kind. Smoothing is kept in the URL (?smooth=0.6, shareable) and in this browser across
// reloads; the URL state's parse / serialize below are pure (unit-tested under node). The
// user's panels share the address (`?panels=`, run-panels-data.js).
import { panelsParam } from "./run-panels-data.js";

const SMOOTH_KEY = "ilpoStudioSmoothing";
const MAX_SMOOTHING = 0.99;

/** @param {number} a */
export function clampSmoothing(a) {
  return Math.max(0, Math.min(MAX_SMOOTHING, a));
}

/** The smoothing to start with: the URL's `smooth` when it is a number, else the stored one, else off.
 * @param {string | undefined} fromUrl
 * @param {string | null | undefined} stored
 */
export function parseSmoothing(fromUrl, stored) {
  const u = Number(fromUrl);
  if (fromUrl !== undefined && Number.isFinite(u)) return clampSmoothing(u);
  const s = Number(stored);
  return Number.isFinite(s) ? clampSmoothing(s) : 0;
}

/** The run page's address with this smoothing (none when off) and the user's panels (each a
 *  list of metric keys; run-panels-data.js writes and reads them).
 * @param {number | string} id
 * @param {number} smoothing
 * @param {string[][]} [panels]
 */
export function runHash(id, smoothing, panels = []) {
  const q = [];
  if (smoothing) q.push(`smooth=${smoothing}`);
  if (panels.length) q.push(`panels=${panelsParam(panels)}`);
  return `#/runs/${id}${q.length ? `?${q.join("&")}` : ""}`;
}

/** @param {number} a */
export function smoothingLabel(a) {
  return a ? a.toFixed(2) : "off";
}

function storedSmoothing() {
  try {
    return localStorage.getItem(SMOOTH_KEY);
  } catch {
    return null; // storage blocked: the URL keeps it
  }
}

/** @param {number} a */
function saveSmoothing(a) {
  try {
    localStorage.setItem(SMOOTH_KEY, String(a));
  } catch {
    /* private mode: the URL keeps it */
  }
}

/**
 * Wires the controls to the charts. `redraw()` draws every chart again from the store.
 * @param {{smoothInput: HTMLInputElement, smoothValue: HTMLElement, logInput: HTMLInputElement, resetZoom: HTMLElement, usageSel: HTMLSelectElement}} els
 *   from runSkeleton
 * @param {import("./charts.js").SeriesChart[]} charts
 * @param {{id: number, query: Record<string, string | undefined>, redraw: () => void, panels?: () => string[][]}} opts
 */
export function bindControls(els, charts, { id, query, redraw, panels = () => [] }) {
  const { smoothInput, smoothValue, logInput, resetZoom, usageSel } = els;
  let smoothing = 0;
  /** @param {number} a @param {boolean} save */
  const setSmoothing = (a, save) => {
    smoothing = a;
    smoothInput.value = String(a);
    smoothValue.textContent = smoothingLabel(a);
    for (const c of charts) if (!c.spec.stack) c.smoothing = a;
    if (!save) return;
    saveSmoothing(a);
    history.replaceState(null, "", runHash(id, a, panels()));
  };
  setSmoothing(parseSmoothing(query.smooth, storedSmoothing()), false);
  smoothInput.addEventListener("input", () => {
    setSmoothing(Number(smoothInput.value), true);
    redraw();
  });
  logInput.addEventListener("change", () => {
    for (const c of charts) if (c.spec.log !== false) c.logY = logInput.checked;
    redraw();
  });
  resetZoom.addEventListener("click", () => {
    for (const c of charts) c.resetZoom();
  });
  usageSel.addEventListener("change", () => {
    charts.find((c) => c.spec.id === "usage")?.setContext({ usageKind: usageSel.value });
  });
  return {
    /** Writes the page's address again (the user's panels changed). */
    writeUrl: () => history.replaceState(null, "", runHash(id, smoothing, panels())),
  };
}
