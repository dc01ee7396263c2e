// Issue 29 on the run page: every logged metric drawn (item 5), something moving on the first
// screen while ILPO-MP clusters and pre-trains (item 6), one collapse onset step (item 10),
// the notification hint, whole-number count axes and labels instead of identifiers (item 14).
import assert from "node:assert/strict";
import { test } from "node:test";
import { notifyOffer } from "../../static/js/alerts.js";
import {
  collapseAlertSentence,
  collapseOnset,
  collapseRows,
  eventWords,
  evidenceLines,
  inWords,
  runVerdict,
} from "../../static/js/outcome.js";
import { runHash } from "../../static/js/run-controls.js";
import {
  chartOrder,
  countAxis,
  isIlpoRun,
  keyLabel,
  leadChart,
  namespacePanels,
  nsPanelTitle,
  panelsParam,
  parsePanels,
  phaseNow,
  phaseSteps,
  pickerGroups,
  rightAxisKeys,
  serializePanels,
  signalAxes,
} from "../../static/js/run-panels-data.js";

// what ILPO's own panels draw (run-charts.js's specs), for the tests
const ILPO_DRAWN =
  /^(latent\/(unique_latents|usage\/\d+|min_wins\/\d+|loss_\w+|perplexity)|pretrain\/loss_\w+|eval\/return)$/;
const drawn = (k) => ILPO_DRAWN.test(k);
const external = { id: 4, external: true, method: "ppo", status: "running", progress: {} };

test("item 5: the keys no ILPO panel draws get one panel per namespace, ILPO's namespaces first", () => {
  // an external run's own metrics (issue 29: train/loss and train/lr were never drawn)
  assert.deepEqual(namespacePanels(["train/lr", "train/loss"], drawn), [
    { id: "ns-train", ns: "train", keys: ["train/loss", "train/lr"] },
  ]);
  const keys = ["zeta/x", "latent/unique_latents", "latent/epoch", "latent/idle/10", "latent/idle/2", "eval/return"];
  keys.push("eval/mean_return", "pretrain/epoch", "loose", "latent/usage/0");
  const panels = namespacePanels(keys, drawn);
  assert.deepEqual(
    panels.map((p) => p.ns),
    ["pretrain", "latent", "eval", "", "zeta"],
  );
  assert.deepEqual(panels[1].keys, ["latent/epoch", "latent/idle/2", "latent/idle/10"]);
  // nothing ILPO's panels draw is drawn twice
  assert.ok(!panels.some((p) => p.keys.some(drawn)));
  assert.equal(nsPanelTitle("train", false), "train/… metrics");
  assert.equal(nsPanelTitle("latent", true), "Other latent learning metrics (latent/…)");
  assert.equal(keyLabel("train/loss"), "loss");
  assert.equal(keyLabel("latent/alarm"), "collapse alarm (1 = raised)");
  assert.deepEqual(
    pickerGroups(["train/lr", "latent/x", "train/loss"]).map((g) => g.ns),
    ["latent", "train"],
  );
});

test("item 5: an external run of another method is not ILPO's: no phase checklist, nothing ticked", () => {
  assert.equal(isIlpoRun(external, ["train/loss", "eval/episode_return"]), false);
  assert.equal(isIlpoRun({ ...external, method: null }, ["latent/unique_latents"]), true);
  assert.equal(isIlpoRun({ ...external, method: "ilpo-mp" }, []), true);
  assert.equal(isIlpoRun({ status: "running", method: "ilpo" }, []), true); // managed
  assert.equal(phaseSteps({ ...external, status: "succeeded" }, ["train/loss"]), null);
  // an external ILPO run ticks only the phases it reported, even once it succeeded
  const ilpoRun = { ...external, method: "ilpo", status: "succeeded", summary: {} };
  const steps = phaseSteps(ilpoRun, ["latent/unique_latents"]);
  assert.deepEqual(
    steps.map((s) => [s.phase, s.state]),
    [
      ["dataset", "unreported"],
      ["latent", "done"],
      ["remap", "unreported"],
      ["eval", "unreported"],
    ],
  );
  // a managed run that succeeded ran every phase of its method
  const managed = phaseSteps({ method: "ilpo-mp", status: "succeeded", progress: {} }, []);
  assert.equal(managed.length, 6);
  assert.ok(managed.every((s) => s.state === "done"));
  const running = phaseSteps({ method: "ilpo-mp", status: "running", progress: { phase: "pretrain", fraction: 0.4 } });
  assert.deepEqual(
    running.map((s) => s.state),
    ["done", "done", "current", "pending", "pending", "pending"],
  );
  assert.equal(running[2].fraction, 0.4);
  // the verdict card makes no ILPO promise to such a run
  const v = runVerdict(external, { ilpo: false });
  assert.equal(v.head, "External run");
  assert.ok(v.plain && !/collapse/i.test(v.text), v.text);
});

test("item 5: the user's panels survive the address (reload, share), whatever their keys hold", () => {
  const panels = [["train/loss", "train/lr"], ["odd,key;with%signs"], ["eval/x"]];
  assert.deepEqual(parsePanels(serializePanels(panels)), panels);
  const hash = runHash(7, 0.6, panels);
  assert.ok(hash.startsWith("#/runs/7?smooth=0.6&panels=train/loss,train/lr;"), hash);
  const query = new URLSearchParams(hash.split("?")[1]);
  assert.deepEqual(parsePanels(query.get("panels")), panels);
  assert.equal(query.get("smooth"), "0.6");
  assert.equal(runHash(7, 0, []), "#/runs/7");
  assert.equal(panelsParam([["a/b"]]), "a/b");
  // empty, blank and repeated panels are dropped; repeated keys within one panel too
  assert.deepEqual(parsePanels(";a/b,,a/b; ;a/b"), [["a/b"]]);
  assert.deepEqual(parsePanels(undefined), []);
});

test("item 5: a key far smaller than the others (a learning rate) gets the right axis", () => {
  const right = rightAxisKeys({ "train/loss": [2, 0.5, 0.1], "train/lr": [3e-4, 1.5e-4] });
  assert.deepEqual([...right], ["train/lr"]);
  assert.deepEqual([...rightAxisKeys({ a: [1, 2], b: [0.5] })], []);
  assert.deepEqual([...rightAxisKeys({ a: [1e-5] })], []); // alone: stays left
});

test("item 6: pre-training leads the page while ILPO-MP clusters and pre-trains, then latent learning", () => {
  const mp = { method: "ilpo-mp", status: "running", started_at: 1000, progress: { phase: "clustering" } };
  assert.equal(leadChart(mp), "pretrain-loss");
  assert.equal(leadChart({ ...mp, progress: { phase: "pretrain", step: 10, total: 100 } }), "pretrain-loss");
  assert.equal(leadChart({ ...mp, method: "guided", progress: { phase: "dataset" } }), "pretrain-loss");
  assert.equal(leadChart({ ...mp, progress: { phase: "latent" } }), null);
  assert.equal(leadChart(mp, ["latent/unique_latents"]), null); // latent points: it has started
  assert.equal(leadChart({ ...mp, method: "ilpo" }), null); // no pre-training
  assert.equal(leadChart({ ...mp, status: "succeeded" }), null);
  const ids = ["unique", "return", "usage", "pretrain-loss", "zstar"];
  assert.deepEqual(chartOrder(ids, "pretrain-loss"), ["pretrain-loss", "unique", "return", "usage", "zstar"]);
  assert.deepEqual(chartOrder(ids, null), ids);
  const series = new Map([
    ["pretrain/loss_total", { steps: [10, 20], values: [0.9, 0.4321] }],
    ["pretrain/label_accuracy", { steps: [10, 20], values: [0.5, 0.87] }],
  ]);
  const pre = { ...mp, progress: { phase: "pretrain", step: 450, total: 2000, fraction: 0.225 } };
  assert.equal(
    phaseNow(pre, series, 1075),
    "Now: pre-training step 450 of 2,000 (23%) · L_pretrain 0.432 at step 20 · label accuracy 87% · running for 1 min 15 s",
  );
  assert.match(phaseNow(mp, new Map(), 1010), /^Now: clustering the expert transitions/);
  assert.equal(phaseNow({ ...mp, progress: { phase: "latent" } }, series), null);
});

// A collapsed run's summary as issue 29 found it: six steps that read as onsets.
const COLLAPSED = {
  state: "collapsed",
  collapsed: true,
  ever_collapsed: true,
  first_collapse_step: 350,
  alarm_step: 250,
  collapsed_fraction: 0.5,
  flagged_fraction: 0.45,
  steps: 1000,
  verdict:
    "mode collapse: the latent policy used <= 1 latent action(s) per batch for the last 502 batches (since step 498); 45% of all batches were in a collapse",
  evidence: [
    { signal: "unique_latents", rule: "<= 1 per batch", votes: true, flagged: true, value: 1, since: 498 },
    { signal: "perplexity", rule: "r", votes: true, flagged: true, value: 0.1, since: 350, first_flagged_step: 300 },
    { signal: "dead_latents", rule: "r", votes: true, flagged: true, value: 1, since: 500 },
    { signal: "mutual_information", rule: "r", votes: true, flagged: true, value: 0.01, since: 520 },
    { signal: "probe_nmi", rule: "r", votes: false, flagged: true, value: 0, since: 600 },
    { signal: "mode_separation", rule: "r", votes: true, flagged: false, value: 1.2, since: null },
  ],
};

/** Every "step N" a text mentions, but in the parts labelled as evidence. */
const onsetSteps = (text) =>
  [...text.replace(/evidence: flagged since step \d+/g, "").matchAll(/step (\d+)/g)].map((m) => Number(m[1]));

test("item 10: the page quotes one onset step, the verdict's; the evidence steps are labelled so", () => {
  assert.equal(collapseOnset(COLLAPSED), 498);
  const run = { status: "succeeded", summary: { collapse: COLLAPSED } };
  const alarm = "mode collapse at step 560: flagged signals: perplexity";
  const texts = [
    COLLAPSED.verdict,
    collapseAlertSentence(run, alarm),
    ...collapseRows(COLLAPSED).map(([label, value]) => `${label}: ${value}`),
    ...evidenceLines(COLLAPSED),
  ];
  const steps = new Set(texts.flatMap(onsetSteps));
  assert.deepEqual([...steps], [498], texts.join("\n"));
  assert.ok(collapseRows(COLLAPSED).some(([label, value]) => label === "Collapse onset" && value === "step 498"));
  // each flagged signal is listed, its streak labelled as evidence
  assert.equal(evidenceLines(COLLAPSED).length, 5);
  assert.match(evidenceLines(COLLAPSED)[1], /^Perplexity 0\.100 \(rule r; evidence: flagged since step 350\)$/);
  // the live events are the alarm as it fired, not an onset
  assert.deepEqual(eventWords({ kind: "collapse", message: alarm }), {
    kind: "alarm",
    message: "alarm raised at step 560: flagged signals: perplexity",
  });
  // a run still training has no verdict: the live alarm's own step is the only one
  assert.equal(collapseAlertSentence({ status: "running" }, alarm), " at step 560: flagged signals: perplexity");
});

test("item 10: the onset of a recovered run, a quorum's collapse and an old summary", () => {
  assert.equal(collapseOnset({ state: "recovered", first_collapse_step: 300, alarm_step: 280 }), 300);
  assert.equal(collapseOnset({ state: "recovered", first_collapse_step: null, alarm_step: 280 }), 280);
  const quorum = {
    state: "collapsed",
    evidence: [
      { signal: "unique_latents", votes: true, flagged: false, since: null },
      { signal: "perplexity", votes: true, flagged: true, since: 410 },
      { signal: "mutual_information", votes: true, flagged: true, since: 390 },
      { signal: "probe_nmi", votes: false, flagged: true, since: 100 }, // does not vote
    ],
    verdict: "mode collapse by 2 signals (perplexity, mutual_information) since step 390, though not ...",
  };
  assert.equal(collapseOnset(quorum), 390);
  assert.equal(collapseOnset({ state: "collapsed", verdict: "mode collapse: ... (since step 77); ..." }), 77);
  assert.equal(collapseOnset({ state: "healthy", first_collapse_step: null }), null);
  assert.equal(collapseOnset(undefined), null);
  assert.ok(
    !collapseRows({ state: "healthy", verdict: "no mode collapse", steps: 5 }).some(([l]) => l === "Collapse onset"),
  );
});

test("the onset is the server's onset_step when the summary has it; older ones derive it", () => {
  // the server's step wins over the evidence the page would otherwise derive it from
  assert.equal(collapseOnset({ ...COLLAPSED, onset_step: 480 }), 480);
  assert.equal(collapseOnset({ state: "recovered", onset_step: 290, first_collapse_step: 300 }), 290);
  assert.ok(
    collapseRows({ ...COLLAPSED, onset_step: 480 }).some(([l, v]) => l === "Collapse onset" && v === "step 480"),
  );
  // null (no collapse) or missing (an older summary): the derived step, as before
  assert.equal(collapseOnset({ ...COLLAPSED, onset_step: null }), 498);
  assert.equal(collapseOnset(COLLAPSED), 498);
  // never an onset without a collapse, whatever the field says
  assert.equal(collapseOnset({ state: "healthy", onset_step: 12 }), null);
});

test("item 14: a hint when the browser blocks notifications, none after the collapse", () => {
  assert.equal(notifyOffer("default"), "ask");
  assert.equal(notifyOffer("denied"), "blocked");
  assert.equal(notifyOffer("granted"), null);
  assert.equal(notifyOffer(null), null); // no Notification API
  assert.equal(notifyOffer("denied", { collapsed: true }), null);
  assert.equal(notifyOffer("default", { collapsed: true }), null);
});

test("item 14: dead-latent counts have whole-number ticks from 0 on an axis of their own", () => {
  for (const Z of [undefined, null, 2, 5, 16]) {
    const a = countAxis(Z);
    assert.equal(a.rangemode, "nonnegative");
    assert.equal(a.tickformat, "d");
    assert.equal(a.tickmode, "linear");
    assert.equal(a.tick0, 0);
    assert.ok(Number.isInteger(a.dtick) && a.dtick >= 1, String(a.dtick));
    if (a.range) assert.equal(a.range[0], 0);
  }
  assert.deepEqual(countAxis(16).dtick, 4);
  // the count never shares an axis with the generator's separation (a distance)
  assert.deepEqual(signalAxes(["latent/perplexity", "latent/dead_latents", "latent/mode_separation"]), {
    "latent/dead_latents": "y2",
    "latent/mode_separation": "y3",
  });
  assert.deepEqual(signalAxes(["latent/dead_latents", "latent/mode_separation"]), {
    "latent/dead_latents": "y",
    "latent/mode_separation": "y2",
  });
  assert.deepEqual(signalAxes(["latent/perplexity"]), {});
});

test("item 14: the server's sentences name the signals in words, not identifiers", () => {
  const text = inWords("mode collapse by 2 signals (perplexity, mutual_information, probe_nmi, choice_winner_gap)");
  assert.ok(!/[a-z]+_[a-z]+/.test(text), text);
  assert.match(text, /mutual information, probe NMI \(expert actions\), choice–winner gap/);
  assert.ok(!evidenceLines(COLLAPSED).some((l) => /[a-z]_[a-z]/.test(l.split(" (rule")[0])));
});
