// @ts-check
/**
 * Compare panel: pick several datasets, overlay their Allan curves (each with its 68 % band) on
 * one plot per sensor, and their noise terms side by side in one table with the ratio to a
 * chosen baseline. Uses the GET /datasets/{id}/allan answers as they are.
 */
import { api } from "./api.js";
import { SENSOR_LABEL, esc, fmt } from "./format.js";

/** One colour per compared dataset (Okabe-Ito, colour-blind safe). */
const COLORS = ["#0072b2", "#e69f00", "#009e73", "#cc79a7", "#d55e00", "#56b4e9", "#000000"];
const AXES = ["x", "y", "z"];
const DASHES = ["solid", "dash", "dot"];
/** Noise-table rows compared: symbol, the term it is, its unit is the row's own. */
const COMPARED = [["N", "white noise density"], ["B", "bias instability"], ["K", "random walk"]];

/** @param {string} hex @param {number} a */
function rgba(hex, a) {
  const n = parseInt(hex.slice(1), 16);
  return `rgba(${(n >> 16) & 255},${(n >> 8) & 255},${n & 255},${a})`;
}

/**
 * The first table row of ``symbol`` (the SI row: B appears again in deg/h or mg below it).
 * @param {any} sensor @param {string} symbol
 */
function row(sensor, symbol) {
  return (sensor.table || []).find((/** @type {any} */ r) => r.symbol === symbol) || null;
}

/** What the panel shows in place of its plot until two datasets are compared. */
const EMPTY_HINT = "Tick two or more datasets and press compare: their Allan curves appear here.";

export class ComparePanel {
  /** @param {HTMLElement} root the panel's host (data-testid="compare-panel") */
  constructor(root) {
    this.name = "compare";
    this.root = root;
    root.innerHTML = `
      <div class="card-head"><h2>Compare datasets</h2>
        <span class="hint">tick two or more; the baseline is the reference of the ratios</span></div>
      <div class="compare-controls">
        <ul class="compare-picker" data-testid="compare-picker"></ul>
        <label>baseline <select data-testid="compare-baseline"></select></label>
        <button type="button" class="button" data-testid="compare-run">compare</button>
      </div>
      <p class="hint compare-empty" data-testid="compare-empty">${EMPTY_HINT}</p>
      <div class="plot compare-plot" data-testid="compare-plot" hidden></div>
      <div class="noise-table" data-testid="compare-table"></div>`;
    this.picker = /** @type {HTMLElement} */ (root.querySelector('[data-testid="compare-picker"]'));
    this.baseline = /** @type {HTMLSelectElement} */ (root.querySelector('[data-testid="compare-baseline"]'));
    this.plot = /** @type {HTMLElement} */ (root.querySelector('[data-testid="compare-plot"]'));
    this.table = /** @type {HTMLElement} */ (root.querySelector('[data-testid="compare-table"]'));
    this.empty = /** @type {HTMLElement} */ (root.querySelector('[data-testid="compare-empty"]'));
    /** @type {Record<string, string>} */
    this.names = {};
    root.querySelector('[data-testid="compare-run"]')?.addEventListener("click", () => this.compare());
    this.picker.addEventListener("change", () => this.fillBaseline());
  }

  /** The list of datasets is refreshed whenever one is selected (an upload adds one). */
  async onDataset() {
    const ticked = new Set(this.ticked());
    const { datasets } = await api("/datasets");
    this.names = Object.fromEntries(datasets.map((/** @type {any} */ d) => [d.id, d.name]));
    this.picker.innerHTML = datasets
      .map((/** @type {any} */ d) => `<li><label><input type="checkbox" value="${esc(d.id)}"
        ${ticked.has(d.id) ? "checked" : ""}> ${esc(d.name)}</label></li>`)
      .join("");
    this.fillBaseline();
  }

  /** @returns {string[]} ids ticked, in list order */
  ticked() {
    return [...this.picker.querySelectorAll("input:checked")].map((el) => /** @type {HTMLInputElement} */ (el).value);
  }

  fillBaseline() {
    const ids = this.ticked();
    const keep = this.baseline.value;
    this.baseline.innerHTML = ids.map((id) => `<option value="${esc(id)}">${esc(this.names[id] || id)}</option>`).join("");
    if (ids.includes(keep)) this.baseline.value = keep;
  }

  async compare() {
    const ids = this.ticked();
    if (ids.length < 2) {
      this.showPlot(false);
      this.table.innerHTML = "<p class=\"warn\">Tick at least two datasets to compare.</p>";
      return;
    }
    const answers = await Promise.all(ids.map((id) => api(`/datasets/${id}/allan`)));
    const sets = ids.map((id, i) => ({ id, name: this.names[id] || id, allan: answers[i], color: COLORS[i % COLORS.length] }));
    this.showPlot(true);
    this.draw(sets);
    this.renderTable(sets, this.baseline.value || ids[0]);
  }

  /**
   * The plot area only while two or more datasets are compared; the one-line hint otherwise
   * (an empty 360 px plot would push the page down for nothing).
   * @param {boolean} shown
   */
  showPlot(shown) {
    this.plot.hidden = !shown;
    this.empty.hidden = shown;
    // @ts-ignore Plotly is a global from /vendor/plotly.min.js
    if (!shown && this.plot.data) Plotly.purge(this.plot);
  }

  /**
   * One log-log subplot per sensor any compared dataset has; per dataset one colour, per axis
   * one dash style, each curve with its band.
   * @param {{id: string, name: string, allan: any, color: string}[]} sets
   */
  draw(sets) {
    const sensors = [...new Set(sets.flatMap((s) => Object.keys(s.allan.sensors)))];
    /** @type {any[]} */
    const traces = [];
    /** @type {any} */
    const layout = { margin: { l: 60, r: 10, t: 28, b: 40 }, legend: { orientation: "h", y: -0.22 }, annotations: [], hovermode: "closest" };
    const gap = 0.06;
    const w = (1 - gap * (sensors.length - 1)) / Math.max(sensors.length, 1);
    sensors.forEach((sensor, si) => {
      const xa = si === 0 ? "x" : `x${si + 1}`;
      const ya = si === 0 ? "y" : `y${si + 1}`;
      const x0 = si * (w + gap);
      const unit = sets.map((s) => s.allan.sensors[sensor]).find(Boolean).unit;
      layout[si === 0 ? "xaxis" : `xaxis${si + 1}`] = { type: "log", domain: [x0, x0 + w], title: { text: "τ (s)" }, exponentformat: "power" };
      layout[si === 0 ? "yaxis" : `yaxis${si + 1}`] = { type: "log", anchor: xa, exponentformat: "power", title: { text: `σ(τ) ${unit}` } };
      layout.annotations.push({ text: `<b>${SENSOR_LABEL[sensor] || sensor}</b>`, xref: "paper", yref: "paper", x: x0 + w / 2, y: 1.06, showarrow: false });
      for (const set of sets) {
        const s = set.allan.sensors[sensor];
        if (!s) continue;
        s.adev.forEach((/** @type {any[]} */ adev, /** @type {number} */ ai) => {
          const meta = { dataset: set.id, sensor, axis: AXES[ai] };
          traces.push({
            x: [...s.tau, ...[...s.tau].reverse()], y: [...(s.hi[ai] || []), ...[...(s.lo[ai] || [])].reverse()],
            xaxis: xa, yaxis: ya, type: "scatter", mode: "lines", fill: "toself", fillcolor: rgba(set.color, 0.12),
            line: { width: 0 }, hoverinfo: "skip", showlegend: false, meta: { ...meta, kind: "band" },
          });
          traces.push({
            x: s.tau, y: adev, xaxis: xa, yaxis: ya, type: "scatter", mode: "lines+markers",
            line: { color: set.color, width: 2, dash: DASHES[ai] }, marker: { size: 3 },
            name: `${set.name} ${AXES[ai]}`, legendgroup: set.id, showlegend: si === 0,
            meta: { ...meta, kind: "adev" },
            hovertemplate: `${esc(set.name)} ${sensor}_${AXES[ai]} τ=%{x:.3g} s σ=%{y:.3g}<extra></extra>`,
          });
        });
      }
    });
    // @ts-ignore Plotly is a global from /vendor/plotly.min.js
    Plotly.react(this.plot, traces, layout, { responsive: true, displaylogo: false });
  }

  /**
   * One table: per sensor, term and axis a row; per dataset its value (± the fit's 1 sigma) and
   * its ratio to the baseline's value.
   * @param {{id: string, name: string, allan: any}[]} sets @param {string} baseId
   */
  renderTable(sets, baseId) {
    const base = sets.find((s) => s.id === baseId) || sets[0];
    const sensors = [...new Set(sets.flatMap((s) => Object.keys(s.allan.sensors)))];
    let html = `<table data-testid="compare-terms"><thead><tr><th>sensor</th><th>term</th><th>axis</th><th>unit</th>`;
    for (const s of sets) html += `<th title="${esc(s.id)}">${esc(s.name)}${s === base ? " (baseline)" : ""}</th>`;
    html += "</tr></thead><tbody>";
    for (const sensor of sensors) {
      for (const [symbol, what] of COMPARED) {
        AXES.forEach((axis, ai) => {
          const baseRow = base.allan.sensors[sensor] ? row(base.allan.sensors[sensor], symbol) : null;
          const baseValue = baseRow ? baseRow.values[ai] : null;
          const unit = sets.map((s) => s.allan.sensors[sensor] && row(s.allan.sensors[sensor], symbol)).find(Boolean);
          html += `<tr data-sensor="${sensor}" data-symbol="${symbol}" data-axis="${axis}"><td>${esc(sensor)}</td><td title="${esc(what)}">${symbol}</td><td>${axis}</td><td>${esc(unit ? unit.unit : "")}</td>`;
          for (const s of sets) {
            const r = s.allan.sensors[sensor] ? row(s.allan.sensors[sensor], symbol) : null;
            const v = r ? r.values[ai] : null;
            if (v === null || v === undefined) {
              html += `<td class="na">n/a</td>`;
              continue;
            }
            const rel = r.rel && r.rel[ai] !== null ? ` <small class="pm">±${fmt(100 * r.rel[ai], 2)}%</small>` : "";
            const ratio = s !== base && baseValue ? ` <small class="ratio" data-ratio="${v / baseValue}">×${fmt(v / baseValue)}</small>` : "";
            html += `<td>${fmt(v)}${rel}${ratio}</td>`;
          }
          html += "</tr>";
        });
      }
    }
    html += "</tbody></table>";
    this.table.innerHTML = `${html}<p class="hint">×: the value divided by the baseline's (same term and axis); n/a: not identifiable from that log.</p>`;
  }
}
