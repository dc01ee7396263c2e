// @ts-check
// Form labels for config fields (issue 29 item 14): words a researcher reads, not pydantic's
// title-cased identifiers ("Lr", "Mi Below"). Pure: unit-tested in tests/js/.

/** @type {Record<string, string>} */
const NAMES = {
  lr: "Learning rate",
  beta1: "Adam β1",
  batch_size: "Batch size",
  epochs: "Epochs",
  steps: "Steps",
  epsilon: "Exploration ε",
  eval_every: "Evaluate every (steps)",
  eval_episodes: "Evaluation episodes",
  final_episodes: "Final evaluation episodes",
  replay_size: "Replay size",
  dataset_size: "Dataset size (transitions)",
  dataset_seed: "Dataset seed",
  log_every: "Log every (steps)",
  threads: "CPU threads",
  threshold: "Collapse threshold (latent actions)",
  window: "Detector window (batches)",
  quorum: "Signals needed (quorum)",
  patience: "Patience (windows)",
  warmup: "Warm-up (steps)",
  dead_after: "Dead after (steps unchosen)",
  effective_latents_below: "Effective latents below",
  mi_below: "Mutual information below (× log|Z|)",
  separation_below: "Mode separation below",
  gap_above: "Choice–winner gap above",
  probe_nmi_below: "Probe NMI below",
  probe_size: "Probe size",
  probe_every: "Probe every (steps)",
  on_collapse: "On collapse",
  signals: "Voting signals",
  noise: "Expert noise",
  // the collapse detector's signals (the run page's alert and verdict)
  probe_nmi: "Probe NMI (expert actions)",
  choice_winner_gap: "Choice–winner gap (TV)",
  mode_separation: "Mode separation of G",
  unique_latents: "Unique latent actions per batch",
};

/**
 * The label of config field `path` ("latent.lr"); the schema's own title otherwise.
 * @param {string} path
 * @param {string | null} [title]
 */
export function fieldLabel(path, title) {
  const name = String(path).split(".").pop() || "";
  if (NAMES[name]) return NAMES[name];
  const text = String(title || name).replaceAll("_", " ");
  return text ? text[0].toUpperCase() + text.slice(1).toLowerCase() : text;
}
