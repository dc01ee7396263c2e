// @ts-check
// What the analysis page and the collapse alert say about the chosen k (issue 29 item 2): the
// criterion that decided it by name, and its confidence. A low-confidence k never gets the
// green check, and every button that uses it says so. Pure: unit-tested in tests/js/.

/** The cluster-count criteria by name, as a reader knows them. */
/** @type {Record<string, string>} */
export const CRITERION_LABELS = {
  argmin: "the argmin of the transitions-vs-clusters disparity",
  first_local_min: "the first local minimum of the transitions-vs-clusters disparity",
  knee: "the knee of the transitions-vs-clusters disparity",
  stability: "the stability of the Ward cuts under subsampling",
  calinski_harabasz: "the Calinski–Harabasz score",
  silhouette: "the silhouette score",
  gap: "the gap statistic",
};

/** Short names, for a chart legend or a button. */
/** @type {Record<string, string>} */
export const CRITERION_SHORT = {
  argmin: "disparity argmin",
  first_local_min: "first local minimum",
  knee: "knee",
  stability: "stability",
  calinski_harabasz: "Calinski–Harabasz",
  silhouette: "silhouette",
  gap: "gap statistic",
};

/** @param {string | null | undefined} name */
export function criterionLabel(name) {
  return (name && CRITERION_LABELS[name]) || String(name || "the configured criterion").replaceAll("_", " ");
}

/**
 * The verdict of an analysis: its icon, level, headline and the mode-prior button's text.
 * @param {{chosen_k: number, criterion_name?: string, runner_up?: number|null, ambiguous?: boolean, flat?: boolean}} sel
 * @param {{clusterable?: boolean}} cl
 */
export function kVerdict(sel, cl) {
  const k = sel?.chosen_k;
  const by = criterionLabel(sel?.criterion_name);
  const low = Boolean(sel?.ambiguous || sel?.flat);
  const why = low
    ? `${by} picks k = ${k} with low confidence${sel?.runner_up != null ? ` (k = ${sel.runner_up} scores almost as well)` : ""}`
    : `${by} picks k = ${k}`;
  if (!cl?.clusterable)
    return {
      icon: "≈",
      level: "warn",
      low,
      head: "The transitions do not cluster: plain ILPO is recommended",
      why,
      button: `Start ILPO-MP with k = ${k}…`,
    };
  if (low)
    return {
      icon: "?",
      level: "warn",
      low,
      head: `The transitions cluster, but the number of clusters is uncertain: ${why}`,
      why,
      button: `Start ILPO-MP with k = ${k} (uncertain)…`,
    };
  return {
    icon: "✓",
    level: "ok",
    low,
    head: `The transitions cluster: a mode prior with ${k} latent actions should help`,
    why,
    button: `Start ILPO-MP with k = ${k}…`,
  };
}

/**
 * Where the mode prior's k comes from, for the collapse alert: the analysis, its criterion
 * and its confidence (an uncertain k is never used silently).
 * @param {number} analysisId
 * @param {{chosen_k: number, criterion_name?: string, runner_up?: number|null, ambiguous?: boolean, flat?: boolean}} sel
 */
export function kSource(analysisId, sel) {
  const v = kVerdict(sel, { clusterable: true });
  return { k: sel.chosen_k, low: v.low, source: `analysis #${analysisId}: ${v.why}` };
}
