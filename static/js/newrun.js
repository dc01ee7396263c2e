// New run: a form built from the run config's JSON schema (GET /api/schema/run) and the
// environments (GET /api/envs). Defaults are the paper's and are shown next to each budget;
// the server validates (422 errors appear next to their field); submitting opens the run.
import { fieldLabel } from "./labels.js";
import { api } from "./api.js";
import { fmtBytes, h, methodLabel, replace } from "./dom.js";
import { notify, notifyError } from "./ui.js";

const EMPTY = Symbol("empty");

const PRESETS = {
  paper: {
    label: "Paper budgets",
    title:
      "The paper's defaults (A.1): 50,000 transitions, 20 pre-training and 50 latent epochs, 1,000 remapping steps",
    values: {},
  },
  quick: {
    label: "Quick look",
    title: "About a minute on CartPole: 5,000 transitions, 5 + 10 epochs, 500 remapping steps",
    values: {
      dataset_size: 5000,
      "pretrain.epochs": 5,
      "latent.epochs": 10,
      "remap.steps": 500,
      "remap.eval_every": 50,
      "remap.final_episodes": 5,
    },
  },
  smoke: {
    label: "Smoke test",
    title: "Seconds: 300 transitions, 1 + 1 epochs, 60 remapping steps (checks the pipeline, learns little)",
    values: {
      dataset_size: 300,
      "pretrain.epochs": 1,
      "latent.epochs": 1,
      "remap.steps": 60,
      "remap.eval_every": 30,
      "remap.final_episodes": 1,
      log_every: 5,
    },
  },
};

const SPECIAL = new Set([
  "env",
  "method",
  "expert",
  "noise",
  "seed",
  "latents",
  "dataset_size",
  "dataset_seed",
  "dataset",
]);

const METHOD_TEXT = {
  ilpo: "Edwards et al. (2019): a latent policy and a latent forward model learned together (Eqs. 5, 6), then remapped to real actions. Prone to mode collapse from deterministic experts.",
  "ilpo-mp":
    "Clusters the expert transitions (Ward) and pre-trains on the cluster labels as a mode prior (Algorithm 1, Eq. 9) before ILPO's latent learning.",
  guided:
    "ILPO-MP plus the pre-training term during latent learning, decaying as 1 − e/N (Eq. 10): guards against late collapse.",
};

const GROUP_TEXT = {
  pretrain:
    "ILPO-MP and guided only: fits the latent policy and the forward model to the cluster pseudo-labels (Eq. 9).",
  latent: "Learns the latent policy and the latent forward model from state-only data (Eqs. 5, 6; guided: Eq. 10).",
  remap: "Maps latent to real actions with a few environment interactions, then evaluates greedily.",
  collapse: "Flags mode collapse from the unique latent actions per batch (paper Fig. 1b).",
};

export function parseSeeds(text) {
  const out = [];
  for (const part of String(text)
    .split(/[\s,;]+/)
    .filter(Boolean)) {
    const range = /^(\d+)\s*(?:-|\.\.)\s*(\d+)$/.exec(part);
    if (range) {
      const a = Number(range[1]),
        b = Number(range[2]);
      if (b < a || b - a > 99) throw new Error("a seed range goes up, at most 100 seeds");
      for (let s = a; s <= b; s += 1) out.push(s);
    } else if (/^\d+$/.test(part)) {
      out.push(Number(part));
    } else {
      throw new Error(`"${part}" is not a seed: use 0, or 0,1,2, or 0-4`);
    }
  }
  if (!out.length) throw new Error("give at least one seed");
  return [...new Set(out)];
}

function resolve(prop, defs) {
  if (prop?.$ref) return defs[prop.$ref.split("/").pop()];
  return prop;
}

export async function newRunPage(view, { query }) {
  const [schemaResp, envs, datasets] = await Promise.all([
    api.runSchema(),
    api.envs(),
    api.datasets().catch((err) => {
      notifyError(err, "Listing datasets");
      return [];
    }),
  ]);
  const schema = schemaResp.schema;
  const defaults = schemaResp.defaults;
  const defs = schema.$defs || {};
  const props = schema.properties;
  const fields = new Map(); // path -> {input, kind, def, wrap, err}
  const envById = new Map(envs.map((e) => [e.env_id, e]));

  // ------------------------------------------------------------------ field builders

  function wrapField(path, labelText, input, { help, def, hint } = {}) {
    const err = h("div.field-error", { id: `err-${path}`, "data-error-for": path, "aria-live": "polite" });
    const id = `f-${path}`;
    input.id = input.id || id;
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

  function register(path, input, kind, def, wrap, err) {
    fields.set(path, { input, kind, def, wrap, err });
    input.addEventListener("input", () => {
      clearError(path);
      markChanged(path);
    });
    input.addEventListener("change", () => {
      clearError(path);
      markChanged(path);
    });
  }

  function genericField(path, prop, def) {
    prop = resolve(prop, defs);
    let input, kind;
    if (prop.enum) {
      kind = "enum";
      input = h(
        "select.input",
        { name: path },
        prop.enum.map((v) => h("option", { value: v }, String(v))),
      );
      input.value = def ?? prop.enum[0];
    } else if (prop.type === "integer" || prop.type === "number") {
      kind = prop.type === "integer" ? "int" : "float";
      const min = prop.minimum ?? prop.exclusiveMinimum,
        max = prop.maximum ?? prop.exclusiveMaximum;
      input = h("input.input", {
        type: "number",
        name: path,
        inputmode: kind === "int" ? "numeric" : "decimal",
        step: kind === "int" ? "1" : "any",
        min,
        max,
        value: def ?? "",
      });
    } else if (prop.type === "boolean") {
      kind = "bool";
      input = h("input", { type: "checkbox", name: path, checked: !!def });
    } else {
      kind = "string";
      input = h("input.input", { type: "text", name: path, value: def ?? "" });
    }
    const { wrap, err } = wrapField(path, fieldLabel(path, prop.title), input, { help: plain(prop.description), def });
    register(path, input, kind, def, wrap, err);
    return wrap;
  }

  // ------------------------------------------------------------------ the form

  // env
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
  const envField = wrapField("env", "Environment", envSelect, { help: null });
  envField.wrap.insertBefore(envDesc, envField.err);
  register("env", envSelect, "enum", defaults.env, envField.wrap, envField.err);

  // expert kind (+ noise)
  const expertRadios = radioGroup("expert", props.expert.enum, defaults.expert, {
    deterministic: ["Deterministic", "the mode of the shipped PPO expert's policy: the hard case for ILPO"],
    noisy: ["Noisy", "a uniform random action with probability noise (paper: 0.2)"],
  });
  const expertField = wrapField("expert", "Expert demonstrations", expertRadios.el, {
    help: plain(props.expert.description),
  });
  fields.set("expert", {
    input: expertRadios.el,
    kind: "radio",
    def: defaults.expert,
    wrap: expertField.wrap,
    err: expertField.err,
    get: expertRadios.get,
    set: expertRadios.set,
  });
  expertRadios.el.addEventListener("change", () => {
    clearError("expert");
    syncVisibility();
  });
  const noiseWrap = genericField("noise", props.noise, defaults.noise);

  // dataset source
  const recordRadio = h("input", { type: "radio", name: "dataset-source", value: "record", checked: true });
  const fileRadio = h("input", { type: "radio", name: "dataset-source", value: "file" });
  const sizeWrap = genericField("dataset_size", props.dataset_size, defaults.dataset_size);
  const dseedWrap = genericField("dataset_seed", props.dataset_seed, defaults.dataset_seed);
  const datasetSelect = h("select.input", { name: "dataset" });
  const datasetField = wrapField("dataset", "Dataset file", datasetSelect, {
    help: "A dataset in the data directory: uploaded on the Datasets page, or recorded by an earlier run.",
  });
  fields.set("dataset", {
    input: datasetSelect,
    kind: "dataset",
    def: null,
    wrap: datasetField.wrap,
    err: datasetField.err,
  });
  datasetSelect.addEventListener("change", () => clearError("dataset"));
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
  for (const r of [recordRadio, fileRadio]) r.addEventListener("change", syncVisibility);

  // method
  const methodRadios = radioGroup(
    "method",
    props.method.enum,
    defaults.method,
    Object.fromEntries(props.method.enum.map((m) => [m, [methodLabel(m), METHOD_TEXT[m] || ""]])),
    true,
  );
  const methodField = wrapField("method", "Method", methodRadios.el, {});
  fields.set("method", {
    input: methodRadios.el,
    kind: "radio",
    def: defaults.method,
    wrap: methodField.wrap,
    err: methodField.err,
    get: methodRadios.get,
    set: methodRadios.set,
  });
  methodRadios.el.addEventListener("change", () => {
    clearError("method");
    methodLatents();
    syncVisibility();
  });

  // |Z|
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
  const latentsField = wrapField("latents", "Latent actions |Z|", latentsBox, {
    help: plain(props.latents.description),
  });
  latentsField.wrap.querySelector("label").setAttribute("for", "f-latents-mode");
  latentMode.id = "f-latents-mode";
  fields.set("latents", {
    input: latentMode,
    kind: "latents",
    def: null,
    wrap: latentsField.wrap,
    err: latentsField.err,
  });
  // |Z| follows the method (the paper's: the number of actions for ILPO, the selected k for
  // ILPO-MP and guided; the same table as a sweep's) until it is chosen by hand or filled in.
  let latentsChosen = false;
  const methodLatents = () => {
    if (latentsChosen) return;
    const z = schemaResp.latents_by_method?.[methodRadios.get()];
    latentMode.value = z === "auto" || z === "paper" ? z : "default";
  };
  methodLatents();
  latentMode.addEventListener("change", () => {
    latentsChosen = true;
    clearError("latents");
    syncVisibility();
  });
  latentNum.addEventListener("input", () => clearError("latents"));

  // seeds
  const seedsInput = h("input.input", {
    type: "text",
    name: "seeds",
    value: String(defaults.seed),
    inputmode: "numeric",
    autocomplete: "off",
  });
  const seedsField = wrapField("seed", "Seed(s)", seedsInput, {
    help: "One run per seed: 0, or 0,1,2, or 0-4 (the paper uses 12 seeds; Compare shows mean ± std).",
  });
  seedsInput.id = "f-seed";
  fields.set("seed", {
    input: seedsInput,
    kind: "seeds",
    def: defaults.seed,
    wrap: seedsField.wrap,
    err: seedsField.err,
  });
  seedsInput.addEventListener("input", () => {
    clearError("seed");
    syncSubmit();
  });

  // budgets: every object-valued property of the schema, generically
  const budgetGroups = [];
  const advanced = [];
  for (const [name, prop] of Object.entries(props)) {
    if (SPECIAL.has(name)) continue;
    const target = resolve(prop, defs);
    if (target && target.type === "object" && target.properties) {
      const groupDefaults = defaults[name] || {};
      const inputs = Object.entries(target.properties).map(([sub, sp]) =>
        genericField(`${name}.${sub}`, sp, groupDefaults[sub]),
      );
      const fs = h(
        "fieldset.group",
        { "data-group": name },
        h("legend", prettyGroup(name, prop, target)),
        h("p.group-help", GROUP_TEXT[name] || target.description || prop.description || ""),
        h("div.group-grid", inputs),
      );
      budgetGroups.push(fs);
    } else {
      advanced.push(genericField(name, prop, defaults[name]));
    }
  }
  const nameInput = h("input.input", {
    type: "text",
    name: "name",
    maxlength: 200,
    placeholder: "optional, e.g. cartpole-sweep",
  });
  const nameField = wrapField("name", "Display name", nameInput, { help: "Shown in the runs table (sent as ?name=)." });
  fields.set("name", { input: nameInput, kind: "name", def: "", wrap: nameField.wrap, err: nameField.err });

  const submitBtn = h("button.btn.btn-primary.btn-large", { type: "submit", "data-action": "submit-run" }, "Start run");
  const formError = h("div.form-error", { role: "alert", hidden: true });
  const presetBar = h(
    "div.presets",
    h("span.muted", "Budgets:"),
    Object.entries(PRESETS).map(([id, p]) =>
      h("button.chip", { type: "button", "data-preset": id, title: p.title, onclick: () => applyPreset(id) }, p.label),
    ),
  );

  const form = h(
    "form#run-form.run-form",
    { novalidate: true, autocomplete: "off" },
    h(
      "div.form-columns",
      h(
        "section.card.form-card",
        h("h2.card-title", "What to imitate"),
        envField.wrap,
        expertField.wrap,
        noiseWrap,
        sourceField,
      ),
      h(
        "section.card.form-card",
        h("h2.card-title", "How to learn"),
        methodField.wrap,
        latentsField.wrap,
        seedsField.wrap,
      ),
    ),
    h(
      "section.card.form-card",
      h("div.card-head", h("h2.card-title", "Budgets"), presetBar),
      h("p.muted", "Each field shows the paper's default; changed values are highlighted."),
      h("div.groups", budgetGroups),
    ),
    h("details.card.form-card.advanced", h("summary", "Advanced"), h("div.group-grid", advanced, nameField.wrap)),
    formError,
    h("div.form-actions", submitBtn, h("span.muted.submit-note")),
  );

  replace(
    view,
    h(
      "section.page",
      h(
        "header.page-head",
        h(
          "div",
          h("h1", "New run"),
          h(
            "p.lede",
            "A run records state-only demonstrations from a shipped PPO expert (or reads your dataset), learns a latent policy, remaps latent to real actions with a few environment steps and evaluates it. Watch the unique latent actions per batch to see mode collapse as it happens.",
          ),
        ),
      ),
      form,
    ),
  );

  // ------------------------------------------------------------------ behaviour

  function syncVisibility() {
    const env = envById.get(envSelect.value);
    envDesc.textContent = env ? env.description : "";
    latentMode.options[0].textContent = env ? `number of real actions (${env.n_actions})` : "number of real actions";
    fields.get("noise").wrap.hidden = expertRadios.get() !== "noisy";
    const file = fileRadio.checked;
    recordBox.hidden = file;
    fileBox.hidden = !file;
    latentNum.hidden = latentMode.value !== "custom";
    const method = methodRadios.get();
    const pre = form.querySelector('[data-group="pretrain"]');
    if (pre) {
      pre.classList.toggle("inactive", method === "ilpo");
      pre.querySelector(".group-help").textContent =
        method === "ilpo" ? "Not used by ILPO (pre-training is ILPO-MP's mode prior)." : GROUP_TEXT.pretrain;
    }
    syncSubmit();
  }

  function syncSubmit() {
    let n = 1;
    try {
      n = parseSeeds(seedsInput.value).length;
    } catch {
      n = 1;
    }
    submitBtn.textContent = n > 1 ? `Start ${n} runs` : "Start run";
  }

  envSelect.addEventListener("change", () => {
    fillDatasets();
    syncVisibility();
  });

  function markChanged(path) {
    const f = fields.get(path);
    if (!f || f.def === undefined || f.def === null || !f.wrap) return;
    if (!f.wrap.closest(".group, .subfields, .advanced")) return; // budgets only
    const v = readRaw(f);
    f.wrap.classList.toggle("changed", v !== "" && String(v) !== String(f.def));
  }

  function applyPreset(id) {
    const values = PRESETS[id].values;
    for (const [path, f] of fields) {
      const budget = path.includes(".") || path === "dataset_size" || path === "log_every";
      if (!budget || f.def === undefined) continue;
      setValue(path, path in values ? values[path] : f.def);
    }
    for (const b of presetBar.querySelectorAll("[data-preset]")) b.classList.toggle("active", b.dataset.preset === id);
  }

  function readRaw(f) {
    if (f.get) return f.get();
    if (f.kind === "bool") return f.input.checked;
    return f.input.value;
  }

  function setValue(path, value) {
    const f = fields.get(path);
    if (!f) return false;
    if (f.set) f.set(value);
    else if (f.kind === "bool") f.input.checked = value === true || value === "true";
    else if (f.kind === "latents") {
      latentsChosen = true;
      if (value === null || value === undefined || value === "" || value === "default") latentMode.value = "default";
      else if (String(value) === "auto" || String(value) === "paper") latentMode.value = String(value);
      else {
        latentMode.value = "custom";
        latentNum.value = String(value);
      }
    } else if (f.kind === "dataset") {
      if (value) {
        fileRadio.checked = true;
        fillDatasets(String(value));
      } else recordRadio.checked = true;
    } else f.input.value = value === null || value === undefined ? "" : String(value);
    markChanged(path);
    return true;
  }

  function parseField(f) {
    const raw = readRaw(f);
    if (f.kind === "int" || f.kind === "float") {
      // An emptied field is an error, never a silent fallback to the server's default.
      if (raw === "") return f.def === null || f.def === undefined ? undefined : EMPTY;
      const n = Number(raw);
      return Number.isFinite(n) ? n : raw; // the server explains what is wrong with it
    }
    if (f.kind === "bool") return !!raw;
    if (f.kind === "string") return raw === "" ? null : raw;
    return raw;
  }

  function collect() {
    const body = {};
    const setPath = (path, value) => {
      const parts = path.split(".");
      let o = body;
      for (const p of parts.slice(0, -1)) o = o[p] = o[p] || {};
      o[parts[parts.length - 1]] = value;
    };
    const empty = [];
    for (const [path, f] of fields) {
      if (["seed", "latents", "dataset", "name"].includes(path)) continue;
      if (["dataset_size", "dataset_seed"].includes(path) && fileRadio.checked) continue;
      const v = parseField(f);
      if (v === EMPTY)
        empty.push({ loc: path.split("."), path, msg: `enter a number (the paper's default is ${fmtDefault(f.def)})` });
      else if (v !== undefined) setPath(path, v);
    }
    Object.defineProperty(body, "emptyErrors", { value: empty, enumerable: false });
    if (latentMode.value === "auto" || latentMode.value === "paper") body.latents = latentMode.value;
    else if (latentMode.value === "custom") {
      const n = Number(latentNum.value);
      body.latents = latentNum.value === "" ? "" : Number.isInteger(n) ? n : latentNum.value;
    } else body.latents = null;
    if (fileRadio.checked) body.dataset = datasetSelect.value || "";
    return body;
  }

  function clearError(path) {
    const f = fields.get(path);
    if (!f) return;
    f.err.textContent = "";
    f.wrap.classList.remove("has-error");
    f.input.removeAttribute("aria-invalid");
  }

  function clearErrors() {
    for (const path of fields.keys()) clearError(path);
    formError.hidden = true;
    formError.textContent = "";
  }

  function showErrors(list) {
    const general = [];
    let first = null;
    for (const e of list) {
      let path = null;
      for (let n = e.loc.length; n > 0; n -= 1) {
        const candidate = e.loc.slice(0, n).join(".");
        if (fields.has(candidate)) {
          path = candidate;
          break;
        }
      }
      if (!path) {
        general.push(e.path ? `${e.path}: ${e.msg}` : e.msg);
        continue;
      }
      const f = fields.get(path);
      f.err.textContent = f.err.textContent ? `${f.err.textContent}; ${e.msg}` : e.msg;
      f.wrap.classList.add("has-error");
      f.input.setAttribute("aria-invalid", "true");
      const details = f.wrap.closest("details");
      if (details) details.open = true;
      first = first || f;
    }
    if (general.length) {
      formError.hidden = false;
      formError.textContent = general.join("; ");
    }
    if (first) {
      first.wrap.scrollIntoView({ block: "center", behavior: "smooth" });
      (first.input.querySelector ? first.input.querySelector("input,select") || first.input : first.input).focus({
        preventScroll: true,
      });
    }
  }

  // Every error at once: the form's own (seeds, emptied fields) beside the server's, which
  // POST /api/runs/validate reports for the same request without starting anything.
  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    clearErrors();
    const mine = [];
    let seeds = null;
    try {
      seeds = parseSeeds(seedsInput.value);
    } catch (err) {
      mine.push({ loc: ["seed"], path: "seed", msg: err.message });
    }
    const body = collect();
    mine.push(...body.emptyErrors);
    const name = nameInput.value.trim() || undefined;
    submitBtn.disabled = true;
    submitBtn.classList.add("busy");
    const created = [];
    try {
      let server = [];
      if (mine.length) {
        try {
          await api.validateRun({ ...body, seed: seeds ? seeds[0] : 0 });
        } catch (err) {
          if (!err.fieldErrors?.length) throw err;
          server = err.fieldErrors.filter((x) => !mine.some((m) => m.path === x.path));
        }
        showErrors([...mine, ...server]);
        return;
      }
      for (const seed of seeds) {
        const run = await api.submitRun({ ...body, seed }, seeds.length > 1 && name ? `${name}-s${seed}` : name);
        created.push(run);
      }
    } catch (err) {
      if (err.fieldErrors?.length) showErrors(err.fieldErrors);
      else {
        formError.hidden = false;
        formError.textContent = err.message;
        notifyError(err, "Could not start the run");
      }
    } finally {
      submitBtn.disabled = false;
      submitBtn.classList.remove("busy");
    }
    if (!created.length) return;
    if (created.length < seeds.length) notify(`Started ${created.length} of ${seeds.length} runs`, "error");
    else notify(created.length === 1 ? `Run #${created[0].id} queued` : `${created.length} runs queued`, "ok");
    location.hash =
      created.length === 1 ? `#/runs/${created[0].id}` : `#/compare?ids=${created.map((r) => r.id).join(",")}`;
  });

  // ------------------------------------------------------------------ prefill

  fillDatasets();
  if (query.from) {
    try {
      const run = await api.run(query.from);
      prefill(run.config || {});
      nameInput.value = run.name ? `${run.name}-copy` : "";
      notify(`Form filled from run #${run.id}`, "info");
    } catch (err) {
      notifyError(err, `Copy run #${query.from}`);
    }
  }
  const flat = { ...query };
  delete flat.from;
  if (flat.seeds) {
    flat.seed = flat.seeds;
    delete flat.seeds;
  }
  prefillFlat(flat);
  syncVisibility();

  function prefill(config, prefix = "") {
    for (const [k, v] of Object.entries(config)) {
      const path = prefix + k;
      if (v && typeof v === "object" && !Array.isArray(v)) prefill(v, `${path}.`);
      else if (path === "seed") seedsInput.value = String(v);
      else if (fields.has(path)) setValue(path, v);
    }
    syncVisibility();
  }

  function prefillFlat(values) {
    for (const [path, v] of Object.entries(values)) {
      if (path === "seed") {
        seedsInput.value = v;
        continue;
      }
      if (path === "env" && !envById.has(v)) envSelect.append(h("option", { value: v }, v));
      setValue(path, v);
      if (path === "env") fillDatasets(values.dataset);
    }
  }

  window.__studio.page = { name: "new", fields, collect };
  return null;

  // ------------------------------------------------------------------ helpers

  function radioGroup(name, options, value, labels, cards = false) {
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
      get: () => el.querySelector("input:checked")?.value,
      set: (v) => {
        const i = el.querySelector(`input[value="${CSS.escape(String(v))}"]`);
        if (i) i.checked = true;
      },
    };
  }
}

/** Docstring markup (``code``) as plain text. */
function plain(text) {
  return text
    ? String(text)
        .replace(/``([^`]+)``/g, "$1")
        .replace(/\s*\n\s*/g, " ")
    : text;
}

function fmtDefault(v) {
  if (v === null) return "none";
  if (Array.isArray(v)) return v.join(", ");
  if (typeof v === "number") return v >= 10000 ? v.toLocaleString("en-US") : String(v);
  return String(v);
}

function prettyGroup(name, prop, target) {
  const names = {
    pretrain: "Pre-training (Eq. 9)",
    latent: "Latent policy learning",
    remap: "Action remapping & evaluation",
    collapse: "Collapse detector",
  };
  return names[name] || target.title || prop.title || name;
}
