// @ts-check
/** The dashboard: wires the upload, dataset list, plots, tuning panel and 3D view together. */
import { renderAllan, renderNoiseTable } from "./allan.js";
import { api, apiUrl } from "./api.js";
import { ComparePanel } from "./compare.js";
import { DatasheetPanel } from "./datasheet.js";
import { AXIS_COLORS, KIND_STYLE, SENSOR_LABEL, SENSOR_UNIT, esc, fmt } from "./format.js";
import { PageState } from "./pagestate.js";
import * as status from "./status.js";
import { Panels } from "./panels.js";
import { TuningPanel } from "./tuning.js";
import { Uploader } from "./upload.js";
import { WindowPlot } from "./windowplot.js";

const PLOT_CONFIG = {
  responsive: true,
  displaylogo: false,
  showSendToCloud: false,
  showLink: false,
  modeBarButtonsToRemove: ["sendDataToCloud", "lasso2d", "select2d"],
};

/** @param {string} id */
const $ = (id) => /** @type {HTMLElement} */ (document.getElementById(id));

const state = {
  /** @type {any} */ health: null,
  /** @type {any} */ dataset: null,
  /** @type {any} */ run: null,
  /** @type {any[]} */ datasets: [],
  /** @type {string | null} */ jobId: null,
  /** @type {EventSource | null} */ jobEvents: null,
  /** @type {EventSource | null} */ cursorEvents: null,
  commitSeq: 0,
  previewSeq: 0,
  previewBusy: false,
  previewAgain: false,
  lastCursorPost: 0,
  /** @type {number | null} */ pendingCursor: null,
};

/** the view (dataset, run, zoom, cursor, compared set): one place, mirrored in the URL */
const page = new PageState();

const signals = new WindowPlot($("signal-plot"), {
  rows: [],
  kinds: [
    { kind: "raw", label: "raw", ...KIND_STYLE.rawSignal },
    { kind: "filtered", label: "filtered", ...KIND_STYLE.filteredSignal },
  ],
  colors: AXIS_COLORS,
  config: PLOT_CONFIG,
  onRange: (r) => setRange(r, signals),
  onClick: (t) => moveCursor(t, true),
});

const attitude = new WindowPlot($("attitude-plot"), {
  rows: ["roll", "pitch", "yaw"].map((a) => ({ title: a, unit: "deg", channels: [a] })),
  kinds: [
    { kind: "reference", label: "reference", ...KIND_STYLE.reference },
    { kind: "raw", label: "from raw", ...KIND_STYLE.raw },
    { kind: "filtered", label: "from filtered", ...KIND_STYLE.filtered },
  ],
  colors: [KIND_STYLE.filtered.color],
  config: PLOT_CONFIG,
  wrapDeg: 180,
  onRange: (r) => setRange(r, attitude),
  onClick: (t) => moveCursor(t, true),
});

const tuning = new TuningPanel($("sensor-tuning"), {
  onPreview: () => requestPreview(),
  onCommit: () => commitRun(),
});

/**
 * The zoom of every time plot (null: the whole log), kept in the view.
 * @param {[number, number] | null} r seconds
 * @param {WindowPlot} [from] the plot the user zoomed (already at r)
 */
function setRange(r, from) {
  page.set({ range: r });
  for (const p of [signals, attitude]) if (p !== from) p.setRange(r);
  updateRangeLink();
}

const uploader = new Uploader({
  onStored: async (dataset, replaces) => {
    if (replaces) await api(`/datasets/${replaces}`, { method: "DELETE" }).catch(() => null);
    await refreshList();
    await selectDataset(dataset.id);
  },
  busy: status.busy,
  done: status.done,
  error: status.error,
});

// ----------------------------------------------------------------------------- cursor

/**
 * Move the vertical cursor on every plot; ``notify`` also tells the 3D view (throttled).
 * @param {number} t seconds
 * @param {boolean} [notify]
 */
function moveCursor(t, notify = false) {
  panels.cursor(t);
  page.set({ cursor: t });
  if (!notify || !state.health || !state.health.viser || !state.dataset) return;
  state.pendingCursor = t;
  const now = performance.now();
  const wait = Math.max(0, 100 - (now - state.lastCursorPost));
  setTimeout(() => {
    if (state.pendingCursor === null || !state.dataset) return;
    const tt = state.pendingCursor;
    state.pendingCursor = null;
    state.lastCursorPost = performance.now();
    api(`/datasets/${state.dataset.id}/cursor`, { method: "POST", json: { t: tt } }).catch(() => null);
  }, wait);
}

// keyboard scrubbing on the focused signal plot: 1 % of the visible range a step (10 % with shift)
$("signal-plot").addEventListener("keydown", (ev) => {
  if (ev.key !== "ArrowLeft" && ev.key !== "ArrowRight") return;
  const r = signals.visibleRange();
  if (!r) return;
  ev.preventDefault();
  const step = ((r[1] - r[0]) / 100) * (ev.shiftKey ? 10 : 1) * (ev.key === "ArrowLeft" ? -1 : 1);
  const now = signals.cursor === null ? r[0] : signals.cursor;
  moveCursor(Math.min(r[1], Math.max(r[0], now + step)), true);
});

/** The public hook: other views (the 3D playback) move the plots' cursor with it. */
// @ts-ignore
window.imulab = Object.assign(window.imulab || {}, {
  /** @param {number} t */
  setCursor: (t) => moveCursor(Number(t), false),
  signals,
  attitude,
  state,
  page,
});
window.addEventListener("message", (ev) => {
  if (ev.origin !== location.origin) return;
  const d = ev.data;
  if (d && d.type === "imulab:cursor" && Number.isFinite(d.t)) moveCursor(Number(d.t), false);
});

function listenCursor() {
  if (state.cursorEvents) state.cursorEvents.close();
  state.cursorEvents = null;
  if (!state.health || !state.health.viser || !state.dataset) return;
  const es = new EventSource(apiUrl(`/datasets/${state.dataset.id}/cursor/events`));
  es.onmessage = (ev) => {
    try {
      const d = JSON.parse(ev.data);
      if (d.source === "viser" && Number.isFinite(d.t)) moveCursor(d.t, false);
    } catch {
      /* ignore malformed events */
    }
  };
  state.cursorEvents = es;
}

// ----------------------------------------------------------------------------- datasets

async function refreshList() {
  const { datasets } = await api("/datasets");
  state.datasets = datasets;
  const ul = $("dataset-list");
  ul.innerHTML = datasets.length
    ? datasets
        .map(
          (/** @type {any} */ d) => `
      <li data-id="${esc(d.id)}" class="${state.dataset && state.dataset.id === d.id ? "selected" : ""}">
        <button type="button" class="pick" data-id="${esc(d.id)}" title="${esc(d.name)}">
          <span class="name">${esc(d.name)}</span>
          <span class="meta">${d.n.toLocaleString()} samples · ${fmt(d.rate, 4)} Hz · ${fmt(d.duration, 3)} s${d.has_reference ? " · ref" : ""}</span>
        </button>
        <button type="button" class="delete" data-id="${esc(d.id)}" aria-label="delete ${esc(d.name)}">×</button>
      </li>`,
        )
        .join("")
    : "<li class=\"empty\">no datasets yet: upload a log</li>";
  return datasets;
}

$("dataset-list").addEventListener("click", async (ev) => {
  const btn = /** @type {HTMLElement} */ (ev.target).closest("button");
  if (!btn) return;
  const id = /** @type {string} */ (btn.dataset.id);
  if (btn.classList.contains("delete")) {
    if (!btn.classList.contains("confirming")) return askDelete(btn);
    await status.track("deleting", async () => {
      await api(`/datasets/${id}`, { method: "DELETE" });
      const list = await refreshList();
      if (state.dataset && state.dataset.id === id) {
        state.dataset = null;
        if (list.length) await selectDataset(list[0].id);
      }
    });
  } else {
    await selectDataset(id);
  }
});

/**
 * The first click on a delete button asks; a second click within 6 s deletes, Escape or leaving
 * the button cancels.
 * @param {HTMLElement} btn
 */
function askDelete(btn) {
  const name = btn.getAttribute("aria-label") || "";
  btn.classList.add("confirming");
  btn.textContent = "delete?";
  btn.setAttribute("aria-label", `confirm ${name}: press again to delete`);
  // One reset ends this ask whatever ends it (Escape, blur, the timer): its listeners go with
  // it, so a later ask is not reset by this one's, and a key other than Escape does not use up
  // the Escape listener.
  const asking = new AbortController();
  const reset = () => {
    asking.abort();
    clearTimeout(timer);
    btn.classList.remove("confirming");
    btn.textContent = "×";
    btn.setAttribute("aria-label", name);
  };
  const timer = setTimeout(reset, 6000);
  btn.addEventListener("blur", reset, { signal: asking.signal });
  btn.addEventListener("keydown", (ev) => { if (ev.key === "Escape") reset(); }, { signal: asking.signal });
}

/**
 * Open a dataset. ``want`` is the rest of the view to open it with (from the URL or the back
 * button): its run, zoom and cursor; without it the whole log and the newest finished run.
 * @param {string} id
 * @param {{run?: string | null, range?: [number, number] | null, cursor?: number | null}} [want]
 */
async function selectDataset(id, want = {}) {
  await status.track("loading dataset", async () => {
    const meta = await api(`/datasets/${id}`);
    state.dataset = meta;
    state.run = null;
    const range = want.range || null;
    page.set({ dataset: id, run: null, range, cursor: want.cursor ?? null });
    signals.range = range;
    attitude.range = range;
    document.querySelectorAll("#dataset-list li").forEach((li) => li.classList.toggle("selected", /** @type {HTMLElement} */ (li).dataset.id === id));
    await panels.dataset(meta);
    if (state.dataset.id !== id) return;
    const done = meta.runs.filter((/** @type {any} */ r) => r.status === "done");
    const chosen = done.find((/** @type {any} */ r) => r.id === want.run) || done[0];
    if (chosen) await showRun(await api(`/runs/${chosen.id}`));
    else await commitRun();
    if (want.cursor !== undefined && want.cursor !== null) moveCursor(want.cursor, false);
    // the 3D view, also when the filter run failed (its raw estimate needs no run)
    if (state.dataset && state.dataset.id === id) setup3d(state.dataset, true);
  });
}

/** @param {any} meta the dataset's rows of the signal plot: one per sensor, x, y, z */
function signalRows(meta) {
  return meta.sensors.map((/** @type {string} */ s) => ({
    title: SENSOR_LABEL[s] || s,
    unit: s === "mag" ? (meta.units && meta.units.mag === "unknown" ? "" : "µT") : SENSOR_UNIT[s] || "",
    channels: ["x", "y", "z"].map((a) => `${s}_${a}`),
  }));
}

// @ts-ignore Plotly global: no figure of the previous dataset stays on screen
const purge = (/** @type {string} */ el) => Plotly.purge(el);

// ----------------------------------------------------------------------------- panels

const panels = new Panels();
panels.register({
  name: "allan",
  onDataset: (meta) => {
    purge("allan-plot");
    $("noise-table").innerHTML = "";
    setKalibrLink(null, "computing the Allan deviation");
    return loadAllan(meta.id);
  },
});
panels.register({
  name: "signals",
  onDataset: (meta) => {
    purge("signal-plot");
    signals.bound = false;
    return signals.show(meta.id, null, signalRows(meta), page.view.range);
  },
  onRun: (run) => signals.show(run.dataset_id, run.id, undefined, page.view.range),
  onCursor: (t) => signals.setCursor(t),
});
panels.register({
  name: "attitude",
  onDataset: (meta) => {
    purge("attitude-plot");
    attitude.data = {};
    attitude.bound = false;
    attitude.datasetId = null;
    $("verdict").textContent = "";
    $("attitude-errors").innerHTML = "";
    showResultStrip(null, meta);
  },
  onRun: (run) => {
    showAttitudeSummary(run.summary);
    showResultStrip(run, state.dataset);
    return run.summary && run.summary.estimator ? attitude.show(run.dataset_id, run.id, undefined, page.view.range) : undefined;
  },
  onCursor: (t) => attitude.setCursor(t),
});
panels.register({
  name: "tuning",
  onDataset: (meta) => tuning.setup(meta.sensors, meta.rate, meta.has_reference && meta.sensors.includes("acc") && meta.sensors.includes("gyr"), meta.units),
  onRun: (run) => {
    tuning.applyParams(run.params, run.request);
    if (!run.request) return;
    /** @type {HTMLInputElement} */ ($("smooth")).checked = !!run.request.smooth;
    /** @type {HTMLSelectElement} */ ($("estimator")).value = run.request.estimator || tuning.defaultEstimator;
  },
});
panels.register({
  name: "downloads",
  onDataset: () => setDownloads(null),
  onRun: (run) => setDownloads(run),
});
panels.register({
  name: "3d",
  onDataset: (meta) => {
    $("attitude-3d").dataset.dataset = "";
    setup3d(meta); // attached by selectDataset once the first run is shown (no CPU race)
    listenCursor();
  },
});
panels.register(new DatasheetPanel($("datasheet-panel"), $("allan-plot")));
panels.register(new ComparePanel($("compare-panel")));

/** @param {string} id */
async function loadAllan(id) {
  const allan = await api(`/datasets/${id}/allan`);
  if (!state.dataset || state.dataset.id !== id) return;
  renderAllan($("allan-plot"), allan, PLOT_CONFIG);
  renderNoiseTable($("noise-table"), allan);
  offerStaticDemo();
  setKalibrLink(allan.kalibr_yaml ? apiUrl(`/datasets/${id}/allan/kalibr.yaml`) : null, allan.kalibr_note);
}

/** On a moving log, point to the static demo recording when the list holds it. */
function offerStaticDemo() {
  const slot = document.querySelector("#noise-table [data-static-link]");
  const demo = state.datasets.find((/** @type {any} */ d) => d.id === "demo-static");
  if (!slot || !demo || (state.dataset && state.dataset.id === demo.id)) return;
  slot.innerHTML = `; the <button type="button" class="linkish">static demo recording</button> shows them for this sensor`;
  /** @type {HTMLElement} */ (slot.querySelector("button")).addEventListener("click", () => selectDataset(demo.id));
}

/**
 * The Kalibr link: a download when the file exists; otherwise plain text (no href, so it is no
 * tab stop and starts no failing download) with the reason.
 * @param {string | null} href
 * @param {string} [note]
 */
function setKalibrLink(href, note) {
  const link = /** @type {HTMLAnchorElement} */ ($("kalibr-link"));
  if (href) {
    link.href = href;
    link.removeAttribute("aria-disabled");
    link.textContent = "Kalibr imu.yaml";
    link.title = "Kalibr-style noise file (continuous densities, max over axes)";
  } else {
    link.removeAttribute("href");
    link.setAttribute("aria-disabled", "true");
    link.textContent = "Kalibr imu.yaml: n/a";
    link.title = note || "the log needs an accelerometer and a gyroscope";
  }
}

/**
 * The 3D panel. The viewer is attached once the dataset's first run is shown (``attach``), so
 * its scene holds the run's raw and filtered tracks and its start does not compete with the
 * first plots for the CPU.
 * @param {any} meta
 * @param {boolean} [attach]
 */
function setup3d(meta, attach = false) {
  const host = $("attitude-3d");
  if (!attach) {
    host.innerHTML = `<p class="note">The 3D view opens when the first filter run is ready.</p>`;
    return;
  }
  if (host.dataset.dataset === meta.id && host.querySelector("iframe")) return;
  host.dataset.dataset = meta.id;
  const src = `/viser/${encodeURIComponent(meta.id)}/`; // the token rides in the cookie
  host.innerHTML = `<iframe title="3D attitude of ${esc(meta.name)}" src="${src}" loading="lazy"></iframe>`;
  // loading the viewer rebuilds the dataset's scene with the finished run's tracks: the cursor
  // stream opened before would follow the old scene, so it is opened again on the new one
  /** @type {HTMLIFrameElement} */ (host.querySelector("iframe")).addEventListener("load", () => {
    if (state.dataset && state.dataset.id === meta.id) listenCursor();
  });
}

// ----------------------------------------------------------------------------- runs

/** @param {any} run */
function setDownloads(run) {
  const full = /** @type {HTMLAnchorElement} */ ($("download-csv"));
  const range = /** @type {HTMLAnchorElement} */ ($("download-range"));
  if (!run) {
    full.removeAttribute("href");
    range.removeAttribute("href");
    full.setAttribute("aria-disabled", "true");
    range.setAttribute("aria-disabled", "true");
    return;
  }
  full.href = apiUrl(`/runs/${run.id}/export.csv`);
  full.removeAttribute("aria-disabled");
  range.removeAttribute("aria-disabled");
  updateRangeLink();
}

function updateRangeLink() {
  const range = /** @type {HTMLAnchorElement} */ ($("download-range"));
  if (!state.run) return;
  const r = signals.visibleRange();
  range.href = apiUrl(`/runs/${state.run.id}/export.csv`, r ? { t0: r[0].toFixed(6), t1: r[1].toFixed(6) } : {});
}

/** @param {any} run */
async function showRun(run) {
  if (!state.dataset || run.dataset_id !== state.dataset.id) return;
  state.run = run;
  page.set({ run: run.id });
  await panels.run(run);
  $("run-info").textContent = `run ${run.id.slice(0, 8)}: ${run.summary ? `${fmt(run.summary.seconds)} s` : ""}`;
}

/** The trial files of BROAD the imulab estimator's defaults were chosen on ("07_undisturbed..."). */
const BROAD_TRIAL = /^(\d{2})_(?:un)?disturbed_[a-z0-9_]+?(?:\.csv)?(?:\.gz)?$/i;

/**
 * A note when the estimator's parameters were chosen on the log shown: imulab's defaults come
 * from the BROAD trials, so a BROAD trial is an in-sample figure for it.
 * @param {any} run
 * @param {any} meta
 * @returns {string}
 */
function inSampleNote(run, meta) {
  const estimator = run && run.summary && run.summary.estimator;
  if (!estimator || !estimator.startsWith("imulab") || !meta) return "";
  const names = [meta.name, meta.source].filter(Boolean).map((n) => String(n).split(/[\\/]/).pop() || "");
  const hit = names.map((n) => n.match(BROAD_TRIAL)).find(Boolean);
  return hit
    ? `In-sample: imulab's estimator defaults were chosen on the nine shared BROAD trials, trial ${hit[1]} among them; its figures here are not held-out ones.`
    : "";
}

/**
 * The result strip beside the tuning panel: the verdict and the total RMSE raw vs filtered.
 * @param {any} run null while a dataset opens
 * @param {any} meta the dataset
 */
function showResultStrip(run, meta) {
  const strip = $("result-strip");
  const summary = run && run.summary;
  const errs = summary && summary.errors;
  const raw = errs && errs.raw && errs.raw.total_rmse_deg;
  const filt = errs && errs.filtered && errs.filtered.total_rmse_deg;
  const head = $("result-numbers");
  if (!summary) {
    head.textContent = meta ? "waiting for the first filter run" : "";
  } else if (Number.isFinite(raw) && Number.isFinite(filt)) {
    const worse = filt > raw * 1.0005;
    head.innerHTML = `total attitude RMSE: raw <b>${fmt(raw)}°</b> → filtered <b class="${worse ? "bad" : "good"}">${fmt(filt)}°</b>`;
  } else {
    head.textContent = meta && meta.has_reference ? "no attitude error (the estimate failed)" : "no reference orientation: no attitude error to show";
  }
  $("result-verdict").textContent = summary && summary.verdict ? summary.verdict : "";
  $("result-note").textContent = inSampleNote(run, meta);
  strip.classList.toggle("bad", !!(summary && /worse/.test(summary.verdict || "")));
}

/** @param {any} summary */
function showAttitudeSummary(summary) {
  const v = $("verdict");
  v.textContent = summary && summary.verdict ? `${summary.estimator || "attitude"}: ${summary.verdict}` : "";
  if (summary && summary.tuning && summary.tuning.verdict) {
    v.textContent += ` Search: ${summary.tuning.verdict}`;
  }
  v.className = "verdict" + (summary && /worse/.test(summary.verdict || "") ? " bad" : "");
  const host = $("attitude-errors");
  const errs = summary && summary.errors;
  if (!errs) {
    host.innerHTML = "";
    return;
  }
  const cols = ["total", "inclination", "heading", "roll", "pitch", "yaw"];
  const row = (/** @type {string} */ label, /** @type {any} */ e) =>
    `<tr><th scope="row">${label}</th>${cols.map((c) => `<td>${fmt(e && e[`${c}_rmse_deg`])}</td>`).join("")}</tr>`;
  host.innerHTML = `<table><caption>RMSE against the reference (deg)</caption>
    <thead><tr><th></th>${cols.map((c) => `<th>${c}</th>`).join("")}</tr></thead>
    <tbody>${row("from raw", errs.raw)}${row("from filtered", errs.filtered)}</tbody></table>`;
}

/** Filter the whole log with the panel's settings (a job with progress when it is long). */
async function commitRun() {
  if (!state.dataset) return;
  const seq = ++state.commitSeq;
  const id = state.dataset.id;
  if (state.jobId) {
    api(`/jobs/${state.jobId}`, { method: "DELETE" }).catch(() => null);
    state.jobId = null;
  }
  if (state.jobEvents) state.jobEvents.close();
  const ok = await status.track("filtering the whole log", async () => {
    const res = await api(`/datasets/${id}/filter`, { method: "POST", json: tuning.request() });
    if (seq !== state.commitSeq) return true;
    if (res.job_id) {
      state.jobId = res.job_id;
      await followJob(res.job_id);
    }
    if (seq !== state.commitSeq) return true;
    const run = res.run || (await api(`/runs/${res.run_id}`));
    if (run.status !== "done") throw new Error(run.error || `run ${run.status}`);
    await showRun(run);
    return true;
  });
  if (!ok && seq === state.commitSeq) restoreApplied();
}

/**
 * After a cancelled or failed run the controls go back to the run in effect, and the status
 * line says so (the plots never left it).
 */
function restoreApplied() {
  const run = state.run;
  if (!run || !state.dataset || run.dataset_id !== state.dataset.id) return;
  tuning.restore(run.params, run.request);
  const st = $("status");
  const was = st.textContent && st.textContent.startsWith("error") ? `${st.textContent}; ` : "cancelled; ";
  st.textContent = `${was}showing the last applied run (${run.id.slice(0, 8)})`;
  $("run-info").textContent = `in effect: run ${run.id.slice(0, 8)}`;
}

/**
 * Follow a job over SSE until it ends; the status line shows its progress.
 * @param {string} jobId
 */
function followJob(jobId) {
  const cancel = $("cancel-job");
  cancel.hidden = false;
  return new Promise((resolve, reject) => {
    const es = new EventSource(apiUrl(`/jobs/${jobId}/events`));
    state.jobEvents = es;
    // cancel takes effect at once: the job is stopped on the server, its stream dropped, and
    // the controls go back to the run in effect (commitRun's AbortError path)
    cancel.onclick = () => {
      api(`/jobs/${jobId}`, { method: "DELETE" }).catch(() => null);
      es.close();
      cancel.hidden = true;
      if (state.jobId === jobId) state.jobId = null;
      reject(new DOMException("cancelled", "AbortError"));
    };
    const handle = (/** @type {MessageEvent} */ ev) => {
      const job = JSON.parse(ev.data);
      if (job.status === "running" || job.status === "queued") {
        $("status").textContent = `busy: ${job.message} ${Math.round(100 * job.progress)} %`;
        return;
      }
      es.close();
      cancel.hidden = true;
      if (state.jobId === jobId) state.jobId = null;
      if (job.status === "done") resolve(job);
      else if (job.status === "cancelled") reject(new DOMException("cancelled", "AbortError"));
      else reject(new Error(job.error || "the job failed"));
    };
    es.addEventListener("progress", handle);
    es.addEventListener("end", handle);
    es.onerror = () => {
      es.close();
      cancel.hidden = true;
      reject(new Error("lost the job's progress stream"));
    };
  });
}

/** Re-filter only the visible window now (one request in flight; the newest settings win). */
async function requestPreview() {
  if (!state.dataset) return;
  if (state.previewBusy) {
    state.previewAgain = true;
    return;
  }
  state.previewBusy = true;
  const seq = ++state.previewSeq;
  try {
    const r = signals.visibleRange();
    const req = tuning.request();
    if (tuning.presets.some((p) => p.search && p.name === req.preset)) return; // a search, not a preview
    const body = {
      ...req,
      t0: r ? r[0] : null,
      t1: r ? r[1] : null,
      points: signals.points(),
      channels: signals.channels(),
    };
    const res = await api(`/datasets/${state.dataset.id}/preview`, { method: "POST", json: body });
    if (seq === state.previewSeq) {
      /** @type {Record<string, any>} */
      const series = {};
      for (const [ch, v] of Object.entries(res.channels)) series[ch] = v.filtered;
      signals.setPreview(series);
      tuning.applyPreview(res.sensors);
      $("run-info").textContent = `preview: ${fmt(res.server_ms)} ms on the server`;
    }
  } catch (err) {
    status.error(err);
  } finally {
    state.previewBusy = false;
    if (state.previewAgain) {
      state.previewAgain = false;
      requestPreview();
    }
  }
}

// ----------------------------------------------------------------------------- start

/**
 * Let the file chooser offer every file ending the server reads (GET /api/v1/meta), so a
 * format added to the registry needs no edit here.
 * @param {string[] | undefined} suffixes
 */
function offerFormats(suffixes) {
  const input = /** @type {HTMLInputElement | null} */ (document.getElementById("upload-input"));
  if (input && suffixes && suffixes.length) input.accept = [...suffixes, "text/csv"].join(",");
}

async function start() {
  await status.track("connecting", async () => {
    const [health, meta] = await Promise.all([api("/health"), api("/meta")]);
    state.health = health;
    tuning.setMeta(meta);
    offerFormats(meta.upload_suffixes);
    const list = await refreshList();
    const want = page.view; // from the URL: a copied link, a reload, the Fleet page's links
    const first = list.find((/** @type {any} */ d) => d.id === want.dataset) || list[0];
    if (first) await selectDataset(first.id, first.id === want.dataset ? { ...want } : {});
  });
}

/** The back / forward button: open the view of the URL. */
window.addEventListener("popstate", async () => {
  const want = { ...page.reload() };
  if (!want.dataset) return;
  page.restoring = true;
  try {
    if (!state.dataset || state.dataset.id !== want.dataset) {
      await selectDataset(want.dataset, want);
      return;
    }
    if (want.run && (!state.run || state.run.id !== want.run)) {
      await status.track("loading run", async () => showRun(await api(`/runs/${want.run}`)));
    }
    setRange(want.range);
    if (want.cursor !== null) moveCursor(want.cursor, false);
  } finally {
    page.restoring = false;
  }
});

function whenPlotly() {
  // @ts-ignore
  if (window.Plotly) start();
  else window.addEventListener("load", start, { once: true });
}
whenPlotly();
