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
      "Run page, “Remapping return”: the greedy evaluation return every eval_every environment steps of remapping, the ε-greedy training episodes as faint dots, the final return (mean of final_episodes greedy episodes) as a star, and the expert's and a random policy's returns as dashed reference lines.",
    where: "#/runs",
  },
  {
    id: "Fig. 1b",
    title: "Mode collapse: unique latent actions per batch",
    paper:
      "Number of unique latent actions the latent policy picks in a batch during the first 17% of latent policy learning. With deterministic demonstrations it drops to 1 early and never recovers: the forward model explains every transition with one latent action, which cannot be remapped to several real actions.",
    dashboard:
      "Run page, “Unique latent actions per batch”: the same signal, live. The red line at 1 is the collapse line; the collapse detector flags the run when a window of consecutive batches (collapse.window, 500 by default) stays at or below collapse.threshold.",
    where: "#/runs",
  },
  {
    id: "Table 1",
    title: "Are transitions a better mode prior than states?",
    paper:
      "Procrustes disparity between the distance matrix of expert states (or transitions s' − s) and the action-inequality matrix, 5,000 states: 0 means the same structure, 1 unrelated. Transitions are much closer to the actions than states everywhere except Acrobot (0.94).",
    dashboard:
      "Analysis page, “Table 1”, for the dataset analysed (needs ground-truth actions, which only the diagnostics read).",
    where: "#/datasets",
  },
  {
    id: "Fig. 3",
    title: "Distance matrices of states, transitions and actions",
    paper:
      "Pairwise distances of the first 200 LunarLander samples: states (left), transitions (middle) and expert actions (right, 1 where actions differ). The transition matrix resembles the action matrix; the state matrix does not.",
    dashboard: "Analysis page, the three heatmaps (first heatmap_samples samples).",
    where: "#/datasets",
  },
  {
    id: "Fig. 4",
    title: "Transitions cluster by action",
    paper:
      "Pong: transitions Δ = s' − s projected on two principal components, coloured by expert action, and the agglomerative clustering with 6 clusters. Clusters of similar transitions share an action, so the cluster labels are a good initialisation (the mode prior of ILPO-MP).",
    dashboard: "Analysis page, “Transitions PCA”: the same projection coloured by action and by the chosen clustering.",
    where: "#/datasets",
  },
  {
    id: "Fig. 5",
    title: "Task performance across seeds",
    paper:
      "LunarLander, Pong and Pong-from-pixels returns of ILPO, ILPO-MP and guided ILPO-MP from deterministic and noisy experts: mean across seeds with a spread band.",
    dashboard:
      "Compare page, “Return by method”: runs grouped by method and expert kind, mean and ±1 std band across seeds, in the paper's colours (ILPO blue/orange, ILPO-MP green/red).",
    where: "#/compare",
  },
  {
    id: "Fig. 7",
    title: "Choosing the number of latent actions",
    paper:
      "Procrustes disparity for 2–20 Ward clusters of the transitions: transitions vs clusters (dark red), states vs clusters (light blue) and clusters vs true actions (purple). The chosen number of clusters minimises the transitions-vs-clusters disparity (dashed red line); it needs no expert actions. If the curve stays near 1 for every k the data do not cluster (Acrobot, Sec. 6.2).",
    dashboard:
      "Analysis page, “Cluster-count selection”, with the chosen k marked and a button that starts ILPO-MP with that |Z|.",
    where: "#/datasets",
  },
  {
    id: "Fig. 8",
    title: "Per-seed performance: initialisation matters",
    paper:
      "MountainCar return for every seed. ILPO from deterministic data succeeds for one seed only, from noisy data for a few; ILPO-MP prevents the catastrophic failures.",
    dashboard: "Compare page, “Return per seed”: one line per run.",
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
];

/** @param {string} id */
export function figure(id) {
  return FIGURES.find((f) => f.id === id) || null;
}
