// @ts-check
// Compare's toolbar: Group by (like for like by default: every config field that differs; the
// paper's method & expert; any config field), the x axis and the EMA smoothing, all kept in
// the URL (compare-data.js compareHash; smoothing also in localStorage), and Export CSV.
import { leaves } from "./columns.js";
import { clampSmoothing, configDiff, LIKE_GROUP, PAPER_GROUP, X_MODES } from "./compare-data.js";
import { h, replace } from "./dom.js";

/** @typedef {import("./compare-data.js").CompareOptions} CompareOptions */
/** @typedef {import("./api.js").Run} Run */

export const SMOOTH_KEY = "ilpoStudioCompareSmoothing";

/**
 * The smoothing the page opens with: the URL's, else the stored one, else off.
 * @param {Record<string, string | undefined>} query
 */
export function initialSmoothing(query) {
  let stored = null;
  try {
    stored = localStorage.getItem(SMOOTH_KEY);
  } catch {
    /* private mode */
  }
  return clampSmoothing(query.smooth ?? stored);
}

const BUILTIN_GROUPS = () => [
  h("option", { value: LIKE_GROUP }, "config: every field that differs (like for like)"),
  h("option", { value: PAPER_GROUP }, "method & expert (paper)"),
];

/**
 * The toolbar; `onChange` runs after any option changed (opts is updated in place).
 * @param {CompareOptions} opts
 * @param {{ onChange: () => void, onExport: () => void }} handlers
 */
export function compareControls(opts, { onChange, onExport }) {
  const groupSel = h("select.input", { name: "group", "aria-label": "Group runs by" }, BUILTIN_GROUPS());
  const xSel = h(
    "select.input",
    { name: "x", "aria-label": "x axis" },
    Object.entries(X_MODES).map(([k, m]) => h("option", { value: k }, m.label)),
  );
  xSel.value = opts.x;
  const smoothInput = h("input", {
    type: "range",
    min: 0,
    max: 0.99,
    step: 0.01,
    value: opts.smoothing,
    "aria-label": "Smoothing (EMA)",
    name: "smooth",
  });
  /** @param {number} v */
  const smoothText = (v) => (v ? v.toFixed(2) : "off");
  const smoothValue = h("span.mono", smoothText(opts.smoothing));
  const exportBtn = h(
    "button.btn.btn-ghost",
    { type: "button", "data-action": "export-csv", title: "The curves this page draws, as CSV" },
    "Export CSV",
  );

  groupSel.addEventListener("change", () => {
    opts.group = groupSel.value;
    onChange();
  });
  xSel.addEventListener("change", () => {
    opts.x = xSel.value;
    onChange();
  });
  smoothInput.addEventListener("input", () => {
    opts.smoothing = Number(smoothInput.value);
    smoothValue.textContent = smoothText(opts.smoothing);
    try {
      localStorage.setItem(SMOOTH_KEY, String(opts.smoothing));
    } catch {
      /* the URL keeps it */
    }
    onChange();
  });
  exportBtn.addEventListener("click", onExport);

  /**
   * The Group-by choices of these runs: the built-ins, the fields that differ, then the others.
   * @param {Run[]} runs
   */
  function fillGroupOptions(runs) {
    const diff = configDiff(runs)
      .map((d) => d.path)
      .filter((p) => p !== "seed");
    const all = new Set();
    for (const r of runs) for (const [p] of leaves(r.config)) all.add(p);
    const rest = [...all].filter((p) => !diff.includes(p) && p !== "seed").sort();
    /**
     * @param {string} label
     * @param {string[]} paths
     */
    const group = (label, paths) =>
      paths.length
        ? h(
            "optgroup",
            { label },
            paths.map((p) => h("option", { value: p }, p)),
          )
        : null;
    replace(groupSel, BUILTIN_GROUPS(), group("Fields that differ", diff), group("Other config fields", rest));
    if (![...groupSel.options].some((o) => o.value === opts.group))
      groupSel.append(h("option", { value: opts.group }, opts.group));
    groupSel.value = opts.group;
  }

  const toolbar = h(
    "div.toolbar.compare-toolbar",
    h("label.control", h("span", "Group by"), groupSel),
    h("label.control", h("span", "x axis"), xSel),
    h("label.control", h("span", "Smoothing (EMA)"), smoothInput, smoothValue),
  );
  return { toolbar, exportBtn, fillGroupOptions };
}
