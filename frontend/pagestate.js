// @ts-check
/**
 * The page's view state in one place: the selected dataset, its run, the zoom, the cursor and the
 * compared datasets. It mirrors itself into the URL (?ds=&run=&t0=&t1=&t=&cmp=a,b), so a copied
 * link or a reload reopens the same view and the back button returns to the previous dataset.
 *
 * Changing the dataset or the run pushes a history entry; zoom and cursor replace the current
 * one (dragging must not fill the history). Panels read the view, main.js writes it.
 */

/** @typedef {{dataset: string | null, run: string | null, range: [number, number] | null, cursor: number | null, compare: string[]}} View */

/** @returns {View} */
export function emptyView() {
  return { dataset: null, run: null, range: null, cursor: null, compare: [] };
}

/**
 * The view a URL's query string names (missing or malformed parts are null / empty).
 * @param {string} search location.search
 * @returns {View}
 */
export function viewFromQuery(search) {
  const q = new URLSearchParams(search);
  const num = (/** @type {string} */ k) => {
    const v = q.get(k);
    const x = v === null || v === "" ? NaN : Number(v);
    return Number.isFinite(x) ? x : null;
  };
  const t0 = num("t0");
  const t1 = num("t1");
  return {
    dataset: q.get("ds") || null,
    run: q.get("run") || null,
    range: t0 !== null && t1 !== null && t1 > t0 ? [t0, t1] : null,
    cursor: num("t"),
    compare: (q.get("cmp") || "").split(",").filter(Boolean),
  };
}

/**
 * The query string of a view (only the parts that are set; times rounded to 1 us).
 * @param {View} v
 */
export function queryOfView(v) {
  const q = new URLSearchParams();
  const t = (/** @type {number} */ x) => String(Number(x.toFixed(6)));
  if (v.dataset) q.set("ds", v.dataset);
  if (v.run) q.set("run", v.run);
  if (v.range) {
    q.set("t0", t(v.range[0]));
    q.set("t1", t(v.range[1]));
  }
  if (v.cursor !== null) q.set("t", t(v.cursor));
  if (v.compare.length) q.set("cmp", v.compare.join(","));
  const s = q.toString();
  return s ? `?${s}` : "";
}

export class PageState {
  constructor() {
    /** @type {View} */
    this.view = viewFromQuery(location.search);
    /** true while the page follows the back / forward button: the URL is only replaced */
    this.restoring = false;
  }

  /**
   * Change parts of the view and write the URL: a new history entry when the dataset or the run
   * changes, otherwise the current entry is replaced.
   * @param {Partial<View>} changes
   */
  set(changes) {
    const before = this.view;
    this.view = { ...before, ...changes };
    const push = this.view.dataset !== before.dataset || (before.run !== null && this.view.run !== before.run);
    const url = `${location.pathname}${queryOfView(this.view)}`;
    if (url === `${location.pathname}${location.search}`) return;
    if (push && !this.restoring && before.dataset !== null) history.pushState(null, "", url);
    else history.replaceState(null, "", url);
  }

  /** Re-read the URL (after the back / forward button); returns the new view. */
  reload() {
    this.view = viewFromQuery(location.search);
    return this.view;
  }
}
