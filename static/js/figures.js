// @ts-check
// What each chart shows and which figure of the paper it mirrors (Struckmeier & Kyrki,
// "ILPO-MP: Mode Priors Prevent Mode Collapse when Imitating Latent Policies from
// Observations"). Used by the chart captions and the Guide page.

export const PAPER =
  "Struckmeier & Kyrki, ILPO-MP: Mode Priors Prevent Mode Collapse when Imitating Latent Policies from Observations";

export const FIGURES = [
  {
    id: "Fig. 1a",
    title: "Task performance: remapping return against environment steps",
    paper:
      "MountainCar return of ILPO learned from deterministic (blue) and noisy (orange) expert demonstrations while the latent policy is remapped to real actions; dashed lines are the experts' returns. From deterministic data ILPO performs like a random policy (−200): the task is not learned.",
    dashboard:
      "Run page, “Remapping return”: the greedy evaluation return every eval_every environment steps of remapping, the ε-greedy training episodes as faint dots, the final return (mean of final_episodes greedy episodes) as a star, the expert's return as a dashed and a random policy's as a dotted reference line. The verdict card above the charts says first what the run achieved: its normalized score (return − random) / (expert − random), 1 at the expert's level, 0 at a random policy's. A sweep's page draws the same curve per (method, expert) as a mean ± std band across seeds.",
    where: "#/runs",
  },
  {
    id: "Fig. 1b",
    title: "Mode collapse: unique latent actions per batch",
    paper:
      "Number of unique latent actions the latent policy picks in a batch during the first 17% of latent policy learning. With deterministic demonstrations it drops to 1 early and never recovers: the forward model explains every transition with one latent action, which cannot be remapped to several real actions.",
    dashboard:
      "Run page, “Unique latent actions per batch”: the same signal, live, with the red collapse line at collapse.threshold (1) and a dotted line at |Z|. The detector raises a collapse when a whole window of consecutive batches (collapse.window, 500) stays at the line, or when a quorum (collapse.quorum, 2) of the window signals on “Collapse signals” (perplexity, dead latents, mutual information, mode separation) is flagged for collapse.patience windows; the alert card then shows the evidence and offers to stop the run or to start ILPO-MP instead. The verdict card judges the whole latent phase (healthy, intermittent, recovered, collapsed), never the last batch alone. Compare and a sweep's page draw the same curve for every run or seed.",
    where: "#/runs",
  },
  {
    id: "Table 1",
    title: "Are transitions a better mode prior than states?",
    paper:
      "Procrustes disparity between the distance matrix of expert states (or transitions s' − s) and the action-inequality matrix, 5,000 states: 0 means the same structure, 1 unrelated. Transitions are much closer to the actions than states everywhere except Acrobot (0.94).",
    dashboard:
      "Analysis page, “State–action vs transition–action disparity”: the two disparities of the dataset analysed beside the paper's for the same environment, and why they differ (sample count, the shipped expert, one recording seed). It needs ground-truth actions, which only the diagnostics read.",
    where: "#/datasets",
  },
  {
    id: "Fig. 3",
    title: "Distance matrices of states, transitions and actions",
    paper:
      "Pairwise distances of the first 200 LunarLander samples: states (left), transitions (middle) and expert actions (right, 1 where actions differ). The transition matrix resembles the action matrix; the state matrix does not.",
    dashboard:
      "Analysis page, “Distance matrices: states, transitions, actions”: the three heatmaps of the first heatmap_samples (200) samples.",
    where: "#/datasets",
  },
  {
    id: "Fig. 4",
    title: "Transitions cluster by action",
    paper:
      "Pong: transitions Δ = s' − s projected on two principal components, coloured by expert action, and the agglomerative clustering with 6 clusters. Clusters of similar transitions share an action, so the cluster labels are a good initialisation (the mode prior of ILPO-MP).",
    dashboard:
      "Analysis page, “Transitions PCA, by action and by cluster”: the same projection coloured by expert action and by the clustering at the chosen k.",
    where: "#/datasets",
  },
  {
    id: "Fig. 5",
    title: "Task performance across seeds",
    paper:
      "LunarLander, Pong and Pong-from-pixels returns of ILPO, ILPO-MP and guided ILPO-MP from deterministic and noisy experts: mean across seeds with a spread band.",
    dashboard:
      "Compare page, “Return by group (mean ± std across seeds)”: one chart per environment, runs grouped by method and expert kind in the paper's colours (ILPO blue/orange, ILPO-MP green/red) or by any config field (Group by), mean and ±1 std band across seeds. A sweep's page draws the same per (method, expert), with its table of final returns and the seed-level card (every seed's final return, IQM, performance profiles, P(X > Y)).",
    where: "#/compare",
  },
  {
    id: "Fig. 7",
    title: "Choosing the number of latent actions",
    paper:
      "Procrustes disparity for 2–20 Ward clusters of the transitions: transitions vs clusters (dark red), states vs clusters (light blue) and clusters vs true actions (purple). The chosen number of clusters minimises the transitions-vs-clusters disparity (dashed red line); it needs no expert actions. If the curve stays near 1 for every k the data do not cluster (Acrobot, Sec. 6.2).",
    dashboard:
      "Analysis page, “Cluster-count selection”: the disparity curves against k with the chosen k marked and the deciding criterion's scores on the right axis, beside ILPO-MP's measured final return against k for that environment. “Start ILPO-MP with k = N” opens the New-run form filled in (method, |Z|, dataset); it starts nothing.",
    where: "#/datasets",
  },
  {
    id: "Fig. 8",
    title: "Per-seed performance: initialisation matters",
    paper:
      "MountainCar return for every seed. ILPO from deterministic data succeeds for one seed only, from noisy data for a few; ILPO-MP prevents the catastrophic failures.",
    dashboard:
      "Compare page, “Return per run”: one line per run; “Final return per run” shows every run's final return. A sweep's page draws one thin line per seed under each band, and its seed-level card every seed's final return.",
    where: "#/compare",
  },
];

export const TERMS = [
  [
    "Mode collapse",
    "The latent forward model G(s' | s, z) explains the data with one latent action, so the latent policy always picks the same z: nothing is left to map to several real actions. Seen as unique latents per batch dropping to 1 (Fig. 1b) and a return no better than random (Fig. 1a).",
  ],
  [
    "L_min (Eq. 5)",
    "min over z of ‖Δ − G(s, z)‖²: only the best latent's prediction is trained. If one z wins every sample of a batch the others never learn (Eq. 11).",
  ],
  ["L_exp (Eq. 6)", "‖Δ − Σ_z π(z|s) G(s, z)‖²: trains the latent policy to weigh the predictions."],
  ["L_pretrain (Eq. 9)", "ILPO-MP's pre-training on cluster pseudo-labels z¹: dynamics term plus policy term."],
  ["Guided (Eq. 10)", "(1 − e/N)·L_pre + L_exp + L_min: the pre-training term decays over the epochs."],
  [
    "Remapping",
    "A small network learns P(a | z) from a few environment steps with ε-greedy exploration; the return is measured with greedy episodes.",
  ],
  [
    "Normalized score",
    "(return − random) / (expert − random): 1 at the expert's level, 0 at a random policy's. Green from 0.8, red up to 0.2. A run that did not collapse but scores at random level failed elsewhere (remapping, data).",
  ],
  [
    "Collapse verdict",
    "Computed once from every batch of the latent phase: healthy, intermittent (often at the line, never a whole window), recovered (flagged, healthy again at the end), collapsed (still collapsed at the end), uninformative (diverse latents that carry nothing) or not-run.",
  ],
  [
    "IQM, performance profile, P(X > Y)",
    "Seed-level statistics of a sweep or Compare: the interquartile mean (mean of the middle 50 % of seeds), the fraction of seeds above each normalized score, and the chance that a seed of one group ends above a seed of another (0.5: no difference), each with a 95 % bootstrap interval.",
  ],
];

/** The pages, in the order of the header, and what each is for. */
export const PAGES = [
  [
    "#/runs",
    "Runs",
    "Every run, live: outcome (score · return), collapse verdict, progress; filter, sort, choose columns, compare.",
  ],
  [
    "#/new",
    "New run",
    "A run (one per seed) from the paper's defaults or a preset; the cost estimate under the form follows every change and the form asks before starting more than an hour of worker time or more than 12 runs.",
  ],
  ["#/datasets", "Datasets", "Recordings and uploads; analyse one (Table 1, Figs. 3, 4, 7) or train on it."],
  ["#/compare", "Compare", "Runs side by side, one environment per chart: groups, seeds, config diff, smoothing, CSV."],
  [
    "#/sweeps",
    "Sweeps",
    "The paper's protocol as one object (methods × experts × seeds); its page aggregates the seeds live (Figs. 1b, 5, 8). The form counts the runs and estimates their cost before anything is queued.",
  ],
  ["#/paper", "Paper", "Every claim of the paper with our verdict and the sweep it rests on."],
];

/** @param {string} id */
export function figure(id) {
  return FIGURES.find((f) => f.id === id) || null;
}
