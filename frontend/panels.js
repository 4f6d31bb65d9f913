// @ts-check
/**
 * The panel interface: every part of the dashboard that follows the selected dataset, its runs
 * and the time cursor is a Panel, registered once in main.js. main.js calls the hooks; a panel
 * never reaches into another one.
 *
 * To add a panel: write its module (a class or object with the hooks it needs) and one
 * ``panels.register(...)`` line in main.js (plus its host element in index.html).
 */

/**
 * @typedef {object} Panel
 * @property {string} name for messages
 * @property {(dataset: any) => (Promise<void> | void)} [onDataset] a dataset was selected
 *   (its metadata, GET /datasets/{id}); clear what belonged to the previous one, load its own
 * @property {(run: any) => (Promise<void> | void)} [onRun] a finished run is shown (GET /runs/{id})
 * @property {(t: number) => void} [onCursor] the time cursor moved to t seconds
 */

export class Panels {
  constructor() {
    /** @type {Panel[]} */
    this.list = [];
  }

  /**
   * @template {Panel} P
   * @param {P} panel
   * @returns {P}
   */
  register(panel) {
    this.list.push(panel);
    return panel;
  }

  /** @param {any} dataset */
  async dataset(dataset) {
    await Promise.all(this.list.map((p) => (p.onDataset ? p.onDataset(dataset) : undefined)));
  }

  /** @param {any} run */
  async run(run) {
    await Promise.all(this.list.map((p) => (p.onRun ? p.onRun(run) : undefined)));
  }

  /** @param {number} t */
  cursor(t) {
    for (const p of this.list) if (p.onCursor) p.onCursor(t);
  }
}
