// @ts-check
// #/sweeps/new: the sweep form (environment, methods, experts with noise, seeds, remaps, |Z|
// per method and the run budgets every member shares, their defaults shown). It counts the
// runs and estimates their cost as it changes (POST /api/estimate), asks before queueing a
// large sweep (sweep-notes.js: more than 12 runs, or the estimate's threshold) and shows a
// 422 next to its field.
import { api, typed } from "./api.js";
import { h, methodLabel, replace } from "./dom.js";
import { EstimateBox } from "./estimate.js";
import { METHODS, RUN_FIELDS, fieldId, getPath, sweepRequest } from "./sweep-data.js";
import { sweepConfirmText, sweepRunCount } from "./sweep-notes.js";
import { confirmAction, notify } from "./ui.js";

export const sweepApi = {
  /** @param {import("./api.js").Query} [query] */
  list: (query) => typed("GET /api/sweeps", api.get("/api/sweeps", query)),
  /** @param {number | string} id */
  get: (id) => typed("GET /api/sweeps/{sweep_id}", api.get(`/api/sweeps/${id}`)),
  /** @param {import("../types/api").SweepCreate | Record<string, unknown>} body */
  create: (body) => typed("POST /api/sweeps", api.post("/api/sweeps", body)),
  /** @param {number | string} id */
  cancel: (id) => typed("POST /api/sweeps/{sweep_id}/cancel", api.post(`/api/sweeps/${id}/cancel`)),
  /** @param {number | string} id */
  resume: (id) => typed("POST /api/sweeps/{sweep_id}/resume", api.post(`/api/sweeps/${id}/resume`)),
  /** @param {number | string} id */
  del: (id) => api.del(`/api/sweeps/${id}`),
};

/**
 * @param {import("../types/api").EnvPublic[]} envs
 * @param {Record<string, string | undefined>} query
 */
function controls(envs, query) {
  /**
   * @param {string} name
   * @param {string} value
   * @param {boolean} checked
   * @param {string} text
   */
  const check = (name, value, checked, text) =>
    h("label.check", h("input", { type: "checkbox", name, value, checked, id: `sw-${name}-${value}` }), ` ${text}`);
  /** @param {string} id @param {Record<string, unknown>} [attrs] */
  const input = (id, attrs = {}) => h("input.input", { id, ...attrs });
  /**
   * @param {string} id
   * @param {string} text
   * @param {HTMLElement} control
   * @param {string} [help]
   */
  const field = (id, text, control, help) =>
    h(
      "div.field",
      { "data-field": id },
      h("label", { for: id }, text),
      control,
      help ? h("p.help", help) : null,
      h("p.field-error", { hidden: true }),
    );
  const envSelect = h(
    "select.input",
    { id: "sw-env" },
    (envs.length ? envs.map((e) => e.env_id) : ["CartPole-v1"]).map((e) =>
      h("option", { value: e, selected: e === (query.env || "CartPole-v1") }, e),
    ),
  );
  return [
    field("sw-name", "Name", input("sw-name", { placeholder: "optional" })),
    field("sw-env", "Environment", envSelect),
    h(
      "fieldset.field",
      { "data-field": "methods" },
      h("legend", "Methods"),
      METHODS.map((m) => check("method", m, m !== "guided", methodLabel(m))),
      h("p.field-error", { hidden: true }),
    ),
    h(
      "fieldset.field",
      { "data-field": "experts" },
      h("legend", "Experts"),
      check("expert", "deterministic", true, "deterministic"),
      check("expert", "noisy", true, "noisy, noise "),
      input("sw-noise", { type: "number", step: "0.05", min: "0", max: "1", value: "0.2", style: { width: "6em" } }),
      h("p.field-error", { hidden: true }),
    ),
    field(
      "sw-seeds",
      "Seeds",
      input("sw-seeds", { value: "12" }),
      "A count (seeds 0 … n−1; the paper ran 12) or a comma-separated list.",
    ),
    field(
      "sw-remaps",
      "Remaps per latent policy",
      input("sw-remaps", { type: "number", min: "1", value: "25" }),
      "Independent remappings of each latent policy (the paper ran 25).",
    ),
    h(
      "fieldset.field",
      { "data-field": "latents" },
      h("legend", "|Z| per method"),
      METHODS.map((m) =>
        h(
          "label.inline",
          `${methodLabel(m)} `,
          input(`sw-latents-${m}`, {
            placeholder: m === "ilpo" ? "number of actions" : "auto",
            style: { width: "10em" },
          }),
        ),
      ),
      h("p.help", "Empty: the paper's choice (ILPO: the number of actions; ILPO-MP and guided: the selected k)."),
    ),
    h(
      "fieldset.field",
      h("legend", "Run budgets shared by every member (empty: the default)"),
      RUN_FIELDS.map(([path, text]) => field(fieldId(path), text, input(fieldId(path), { inputmode: "numeric" }))),
    ),
  ];
}

/** A 422's errors next to their fields; returns how many found one.
 * @param {HTMLElement} form
 * @param {unknown} error  an ApiError (others have no field errors)
 */
function showFieldErrors(form, error) {
  let shown = 0;
  for (const fe of /** @type {{ fieldErrors?: import("./api.js").FieldError[] }} */ (error).fieldErrors || []) {
    const key = fe.loc[0] === "run" ? fieldId(fe.loc.slice(1).join(".")) : fe.loc[0] ? `sw-${fe.loc[0]}` : null;
    const box =
      key &&
      (form.querySelector(`[data-field='${key}'] .field-error`) ||
        form.querySelector(`[data-field='${fe.loc[0]}'] .field-error`));
    if (box instanceof HTMLElement) {
      box.hidden = false;
      box.textContent = fe.msg;
      shown += 1;
    }
  }
  return shown;
}

/**
 * @param {HTMLElement} view
 * @param {{ query: Record<string, string | undefined> }} route
 */
export async function newSweepPage(view, { query }) {
  /** @type {import("../types/api").EnvPublic[]} */
  const envs = await api.envs().catch(() => []);
  /** @type {{ name: string, estimate?: EstimateBox, lastError?: string }} */
  const page = { name: "new-sweep" };
  window.__studio.page = page;
  const err = h("p.callout.callout-bad", { hidden: true, id: "sw-error" });
  const runCount = h("span.muted.sweep-run-count", { id: "sw-run-count", "aria-live": "polite" });
  const estimate = new EstimateBox({ id: "sw-estimate" });
  const form = h(
    "form.form.card",
    controls(envs, query),
    err,
    h("div.form-actions", h("button.btn.btn-primary", { type: "submit", id: "sw-submit" }, "Start sweep"), runCount),
    estimate.el, // below the button: its changing text never moves what is clicked
  );
  page.estimate = estimate;
  // the budgets' defaults shown in their empty fields, the runs counted as the form changes
  /** @type {{ defaults: Record<string, any> }} */
  const schema = await api.runSchema().catch(() => ({ defaults: {} }));
  for (const [path] of RUN_FIELDS) {
    const d = getPath(schema.defaults, path);
    const box = /** @type {HTMLInputElement} */ (form.querySelector(`#${fieldId(path)}`));
    if (d !== undefined) box.placeholder = `default ${d}`;
  }
  /** The form's own controls (controls() made them all). @param {string} id */
  const val = (id) => /** @type {HTMLInputElement | HTMLSelectElement} */ (form.querySelector(`#${id}`)).value;
  /** @param {string} name */
  const checked = (name) =>
    [...form.querySelectorAll(`input[name=${name}]:checked`)].map((x) => /** @type {HTMLInputElement} */ (x).value);
  const body = () =>
    sweepRequest({
      name: val("sw-name"),
      env: val("sw-env"),
      methods: checked("method"),
      experts: checked("expert"),
      noise: val("sw-noise"),
      seeds: val("sw-seeds"),
      remaps: val("sw-remaps"),
      latents: Object.fromEntries(METHODS.map((m) => [m, val(`sw-latents-${m}`)])),
      run: Object.fromEntries(RUN_FIELDS.map(([path]) => [path, val(fieldId(path))])),
    });
  const changed = () => {
    const n = sweepRunCount(body());
    runCount.textContent = `${n} run${n === 1 ? "" : "s"}`;
    estimate.update(() => ({ sweep: body() }));
  };
  form.addEventListener("input", changed);
  form.addEventListener("change", changed);
  changed();
  replace(
    view,
    h(
      "section.page",
      h(
        "header.page-head",
        h(
          "div",
          h("h1", "New sweep"),
          h(
            "p.lede",
            "Every method × expert × seed as runs of the studio, trained group by group (one worker per method and expert), aggregated on the sweep's page.",
          ),
        ),
      ),
      form,
    ),
  );

  form.addEventListener("submit", async (e) => {
    e.preventDefault();
    for (const el of /** @type {NodeListOf<HTMLElement>} */ (form.querySelectorAll(".field-error"))) {
      el.hidden = true;
      el.textContent = "";
    }
    err.hidden = true;
    const request = body();
    const cost = await estimate.settle({ sweep: request });
    const ask = sweepConfirmText(request, schema.defaults, cost);
    if (ask && !(await confirmAction(ask))) return;
    try {
      const sweep = await sweepApi.create(request);
      notify(`Sweep #${sweep.id}: ${sweep.counts.total} runs queued`, "ok");
      location.hash = `#/sweeps/${sweep.id}`;
    } catch (error) {
      showFieldErrors(form, error);
      err.hidden = false;
      const message = /** @type {Error} */ (error).message;
      err.textContent = message;
      page.lastError = message;
    }
  });
  return () => estimate.dispose();
}
