// @ts-check
// The cost estimate under the New-run and Sweep forms (POST /api/estimate, docs/api.md): the
// server's sentence and its phases, re-read DEBOUNCE_MS after the last edit (a newer request
// aborts the one in flight). Its own small fetch: a missing token never prompts here (the
// form asks when it starts something).
import { ApiError, getToken } from "./api.js";
import { h, replace } from "./dom.js";
import { DEBOUNCE_MS, headline, phaseRows, sameRequest, unavailableText } from "./estimate-data.js";

/** @typedef {import("../types/api").CostEstimate} CostEstimate */

/**
 * POST /api/estimate; resolves with the CostEstimate, throws an ApiError.
 * @param {unknown} body  the EstimateRequest
 * @param {AbortSignal} [signal]
 * @returns {Promise<CostEstimate>}
 */
export async function fetchEstimate(body, signal) {
  /** @type {Record<string, string>} */
  const headers = { "Content-Type": "application/json" };
  const token = getToken();
  if (token) headers.Authorization = `Bearer ${token}`;
  let resp;
  try {
    resp = await fetch("/api/estimate", { method: "POST", headers, body: JSON.stringify(body), signal });
  } catch (err) {
    // fetch rejects with a DOMException (aborted) or a TypeError (no answer)
    const e = /** @type {Error} */ (err);
    if (e.name === "AbortError") throw err;
    throw new ApiError(0, e.message || "network error", "/api/estimate");
  }
  const data = await resp.json().catch(() => null);
  if (!resp.ok) throw new ApiError(resp.status, data?.detail, "/api/estimate");
  return data;
}

export class EstimateBox {
  /** @param {{id: string, fetch?: typeof fetchEstimate, delay?: number}} options */
  constructor({ id, fetch = fetchEstimate, delay = DEBOUNCE_MS }) {
    this.fetch = fetch;
    this.delay = delay;
    this.line = h("p.estimate-line", "Estimating the cost…");
    this.details = h("ul.estimate-phases.small.muted");
    this.el = h(
      "div.estimate",
      { id, "aria-live": "polite", "data-estimate": "pending" },
      this.line,
      h("details.estimate-more", h("summary.small", "per phase"), this.details),
    );
    /** @type {ReturnType<typeof setTimeout> | undefined} */
    this.timer = undefined;
    /** @type {AbortController | null} */
    this.controller = null;
    /** @type {unknown} */
    this.body = null; // the request of `estimate`
    /** @type {CostEstimate | null} */
    this.estimate = null;
    /** @type {ApiError | null} */
    this.error = null;
    /** @type {Promise<CostEstimate | null> | null} */
    this.pending = null;
  }

  /** Asks again for `makeBody()` (null: nothing to estimate) after the debounce delay.
   * @param {() => unknown} makeBody
   * @returns {Promise<CostEstimate | null>}
   */
  update(makeBody) {
    clearTimeout(this.timer);
    this.el.dataset.estimate = "pending";
    this.pending = new Promise((resolve) => {
      this.timer = setTimeout(() => resolve(this.read(makeBody())), this.delay);
    });
    return this.pending;
  }

  /** The estimate of `body` now: the one shown when it is of the same request, else read.
   * @param {unknown} body
   */
  async settle(body) {
    clearTimeout(this.timer);
    if (this.estimate && sameRequest(this.body, body)) return this.estimate;
    return this.read(body);
  }

  /**
   * @param {unknown} body  null: nothing to estimate
   * @returns {Promise<CostEstimate | null>}
   */
  async read(body) {
    this.controller?.abort();
    if (body === null) return this.show(null, null, null);
    const controller = new AbortController();
    this.controller = controller;
    try {
      const estimate = await this.fetch(body, controller.signal);
      return this.show(body, estimate, null);
    } catch (err) {
      if (/** @type {Error} */ (err).name === "AbortError") return null;
      return this.show(body, null, /** @type {ApiError} */ (err));
    } finally {
      if (this.controller === controller) this.controller = null;
    }
  }

  /**
   * @param {unknown} body
   * @param {CostEstimate | null} estimate
   * @param {ApiError | null} error
   */
  show(body, estimate, error) {
    this.body = body;
    this.estimate = estimate;
    this.error = error;
    this.el.dataset.estimate = estimate ? "ready" : error ? "error" : "none";
    if (estimate) {
      this.el.dataset.workerHours = String(estimate.worker_hours);
      this.el.dataset.basedOn = String(estimate.based_on);
      this.el.classList.toggle("estimate-large", !!estimate.confirm);
      this.line.textContent = `Estimate: ${headline(estimate)}`;
      replace(
        this.details,
        phaseRows(estimate).map((r) =>
          h("li", { "data-phase": r.phase }, `${r.label} ${r.text}`, r.basis ? ` (${r.basis})` : ""),
        ),
      );
    } else {
      this.el.classList.remove("estimate-large");
      this.line.textContent = unavailableText(error);
      replace(this.details);
    }
    const more = this.el.querySelector("details");
    if (more) more.hidden = !estimate;
    return estimate;
  }

  dispose() {
    clearTimeout(this.timer);
    this.controller?.abort();
  }
}
