// @ts-check
// The New-run form's fields: labelled controls with the paper's default beside them, their
// values, the "changed" highlight and the errors shown next to them (a 422's `loc`).
import { h } from "./dom.js";
import { fieldLabel } from "./labels.js";
import { fieldForLoc, fmtDefault, parseValue, plain, resolveRef } from "./newrun-data.js";

/** A field's control: an input, a select, or a group's element (with the field's get / set).
 *  @typedef {HTMLElement & { value?: string, checked?: boolean }} FieldControl */
/**
 * One field of the form.
 * @typedef {object} Field
 * @property {FieldControl} input
 * @property {import("./newrun-data.js").FieldKind} kind
 * @property {unknown} [def]  the paper's default
 * @property {HTMLElement} wrap
 * @property {HTMLElement} err
 * @property {() => any} [get]
 * @property {(v: any) => void} [set]
 */
/** A 422 detail: its loc, its dotted path, its message. @typedef {import("./api.js").FieldError} FieldError */

export class FieldSet {
  /** @param {Record<string, any>} defs the schema's `$defs` */
  constructor(defs = {}) {
    this.defs = defs;
    /** @type {Map<string, Field>} path -> {input, kind, def, wrap, err, get?, set?} */
    this.fields = new Map();
  }

  /** @param {string} path */
  has(path) {
    return this.fields.has(path);
  }

  /** @param {string} path */
  get(path) {
    return this.fields.get(path);
  }

  /** A label (with the default), the control, a hint, help and the error line.
   * @param {string} path
   * @param {string} labelText
   * @param {HTMLElement} input
   * @param {{ help?: string | null, def?: unknown, hint?: DomChild }} [opts]
   */
  wrap(path, labelText, input, { help, def, hint } = {}) {
    const err = h("div.field-error", { id: `err-${path}`, "data-error-for": path, "aria-live": "polite" });
    input.id = input.id || `f-${path}`;
    input.setAttribute("aria-describedby", `err-${path}`);
    const wrap = h(
      "div.field",
      { "data-field": path },
      h(
        "label.field-label",
        { for: input.id },
        labelText,
        def !== undefined
          ? h("span.field-default", { title: "The paper's default" }, `default ${fmtDefault(def)}`)
          : null,
      ),
      input,
      hint || null,
      help ? h("div.field-help", help) : null,
      err,
    );
    return { wrap, err };
  }

  /** Records a field; editing it clears its error and updates its highlight.
   * @param {string} path
   * @param {Field} entry
   * @param {{ listen?: boolean }} [opts]
   */
  add(path, entry, { listen = true } = {}) {
    this.fields.set(path, entry);
    if (!listen) return entry;
    for (const type of ["input", "change"])
      entry.input.addEventListener(type, () => {
        this.clearError(path);
        this.markChanged(path);
      });
    return entry;
  }

  /** A control from a schema property: select (enum), number, checkbox or text.
   * @param {string} path
   * @param {import("./api.js").JsonSchemaProperty} prop
   * @param {unknown} def
   */
  generic(path, prop, def) {
    prop = resolveRef(prop, this.defs) ?? prop;
    /** @type {HTMLInputElement | HTMLSelectElement} */
    let input;
    /** @type {import("./newrun-data.js").FieldKind} */
    let kind;
    if (prop.enum) {
      kind = "enum";
      input = h(
        "select.input",
        { name: path },
        prop.enum.map((v) => h("option", { value: v }, String(v))),
      );
      input.value = /** @type {string} */ (def ?? prop.enum[0]);
    } else if (prop.type === "integer" || prop.type === "number") {
      kind = prop.type === "integer" ? "int" : "float";
      input = h("input.input", {
        type: "number",
        name: path,
        inputmode: kind === "int" ? "numeric" : "decimal",
        step: kind === "int" ? "1" : "any",
        min: prop.minimum ?? prop.exclusiveMinimum,
        max: prop.maximum ?? prop.exclusiveMaximum,
        value: def ?? "",
      });
    } else if (prop.type === "boolean") {
      kind = "bool";
      input = h("input", { type: "checkbox", name: path, checked: !!def });
    } else {
      kind = "string";
      input = h("input.input", { type: "text", name: path, value: def ?? "" });
    }
    const { wrap, err } = this.wrap(path, fieldLabel(path, prop.title), input, {
      help: plain(/** @type {string | undefined} */ (prop.description)),
      def,
    });
    this.add(path, { input, kind, def, wrap, err });
    return wrap;
  }

  /** Radio buttons (cards: a title and a sentence each) with get/set.
   * @param {string} name
   * @param {string[]} options
   * @param {unknown} value  the checked one
   * @param {Record<string, [string, string]>} labels  title and sentence by option
   * @param {boolean} [cards]
   */
  radioGroup(name, options, value, labels, cards = false) {
    const el = h(`div.${cards ? "radio-cards" : "radio-row"}`, { role: "radiogroup", id: `f-${name}` });
    for (const opt of options) {
      const [label, text] = labels[opt] || [opt, ""];
      const input = h("input", { type: "radio", name, value: opt, checked: opt === value });
      el.append(
        h(
          `label.${cards ? "radio-card" : "radio"}`,
          { "data-value": opt },
          input,
          h("span.radio-body", h("strong", label), text ? h("span.radio-text", text) : null),
        ),
      );
    }
    return {
      el,
      get: () => /** @type {HTMLInputElement | null} */ (el.querySelector("input:checked"))?.value,
      /** @param {unknown} v */
      set: (v) => {
        const i = /** @type {HTMLInputElement | null} */ (el.querySelector(`input[value="${CSS.escape(String(v))}"]`));
        if (i) i.checked = true;
      },
    };
  }

  /**
   * A field's control value as it is (a checkbox: checked).
   * @param {string} path  a field's (callers ask for their own fields only)
   */
  raw(path) {
    const f = /** @type {Field} */ (this.fields.get(path));
    if (f.get) return f.get();
    if (f.kind === "bool") return f.input.checked;
    return f.input.value;
  }

  /** The value the request sends (see `parseValue`).
   * @param {string} path  a field's
   */
  value(path) {
    const f = /** @type {Field} */ (this.fields.get(path));
    return parseValue(f.kind, this.raw(path), f.def);
  }

  /** Budgets only: highlighted when they differ from the paper's default.
   * @param {string} path
   */
  markChanged(path) {
    const f = this.fields.get(path);
    if (!f || f.def === undefined || f.def === null || !f.wrap) return;
    if (!f.wrap.closest(".group, .subfields, .advanced")) return;
    const v = this.raw(path);
    f.wrap.classList.toggle("changed", v !== "" && String(v) !== String(f.def));
  }

  /** @param {string} path */
  clearError(path) {
    const f = this.fields.get(path);
    if (!f) return;
    f.err.textContent = "";
    f.wrap.classList.remove("has-error");
    f.input.removeAttribute("aria-invalid");
  }

  clearErrors() {
    for (const path of this.fields.keys()) this.clearError(path);
  }

  /**
   * Each error next to its field (the first scrolled to and focused); returns the messages
   * no field owns.
   * @param {FieldError[]} list
   * @returns {string[]}
   */
  showErrors(list) {
    /** @type {string[]} */
    const general = [];
    /** @type {Field | null} */
    let first = null;
    for (const e of list) {
      const path = fieldForLoc(e.loc, (p) => this.fields.has(p));
      if (!path) {
        general.push(e.path ? `${e.path}: ${e.msg}` : e.msg);
        continue;
      }
      const f = /** @type {Field} */ (this.fields.get(path)); // fieldForLoc found it
      f.err.textContent = f.err.textContent ? `${f.err.textContent}; ${e.msg}` : e.msg;
      f.wrap.classList.add("has-error");
      f.input.setAttribute("aria-invalid", "true");
      const details = f.wrap.closest("details");
      if (details) details.open = true;
      first = first || f;
    }
    if (first) {
      first.wrap.scrollIntoView({ block: "center", behavior: "smooth" });
      /** @type {HTMLElement} */
      const target = first.input.querySelector
        ? /** @type {HTMLElement | null} */ (first.input.querySelector("input,select")) || first.input
        : first.input;
      target.focus({ preventScroll: true });
    }
    return general;
  }
}
