// @ts-check
// New run: a form built from the run config's JSON schema (GET /api/schema/run) and the
// environments (GET /api/envs). Defaults are the paper's and are shown next to each budget;
// the server validates (422 errors appear next to their field); the cost estimate under the
// form follows every change (POST /api/estimate) and above its threshold the form asks before
// starting; submitting opens the run. The pieces: newrun-sections.js (the cards),
// newrun-fields.js (fields, values, errors), newrun-data.js (pure), estimate.js.
import { api } from "./api.js";
import { h, replace } from "./dom.js";
import { EstimateBox } from "./estimate.js";
import { runConfirmText } from "./estimate-data.js";
import { FieldSet } from "./newrun-fields.js";
import {
  EMPTY,
  GROUP_TEXT,
  OWN_CONTROLS,
  PRESETS,
  flatten,
  fmtDefault,
  isBudget,
  latentsMode,
  latentsValue,
  parseSeeds,
  runName,
  seedCount,
  setPath,
  submitLabel,
} from "./newrun-data.js";
import { budgetSection, imitateSection, learnSection } from "./newrun-sections.js";
import { confirmAction, notify, notifyError } from "./ui.js";

export { parseSeeds } from "./newrun-data.js";

/** @typedef {import("./api.js").FieldError} FieldError */
/** The run request the form makes (the server validates it); `emptyErrors` (not enumerable):
 *  the emptied number fields. @typedef {Record<string, any> & { emptyErrors: FieldError[] }} RunBody */

/**
 * @param {HTMLElement} view
 * @param {{ query: Record<string, string | undefined> }} route
 */
export async function newRunPage(view, { query }) {
  const [schemaResp, envs, datasets] = await Promise.all([
    api.runSchema(),
    api.envs(),
    api.datasets().catch((err) => {
      notifyError(err, "Listing datasets");
      return /** @type {import("../types/api").DatasetPublic[]} */ ([]);
    }),
  ]);
  const { schema, defaults } = schemaResp;
  const context = { props: schema.properties, defaults, defs: schema.$defs || {}, envs, datasets };
  const fs = new FieldSet(context.defs);
  const envById = new Map(envs.map((e) => [e.env_id, e]));
  const imitate = imitateSection(fs, context);
  const learn = learnSection(fs, context);
  const budgets = budgetSection(fs, context, applyPreset);
  const { envSelect, expert, fileRadio, recordRadio, datasetSelect, fillDatasets } = imitate;
  const { method, latentMode, latentNum, seedsInput } = learn;
  const estimate = new EstimateBox({ id: "run-estimate" });

  const submitBtn = h("button.btn.btn-primary.btn-large", { type: "submit", "data-action": "submit-run" }, "Start run");
  const formError = h("div.form-error", { role: "alert", hidden: true });
  const form = h(
    "form#run-form.run-form",
    { novalidate: true, autocomplete: "off" },
    h("div.form-columns", imitate.card, learn.card),
    budgets.card,
    budgets.advancedCard,
    formError,
    h("div.form-actions", submitBtn, h("span.muted.submit-note")),
    estimate.el, // below the button: its changing text never moves what is clicked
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

  // |Z| follows the method (the paper's: the number of actions for ILPO, the selected k for
  // ILPO-MP and guided; the same table as a sweep's) until it is chosen by hand or filled in.
  let latentsChosen = false;
  const methodLatents = () => {
    if (latentsChosen) return;
    const z = /** @type {Record<string, unknown> | undefined} */ (schemaResp.latents_by_method)?.[method.get() ?? ""];
    latentMode.value = z === "auto" || z === "paper" ? z : "default";
  };

  function syncVisibility() {
    const env = envById.get(envSelect.value);
    imitate.envDesc.textContent = env ? env.description : "";
    latentMode.options[0].textContent = env ? `number of real actions (${env.n_actions})` : "number of real actions";
    const noise = fs.get("noise");
    if (noise) noise.wrap.hidden = expert.get() !== "noisy";
    imitate.recordBox.hidden = fileRadio.checked;
    imitate.fileBox.hidden = !fileRadio.checked;
    latentNum.hidden = latentMode.value !== "custom";
    const pre = form.querySelector('[data-group="pretrain"]');
    const help = pre?.querySelector(".group-help");
    if (pre && help) {
      const ilpo = method.get() === "ilpo";
      pre.classList.toggle("inactive", ilpo);
      help.textContent = ilpo ? "Not used by ILPO (pre-training is ILPO-MP's mode prior)." : GROUP_TEXT.pretrain;
    }
    submitBtn.textContent = submitLabel(seedCount(seedsInput.value));
  }

  /** @param {string} id  a key of PRESETS */
  function applyPreset(id) {
    const values = PRESETS[id].values;
    for (const [path, f] of fs.fields) {
      if (!isBudget(path) || f.def === undefined) continue;
      setValue(path, path in values ? values[path] : f.def);
    }
    for (const b of /** @type {NodeListOf<HTMLElement>} */ (budgets.presetBar.querySelectorAll("[data-preset]")))
      b.classList.toggle("active", b.dataset.preset === id);
    changed();
  }

  /**
   * @param {string} path
   * @param {unknown} value
   */
  function setValue(path, value) {
    const f = fs.get(path);
    if (!f) return false;
    if (f.set) f.set(value);
    else if (f.kind === "bool") f.input.checked = value === true || value === "true";
    else if (f.kind === "latents") {
      latentsChosen = true;
      [latentMode.value, latentNum.value] = latentsMode(value);
    } else if (f.kind === "dataset") {
      if (value) {
        fileRadio.checked = true;
        fillDatasets(String(value));
      } else recordRadio.checked = true;
    } else f.input.value = value === null || value === undefined ? "" : String(value);
    fs.markChanged(path);
    return true;
  }

  /** The request body (without the seed); `emptyErrors`: the emptied number fields.
   * @returns {RunBody}
   */
  function collect() {
    const body = /** @type {RunBody} */ ({});
    /** @type {FieldError[]} */
    const empty = [];
    for (const [path, f] of fs.fields) {
      if (OWN_CONTROLS.has(path)) continue;
      if ((path === "dataset_size" || path === "dataset_seed") && fileRadio.checked) continue;
      const v = fs.value(path);
      if (v === EMPTY)
        empty.push({ loc: path.split("."), path, msg: `enter a number (the paper's default is ${fmtDefault(f.def)})` });
      else if (v !== undefined) setPath(body, path, v);
    }
    Object.defineProperty(body, "emptyErrors", { value: empty, enumerable: false });
    body.latents = latentsValue(latentMode.value, latentNum.value);
    if (fileRadio.checked) body.dataset = datasetSelect.value || "";
    return body;
  }

  /** The estimate's request for the form as it is (null while a budget is empty). */
  function estimateBody() {
    const body = collect();
    if (body.emptyErrors.length) return null;
    let seeds = [0];
    try {
      seeds = parseSeeds(seedsInput.value);
    } catch {
      /* one run until the seeds parse (the form says what is wrong on submit) */
    }
    return { run: { ...body, seed: seeds[0] }, runs: seeds.length };
  }

  function changed() {
    syncVisibility();
    estimate.update(estimateBody);
  }

  for (const type of ["input", "change"]) form.addEventListener(type, changed);
  expert.el.addEventListener("change", () => fs.clearError("expert"));
  method.el.addEventListener("change", () => {
    fs.clearError("method");
    methodLatents();
  });
  latentMode.addEventListener("change", () => {
    latentsChosen = true;
    fs.clearError("latents");
  });
  envSelect.addEventListener("change", () => fillDatasets(undefined));

  /** @param {FieldError[]} list */
  function showErrors(list) {
    const general = fs.showErrors(list);
    if (general.length) {
      formError.hidden = false;
      formError.textContent = general.join("; ");
    }
  }

  // Every error at once: the form's own (seeds, emptied fields) beside the server's, which
  // POST /api/runs/validate reports for the same request without starting anything.
  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    fs.clearErrors();
    formError.hidden = true;
    formError.textContent = "";
    /** @type {FieldError[]} */
    const mine = [];
    /** @type {number[] | null} */
    let seeds = null;
    try {
      seeds = parseSeeds(seedsInput.value);
    } catch (err) {
      mine.push({ loc: ["seed"], path: "seed", msg: /** @type {Error} */ (err).message });
    }
    const body = collect();
    mine.push(...body.emptyErrors);
    const name = budgets.nameInput.value.trim() || undefined;
    submitBtn.disabled = true;
    submitBtn.classList.add("busy");
    /** @type {import("./api.js").Run[]} */
    const created = [];
    try {
      if (mine.length || !seeds) {
        /** @type {FieldError[]} */
        let server = [];
        try {
          await api.validateRun({ ...body, seed: seeds ? seeds[0] : 0 });
        } catch (err) {
          const fieldErrors = /** @type {{ fieldErrors?: FieldError[] }} */ (err).fieldErrors;
          if (!fieldErrors?.length) throw err;
          server = fieldErrors.filter((x) => !mine.some((m) => m.path === x.path));
        }
        showErrors([...mine, ...server]);
        return;
      }
      // above the threshold (worker-hours or runs), ask first
      const cost = await estimate.settle({ run: { ...body, seed: seeds[0] }, runs: seeds.length });
      const ask = runConfirmText(cost);
      if (ask && !(await confirmAction(ask))) return;
      for (const seed of seeds) created.push(await api.submitRun({ ...body, seed }, runName(name, seed, seeds.length)));
    } catch (err) {
      const fieldErrors = /** @type {{ fieldErrors?: FieldError[] }} */ (err).fieldErrors;
      if (fieldErrors?.length) showErrors(fieldErrors);
      else {
        formError.hidden = false;
        formError.textContent = /** @type {Error} */ (err).message;
        notifyError(err, "Could not start the run");
      }
    } finally {
      submitBtn.disabled = false;
      submitBtn.classList.remove("busy");
    }
    if (!created.length || !seeds) return;
    if (created.length < seeds.length) notify(`Started ${created.length} of ${seeds.length} runs`, "error");
    else notify(created.length === 1 ? `Run #${created[0].id} queued` : `${created.length} runs queued`, "ok");
    location.hash =
      created.length === 1 ? `#/runs/${created[0].id}` : `#/compare?ids=${created.map((r) => r.id).join(",")}`;
  });

  // ------------------------------------------------------------------ prefill

  methodLatents();
  fillDatasets(undefined);
  if (query.from) {
    try {
      const run = await api.run(Number(query.from));
      prefill(flatten(run.config || {}));
      budgets.nameInput.value = run.name ? `${run.name}-copy` : "";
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
  prefill(Object.entries(flat), flat.dataset);
  changed();

  /**
   * @param {[string, unknown][]} entries  [path, value]
   * @param {string} [dataset]  the dataset to select once the environment is set
   */
  function prefill(entries, dataset) {
    for (const [path, v] of entries) {
      if (path === "seed") {
        seedsInput.value = String(v);
        continue;
      }
      if (path === "env" && !envById.has(String(v))) envSelect.append(h("option", { value: v }, String(v)));
      if (fs.has(path)) setValue(path, v);
      if (path === "env") fillDatasets(dataset);
    }
  }

  window.__studio.page = { name: "new", fields: fs.fields, collect, estimate };
  return () => estimate.dispose();
}
