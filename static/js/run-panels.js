// @ts-check
// The run page's "Add panel" picker: any of the run's metric keys (what the metric-keys
// endpoint lists, held in the page's store), drawn together in a panel of the user's own.
// run.js keeps the user's panels in the page's address (run-panels-data.js).
import { h, replace } from "./dom.js";
import { pickerGroups } from "./run-panels-data.js";

/**
 * @param {{addPanelBtn: HTMLElement, pickerEl: HTMLElement}} els  from runSkeleton
 * @param {{keys: () => string[], add: (keys: string[]) => void}} on  the keys to offer; what
 *   to do with the chosen ones
 */
export function bindPanelPicker(els, on) {
  const { addPanelBtn, pickerEl } = els;
  const close = () => {
    pickerEl.hidden = true;
    addPanelBtn.setAttribute("aria-expanded", "false");
  };
  const open = () => {
    const groups = pickerGroups(on.keys());
    /** @type {HTMLInputElement[]} */
    const boxes = [];
    const filter = h("input.input.input-small", {
      type: "search",
      placeholder: "filter keys",
      "aria-label": "Filter the metric keys",
    });
    const ok = h(
      "button.btn.btn-primary.btn-small",
      { type: "button", "data-action": "add-panel-ok", disabled: true },
      "Add the panel",
    );
    const count = () => boxes.filter((b) => b.checked).length;
    const list = groups.length
      ? groups.map(({ ns, keys }) =>
          h(
            "fieldset.panel-group",
            h("legend.small.muted", ns ? `${ns}/` : "no namespace"),
            keys.map((k) => {
              const box = h("input", { type: "checkbox", value: k, "data-key": k });
              box.addEventListener("change", () => {
                ok.disabled = count() === 0;
              });
              boxes.push(box);
              return h("label.panel-key.mono.small", box, ` ${k}`);
            }),
          ),
        )
      : h("p.muted.small", "This run has logged no metric yet.");
    filter.addEventListener("input", () => {
      const q = filter.value.trim().toLowerCase();
      for (const b of boxes)
        if (b.parentElement) b.parentElement.hidden = Boolean(q) && !b.value.toLowerCase().includes(q);
    });
    ok.addEventListener("click", () => {
      const keys = boxes.filter((b) => b.checked).map((b) => b.value);
      if (!keys.length) return;
      close();
      on.add(keys);
    });
    replace(
      pickerEl,
      h(
        "div.card-head",
        h("h2.card-title", "Add a panel"),
        h("span.muted.small", "Any logged keys, drawn together; kept in this page's address."),
      ),
      filter,
      h("div.panel-keys", list),
      h("div.btn-row", ok, h("button.btn.btn-ghost.btn-small", { type: "button", onclick: close }, "Cancel")),
    );
    pickerEl.hidden = false;
    addPanelBtn.setAttribute("aria-expanded", "true");
    filter.focus();
  };
  addPanelBtn.addEventListener("click", () => (pickerEl.hidden ? open() : close()));
}
