// @ts-check
// The datasets page's forms: the analysis options (the few of AnalysisConfig that matter in
// the UI, from `GET /api/schema/analysis`), record-and-analyse from a shipped expert, and the
// upload of a .npz. Each submits through the page (`start`, `uploaded`).
import { api, ApiError } from "./api.js";
import { datasetLabel } from "./analysis-data.js";
import { h } from "./dom.js";
import { notify } from "./ui.js";

/** @typedef {import("./api.js").ModelSchema} ModelSchema */
/** @typedef {import("../types/api").EnvPublic} EnvPublic */
/** @typedef {import("../types/api").AnalysisCreate} AnalysisCreate */

/** @param {unknown} err */
const message = (err) => (err instanceof Error ? err.message : String(err));

/**
 * The analysis options as inputs, and what they hold (empty fields left out).
 * @param {ModelSchema | null} schemaResp
 */
export function analysisOptions(schemaResp) {
  /** @type {Record<string, HTMLInputElement | HTMLSelectElement>} */
  const opt = {};
  const fields = [];
  const defaults = schemaResp ? schemaResp.defaults : { k_min: 2, k_max: 20, max_samples: null };
  const props = schemaResp ? schemaResp.schema.properties : {};
  for (const key of ["k_min", "k_max", "max_samples", "clusterability_threshold"]) {
    if (schemaResp && !(key in props)) continue;
    const p = props[key] || {};
    const input = h("input.input.input-narrow", {
      type: "number",
      name: key,
      value: defaults[key] ?? "",
      placeholder: defaults[key] === null ? "all" : "",
      step: key === "clusterability_threshold" ? "any" : "1",
      min: p.minimum,
      max: p.maximum,
      id: `a-${key}`,
    });
    opt[key] = input;
    fields.push(
      h("label.field.field-inline", { title: p.description || "" }, h("span.field-label", p.title || key), input),
    );
  }
  // how k is chosen (AnalysisConfig.criterion): every criterion is reported either way
  const crit = props.criterion;
  if (crit?.enum) {
    const select = h(
      "select.input",
      { name: "criterion", id: "a-criterion" },
      crit.enum.map((v) => h("option", { value: v, selected: v === defaults.criterion }, String(v))),
    );
    opt.criterion = select;
    fields.push(
      h(
        "label.field.field-inline",
        { title: crit.description || "" },
        h("span.field-label", crit.title || "criterion"),
        select,
      ),
    );
  }
  /** @returns {Record<string, number | string>} */
  function values() {
    /** @type {Record<string, number | string>} */
    const out = {};
    for (const [k, input] of Object.entries(opt)) {
      if (input.value === "") continue;
      const n = Number(input.value);
      out[k] = Number.isFinite(n) ? n : input.value;
    }
    return out;
  }
  return { fields, values };
}

/**
 * Record from a shipped expert, then analyse.
 * @param {EnvPublic[]} envs
 * @param {(body: AnalysisCreate, errEl: HTMLElement) => Promise<void>} start
 * @param {() => Record<string, unknown>} options  the analysis options
 */
export function recordForm(envs, start, options) {
  const recEnv = h(
    "select.input",
    { name: "rec-env" },
    envs.filter((e) => e.expert_shipped).map((e) => h("option", { value: e.env_id }, e.env_id)),
  );
  const recExpert = h(
    "select.input",
    { name: "rec-expert" },
    h("option", { value: "deterministic" }, "deterministic"),
    h("option", { value: "noisy" }, "noisy (20% random)"),
  );
  const recSize = h("input.input.input-narrow", { type: "number", name: "rec-size", value: 5000, min: 1, step: 1 });
  const recSeed = h("input.input.input-narrow", { type: "number", name: "rec-seed", value: 0, min: 0, step: 1 });
  const recError = h("div.field-error");
  const form = h(
    "form.inline-form",
    { novalidate: true },
    h("label.field.field-inline", h("span.field-label", "Environment"), recEnv),
    h("label.field.field-inline", h("span.field-label", "Expert"), recExpert),
    h("label.field.field-inline", h("span.field-label", "Transitions"), recSize),
    h("label.field.field-inline", h("span.field-label", "Seed"), recSeed),
    h("button.btn.btn-primary", { type: "submit" }, "Record & analyse"),
    recError,
  );
  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    recError.textContent = "";
    const recording = {
      env: recEnv.value,
      expert: /** @type {"deterministic" | "noisy"} */ (recExpert.value),
      size: Number(recSize.value),
      seed: Number(recSeed.value),
    };
    await start({ recording, config: options() }, recError);
  });
  return form;
}

/**
 * Upload a dataset file.
 * @param {EnvPublic[]} envs
 * @param {() => Promise<void>} uploaded  after a successful upload
 */
export function uploadForm(envs, uploaded) {
  const upFile = h("input", { type: "file", accept: ".npz", name: "upload" });
  const upEnv = h(
    "select.input",
    { name: "upload-env" },
    h("option", { value: "" }, "any environment"),
    envs.map((e) => h("option", { value: e.env_id }, e.env_id)),
  );
  const upBtn = h("button.btn", { type: "submit" }, "Upload");
  const upError = h("div.field-error");
  const form = h(
    "form.inline-form",
    { novalidate: true },
    h("label.field.field-inline", h("span.field-label", "File (.npz)"), upFile),
    h("label.field.field-inline", h("span.field-label", "Check against"), upEnv),
    upBtn,
    upError,
  );
  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    upError.textContent = "";
    const file = upFile.files?.[0];
    if (!file) {
      upError.textContent = "choose a .npz file first";
      return;
    }
    upBtn.disabled = true;
    try {
      const d = await api.upload("/api/datasets", file, { name: file.name, env: upEnv.value || undefined });
      notify(`Uploaded ${d.name}: ${datasetLabel(d)}`, "ok");
      upFile.value = "";
      await uploaded();
    } catch (err) {
      const fields = err instanceof ApiError ? err.fieldErrors : [];
      upError.textContent = fields.length ? fields.map((x) => x.msg).join("; ") : message(err);
    } finally {
      upBtn.disabled = false;
    }
  });
  return form;
}
