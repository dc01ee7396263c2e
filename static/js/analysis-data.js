// @ts-check
// The datasets and analysis pages' data, pure: what analysis.json holds (its types: the
// worker writes it, ilpo.diagnostics.selection.analyze_dataset, not the service's schema), the
// words of a dataset and an analysis row, Table 1's reference and why it differs, the New-run
// link of an analysis. Unit-tested in tests/js/analysis-data.test.js.
import { fmtDuration, fmtNum } from "./format.js";

/** @typedef {import("../types/api").DatasetPublic} DatasetPublic */
/** @typedef {import("../types/api").AnalysisPublic} AnalysisPublic */
/** @typedef {import("../types/api").ReturnVsK} ReturnVsK */
/** One criterion's choice of k (ilpo.diagnostics.kcriteria.KChoice). @typedef {{ criterion: string, description?: string, k: number, runner_up: number | null, ks: number[], scores: number[], better: "lower" | "higher", margin: number, flat: boolean, ambiguous: boolean, warnings?: string[] }} KChoice */
/** @typedef {{ env_id?: string | null, expert?: string | null, noise?: number | string | null, seed?: number, size?: number, samples?: number, obs_shape?: number[], n_episodes?: number, has_actions?: boolean, n_actions?: number | null, path?: string }} AnalysedDataset */
/** @typedef {{ k: number[], transitions_vs_clusters: number[], states_vs_clusters?: number[] | null, clusters_vs_actions?: number[] | null, chosen_k: number, criterion?: string, criterion_name?: string, runner_up?: number | null, margin?: number, flat?: boolean, ambiguous?: boolean, cluster_sizes?: number[] }} Selection */
/** @typedef {{ clusterable?: boolean, message?: string, threshold?: number, recommendation?: string }} Clusterability */
/** @typedef {{ x: number[], y: number[], actions?: number[] | null, clusters?: number[] | null, k?: number, samples: number, explained_variance_ratio?: number[] }} PcaFigure */
/** @typedef {{ states?: number[][] | null, transitions?: number[][] | null, actions?: number[][] | null, samples: number }} DistanceMatrices */
/** @typedef {{ state_action: number, transition_action: number, samples: number }} Table1 */
/**
 * `GET /api/analyses/{id}/result`: analysis.json.
 * @typedef {object} AnalysisResult
 * @property {AnalysedDataset} [dataset]
 * @property {Record<string, unknown>} [config]
 * @property {Table1 | null} [table1]
 * @property {Selection} selection
 * @property {KChoice} [evidence]
 * @property {Record<string, KChoice>} [criteria]
 * @property {Clusterability} [clusterability]
 * @property {{ pca?: PcaFigure, distance_matrices?: DistanceMatrices }} [figures]
 * @property {string[]} [notes]
 * @property {Record<string, number>} [timings_s]
 */

/** Table 1 of the paper (5,000 states), for reference next to the dataset's own values
 * (ilpo.paper.tables.PAPER_TABLE1; a test keeps the two equal). */
/** @type {Record<string, [number, number]>} */
export const PAPER_TABLE1 = {
  "Acrobot-v1": [0.99, 0.94],
  "CartPole-v1": [0.93, 0.003],
  "MountainCar-v0": [0.66, 0.61],
  "LunarLander-v3": [0.9, 0.42],
  "ilpo/Wimblepong-v0": [0.99, 0.64],
};

/**
 * A dataset's expert in words: "noisy (0.2)", "deterministic", or null.
 * @param {Record<string, unknown> | null | undefined} meta
 * @param {"paren" | "space"} [style]  "noisy (0.2)" or "noisy 0.2"
 */
export function expertText(meta, style = "paren") {
  const m = meta || {};
  if (!m.expert) return null;
  if (m.expert !== "noisy") return String(m.expert);
  return style === "paren" ? `noisy (${m.noise})` : `noisy ${m.noise}`;
}

/**
 * "CartPole-v1 · noisy (0.2) expert · 5,000 transitions".
 * @param {Pick<DatasetPublic, "env_id" | "size" | "meta">} d
 */
export function datasetLabel(d) {
  const expert = expertText(d.meta);
  return [
    d.env_id || "unknown env",
    expert ? `${expert} expert` : null,
    d.size ? `${fmtNum(d.size)} transitions` : null,
  ]
    .filter(Boolean)
    .join(" · ");
}

/**
 * What an analysis analysed, for its row: the dataset of its summary, else its recording or file.
 * @param {AnalysisPublic} a
 */
export function analysisWhat(a) {
  const ds = /** @type {AnalysedDataset} */ (a.summary?.dataset || {});
  const rec = /** @type {{ env?: string, expert?: string, size?: number } | undefined} */ (a.config?.recording);
  if (ds.env_id)
    return `${ds.env_id}${ds.expert ? ` · ${ds.expert}` : ""} · ${fmtNum(ds.samples ?? ds.size)} transitions`;
  if (rec) return `record ${rec.env} · ${rec.expert} · ${fmtNum(rec.size)}`;
  const path = a.config?.dataset_path;
  return (typeof path === "string" && path.split("/").pop()) || "–";
}

/**
 * The analysis page's progress words.
 * @param {AnalysisPublic} job
 */
export function analysisStatusText(job) {
  if (job.status === "queued") return "waiting for a worker";
  if (job.status === "running") return `${job.progress?.phase || "starting"}…`;
  if (job.finished_at && job.started_at) return `${job.status} after ${fmtDuration(job.finished_at - job.started_at)}`;
  return job.status;
}

/**
 * A Procrustes disparity as Table 1 prints it.
 * @param {number | null | undefined} v
 */
export function fmtDisp(v) {
  if (v === null || v === undefined) return "–";
  const x = Math.max(0, v);
  return x < 0.01 ? x.toPrecision(2) : x.toFixed(3);
}

/**
 * A share of the variance: "42%", "3.1%".
 * @param {number | null | undefined} ratio
 */
export function share(ratio) {
  const p = (ratio || 0) * 100;
  return p >= 10 || p === 0 ? `${Math.round(p)}%` : `${p.toPrecision(2)}%`;
}

/**
 * The variance the first two principal components explain.
 * @param {number[] | null | undefined} ratios
 */
export function pct(ratios) {
  if (!ratios || !ratios.length) return "?";
  return share(ratios[0] + (ratios[1] || 0));
}

/** @param {string} s */
export function capital(s) {
  return s ? s[0].toUpperCase() + s.slice(1) : s;
}

/**
 * Why this dataset's Table 1 values differ from the paper's: what is not the same.
 * @param {Table1} t1
 * @param {[number, number]} paper
 * @param {AnalysedDataset} ds
 */
export function table1Why(t1, paper, ds) {
  const reasons = [];
  if (t1.samples && t1.samples !== 5000)
    reasons.push(
      `${fmtNum(t1.samples)} samples instead of the paper's 5,000 (Procrustes disparities shift with the sample)`,
    );
  reasons.push("the shipped PPO expert instead of the paper's experts (other policies visit other states)");
  if (ds.expert === "noisy") reasons.push("a noisy expert (random actions blur the state–action structure)");
  reasons.push("one recording seed");
  const d = Math.max(Math.abs(t1.state_action - paper[0]), Math.abs(t1.transition_action - paper[1]));
  const same = t1.transition_action < t1.state_action === paper[1] < paper[0];
  return `Why the values differ from the paper's: ${reasons.join("; ")}. The largest difference is ${fmtDisp(d)}; ${same ? "the ordering (transitions closer to the actions than states, or not) is the paper's" : "the ordering differs from the paper's: read the verdict with care"}.`;
}

/**
 * The caption of the measured return-vs-k chart: its protocol and references.
 * @param {ReturnVsK} rvk
 */
export function returnCaption(rvk) {
  const ref = [
    rvk.paper_k ? `paper's Table 2 k = ${rvk.paper_k}` : null,
    rvk.random_return != null ? `random policy ${rvk.random_return.toFixed(0)}` : null,
    rvk.expert_return != null ? `expert ${rvk.expert_return.toFixed(0)}` : null,
  ]
    .filter(Boolean)
    .join(", ");
  return `Measured for ${rvk.env} (${rvk.expert} expert) by experiments/k_grid.py, ${rvk.protocol}; mean ± std over seeds${rvk.complete ? "" : " (partial: the experiment has not measured every k yet)"}. ${ref}. This is the studio's recording, not necessarily this dataset.`;
}

/**
 * The New-run config that uses this analysis: the same data file (or the same recording),
 * its expert, and |Z| = `latents` when given.
 * @param {AnalysedDataset} ds  the result's dataset
 * @param {Record<string, unknown> | undefined} jobConfig  the analysis job's config
 * @param {string | null | undefined} datasetPath  the dataset's path as the studio lists it
 * @param {string} method
 * @param {number | null} latents
 * @returns {Record<string, unknown>}
 */
export function runConfigFor(ds, jobConfig, datasetPath, method, latents) {
  /** @type {Record<string, unknown>} */
  const cfg = { env: ds.env_id, method };
  if (latents) cfg.latents = latents;
  const rec = /** @type {{ size?: number, seed?: number, noise?: unknown, expert?: string } | undefined} */ (
    jobConfig?.recording
  );
  if (datasetPath) cfg.dataset = datasetPath;
  else if (rec) Object.assign(cfg, { dataset_size: rec.size, dataset_seed: rec.seed, noise: rec.noise });
  const expert = ds.expert || rec?.expert;
  if (expert === "deterministic" || expert === "noisy") cfg.expert = expert;
  return cfg;
}

/**
 * The New-run form's link, prefilled with `cfg`.
 * @param {Record<string, unknown>} cfg
 */
export function formLink(cfg) {
  return `#/new?${new URLSearchParams(Object.entries(cfg).map(([k, v]) => [k, String(v)]))}`;
}

/**
 * The link of "Train on it": the New-run form with this dataset file, its env and expert.
 * @param {Pick<DatasetPublic, "env_id" | "path" | "meta">} d
 */
export function trainLink(d) {
  const expert = d.meta?.expert;
  return `#/new?env=${encodeURIComponent(d.env_id || "")}&dataset=${encodeURIComponent(d.path)}${expert ? `&expert=${expert}` : ""}`;
}
