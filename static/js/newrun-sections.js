// @ts-check
// The New-run form's sections: what to imitate (environment, expert, demonstrations), how to
// learn (method, |Z|, seeds) and the budgets (every object of the run schema, generically,
// with presets), each a card whose controls are registered in the form's FieldSet.
import { fmtBytes, h, methodLabel, replace } from "./dom.js";
import { GROUP_TEXT, METHOD_TEXT, PRESETS, SPECIAL, plain, prettyGroup, resolveRef } from "./newrun-data.js";

/** @typedef {import("./newrun-fields.js").FieldSet} FieldSet */
/** @typedef {import("./api.js").JsonSchemaProperty} JsonSchemaProperty */
/**
 * The run schema as the sections read it (GET /api/schema/run) and what the form offers.
 * @typedef {object} FormSchema
 * @property {Record<string, JsonSchemaProperty>} props  the schema's properties
 * @property {Record<string, any>} defaults
 * @property {Record<string, any>} [defs]  the schema's `$defs`
 * @property {import("../types/api").EnvPublic[]} [envs]
 * @property {import("../types/api").DatasetPublic[]} [datasets]
 */

/** A schema enum's values as the options of a control. @param {JsonSchemaProperty} prop */
const options = (prop) => /** @type {string[]} */ (prop.enum);

/**
 * Environment, expert kind (+ noise) and the demonstrations (a recording or a file).
 * @param {FieldSet} fs
 * @param {Required<Pick<FormSchema, "envs" | "datasets">> & FormSchema} schema
 */
export function imitateSection(fs, { props, defaults, envs, datasets }) {
  const envSelect = h(
    "select.input",
    { name: "env" },
    envs.map((e) =>
      h(
        "option",
        { value: e.env_id },
        `${e.env_id} · ${e.n_actions} actions${e.expert_shipped ? "" : " (no shipped expert)"}`,
      ),
    ),
  );
  envSelect.value = defaults.env;
  const envDesc = h("div.field-help");
  const envField = fs.wrap("env", "Environment", envSelect, { help: null });
  envField.wrap.insertBefore(envDesc, envField.err);
  fs.add("env", { input: envSelect, kind: "enum", def: defaults.env, ...envField });

  const expert = fs.radioGroup("expert", options(props.expert), defaults.expert, {
    deterministic: ["Deterministic", "the mode of the shipped PPO expert's policy: the hard case for ILPO"],
    noisy: ["Noisy", "a uniform random action with probability noise (paper: 0.2)"],
  });
  const expertField = fs.wrap("expert", "Expert demonstrations", expert.el, {
    help: plain(/** @type {string | undefined} */ (props.expert.description)),
  });
  fs.add(
    "expert",
    { input: expert.el, kind: "radio", def: defaults.expert, ...expertField, get: expert.get, set: expert.set },
    { listen: false },
  );
  const noiseWrap = fs.generic("noise", props.noise, defaults.noise);

  const recordRadio = h("input", { type: "radio", name: "dataset-source", value: "record", checked: true });
  const fileRadio = h("input", { type: "radio", name: "dataset-source", value: "file" });
  const sizeWrap = fs.generic("dataset_size", props.dataset_size, defaults.dataset_size);
  const dseedWrap = fs.generic("dataset_seed", props.dataset_seed, defaults.dataset_seed);
  const datasetSelect = h("select.input", { name: "dataset" });
  const datasetField = fs.wrap("dataset", "Dataset file", datasetSelect, {
    help: "A dataset in the data directory: uploaded on the Datasets page, or recorded by an earlier run.",
  });
  fs.add("dataset", { input: datasetSelect, kind: "dataset", def: null, ...datasetField }, { listen: false });
  datasetSelect.addEventListener("change", () => fs.clearError("dataset"));
  /** The datasets of the chosen environment (and `selected`, even when it is not listed).
   * @param {string | null | undefined} selected
   */
  function fillDatasets(selected) {
    const env = envSelect.value;
    const fits = datasets.filter((d) => !d.env_id || d.env_id === env);
    replace(
      datasetSelect,
      fits.length ? null : h("option", { value: "" }, `no dataset for ${env} yet`),
      fits.map((d) =>
        h("option", { value: d.path }, `${d.name} · ${d.size ?? "?"} transitions · ${d.source} · ${fmtBytes(d.bytes)}`),
      ),
    );
    if (selected) {
      if (![...datasetSelect.options].some((o) => o.value === selected))
        datasetSelect.append(h("option", { value: selected }, selected));
      datasetSelect.value = selected;
    }
  }
  const recordBox = h("div.subfields", sizeWrap, dseedWrap);
  const fileBox = h("div.subfields", datasetField.wrap);
  const sourceField = h(
    "div.field",
    { "data-field": "dataset-source" },
    h("span.field-label", "Demonstrations"),
    h(
      "div.radio-row",
      h("label.radio", recordRadio, h("span", "Record from the shipped expert")),
      h("label.radio", fileRadio, h("span", "Use a dataset file")),
    ),
    recordBox,
    fileBox,
  );
  const card = h(
    "section.card.form-card",
    h("h2.card-title", "What to imitate"),
    envField.wrap,
    expertField.wrap,
    noiseWrap,
    sourceField,
  );
  return { card, envSelect, envDesc, expert, recordRadio, fileRadio, recordBox, fileBox, datasetSelect, fillDatasets };
}

/**
 * Method (cards), |Z| (a mode and a number) and the seeds.
 * @param {FieldSet} fs
 * @param {FormSchema} schema
 */
export function learnSection(fs, { props, defaults }) {
  const method = fs.radioGroup(
    "method",
    options(props.method),
    defaults.method,
    Object.fromEntries(options(props.method).map((m) => [m, [methodLabel(m), METHOD_TEXT[m] || ""]])),
    true,
  );
  const methodField = fs.wrap("method", "Method", method.el, {});
  fs.add(
    "method",
    { input: method.el, kind: "radio", def: defaults.method, ...methodField, get: method.get, set: method.set },
    { listen: false },
  );

  const latentMode = h(
    "select.input",
    { name: "latents-mode", "aria-label": "How |Z| is chosen" },
    h("option", { value: "default" }, "number of real actions"),
    h("option", { value: "auto" }, "auto: cluster-count selection (Sec. 6.3)"),
    h("option", { value: "paper" }, "paper: the |Z| of the paper's Table 2"),
    h("option", { value: "custom" }, "a number…"),
  );
  const latentNum = h("input.input.input-narrow", {
    type: "number",
    min: 2,
    max: 256,
    step: 1,
    name: "latents",
    id: "f-latents-n",
    placeholder: "e.g. 4",
    "aria-label": "Number of latent actions",
  });
  const latentsBox = h("div.inline", latentMode, latentNum);
  latentsBox.id = "f-latents";
  const latentsField = fs.wrap("latents", "Latent actions |Z|", latentsBox, {
    help: plain(/** @type {string | undefined} */ (props.latents.description)),
  });
  latentsField.wrap.querySelector("label")?.setAttribute("for", "f-latents-mode");
  latentMode.id = "f-latents-mode";
  fs.add("latents", { input: latentMode, kind: "latents", def: null, ...latentsField }, { listen: false });
  latentNum.addEventListener("input", () => fs.clearError("latents"));

  const seedsInput = h("input.input", {
    type: "text",
    name: "seeds",
    value: String(defaults.seed),
    inputmode: "numeric",
    autocomplete: "off",
  });
  const seedsField = fs.wrap("seed", "Seed(s)", seedsInput, {
    help: "One run per seed: 0, or 0,1,2, or 0-4 (the paper uses 12 seeds; Compare shows mean ± std).",
  });
  seedsInput.id = "f-seed";
  fs.add("seed", { input: seedsInput, kind: "seeds", def: defaults.seed, ...seedsField }, { listen: false });
  seedsInput.addEventListener("input", () => fs.clearError("seed"));
  const card = h(
    "section.card.form-card",
    h("h2.card-title", "How to learn"),
    methodField.wrap,
    latentsField.wrap,
    seedsField.wrap,
  );
  return { card, method, latentMode, latentNum, seedsInput };
}

/** Every object-valued schema property as a group of fields, the rest under Advanced.
 * @param {FieldSet} fs
 * @param {FormSchema} schema
 * @param {(id: string) => void} applyPreset
 */
export function budgetSection(fs, { props, defaults, defs = {} }, applyPreset) {
  /** @type {HTMLElement[]} */
  const groups = [];
  /** @type {HTMLElement[]} */
  const advanced = [];
  for (const [name, prop] of Object.entries(props)) {
    if (SPECIAL.has(name)) continue;
    const target = resolveRef(prop, defs);
    if (target && target.type === "object" && target.properties) {
      const groupDefaults = defaults[name] || {};
      const subProps = /** @type {Record<string, JsonSchemaProperty>} */ (target.properties);
      const inputs = Object.entries(subProps).map(([sub, sp]) => fs.generic(`${name}.${sub}`, sp, groupDefaults[sub]));
      groups.push(
        h(
          "fieldset.group",
          { "data-group": name },
          h("legend", prettyGroup(name, prop, target)),
          h("p.group-help", GROUP_TEXT[name] || target.description || prop.description || ""),
          h("div.group-grid", inputs),
        ),
      );
    } else {
      advanced.push(fs.generic(name, prop, defaults[name]));
    }
  }
  const nameInput = h("input.input", {
    type: "text",
    name: "name",
    maxlength: 200,
    placeholder: "optional, e.g. cartpole-sweep",
  });
  const nameField = fs.wrap("name", "Display name", nameInput, { help: "Shown in the runs table (sent as ?name=)." });
  fs.add("name", { input: nameInput, kind: "name", def: "", ...nameField }, { listen: false });
  const presetBar = h(
    "div.presets",
    h("span.muted", "Budgets:"),
    Object.entries(PRESETS).map(([id, p]) =>
      h("button.chip", { type: "button", "data-preset": id, title: p.title, onclick: () => applyPreset(id) }, p.label),
    ),
  );
  const card = h(
    "section.card.form-card",
    h("div.card-head", h("h2.card-title", "Budgets"), presetBar),
    h("p.muted", "Each field shows the paper's default; changed values are highlighted."),
    h("div.groups", groups),
  );
  const advancedCard = h(
    "details.card.form-card.advanced",
    h("summary", "Advanced"),
    h("div.group-grid", advanced, nameField.wrap),
  );
  return { card, advancedCard, nameInput, presetBar };
}
