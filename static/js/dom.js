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

// ----------------------------------------------------------------------------- formatting

export function fmtNum(value, digits = 3) {
  if (value === null || value === undefined || Number.isNaN(value)) return "–";
  if (typeof value !== "number") return String(value);
  if (Number.isInteger(value) && Math.abs(value) < 1e6) return value.toLocaleString("en-US");
  const abs = Math.abs(value);
  if (abs !== 0 && (abs < 1e-3 || abs >= 1e6)) return value.toExponential(2);
  return Number(value.toPrecision(digits + 1)).toLocaleString("en-US", { maximumFractionDigits: 4 });
}

export function fmtReturn(value) {
  if (value === null || value === undefined) return "–";
  return value.toLocaleString("en-US", { maximumFractionDigits: 1, minimumFractionDigits: 1 });
}

export function fmtBytes(n) {
  if (n === null || n === undefined) return "–";
  const units = ["B", "KiB", "MiB", "GiB"];
  let i = 0;
  while (n >= 1024 && i < units.length - 1) {
    n /= 1024;
    i += 1;
  }
  return `${n.toFixed(i ? 1 : 0)} ${units[i]}`;
}

export function fmtDuration(seconds) {
  if (seconds === null || seconds === undefined || seconds < 0) return "–";
  if (seconds < 60) return `${seconds.toFixed(seconds < 10 ? 1 : 0)} s`;
  const m = Math.floor(seconds / 60),
    s = Math.round(seconds % 60);
  if (m < 60) return `${m} min ${s} s`;
  return `${Math.floor(m / 60)} h ${m % 60} min`;
}

export function fmtAgo(t) {
  if (!t) return "–";
  const s = Date.now() / 1000 - t;
  if (s < 5) return "just now";
  if (s < 60) return `${Math.round(s)} s ago`;
  if (s < 3600) return `${Math.round(s / 60)} min ago`;
  if (s < 86400) return `${Math.round(s / 3600)} h ago`;
  return new Date(t * 1000).toLocaleDateString();
}

export function fmtTime(t) {
  return t ? new Date(t * 1000).toLocaleString() : "–";
}

export const METHOD_LABEL = { ilpo: "ILPO", "ilpo-mp": "ILPO-MP", guided: "Guided ILPO-MP" };
export const PHASES = ["dataset", "clustering", "pretrain", "latent", "remap", "eval"];
export const PHASE_LABEL = {
  dataset: "dataset",
  clustering: "clustering",
  pretrain: "pre-training",
  latent: "latent learning",
  remap: "remapping",
  eval: "evaluation",
  analysis: "analysis",
};
export const TERMINAL = new Set(["succeeded", "failed", "cancelled", "crashed"]);
export const ACTIVE = new Set(["queued", "running"]);

export function methodLabel(m) {
  return METHOD_LABEL[m] || m || "–";
}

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

export function jobProgressText(job) {
  const p = job.progress || {};
  if (job.status === "queued") return "queued";
  if (job.status === "succeeded") {
    return job.finished_at && job.started_at ? `done in ${fmtDuration(job.finished_at - job.started_at)}` : "done";
  }
  if (job.status !== "running") return p.phase ? `${job.status} in ${PHASE_LABEL[p.phase] || p.phase}` : job.status;
  if (!p.phase) return job.status === "running" ? "starting" : "";
  const name = PHASE_LABEL[p.phase] || p.phase;
  if (p.total) return `${name} ${fmtNum(p.step ?? 0)}/${fmtNum(p.total)}`;
  return name;
}

/** Overall fraction of a run across its phases (approximate: equal weight per phase). */
export function overallFraction(job) {
  if (job.status === "succeeded") return 1;
  const p = job.progress || {};
  if (!p.phase) return job.status === "running" ? 0 : null;
  const cfg = job.config || {};
  const phases = PHASES.filter((ph) => (cfg.method === "ilpo" ? ph !== "clustering" && ph !== "pretrain" : true));
  const i = phases.indexOf(p.phase);
  if (i < 0) return p.fraction ?? null;
  return (i + (p.fraction ?? 0)) / phases.length;
}

export function el(id) {
  return document.getElementById(id);
}

export function debounce(fn, ms) {
  let t = null;
  const wrapped = (...args) => {
    clearTimeout(t);
    t = setTimeout(() => fn(...args), ms);
  };
  wrapped.cancel = () => clearTimeout(t);
  return wrapped;
}

/** Calls fn at most every `ms` (trailing call guaranteed). Works in background tabs. */
export function throttle(fn, ms) {
  let timer = null,
    pending = false;
  const run = () => {
    timer = null;
    if (pending) {
      pending = false;
      fn();
      timer = setTimeout(run, ms);
    }
  };
  const wrapped = () => {
    pending = true;
    if (!timer) run();
  };
  wrapped.cancel = () => {
    clearTimeout(timer);
    timer = null;
    pending = false;
  };
  return wrapped;
}

export function parseQuery(qs) {
  const out = {};
  for (const [k, v] of new URLSearchParams(qs || "")) out[k] = v;
  return out;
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
