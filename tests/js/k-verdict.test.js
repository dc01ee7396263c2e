// The chosen k's verdict (issue 29 item 2): the sentence names the criterion that chose k,
// and a low-confidence k gets no green check and says so wherever it is used.
import assert from "node:assert/strict";
import { test } from "node:test";
import { criterionLabel, kSource, kVerdict } from "../../static/js/k-verdict.js";

// MountainCar, deterministic expert: Calinski-Harabasz picks 19, the runner-up scores alike
const AMBIGUOUS = { chosen_k: 19, criterion_name: "calinski_harabasz", runner_up: 4, ambiguous: true, flat: false };
const CONFIDENT = { chosen_k: 3, criterion_name: "argmin", runner_up: 4, ambiguous: false, flat: false };

test("an ambiguous k gets no green check and the head names its criterion and k", () => {
  const v = kVerdict(AMBIGUOUS, { clusterable: true });
  assert.notEqual(v.icon, "✓");
  assert.equal(v.level, "warn");
  assert.match(v.head, /uncertain/);
  assert.match(v.head, /Calinski–Harabasz score picks k = 19 with low confidence/);
  assert.match(v.head, /k = 4 scores almost as well/);
  assert.match(v.button, /k = 19 \(uncertain\)/);
});

test("a confident k on clusterable data keeps the check", () => {
  const v = kVerdict(CONFIDENT, { clusterable: true });
  assert.equal(v.icon, "✓");
  assert.equal(v.level, "ok");
  assert.match(v.head, /3 latent actions/);
});

test("data that do not cluster recommend plain ILPO", () => {
  const v = kVerdict(CONFIDENT, { clusterable: false });
  assert.equal(v.level, "warn");
  assert.match(v.head, /plain ILPO/);
});

test("the mode prior's k says where it comes from and how sure it is", () => {
  const s = kSource(7, AMBIGUOUS);
  assert.equal(s.k, 19);
  assert.equal(s.low, true);
  assert.match(s.source, /^analysis #7: the Calinski–Harabasz score picks k = 19 with low confidence/);
});

test("criterion names read as words, never as identifiers", () => {
  assert.equal(criterionLabel("calinski_harabasz"), "the Calinski–Harabasz score");
  assert.equal(criterionLabel("made_up"), "made up");
});
