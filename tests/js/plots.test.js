// plotPurge waits for the element's last render (static/js/plots.js): `node --test tests/js/`.
import assert from "node:assert/strict";
import { test } from "node:test";
import { plotExtend, plotPurge, plotReact } from "../../static/js/plots.js";

/** A Plotly whose renders finish when the test says so, and that logs what it is asked. */
function fakePlotly() {
  const log = [];
  const finish = [];
  const render = (name) => (el) => {
    log.push(`${name} ${el.id}`);
    return new Promise((resolve) => finish.push(() => resolve(el)));
  };
  return {
    log,
    finish: () => {
      for (const f of finish.splice(0)) f();
    },
    react: render("react"),
    extendTraces: render("extend"),
    purge: (el) => log.push(`purge ${el.id}`),
  };
}

const tick = () => new Promise((resolve) => setTimeout(resolve, 0));

test("a purge waits for the render in flight", async () => {
  const plotly = fakePlotly();
  const el = { id: "a" };
  plotReact(el, [], {}, {}, plotly);
  plotPurge(el, plotly);
  await tick();
  assert.deepEqual(plotly.log, ["react a"]); // the render's steps are still running
  plotly.finish();
  await tick();
  assert.deepEqual(plotly.log, ["react a", "purge a"]);
});

test("a purge after live points waits for them too", async () => {
  const plotly = fakePlotly();
  const el = { id: "b" };
  plotReact(el, [], {}, {}, plotly);
  plotly.finish();
  plotExtend(el, { x: [[1]], y: [[2]] }, [0], plotly);
  plotPurge(el, plotly);
  await tick();
  assert.deepEqual(plotly.log, ["react b", "extend b"]);
  plotly.finish();
  await tick();
  assert.deepEqual(plotly.log, ["react b", "extend b", "purge b"]);
});

test("a chart drawn again before the purge ran is kept", async () => {
  const plotly = fakePlotly();
  const el = { id: "c" };
  plotReact(el, [], {}, {}, plotly);
  plotPurge(el, plotly);
  plotReact(el, [], {}, {}, plotly); // in use again
  plotly.finish();
  await tick();
  assert.deepEqual(plotly.log, ["react c", "react c"]);
});

test("an element never drawn is purged at once, and a failed render does not block it", async () => {
  const plotly = fakePlotly();
  plotPurge({ id: "d" }, plotly);
  assert.deepEqual(plotly.log, ["purge d"]);
  const failing = { ...plotly, react: () => Promise.reject(new Error("bad trace")) };
  const el = { id: "e" };
  plotReact(el, [], {}, {}, failing).catch(() => {});
  plotPurge(el, failing);
  await tick();
  assert.deepEqual(plotly.log, ["purge d", "purge e"]);
});
