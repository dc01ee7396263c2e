// @ts-check
// The New-run form's pure parts (no DOM, no fetch; node-tested in tests/js/newrun.test.js):
// presets, texts, seeds, field values and the request body they make.

/** An emptied number field: an error, never a silent fallback to the server's default. */
export const EMPTY = Symbol("empty");

/** @typedef {import("./api.js").JsonSchemaProperty} JsonSchemaProperty */
/** A field's kind, as the form reads it from the schema. @typedef {"int" | "float" | "bool" | "string" | string} FieldKind */

/** @type {Record<string, { label: string, title: string, values: Record<string, number> }>} */
export const PRESETS = {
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

/** Schema properties with a control of their own (not generic budget fields). */
export const SPECIAL = new Set([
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

/** Fields the request body gets from their own controls, not from `parseField`. */
export const OWN_CONTROLS = new Set(["seed", "latents", "dataset", "name"]);

/** @type {Record<string, string>} */
export const METHOD_TEXT = {
  ilpo: "Edwards et al. (2019): a latent policy and a latent forward model learned together (Eqs. 5, 6), then remapped to real actions. Prone to mode collapse from deterministic experts.",
  "ilpo-mp":
    "Clusters the expert transitions (Ward) and pre-trains on the cluster labels as a mode prior (Algorithm 1, Eq. 9) before ILPO's latent learning.",
  guided:
    "ILPO-MP plus the pre-training term during latent learning, decaying as 1 − e/N (Eq. 10): guards against late collapse.",
};

/** @type {Record<string, string>} */
export const GROUP_TEXT = {
  pretrain:
    "ILPO-MP and guided only: fits the latent policy and the forward model to the cluster pseudo-labels (Eq. 9).",
  latent: "Learns the latent policy and the latent forward model from state-only data (Eqs. 5, 6; guided: Eq. 10).",
  remap: "Maps latent to real actions with a few environment interactions, then evaluates greedily.",
  collapse: "Flags mode collapse from the unique latent actions per batch (paper Fig. 1b).",
};

/** @type {Record<string, string>} */
const GROUP_NAMES = {
  pretrain: "Pre-training (Eq. 9)",
  latent: "Latent policy learning",
  remap: "Action remapping & evaluation",
  collapse: "Collapse detector",
};

/** `0`, `0,1,2`, `0-4` (or `0..4`) as distinct seeds; throws with the reason.
 * @param {unknown} text
 * @returns {number[]}
 */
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

/** How many runs the seeds field starts (1 while it does not parse).
 * @param {unknown} text
 */
export function seedCount(text) {
  try {
    return parseSeeds(text).length;
  } catch {
    return 1;
  }
}

/** The submit button's words for that many runs.
 * @param {number} n
 */
export function submitLabel(n) {
  return n > 1 ? `Start ${n} runs` : "Start run";
}

/** A schema property, its `$ref` followed.
 * @param {JsonSchemaProperty | undefined} prop
 * @param {Record<string, any>} defs  the schema's `$defs`
 * @returns {JsonSchemaProperty | undefined}
 */
export function resolveRef(prop, defs) {
  if (typeof prop?.$ref === "string") return defs[prop.$ref.split("/").pop() ?? ""];
  return prop;
}

/** Docstring markup (``code``) as plain text.
 * @template {string | null | undefined} T
 * @param {T} text
 * @returns {string | T}
 */
export function plain(text) {
  return text
    ? String(text)
        .replace(/``([^`]+)``/g, "$1")
        .replace(/\s*\n\s*/g, " ")
    : text;
}

/** @param {unknown} v */
export function fmtDefault(v) {
  if (v === null) return "none";
  if (Array.isArray(v)) return v.join(", ");
  if (typeof v === "number") return v >= 10000 ? v.toLocaleString("en-US") : String(v);
  return String(v);
}

/**
 * @param {string} name
 * @param {{ title?: string }} prop
 * @param {{ title?: string }} target
 */
export function prettyGroup(name, prop, target) {
  return GROUP_NAMES[name] || target.title || prop.title || name;
}

/**
 * A field's raw value as the request sends it: numbers parsed (an emptied number field with
 * a default is `EMPTY`, without one `undefined`: not sent), text empty as null.
 * @param {FieldKind} kind
 * @param {string | boolean} raw  a control's value (a checkbox: checked)
 * @param {unknown} def  the default
 * @returns {unknown}
 */
export function parseValue(kind, raw, def) {
  if (kind === "int" || kind === "float") {
    if (raw === "") return def === null || def === undefined ? undefined : EMPTY;
    const n = Number(raw);
    return Number.isFinite(n) ? n : raw; // the server explains what is wrong with it
  }
  if (kind === "bool") return !!raw;
  if (kind === "string") return raw === "" ? null : raw;
  return raw;
}

/** Sets `a.b.c` in a nested object.
 * @template {Record<string, any>} B
 * @param {B} body
 * @param {string} path
 * @param {unknown} value
 * @returns {B}
 */
export function setPath(body, path, value) {
  const parts = path.split(".");
  /** @type {Record<string, any>} */
  let o = body;
  for (const p of parts.slice(0, -1)) o = o[p] = o[p] || {};
  o[parts[parts.length - 1]] = value;
  return body;
}

/** |Z| from its mode select and number: null (the actions), auto, paper, or the number.
 * @param {string} mode
 * @param {string} numberText
 * @returns {number | string | null}
 */
export function latentsValue(mode, numberText) {
  if (mode === "auto" || mode === "paper") return mode;
  if (mode !== "custom") return null;
  if (numberText === "") return "";
  const n = Number(numberText);
  return Number.isInteger(n) ? n : numberText;
}

/** The |Z| mode a value selects: [mode, number text].
 * @param {unknown} value
 * @returns {[string, string]}
 */
export function latentsMode(value) {
  if (value === null || value === undefined || value === "" || value === "default") return ["default", ""];
  if (String(value) === "auto" || String(value) === "paper") return [String(value), ""];
  return ["custom", String(value)];
}

/** The field a 422 `loc` names: its longest prefix that is a field, or null.
 * @param {(string | number)[]} loc
 * @param {(path: string) => boolean} has
 */
export function fieldForLoc(loc, has) {
  for (let n = loc.length; n > 0; n -= 1) {
    const candidate = loc.slice(0, n).join(".");
    if (has(candidate)) return candidate;
  }
  return null;
}

/** A run's config flattened to [path, value] (nested groups as `a.b`).
 * @param {object | null | undefined} config
 * @param {string} [prefix]
 * @returns {[string, unknown][]}
 */
export function flatten(config, prefix = "") {
  /** @type {[string, unknown][]} */
  const out = [];
  for (const [k, v] of Object.entries(config || {})) {
    if (v && typeof v === "object" && !Array.isArray(v)) out.push(...flatten(v, `${prefix}${k}.`));
    else out.push([prefix + k, v]);
  }
  return out;
}

/** Each seed's display name: `name-s<seed>` when several runs share a name.
 * @param {string | undefined} name
 * @param {number} seed
 * @param {number} count
 */
export function runName(name, seed, count) {
  return count > 1 && name ? `${name}-s${seed}` : name;
}

/** Whether a field is a budget (presets set it, changes are highlighted).
 * @param {string} path
 */
export function isBudget(path) {
  return path.includes(".") || path === "dataset_size" || path === "log_every";
}
