// @ts-check
// Toasts (server errors are shown, never swallowed) and a small modal dialog.
import { h } from "./dom.js";

/** @type {Map<string, { time: number, count: number, node: HTMLElement, counter: HTMLElement }>} message -> time, to fold repeats (a poller failing every 3 s) */
const recent = new Map();

/**
 * Shows a toast. Errors stay until dismissed.
 * @param {unknown} message
 * @param {"error" | "ok" | "info" | "warn"} [kind]
 * @param {{ timeout?: number, key?: string }} [opts]  ms before it goes (0: stays); one toast per key
 */
export function notify(message, kind = "info", { timeout, key } = {}) {
  const box = document.getElementById("toasts");
  if (!box) return null;
  const text = String(message);
  const now = Date.now();
  // One toast per key (a run's collapse flips): the newer message replaces the older one.
  if (key)
    for (const old of box.querySelectorAll(".toast"))
      if (old instanceof HTMLElement && old.dataset.key === key) old.remove();
  const seen = recent.get(text);
  if (seen && now - seen.time < 15000 && seen.node.isConnected) {
    seen.count += 1;
    seen.time = now;
    seen.counter.textContent = ` (×${seen.count})`;
    return seen.node;
  }
  const counter = h("span.toast-count");
  const close = h("button.toast-close", { type: "button", "aria-label": "Dismiss" }, "×");
  const node = h(
    `div.toast.toast-${kind}`,
    { role: kind === "error" ? "alert" : "status" },
    h("span.toast-text", text),
    counter,
    close,
  );
  if (key) node.dataset.key = key;
  close.addEventListener("click", () => node.remove());
  box.append(node);
  recent.set(text, { time: now, count: 1, node, counter });
  const ms = timeout ?? (kind === "error" ? 0 : 4000);
  if (ms) setTimeout(() => node.remove(), ms);
  while (box.children.length > 5) box.children[0].remove();
  return node;
}

/**
 * Removes the toasts whose text contains `text` (e.g. "unreachable" once the server is back).
 * @param {string} text
 */
export function dismissMatching(text) {
  for (const node of document.querySelectorAll("#toasts .toast")) {
    if (node.textContent?.includes(text)) node.remove();
  }
}

/**
 * An error as a toast (and in the console), with what was being done.
 * @param {unknown} err
 * @param {string} [context]
 */
export function notifyError(err, context) {
  const msg = err instanceof Error && err.message ? err.message : String(err);
  console.warn(context ? `${context}: ${msg}` : msg, err);
  return notify(context ? `${context}: ${msg}` : msg, "error");
}

/**
 * A modal with a text input; resolves with the value or null when cancelled.
 * @param {{ title: string, text?: string, label?: string, type?: string, value?: string, submit?: string }} opts
 * @returns {Promise<string | null>}
 */
export function promptModal({ title, text, label, type = "text", value = "", submit = "OK" }) {
  return new Promise((resolve) => {
    const input = h("input.input", { type, value, autocomplete: "off", "aria-label": label || title });
    const form = h(
      "form.modal",
      { role: "dialog", "aria-modal": "true", "aria-label": title },
      h("h2", title),
      text ? h("p.muted", text) : null,
      h("label.field", h("span.field-label", label || ""), input),
      h(
        "div.modal-actions",
        h("button.btn.btn-ghost", { type: "button", "data-action": "cancel" }, "Cancel"),
        h("button.btn.btn-primary", { type: "submit" }, submit),
      ),
    );
    const backdrop = h("div.backdrop", form);
    /** @param {string | null} v */
    const done = (v) => {
      backdrop.remove();
      resolve(v);
    };
    form.addEventListener("submit", (e) => {
      e.preventDefault();
      done(input.value);
    });
    form.querySelector("[data-action=cancel]")?.addEventListener("click", () => done(null));
    backdrop.addEventListener("keydown", (e) => {
      if (e.key === "Escape") done(null);
    });
    document.body.append(backdrop);
    input.focus();
  });
}

/** @param {string} message */
export function confirmAction(message) {
  return window.confirm(message);
}

/**
 * Name and tags of a run; resolves with {name, tags} or null when cancelled.
 * @param {{ name?: string, tags?: string[] }} [current]
 * @returns {Promise<{ name: string, tags: string[] } | null>}
 */
export function labelModal({ name = "", tags = [] } = {}) {
  return new Promise((resolve) => {
    const nameInput = h("input.input", {
      type: "text",
      value: name,
      maxlength: 200,
      autocomplete: "off",
      name: "run-name",
    });
    const tagsInput = h("input.input", {
      type: "text",
      value: tags.join(", "),
      autocomplete: "off",
      name: "run-tags",
      placeholder: "e.g. paper, det",
    });
    const form = h(
      "form.modal",
      { role: "dialog", "aria-modal": "true", "aria-label": "Name and tags" },
      h("h2", "Name and tags"),
      h("label.field", h("span.field-label", "Name"), nameInput),
      h("label.field", h("span.field-label", "Tags (comma-separated)"), tagsInput),
      h(
        "div.modal-actions",
        h("button.btn.btn-ghost", { type: "button", "data-action": "cancel" }, "Cancel"),
        h("button.btn.btn-primary", { type: "submit" }, "Save"),
      ),
    );
    const backdrop = h("div.backdrop", form);
    /** @param {{ name: string, tags: string[] } | null} v */
    const done = (v) => {
      backdrop.remove();
      resolve(v);
    };
    form.addEventListener("submit", (e) => {
      e.preventDefault();
      const list = tagsInput.value
        .split(",")
        .map((t) => t.trim())
        .filter(Boolean);
      done({ name: nameInput.value.trim(), tags: list });
    });
    form.querySelector("[data-action=cancel]")?.addEventListener("click", () => done(null));
    backdrop.addEventListener("keydown", (e) => {
      if (e.key === "Escape") done(null);
    });
    document.body.append(backdrop);
    nameInput.focus();
  });
}
