// Form labels (issue 29 item 14): no raw identifiers such as "Lr" or "Mi Below".
import assert from "node:assert/strict";
import { test } from "node:test";
import { fieldLabel } from "../../static/js/labels.js";

test("fieldLabel names config fields in words", () => {
  assert.equal(fieldLabel("latent.lr", "Lr"), "Learning rate");
  assert.equal(fieldLabel("collapse.mi_below", "Mi Below"), "Mutual information below (× log|Z|)");
  assert.equal(fieldLabel("remap.eval_every", "Eval Every"), "Evaluate every (steps)");
  assert.equal(fieldLabel("something.new_field", "New Field"), "New field");
});
