// @ts-check
/** Allan deviation plot (log-log, one subplot per sensor) and the noise table. */
import { AXIS_COLORS, SENSOR_LABEL, esc, fmt } from "./format.js";

/** @typedef {{unit: string, tau: number[], adev: (number|null)[][], lo: (number|null)[][], hi: (number|null)[][], params: Record<string, (number|null)[]>, model: Record<string, ((number|null)[]|null)[]>, table: {symbol: string, quantity: string, unit: string, values: (number|null)[], rel?: (number|null)[]}[], note: string|null}} SensorAllan */

const AXES = ["x", "y", "z"];
const TERMS = [
  ["white", "white noise (slope -1/2)", "dash"],
  ["bias_instability", "bias instability (flat)", "dot"],
  ["random_walk", "random walk (slope +1/2)", "dashdot"],
];

/** @param {string} hex @param {number} a */
function rgba(hex, a) {
  const n = parseInt(hex.slice(1), 16);
  return `rgba(${(n >> 16) & 255},${(n >> 8) & 255},${n & 255},${a})`;
}

/**
 * Draw the Allan figure.
 * @param {HTMLElement} el
 * @param {{sensors: Record<string, SensorAllan>}} allan
 * @param {object} config plotly config
 */
export function renderAllan(el, allan, config) {
  const sensors = Object.keys(allan.sensors);
  /** @type {any[]} */
  const traces = [];
  /** @type {any} */
  const layout = {
    // the legend sits below the tau titles, clear of them (margin b holds both)
    margin: { l: 60, r: 10, t: 28, b: 96 },
    showlegend: true,
    legend: { orientation: "h", y: -0.34, yanchor: "top", font: { size: 11 } },
    hovermode: "closest",
    annotations: [],
  };
  const gap = 0.11; // room for the next subplot's y title and tick labels
  const w = (1 - gap * (sensors.length - 1)) / Math.max(sensors.length, 1);
  sensors.forEach((sensor, si) => {
    const s = allan.sensors[sensor];
    const xa = si === 0 ? "x" : `x${si + 1}`;
    const ya = si === 0 ? "y" : `y${si + 1}`;
    const x0 = si * (w + gap);
    layout[si === 0 ? "xaxis" : `xaxis${si + 1}`] = {
      type: "log", domain: [x0, x0 + w], title: { text: "τ (s)", standoff: 4 }, exponentformat: "power",
      tickangle: 0, dtick: 1,
    };
    layout[si === 0 ? "yaxis" : `yaxis${si + 1}`] = {
      type: "log", anchor: xa, exponentformat: "power", dtick: 1,
      title: { text: `σ(τ) ${s.unit}`, standoff: 2 },
    };
    layout.annotations.push({
      text: `<b>${SENSOR_LABEL[sensor] || sensor}</b>`, xref: "paper", yref: "paper",
      x: x0 + w / 2, y: 1.06, showarrow: false, font: { size: 13 },
    });
    AXES.forEach((axis, ai) => {
      const color = AXIS_COLORS[ai];
      const lo = s.lo[ai] || [];
      const hi = s.hi[ai] || [];
      const bandX = [...s.tau, ...[...s.tau].reverse()];
      const bandY = [...hi, ...[...lo].reverse()];
      traces.push({
        x: bandX, y: bandY, xaxis: xa, yaxis: ya, type: "scatter", mode: "lines",
        fill: "toself", fillcolor: rgba(color, 0.15), line: { width: 0 }, hoverinfo: "skip",
        legendgroup: `band`, showlegend: si === 0 && ai === 0, name: "68 % band",
      });
      traces.push({
        x: s.tau, y: s.adev[ai], xaxis: xa, yaxis: ya, type: "scatter", mode: "lines+markers",
        line: { color, width: 2 }, marker: { size: 4 }, name: `${axis}`,
        legendgroup: `axis-${axis}`, showlegend: si === 0,
        hovertemplate: `${sensor}_${axis} τ=%{x:.3g} s σ=%{y:.3g} ${s.unit}<extra></extra>`,
      });
      for (const [term, label, dash] of TERMS) {
        const curve = s.model[term] && s.model[term][ai];
        if (!curve) continue;
        traces.push({
          x: s.tau, y: curve, xaxis: xa, yaxis: ya, type: "scatter", mode: "lines",
          line: { color, width: 1, dash }, opacity: 0.8, name: label, legendgroup: term,
          showlegend: false, hovertemplate: `${label} ${axis}: %{y:.3g}<extra></extra>`,
        });
      }
    });
  });
  for (const [term, label, dash] of TERMS) {
    // legend entries for the fitted lines (one per term, all axes toggle together)
    traces.push({
      x: [null], y: [null], type: "scatter", mode: "lines", line: { color: "#555", dash, width: 1 },
      name: label, legendgroup: term, showlegend: true, hoverinfo: "skip",
    });
  }
  // @ts-ignore Plotly is a global from /vendor/plotly.min.js
  Plotly.react(el, traces, layout, config);
}

/**
 * A unit as people write it: m/s^2/sqrt(Hz) -> m/s²/√Hz, deg/h -> °/h.
 * @param {string} u
 */
export function prettyUnit(u) {
  return u
    .replace(/sqrt\(([^)]*)\)/g, "√$1")
    .replace(/\^2/g, "²")
    .replace(/\^3/g, "³")
    .replace(/\*/g, "·")
    .replace(/\bdeg\b/g, "°");
}

/** The sentence of ``motion_note`` (core/noise.py) on a log that moves. */
const MOVING = /^this log moves/;

/**
 * On a log that moves the table is not the sensor's noise: one sentence says why and which
 * recording would give it; the figures stay one click away.
 * @param {string} tables
 */
function movingSummary(tables) {
  return `<div class="moving-summary" data-testid="moving-summary">
    <p>This log moves, so its Allan curves show the motion as well as the sensor's noise: the
      figures below are not the sensor's noise terms. A static recording (the sensor at rest, ideally
      for an hour or more) gives them<span data-static-link></span>.</p>
    <details><summary>show the figures anyway</summary><div class="noise-table">${tables}</div></details>
  </div>`;
}

/**
 * The noise table: one block per sensor, one column per axis.
 * @param {HTMLElement} el
 * @param {{sensors: Record<string, SensorAllan>, rate: number}} allan
 */
export function renderNoiseTable(el, allan) {
  let html = "";
  const moving = Object.values(allan.sensors).some((s) => s.note && MOVING.test(s.note));
  for (const [sensor, s] of Object.entries(allan.sensors)) {
    const note = s.note && !(moving && MOVING.test(s.note)) ? ` <span class="warn">${esc(s.note)}</span>` : "";
    html += `<div class="table-wrap"><table><caption>${esc(SENSOR_LABEL[sensor] || sensor)}${note}</caption>`;
    html += "<thead><tr><th></th><th>unit</th><th>x</th><th>y</th><th>z</th></tr></thead><tbody>";
    for (const row of s.table) {
      const cells = row.values.map((v, i) => {
        if (v === null) return `<td class="na" title="not identifiable from this log">n/a</td>`;
        const r = row.rel ? row.rel[i] : null;
        if (r === null || r === undefined) return `<td>${fmt(v)}</td>`;
        const pct = 100 * r < 10 ? (100 * r).toPrecision(2) : (100 * r).toFixed(0);
        return `<td title="1-sigma uncertainty of the fit: ±${pct} %">${fmt(v)}<small class="pm">±${pct}%</small></td>`;
      });
      html += `<tr><td class="q" title="${esc(row.quantity)}">${esc(row.symbol)}</td><td class="u" title="${esc(row.unit)}">${esc(prettyUnit(row.unit))}</td>${cells.join("")}</tr>`;
    }
    html += "</tbody></table></div>";
  }
  if (html && moving) html = movingSummary(html);
  el.innerHTML = html
    ? `${html}<p class="hint legend-note">N white noise density, σ_d = N·√fs per sample; B bias instability;
       K random walk, σ_bd = K/√fs per sample; ARW angle random walk; RRW rate random walk; VRW velocity
       random walk; Q quantization; R rate ramp. n/a: not identifiable from this log (too short for
       that slope, or not significant). ±: the fit's 1-sigma uncertainty. Hover a symbol for its name.</p>`
    : "<p>No sensor channels.</p>";
}
