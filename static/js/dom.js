// @ts-check
// Small DOM and formatting helpers. Text always goes through textContent (run names, log lines
// and server messages are user data): no innerHTML with anything that came from the server.

/** A child of `h` (globals.d.ts): an element, a text, nothing (null, undefined, false) or a list of them. @typedef {DomChild} Child */
/** Attributes of `h`: `class`, `dataset`, `style` (an object), `on<event>` handlers, the rest as attributes (true: present, false/null: absent). @typedef {Record<string, unknown>} Attrs */

/**
 * h("div.card#id", {attrs}, ...children): create an element (`h("select")` is typed an
 * HTMLSelectElement, from the tag before its classes).
 * @template {string} T
 * @param {T} tag
 * @param {Attrs | Child} [attrs]
 * @param {...Child} children
 * @returns {TagElement<T>}
 */
export function h(tag, attrs, ...children) {
  const [name, ...rest] = tag.split(/(?=[.#])/);
  const el = /** @type {TagElement<T>} */ (document.createElement(name || "div"));
  for (const part of rest) {
    if (part[0] === ".") el.classList.add(part.slice(1));
    else if (part[0] === "#") el.id = part.slice(1);
  }
  if (
    attrs !== undefined &&
    attrs !== null &&
    attrs !== false &&
    (typeof attrs !== "object" || attrs instanceof Node || Array.isArray(attrs))
  ) {
    children.unshift(/** @type {Child} */ (attrs));
    attrs = null;
  }
  for (const [key, value] of Object.entries(/** @type {Attrs | null | undefined | false} */ (attrs) || {})) {
    if (value === undefined || value === null || value === false) continue;
    if (key === "class") el.className += (el.className ? " " : "") + value;
    else if (key === "dataset") Object.assign(el.dataset, value);
    else if (key === "style" && typeof value === "object") Object.assign(el.style, value);
    else if (key.startsWith("on") && typeof value === "function")
      el.addEventListener(key.slice(2), /** @type {EventListener} */ (value));
    else if (value === true) el.setAttribute(key, "");
    else el.setAttribute(key, String(value));
  }
  append(el, children);
  return el;
}

/**
 * @template {Element} E
 * @param {E} el
 * @param {Child[]} children
 * @returns {E}
 */
export function append(el, children) {
  for (const child of /** @type {unknown[]} */ (children).flat(Infinity)) {
    if (child === null || child === undefined || child === false) continue;
    el.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return el;
}

/**
 * @template {Node} E
 * @param {E} el
 * @returns {E}
 */
export function clear(el) {
  while (el.firstChild) el.removeChild(el.firstChild);
  return el;
}

/**
 * The element's children replaced by `children`.
 * @template {Element} E
 * @param {E} el
 * @param {...Child} children
 * @returns {E}
 */
export function replace(el, ...children) {
  clear(el);
  return append(el, children);
}

// Formatting and job-state helpers live in format.js (pure, unit-tested); re-exported here.
export * from "./format.js";

import { STATUS_TEXT, STATUS_TITLE } from "./format.js";

// ----------------------------------------------------------------------------- widgets

/**
 * @param {string | null | undefined} status
 * @param {Child} [extra]
 */
export function badge(status, extra) {
  return h(
    `span.badge.badge-${status || "unknown"}`,
    { "data-status": status || "" },
    status || "unknown",
    extra || null,
  );
}

/**
 * A progress bar; fraction null means indeterminate.
 * @param {number | null | undefined} fraction
 * @param {string} [label]
 */
export function progressBar(fraction, label) {
  const bar = h("div.progress", { role: "progressbar", "aria-valuemin": 0, "aria-valuemax": 100 });
  const fill = h("div.progress-fill");
  bar.append(fill);
  if (label) bar.append(h("span.progress-label", label));
  setProgress(bar, fraction);
  return bar;
}

/**
 * @param {HTMLElement} bar  a progressBar
 * @param {number | null | undefined} fraction  null: indeterminate
 */
export function setProgress(bar, fraction) {
  const fill = /** @type {HTMLElement} */ (bar.querySelector(".progress-fill"));
  if (fraction === null || fraction === undefined) {
    bar.classList.add("indeterminate");
    bar.removeAttribute("aria-valuenow");
    fill.style.width = "";
  } else {
    bar.classList.remove("indeterminate");
    const pct = Math.round(Math.max(0, Math.min(1, fraction)) * 100);
    bar.setAttribute("aria-valuenow", String(pct));
    fill.style.width = `${pct}%`;
  }
}

/** @param {string} id */
export function el(id) {
  return document.getElementById(id);
}

/**
 * @param {string} href
 * @param {Child} text
 * @param {Attrs} [attrs]
 */
export function link(href, text, attrs = {}) {
  return h("a", { href, ...attrs }, text);
}

/**
 * "Fig. 1b" link to the in-app guide section of that figure.
 * @param {string} fig
 * @param {string} [text]
 */
export function figLink(fig, text) {
  return h(
    "a.figlink",
    { href: `#/guide?fig=${encodeURIComponent(fig)}`, title: `What the paper's ${fig} shows` },
    text || fig,
  );
}

/**
 * A status badge that says what the status means ("finished", not "succeeded").
 * @param {string} status
 */
export function statusBadge(status) {
  const b = badge(status);
  b.textContent = STATUS_TEXT[status] || status;
  b.title = STATUS_TITLE[status] || "";
  return b;
}

/**
 * A coloured flag: {level: ok|warn|bad|none, text, title}.
 * @param {{ level: string, text: string, title?: string }} state
 */
export function flag(state) {
  return h(`span.flag.flag-${state.level}`, { title: state.title || "" }, state.text);
}
