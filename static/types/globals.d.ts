// Ambient types of the dashboard for `tsc --noEmit -p .` (tsconfig.json): what the page has
// without an import. Written by hand; the API's types are generated (api.d.ts).

/** A Plotly trace, layout or config: plain objects handed to plotly.js as they are. */
type PlotlyObject = { [key: string]: unknown };

/** The few functions of plotly.js (a global from /vendor/plotly.min.js) the dashboard calls. */
interface PlotlyStatic {
  react(el: HTMLElement, data: object[], layout?: object, config?: object): Promise<HTMLElement>;
  newPlot(el: HTMLElement, data: object[], layout?: object, config?: object): Promise<HTMLElement>;
  extendTraces(el: HTMLElement, update: object, indices: number[], maxPoints?: number): Promise<HTMLElement>;
  relayout(el: HTMLElement, update: object): Promise<HTMLElement>;
  restyle(el: HTMLElement, update: object, indices?: number[]): Promise<HTMLElement>;
  purge(el: HTMLElement): void;
  Plots: { resize(el: HTMLElement): Promise<void> | void };
}

/** `window.__studio`: the current page's state, for debugging and the browser tests. */
interface StudioHooks {
  page: { name: string; [key: string]: unknown } | null;
  errors: string[];
  /** The hash router (app.js). */
  router?: { go(hash: string): void };
  [key: string]: unknown;
}

interface Window {
  Plotly?: PlotlyStatic;
  __studio: StudioHooks;
}

/** The element `h(tag)` makes: `h("select.input")` is an HTMLSelectElement, `h("div#x")` an
 *  HTMLDivElement, a tag only known at run time an HTMLElement. */
type TagName<T extends string> = T extends `${infer N}.${string}`
  ? TagName<N>
  : T extends `${infer N}#${string}`
    ? N
    : T;
type TagElement<T extends string> =
  TagName<T> extends keyof HTMLElementTagNameMap ? HTMLElementTagNameMap[TagName<T>] : HTMLElement;

/** A child of dom.js's `h`: an element, a text (numbers and the like become text), nothing
 *  (null, undefined, false: skipped) or a list of them. */
type DomChild = Node | string | number | boolean | null | undefined | readonly DomChild[];
