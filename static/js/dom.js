// Small DOM and formatting helpers. Text always goes through textContent (run names, log lines
// and server messages are user data): no innerHTML with anything that came from the server.

/** h("div.card#id", {attrs}, ...children): create an element. */
export function h(tag, attrs, ...children) {
  const [name, ...rest] = tag.split(/(?=[.#])/);
  const el = document.createElement(name || "div");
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
    children.unshift(attrs);
    attrs = null;
  }
  for (const [key, value] of Object.entries(attrs || {})) {
    if (value === undefined || value === null || value === false) continue;
    if (key === "class") el.className += (el.className ? " " : "") + value;
    else if (key === "dataset") Object.assign(el.dataset, value);
    else if (key === "style" && typeof value === "object") Object.assign(el.style, value);
    else if (key.startsWith("on") && typeof value === "function") el.addEventListener(key.slice(2), value);
    else if (value === true) el.setAttribute(key, "");
    else el.setAttribute(key, String(value));
  }
  append(el, children);
  return el;
}

export function append(el, children) {
  for (const child of children.flat(Infinity)) {
    if (child === null || child === undefined || child === false) continue;
    el.append(child instanceof Node ? child : document.createTextNode(String(child)));
  }
  return el;
}

export function clear(el) {
  while (el.firstChild) el.removeChild(el.firstChild);
  return el;
}

export function replace(el, ...children) {
  clear(el);
  return append(el, children);
}

// Formatting and job-state helpers live in format.js (pure, unit-tested); re-exported here.
export * from "./format.js";

import { STATUS_TEXT, STATUS_TITLE } from "./format.js";

// ----------------------------------------------------------------------------- widgets

export function badge(status, extra) {
  return h(
    `span.badge.badge-${status || "unknown"}`,
    { "data-status": status || "" },
    status || "unknown",
    extra || null,
  );
}

/** A progress bar; fraction null means indeterminate. */
export function progressBar(fraction, label) {
  const bar = h("div.progress", { role: "progressbar", "aria-valuemin": 0, "aria-valuemax": 100 });
  const fill = h("div.progress-fill");
  bar.append(fill);
  if (label) bar.append(h("span.progress-label", label));
  setProgress(bar, fraction);
  return bar;
}

export function setProgress(bar, fraction) {
  const fill = bar.querySelector(".progress-fill");
  if (fraction === null || fraction === undefined) {
    bar.classList.add("indeterminate");
    bar.removeAttribute("aria-valuenow");
    fill.style.width = "";
  } else {
    bar.classList.remove("indeterminate");
    const pct = Math.round(Math.max(0, Math.min(1, fraction)) * 100);
    bar.setAttribute("aria-valuenow", pct);
    fill.style.width = `${pct}%`;
  }
}

export function el(id) {
  return document.getElementById(id);
}

export function link(href, text, attrs = {}) {
  return h("a", { href, ...attrs }, text);
}

/** "Fig. 1b" link to the in-app guide section of that figure. */
export function figLink(fig, text) {
  return h(
    "a.figlink",
    { href: `#/guide?fig=${encodeURIComponent(fig)}`, title: `What the paper's ${fig} shows` },
    text || fig,
  );
}

/** A status badge that says what the status means ("finished", not "succeeded"). */
export function statusBadge(status) {
  const b = badge(status);
  b.textContent = STATUS_TEXT[status] || status;
  b.title = STATUS_TITLE[status] || "";
  return b;
}

/** A coloured flag: {level: ok|warn|bad|none, text, title}. */
export function flag(state) {
  return h(`span.flag.flag-${state.level}`, { title: state.title || "" }, state.text);
}
