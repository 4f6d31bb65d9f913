// @ts-check
/**
 * The Fleet page: a batch over stored datasets as a job (POST /fleet, progress from
 * GET /jobs/{id}) or a results file of ``imulab batch`` opened (POST /fleet/results); per
 * sensor a strip plot of N, B and K per axis across units, the datasheet limits drawn, failing
 * units red, outliers ringed; a click on a unit opens its Allan panel on the main page.
 */
import { api, apiUrl, token } from "./api.js";
import { SENSOR_LABEL, esc, fmt } from "./format.js";

const TERM_LABEL = /** @type {Record<string, string>} */ ({ white: "N (white noise)", bias_instability: "B (bias instability)", random_walk: "K (random walk)" });
const AXES = ["x", "y", "z"];
/** The unit of a term from the unit of the samples (as the noise table writes it). */
const TERM_UNIT = /** @type {Record<string, (u: string) => string>} */ ({
  white: (u) => `${u}/sqrt(Hz)`, bias_instability: (u) => u, random_walk: (u) => `${u}*sqrt(Hz)`,
});
/** Robust z (|log10 v - median| / (1.4826 MAD)) above which a unit is an outlier. */
const OUTLIER_Z = 3;
const POLL_MS = 300;

/** @param {string} id */
const $ = (id) => /** @type {HTMLElement} */ (document.getElementById(id));
/** @param {string} text */
const say = (text) => { $("fleet-status").textContent = text; };
/** @param {number} ms */
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

/** @type {any} */
let specInfo = null;

/** @returns {any} the spec typed, or null; throws with a message naming the problem */
function specValue() {
  const text = /** @type {HTMLTextAreaElement} */ ($("fleet-spec")).value.trim();
  if (!text) return null;
  try {
    return JSON.parse(text);
  } catch (err) {
    throw new Error(`the datasheet limits are not valid JSON: ${/** @type {Error} */ (err).message}`);
  }
}

/** @param {number[]} xs */
function median(xs) {
  const s = [...xs].sort((a, b) => a - b);
  const m = s.length >> 1;
  return s.length % 2 ? s[m] : (s[m - 1] + s[m]) / 2;
}

/**
 * Indices of outliers among positive values: robust z of log10 above OUTLIER_Z.
 * @param {number[]} values
 * @returns {Set<number>}
 */
export function outliers(values) {
  const logs = values.map((v) => Math.log10(v));
  if (logs.length < 4) return new Set();
  const med = median(logs);
  const mad = median(logs.map((l) => Math.abs(l - med)));
  if (!(mad > 0)) return new Set();
  return new Set(logs.flatMap((l, i) => (Math.abs(l - med) / (1.4826 * mad) > OUTLIER_Z ? [i] : [])));
}

/** A small deterministic jitter per unit, so units on one axis do not hide each other. @param {number} k */
const jitter = (k) => (((k * 0.618034) % 1) - 0.5) * 0.5;

/**
 * One figure per sensor: three subplots (N, B, K), x the axis, y the term (log).
 * @param {any} answer GET /fleet/{job} or POST /fleet/results
 */
function draw(answer) {
  const ok = answer.rows.filter((/** @type {any} */ r) => r.status === "ok");
  const units = [...new Set(ok.map((/** @type {any} */ r) => r.path))];
  const sensors = [...new Set(ok.map((/** @type {any} */ r) => r.sensor))];
  const host = $("fleet-plots");
  host.innerHTML = sensors.map((s) => `<h3>${esc(SENSOR_LABEL[s] || s)}</h3><div class="plot fleet-plot" data-testid="fleet-plot-${s}" id="fleet-plot-${s}"></div>`).join("");
  /** @type {string[]} */
  const flagged = [];
  for (const sensor of sensors) {
    const rows = ok.filter((/** @type {any} */ r) => r.sensor === sensor);
    /** @type {any[]} */
    const traces = [];
    /** @type {any} */
    const layout = { margin: { l: 60, r: 10, t: 26, b: 30 }, showlegend: false, shapes: [], annotations: [], hovermode: "closest" };
    answer.terms.forEach((/** @type {string} */ term, /** @type {number} */ ti) => {
      const xa = ti === 0 ? "x" : `x${ti + 1}`;
      const ya = ti === 0 ? "y" : `y${ti + 1}`;
      const x0 = ti * 0.35;
      layout[ti === 0 ? "xaxis" : `xaxis${ti + 1}`] = { domain: [x0, x0 + 0.29], tickvals: [0, 1, 2], ticktext: AXES, range: [-0.6, 2.6] };
      layout[ti === 0 ? "yaxis" : `yaxis${ti + 1}`] = { type: "log", anchor: xa, exponentformat: "power", title: { text: rows[0] ? (TERM_UNIT[term] || String)(rows[0].unit) : "" } };
      layout.annotations.push({ text: `<b>${TERM_LABEL[term] || term}</b>`, xref: "paper", yref: "paper", x: x0 + 0.145, y: 1.08, showarrow: false });
      const pts = rows.filter((/** @type {any} */ r) => r[term] !== null && r[term] > 0);
      const out = outliers(pts.map((/** @type {any} */ r) => r[term]));
      const verdict = (/** @type {any} */ r) => r[`pass_${sensor}_${term}`];
      traces.push({
        x: pts.map((/** @type {any} */ r) => AXES.indexOf(r.axis) + jitter(units.indexOf(r.path))),
        y: pts.map((/** @type {any} */ r) => r[term]),
        xaxis: xa, yaxis: ya, type: "scatter", mode: "markers",
        marker: {
          size: pts.map((/** @type {any} */ _r, /** @type {number} */ i) => (out.has(i) ? 13 : 8)),
          color: pts.map((/** @type {any} */ r) => (verdict(r) === false ? "#d62728" : verdict(r) === true ? "#2ca02c" : "#888")),
          line: { color: pts.map((/** @type {any} */ _r, /** @type {number} */ i) => (out.has(i) ? "#000" : "rgba(0,0,0,0)")), width: 2 },
        },
        customdata: pts.map((/** @type {any} */ r) => [r.dataset_id || "", r.path]),
        text: pts.map((/** @type {any} */ r) => r.path),
        meta: { sensor, term, failed: pts.map((/** @type {any} */ r) => verdict(r) === false), outlier: pts.map((/** @type {any} */ _r, /** @type {number} */ i) => out.has(i)) },
        hovertemplate: `%{text}<br>${term} %{y:.3g}<extra></extra>`,
      });
      pts.forEach((/** @type {any} */ r, /** @type {number} */ i) => {
        if (verdict(r) === false || out.has(i)) flagged.push(`${r.path}\t${sensor}\t${term}\t${r.axis}\t${r[term]}\t${verdict(r) === false ? "above the limit" : ""}${out.has(i) ? (verdict(r) === false ? ", " : "") + "outlier" : ""}`);
      });
      for (const lim of answer.limits.filter((/** @type {any} */ l) => l.sensor === sensor && l.term === term)) {
        layout.shapes.push({ type: "line", xref: xa, yref: ya, x0: -0.6, x1: 2.6, y0: lim.max_si, y1: lim.max_si, line: { color: "#000", width: 2, dash: "dash" } });
        layout.annotations.push({ text: `limit ${fmt(lim.value)} ${esc(lim.unit)}`, xref: xa, yref: ya, x: 2.5, y: Math.log10(lim.max_si), xanchor: "right", yanchor: "bottom", showarrow: false, font: { size: 10 } });
      }
    });
    const el = $(`fleet-plot-${sensor}`);
    // @ts-ignore Plotly is a global from /vendor/plotly.min.js
    Plotly.newPlot(el, traces, layout, { responsive: true, displaylogo: false });
    /** @type {any} */ (el).on("plotly_click", (/** @type {any} */ ev) => openUnit(ev.points[0].customdata));
  }
  renderFlagged(flagged, answer);
}

/** @param {string[]} flagged @param {any} answer */
function renderFlagged(flagged, answer) {
  const rows = flagged.map((line) => `<tr>${line.split("\t").map((c, i) => `<td>${i === 4 ? fmt(Number(c)) : esc(c)}</td>`).join("")}</tr>`);
  $("fleet-outliers").innerHTML = `<table><caption>${answer.units} units, ${answer.failed} failed to load; flagged:</caption>
    <thead><tr><th>unit</th><th>sensor</th><th>term</th><th>axis</th><th>value</th><th>why</th></tr></thead>
    <tbody>${rows.join("") || "<tr><td colspan=6>none</td></tr>"}</tbody></table>`;
}

/** @param {[string, string]} data [dataset id, path] */
function openUnit(data) {
  const [id, path] = data;
  if (id) location.href = `/?ds=${encodeURIComponent(id)}`;
  else say(`${path} is not a stored dataset: upload it to open its Allan panel`);
}

async function runBatch() {
  const ids = [...document.querySelectorAll("#fleet-datasets input:checked")].map((el) => /** @type {HTMLInputElement} */ (el).value);
  if (!ids.length) return say("tick at least one dataset");
  try {
    const { job_id: jobId } = await api("/fleet", { json: { dataset_ids: ids, spec: specValue() } });
    const bar = /** @type {HTMLProgressElement} */ ($("fleet-progress"));
    for (;;) {
      const job = await api(`/jobs/${jobId}`);
      bar.value = job.progress;
      say(`busy: ${job.message}`);
      if (job.status === "done") break;
      if (job.status === "failed" || job.status === "cancelled") throw new Error(job.error || job.status);
      await sleep(POLL_MS);
    }
    draw(await api(`/fleet/${jobId}`));
    say("ready");
  } catch (err) {
    say(`error: ${/** @type {Error} */ (err).message}`);
  }
}

async function openFile() {
  const input = /** @type {HTMLInputElement} */ ($("fleet-file"));
  const file = input.files && input.files[0];
  if (!file) return;
  try {
    const spec = specValue();
    /** @type {Record<string, string>} */
    const headers = { "Content-Type": "application/octet-stream" };
    if (token) headers.Authorization = `Bearer ${token}`;
    const res = await fetch(apiUrl("/fleet/results", spec ? { spec: JSON.stringify(spec) } : {}), { method: "POST", headers, body: file });
    const data = await res.json();
    if (!res.ok) throw new Error(data.detail || res.statusText);
    draw(data);
    say("ready");
  } catch (err) {
    say(`error: ${/** @type {Error} */ (err).message}`);
  }
}

async function start() {
  try {
    const [{ datasets }, info] = await Promise.all([api("/datasets"), api("/spec")]);
    specInfo = info;
    $("fleet-datasets").innerHTML = datasets.map((/** @type {any} */ d) => `<li><label><input type="checkbox" value="${esc(d.id)}" checked> ${esc(d.name)}</label></li>`).join("") || "<li>no datasets stored</li>";
    const sel = /** @type {HTMLSelectElement} */ ($("fleet-preset"));
    for (const name of Object.keys(info.presets)) sel.insertAdjacentHTML("beforeend", `<option value="${esc(name)}">${esc(name)}</option>`);
    sel.addEventListener("change", () => {
      const p = specInfo.presets[sel.value];
      /** @type {HTMLTextAreaElement} */ ($("fleet-spec")).value = p ? JSON.stringify(p.spec, null, 1) : "";
    });
    $("fleet-run").addEventListener("click", runBatch);
    $("fleet-file").addEventListener("change", openFile);
    say("ready");
  } catch (err) {
    say(`error: ${/** @type {Error} */ (err).message}`);
  }
}

// @ts-ignore Plotly global
if (window.Plotly) start();
else window.addEventListener("load", start, { once: true });
