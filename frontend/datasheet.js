// @ts-check
/**
 * Datasheet panel: a sensor's datasheet figures (typed, or a simulator preset) in datasheet
 * units, checked by the server (POST /spec/check converts the units: none are converted here),
 * drawn as lines on the Allan plot (white noise N / sqrt(tau), slope -1/2; bias instability
 * flat at 0.664 B) and judged per axis in a pass/fail table. Also the dataset's report link,
 * with the datasheet in it.
 */
import { api, apiUrl } from "./api.js";
import { SENSOR_LABEL, esc, fmt } from "./format.js";

/** The figures a datasheet quotes: [sensor, term, label]. */
const FIELDS = [
  ["gyr", "white", "gyro noise density (N)"],
  ["gyr", "bias_instability", "gyro bias instability (B)"],
  ["acc", "white", "accel noise density (N)"],
  ["acc", "bias_instability", "accel bias instability (B)"],
];
/** The unit each field starts with (the units datasheets use). */
const DEFAULT_UNIT = {
  "gyr.white": "deg/s/sqrt(hz)",
  "gyr.bias_instability": "deg/h",
  "acc.white": "ug/sqrt(hz)",
  "acc.bias_instability": "mg",
};
const LINE_COLOR = "#111";
/** How long to wait for the Allan panel to draw before the lines are added (ms). */
const PLOT_WAIT_MS = 30000;

/** @param {number} ms */
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

export class DatasheetPanel {
  /**
   * @param {HTMLElement} root the panel's host (data-testid="datasheet-panel")
   * @param {HTMLElement} allanPlot the Allan plot the lines are drawn on
   */
  constructor(root, allanPlot) {
    this.name = "datasheet";
    this.root = root;
    this.allanPlot = allanPlot;
    /** @type {any} */
    this.dataset = null;
    /** @type {any} */
    this.allan = null;
    /** @type {any} */
    this.check = null;
    /** @type {any} */
    this.info = null;
    this.version = 0;
    this.hooked = false;
    root.innerHTML = `
      <div class="card-head"><h2>Datasheet</h2>
        <a class="button" data-testid="report-link" href="#" target="_blank" rel="noopener">report</a></div>
      <div class="datasheet-form">
        <label>preset <select data-testid="datasheet-preset"><option value="">(type the figures)</option></select></label>
        ${FIELDS.map(([s, t, label]) => `<label class="ds-field">${esc(label)}
          <input type="number" step="any" min="0" data-testid="ds-${s}-${t}" data-sensor="${s}" data-term="${t}">
          <select data-testid="ds-${s}-${t}-unit" data-unit-for="${s}.${t}"></select></label>`).join("")}
        <button type="button" class="button" data-testid="datasheet-check">check</button>
      </div>
      <div data-testid="datasheet-verdicts" class="noise-table"></div>`;
    this.preset = /** @type {HTMLSelectElement} */ (root.querySelector('[data-testid="datasheet-preset"]'));
    this.verdicts = /** @type {HTMLElement} */ (root.querySelector('[data-testid="datasheet-verdicts"]'));
    this.report = /** @type {HTMLAnchorElement} */ (root.querySelector('[data-testid="report-link"]'));
    this.preset.addEventListener("change", () => this.applyPreset());
    root.querySelector('[data-testid="datasheet-check"]')?.addEventListener("click", () => this.run());
  }

  /** The units and preset datasheets, once (GET /spec). */
  async loadInfo() {
    if (this.info) return;
    this.info = await api("/spec");
    for (const [name, p] of Object.entries(this.info.presets)) {
      this.preset.insertAdjacentHTML("beforeend", `<option value="${esc(name)}" title="${esc(/** @type {any} */ (p).description)}">${esc(name)}</option>`);
    }
    for (const sel of this.root.querySelectorAll("select[data-unit-for]")) {
      const [sensor, term] = /** @type {string} */ (/** @type {HTMLElement} */ (sel).dataset.unitFor).split(".");
      const units = this.info.units[sensor][term].units;
      sel.innerHTML = units.map((/** @type {string} */ u) => `<option value="${esc(u)}">${esc(u)}</option>`).join("");
      /** @type {HTMLSelectElement} */ (sel).value = DEFAULT_UNIT[`${sensor}.${term}`];
    }
  }

  applyPreset() {
    const p = this.info && this.info.presets[this.preset.value];
    if (!p) return;
    for (const [sensor, term] of FIELDS) {
      const entry = p.spec[sensor] && p.spec[sensor][term];
      if (!entry) continue;
      this.input(sensor, term).value = String(entry.max);
      this.unitSelect(sensor, term).value = entry.unit.toLowerCase();
    }
  }

  /** @param {string} s @param {string} t */
  input(s, t) {
    return /** @type {HTMLInputElement} */ (this.root.querySelector(`[data-testid="ds-${s}-${t}"]`));
  }

  /** @param {string} s @param {string} t */
  unitSelect(s, t) {
    return /** @type {HTMLSelectElement} */ (this.root.querySelector(`[data-testid="ds-${s}-${t}-unit"]`));
  }

  /** The spec typed (sensor -> term -> {max, unit}), only the filled fields. */
  spec() {
    /** @type {Record<string, Record<string, {max: number, unit: string}>>} */
    const spec = {};
    for (const [sensor, term] of FIELDS) {
      const text = this.input(sensor, term).value.trim();
      if (!text) continue;
      (spec[sensor] = spec[sensor] || {})[term] = { max: Number(text), unit: this.unitSelect(sensor, term).value };
    }
    return spec;
  }

  /** @param {any} meta */
  async onDataset(meta) {
    this.dataset = meta;
    this.allan = null;
    this.check = null;
    this.hooked = false; // the Allan panel purges its plot, and the listeners with it
    this.verdicts.innerHTML = "";
    this.setReportLink();
    await this.loadInfo();
    if (Object.keys(this.spec()).length) await this.run();
  }

  setReportLink() {
    if (!this.dataset) return;
    const spec = this.spec();
    const query = Object.keys(spec).length ? { spec: JSON.stringify(spec) } : {};
    this.report.href = apiUrl(`/datasets/${this.dataset.id}/report.html`, query);
  }

  async run() {
    if (!this.dataset) return;
    const id = this.dataset.id;
    const spec = this.spec();
    this.setReportLink();
    if (!Object.keys(spec).length) {
      this.verdicts.innerHTML = "<p class=\"hint\">Type a figure or pick a preset.</p>";
      return;
    }
    let check;
    try {
      check = await api("/spec/check", { json: { dataset_id: id, spec } });
    } catch (err) {
      this.verdicts.innerHTML = `<p class="warn" data-testid="datasheet-error">${esc(String(/** @type {Error} */ (err).message))}</p>`;
      return;
    }
    if (!this.dataset || this.dataset.id !== id) return;
    this.check = check;
    this.version += 1;
    this.allan = this.allan || (await api(`/datasets/${id}/allan`));
    this.renderVerdicts();
    await this.drawLines();
  }

  renderVerdicts() {
    const c = this.check;
    const word = { true: "pass", false: "FAIL" };
    let html = `<table><caption>datasheet verdict: <b data-testid="datasheet-overall">${c.pass === null ? "not judged" : word[c.pass]}</b></caption>
      <thead><tr><th>term</th><th>datasheet</th><th>x</th><th>y</th><th>z</th></tr></thead><tbody>`;
    for (const lim of c.limits) {
      const cells = lim.pass.map((/** @type {boolean|null} */ p, /** @type {number} */ i) =>
        p === null
          ? `<td class="na" title="not identifiable from this log">n/a</td>`
          : `<td class="${p ? "pass" : "fail"}" data-verdict="${p ? "pass" : "fail"}">${p ? "pass" : "FAIL"} <small>${fmt(lim.fitted[i])}</small></td>`);
      html += `<tr data-sensor="${lim.sensor}" data-term="${lim.term}"><td>${esc(SENSOR_LABEL[lim.sensor] || lim.sensor)} ${lim.term === "white" ? "N" : "B"}</td>
        <td>≤ ${fmt(lim.value)} ${esc(lim.unit)}</td>${cells.join("")}</tr>`;
    }
    html += "</tbody></table>";
    if (c.missing.length) html += `<p class="hint">not in this log: ${esc(c.missing.join(", "))}</p>`;
    this.verdicts.innerHTML = html;
  }

  /** Wait for the Allan panel's figure of this dataset, then add the lines (and keep them). */
  async drawLines() {
    const el = /** @type {any} */ (this.allanPlot);
    const end = Date.now() + PLOT_WAIT_MS;
    while (!(el.data && el.data.length && el.on) && Date.now() < end) await sleep(100);
    if (!el.on) return;
    if (!this.hooked) {
      el.on("plotly_afterplot", () => this.syncLines());
      this.hooked = true;
    }
    this.syncLines();
  }

  /** The traces of the lines, on the subplots of the Allan figure (sensors in its order). */
  lineTraces() {
    if (!this.check || !this.allan) return [];
    const sensors = Object.keys(this.allan.sensors);
    /** @type {any[]} */
    const traces = [];
    for (const lim of this.check.limits) {
      const si = sensors.indexOf(lim.sensor);
      if (si < 0 || !lim.line) continue;
      const tau = this.allan.sensors[lim.sensor].tau;
      const t0 = tau[0];
      const t1 = tau[tau.length - 1];
      const y = lim.line.kind === "flat"
        ? [lim.line.sigma, lim.line.sigma]
        : [lim.line.sigma_at_1s / Math.sqrt(t0), lim.line.sigma_at_1s / Math.sqrt(t1)];
      traces.push({
        x: [t0, t1], y, xaxis: si === 0 ? "x" : `x${si + 1}`, yaxis: si === 0 ? "y" : `y${si + 1}`,
        type: "scatter", mode: "lines", line: { color: LINE_COLOR, width: 2, dash: lim.line.kind === "flat" ? "longdash" : "dashdot" },
        name: `datasheet ${lim.sensor} ${lim.term === "white" ? "N" : "B"} (${fmt(lim.value)} ${lim.unit})`,
        showlegend: true, meta: { kind: "datasheet", sensor: lim.sensor, term: lim.term, version: this.version },
        hovertemplate: `datasheet ${lim.term}: %{y:.3g}<extra></extra>`,
      });
    }
    return traces;
  }

  /** Replace stale datasheet traces by the current ones; a no-op once they are in place. */
  syncLines() {
    const el = /** @type {any} */ (this.allanPlot);
    if (!el.data) return;
    const mine = el.data.map((/** @type {any} */ t, /** @type {number} */ i) => [t, i]).filter((/** @type {any} */ p) => p[0].meta && p[0].meta.kind === "datasheet");
    const current = mine.length && mine.every((/** @type {any} */ p) => p[0].meta.version === this.version);
    const wanted = this.lineTraces();
    if (current && mine.length === wanted.length) return;
    // @ts-ignore Plotly global
    if (mine.length) Plotly.deleteTraces(el, mine.map((/** @type {any} */ p) => p[1]));
    // @ts-ignore Plotly global
    if (wanted.length) Plotly.addTraces(el, wanted);
  }
}
