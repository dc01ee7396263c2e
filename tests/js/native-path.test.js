// The run page's "Loops" row: which path a run's batched loops took (RunSummary.native).
import assert from "node:assert/strict";
import { test } from "node:test";
import { nativePath } from "../../static/js/run-details.js";

test("a native run names its build and hash, a torch run why", () => {
  const built = { path: "native", variant: "avx2", sha256: "e3e0cc4568739679", origin: "prebuilt" };
  assert.equal(nativePath(built), "native · avx2 · e3e0cc4568739679");
  assert.equal(nativePath({ path: "torch", reason: "2 torch threads" }), "torch (2 torch threads)");
  assert.equal(nativePath({ path: "torch" }), "torch");
});
