// @ts-check
/**
 * The tuning panel: per sensor a preset, a cutoff slider (log scale) and q, r inputs, with the
 * effective cutoff and lag; a global smoother switch and attitude estimator.
 * Dragging calls onPreview (the visible window is re-filtered at once); releasing, or editing
 * q / r, calls onCommit (the whole log as a run).
 */
import { SENSOR_LABEL, SENSOR_UNIT, esc, fmt } from "./format.js";

/** ms after the last slider step before the whole log is filtered (keyboard steps, drags) */
const COMMIT_DELAY_MS = 600;

/**
 * A preset's menu label; the thesis preset says it is the thesis's method.
 * @param {{name: string, label: string}} p
 */
function presetLabel(p) {
  return p.name === "thesis" ? "the thesis's method (Allan R, Q = R/√(2n−1))" : p.label;
}

/** @typedef {{preset: string, mode: "preset" | "cutoff" | "qr", cutoff: number | null, q: number[] | null, r: number[] | null}} SensorState */

/** @typedef {{name: string, label: string, description: string, needs_reference: boolean, search: boolean}} Preset */
/** @typedef {{name: string, label: string, description: string, available: boolean}} EstimatorInfo */
/** @typedef {{presets: Preset[], estimators: EstimatorInfo[], default_preset: string, default_estimator: string}} Meta */

/**
 * Parse "a" or "a, b, c" into 3 positive numbers.
 * @param {string} text
 * @returns {number[] | null}
 */
function parseTriple(text) {
  const parts = text.split(/[\s,;]+/).filter(Boolean).map(Number);
  if (parts.length === 1) parts.push(parts[0], parts[0]);
  if (parts.length !== 3 || parts.some((v) => !Number.isFinite(v) || v < 0)) return null;
  return parts;
}

/** @param {number[] | null | undefined} v */
function showTriple(v) {
  if (!v) return "";
  const same = v.every((x) => Math.abs(x - v[0]) <= 1e-12 * Math.abs(v[0]));
  return same ? fmt(v[0], 4) : v.map((x) => fmt(x, 4)).join(", ");
}

export class TuningPanel {
  /**
   * @param {HTMLElement} host
   * @param {{onPreview: () => void, onCommit: () => void}} handlers
   */
  constructor(host, handlers) {
    this.host = host;
    this.handlers = handlers;
    /** @type {Record<string, SensorState>} */
    this.state = {};
    /** @type {Record<string, {enabled: boolean, cutoff: number | null}>} the last run's filters */
    this.found = {};
    this.rate = 100;
    this.smooth = /** @type {HTMLInputElement} */ (document.getElementById("smooth"));
    this.estimator = /** @type {HTMLSelectElement} */ (document.getElementById("estimator"));
    this.smooth.addEventListener("change", () => this.handlers.onCommit());
    this.estimator.addEventListener("change", () => this.handlers.onCommit());
    /** @type {Preset[]} */
    this.presets = [];
    this.defaultPreset = "";
    this.defaultEstimator = "";
    this.best = "";
    /** the preset the page opens a dataset with (see ``pageDefault``) */
    this.openPreset = "";
    this.commitTimer = 0;
  }

  /**
   * The preset a dataset opens with: it must not make the estimate worse on the log shown. With
   * a reference that is the best-for-attitude search (unfiltered is one of its candidates);
   * without one there is nothing to judge a filter by, so the signals stay unfiltered. The
   * thesis preset stays one choice away in every sensor's menu.
   * @param {boolean} hasReference
   */
  pageDefault(hasReference) {
    if (hasReference && this.best) return this.best;
    return this.presets.some((p) => p.name === "none") ? "none" : this.defaultPreset;
  }

  /** Filter the whole log once the user stops moving a slider. */
  commitSoon() {
    clearTimeout(this.commitTimer);
    this.commitTimer = window.setTimeout(() => this.handlers.onCommit(), COMMIT_DELAY_MS);
  }

  /**
   * Build the estimator and preset choices from the registries (GET /api/v1/meta).
   * @param {Meta} meta
   */
  setMeta(meta) {
    this.presets = meta.presets;
    this.defaultPreset = meta.default_preset;
    this.defaultEstimator = meta.default_estimator;
    const search = meta.presets.find((p) => p.search);
    /** the search preset (best for attitude), the one whose ``search`` is true */
    this.best = search ? search.name : "";
    this.estimator.innerHTML = meta.estimators
      .map((e) => {
        const missing = e.available ? "" : " (not installed)";
        return `<option value="${esc(e.name)}" title="${esc(e.description)}"${e.available ? "" : " disabled"}>${esc(e.label + missing)}</option>`;
      })
      .join("");
    this.estimator.value = meta.default_estimator;
  }

  /**
   * Build the controls for a dataset's sensors.
   * @param {string[]} sensors
   * @param {number} rate Hz
   * @param {boolean} [hasReference] offer the best-for-attitude search (needs a reference)
   * @param {Record<string, string>} [units] the dataset's units (mag: as stored)
   */
  setup(sensors, rate, hasReference = false, units = {}) {
    this.rate = rate;
    clearTimeout(this.commitTimer);
    this.openPreset = this.pageDefault(hasReference);
    const presets = this.presets.filter((p) => hasReference || !p.needs_reference);
    const help = presets.map((p) => `${p.label}: ${p.description}`).join("; ");
    this.state = {};
    const maxLog = Math.log10(rate / 2);
    const minLog = Math.log10(Math.max(rate / 2e4, 0.01));
    this.host.innerHTML = sensors.map((s) => this.sensorHtml(s, presets, help, minLog, maxLog, units)).join("");
    for (const s of sensors) {
      this.state[s] = { preset: this.openPreset, mode: "preset", cutoff: null, q: null, r: null };
      this.select(s, "preset").value = this.openPreset;
      this.syncDisabled(s);
      const sel = this.select(s, "preset");
      const slider = this.input(s, "cutoff");
      const q = this.input(s, "q");
      const r = this.input(s, "r");
      sel.addEventListener("change", () => {
        if (sel.value === this.best) {
          // one search over every sensor: all selects follow
          for (const other of Object.keys(this.state)) {
            this.state[other] = { preset: this.best, mode: "preset", cutoff: null, q: null, r: null };
            this.select(other, "preset").value = this.best;
            this.syncDisabled(other);
          }
        } else {
          this.leaveBest();
          this.state[s] = { preset: sel.value, mode: "preset", cutoff: null, q: null, r: null };
        }
        this.syncDisabled(s);
        this.handlers.onCommit();
      });
      slider.addEventListener("input", () => {
        this.leaveBest();
        clearTimeout(this.commitTimer);
        const st = this.state[s];
        if (st.preset === "none") {
          // a cutoff on an unfiltered sensor: the noise model's filter with that cutoff
          st.preset = "noise-model";
          this.select(s, "preset").value = st.preset;
          this.syncDisabled(s);
        }
        st.mode = "cutoff";
        st.cutoff = 10 ** Number(slider.value);
        this.sayCutoff(s);
        this.showEffective(s, null, null);
        this.handlers.onPreview();
      });
      slider.addEventListener("change", () => this.commitSoon());
      /** @type {[HTMLInputElement, "q" | "r"][]} */
      const fields = [[q, "q"], [r, "r"]];
      for (const [el, key] of fields) {
        el.addEventListener("input", () => {
          if (parseTriple(el.value)) this.fieldError(el, "");
        });
        el.addEventListener("change", () => {
          // a field being edited when the next dataset replaced the panel fires change on removal
          if (!el.isConnected || !this.state[s]) return;
          const v = parseTriple(el.value);
          if (!v) {
            this.fieldError(el, `"${el.value}" is not one number or three separated by commas, each >= 0; the filter in effect is still the last run's`);
            return;
          }
          this.fieldError(el, "");
          this.leaveBest();
          const st = this.state[s];
          if (st.mode !== "qr") {
            st.q = parseTriple(q.value);
            st.r = parseTriple(r.value);
          }
          st.mode = "qr";
          st[key] = v;
          this.handlers.onPreview();
          this.handlers.onCommit();
        });
      }
    }
  }

  /**
   * One sensor's controls; every name says the sensor and the unit.
   * @param {string} s
   * @param {Preset[]} presets
   * @param {string} help
   * @param {number} minLog log10 Hz
   * @param {number} maxLog log10 Hz
   * @param {Record<string, string>} units
   */
  sensorHtml(s, presets, help, minLog, maxLog, units) {
    const name = SENSOR_LABEL[s] || s;
    const unit = SENSOR_UNIT[s] || (units && units[s]) || "unit";
    const sq = `(${unit})²`;
    const start = Math.min(1, maxLog);
    return `
      <fieldset class="sensor" data-sensor="${s}">
        <legend>${esc(name)}</legend>
        <div class="row"><label for="preset-${s}">preset</label>
          <select id="preset-${s}" data-testid="preset-${s}" title="${esc(help)}" aria-label="${esc(name)} filter preset">
            ${presets.map((p) => `<option value="${esc(p.name)}">${esc(presetLabel(p))}</option>`).join("")}
          </select></div>
        <div class="row"><label for="cutoff-${s}">cutoff</label>
          <input id="cutoff-${s}" data-testid="cutoff-${s}" type="range" min="${minLog.toFixed(2)}"
                 max="${maxLog.toFixed(2)}" step="0.01" value="${start.toFixed(2)}"
                 aria-label="${esc(name)} cutoff frequency (Hz)" aria-valuetext="${fmt(10 ** start)} Hz"
                 aria-describedby="eff-${s}">
        </div>
        <div class="row"><label for="q-${s}" title="process noise per step, ${esc(sq)}">q</label>
          <input id="q-${s}" data-testid="q-${s}" type="text" inputmode="decimal" spellcheck="false"
                 aria-label="${esc(name)} q, process noise per step in ${esc(sq)}" aria-describedby="err-q-${s}"></div>
        <p id="err-q-${s}" class="field-error" role="alert"></p>
        <div class="row"><label for="r-${s}" title="measurement noise, ${esc(sq)} (the thesis preset puts a deviation here)">r</label>
          <input id="r-${s}" data-testid="r-${s}" type="text" inputmode="decimal" spellcheck="false"
                 aria-label="${esc(name)} r, measurement noise in ${esc(sq)}" aria-describedby="err-r-${s}"></div>
        <p id="err-r-${s}" class="field-error" role="alert"></p>
        <div id="eff-${s}" class="effective" data-testid="effective-${s}" aria-live="polite"></div>
      </fieldset>`;
  }

  /**
   * Mark a q / r field invalid with a message beside it, or clear the mark ("").
   * @param {HTMLInputElement} el
   * @param {string} message
   */
  fieldError(el, message) {
    const box = /** @type {HTMLElement} */ (this.host.querySelector(`#err-${el.id}`));
    if (message) el.setAttribute("aria-invalid", "true");
    else el.removeAttribute("aria-invalid");
    if (box) box.textContent = message;
  }

  /** The cutoff slider announces its frequency in Hz, not its log10 position. @param {string} s */
  sayCutoff(s) {
    const slider = this.input(s, "cutoff");
    slider.setAttribute("aria-valuetext", `${fmt(10 ** Number(slider.value))} Hz`);
  }

  /**
   * Put the controls back to a run's settings (after a cancelled or failed run): the presets,
   * q, r and cutoff the run was made with, every field's error mark cleared.
   * @param {Record<string, any>} params
   * @param {Record<string, any>} [request]
   */
  restore(params, request) {
    clearTimeout(this.commitTimer);
    const best = !!(request && request.preset === this.best && this.best);
    for (const s of Object.keys(this.state)) {
      this.state[s] = { preset: best ? this.best : this.state[s].preset, mode: "preset", cutoff: null, q: null, r: null };
      for (const w of ["q", "r"]) this.fieldError(this.input(s, w), "");
    }
    this.applyParams(params, request);
    if (request) {
      this.smooth.checked = !!request.smooth;
      if (request.estimator) this.estimator.value = request.estimator;
    }
  }

  /**
   * Hand-tuning after a best-for-attitude run: every sensor keeps the cutoff the search found
   * (as the noise-model preset it is), or stays unfiltered.
   */
  leaveBest() {
    for (const [s, st] of Object.entries(this.state)) {
      if (st.preset !== this.best) continue;
      const found = this.found[s];
      if (found && found.enabled && found.cutoff) {
        this.state[s] = { preset: "noise-model", mode: "cutoff", cutoff: found.cutoff, q: null, r: null };
        this.select(s, "preset").value = "noise-model";
      } else {
        this.state[s] = { preset: "none", mode: "preset", cutoff: null, q: null, r: null };
        this.select(s, "preset").value = "none";
      }
      this.syncDisabled(s);
    }
  }

  /** @param {string} s @param {string} what */
  input(s, what) {
    return /** @type {HTMLInputElement} */ (this.host.querySelector(`#${what}-${s}`));
  }

  /** @param {string} s @param {string} what */
  select(s, what) {
    return /** @type {HTMLSelectElement} */ (this.host.querySelector(`#${what}-${s}`));
  }

  /**
   * q and r are disabled where they are not in effect: with "none" and while the search decides
   * (the cutoff slider stays: moving it filters with the noise model at that cutoff).
   * @param {string} s
   */
  syncDisabled(s) {
    const p = this.state[s].preset;
    for (const w of ["q", "r"]) this.input(s, w).disabled = p === "none" || (p === this.best && !!this.best);
  }

  /**
   * The filter request for the current controls (POST /filter and /preview bodies).
   * @returns {any}
   */
  request() {
    const smooth = this.smooth.checked;
    const estimator = this.estimator.value;
    if (this.best && Object.values(this.state).some((st) => st.preset === this.best)) {
      return { preset: this.best, smooth, estimator };
    }
    /** @type {Record<string, any>} */
    const sensors = {};
    for (const [s, st] of Object.entries(this.state)) {
      /** @type {any} */
      const o = { preset: st.preset };
      if (st.preset === "none") o.enabled = false;
      else if (st.mode === "cutoff" && st.cutoff) o.cutoff_hz = st.cutoff;
      else if (st.mode === "qr" && st.q && st.r) {
        o.q = st.q;
        o.r = st.r;
      }
      sensors[s] = o;
    }
    // every sensor names its own preset; the request's own one is never the search here
    const base = this.openPreset && this.openPreset !== this.best ? this.openPreset : "none";
    return { preset: base, smooth, estimator, sensors };
  }

  /**
   * Show a run's (or a preview's) parameters in the controls.
   * @param {Record<string, any>} params {sensor: {preset, enabled, q, r, cutoff_hz, lag_samples}}
   * @param {Record<string, any>} [request] the run's request (per-sensor presets)
   */
  applyParams(params, request) {
    for (const [s, p] of Object.entries(params || {})) {
      if (!this.state[s]) continue;
      const reqPreset = request && request.sensors && request.sensors[s] && request.sensors[s].preset;
      const st = this.state[s];
      this.found[s] = { enabled: !!p.enabled, cutoff: p.cutoff_hz ? p.cutoff_hz[0] : null };
      st.preset = reqPreset || p.preset || st.preset;
      this.select(s, "preset").value = st.preset;
      this.syncDisabled(s);
      if (!p.enabled) {
        // nothing of an earlier run stays editable: the run filtered nothing here
        st.q = null;
        st.r = null;
        this.input(s, "q").value = "";
        this.input(s, "r").value = "";
        this.input(s, "q").placeholder = "not filtered";
        this.input(s, "r").placeholder = "not filtered";
        this.showEffective(s, null, null, "not filtered");
        continue;
      }
      st.q = p.q;
      st.r = p.r;
      this.input(s, "q").value = showTriple(p.q);
      this.input(s, "r").value = showTriple(p.r);
      const fc = p.cutoff_hz && p.cutoff_hz[0];
      if (fc && Number.isFinite(fc) && st.mode !== "cutoff") this.input(s, "cutoff").value = Math.log10(fc).toFixed(2);
      this.sayCutoff(s);
      this.showEffective(s, p.cutoff_hz, p.lag_samples);
    }
  }

  /**
   * @param {string} s
   * @param {(number|null)[] | null} cutoff Hz per axis
   * @param {(number|null)[] | null} lag samples per axis
   * @param {string} [note]
   */
  showEffective(s, cutoff, lag, note) {
    const el = /** @type {HTMLElement} */ (this.host.querySelector(`#eff-${s}`));
    if (note) {
      el.textContent = note;
      return;
    }
    const st = this.state[s];
    if (!cutoff) {
      el.textContent = st.cutoff ? `cutoff ${fmt(st.cutoff)} Hz (computing…)` : "";
      return;
    }
    const fc = cutoff[0];
    const lg = lag ? lag[0] : null;
    const fcText = fc === null ? "above Nyquist" : `${fmt(fc)} Hz`;
    const lagText = lg === null ? "n/a" : `${fmt(lg)} samples (${fmt((1000 * lg) / this.rate)} ms)`;
    el.textContent = `effective cutoff ${fcText}, lag ${lagText}`;
  }

  /** @param {Record<string, any>} sensors preview's per-sensor info */
  applyPreview(sensors) {
    for (const [s, info] of Object.entries(sensors || {})) {
      if (!this.state[s]) continue;
      if (!info.enabled) continue;
      this.input(s, "q").value = showTriple(info.q);
      this.input(s, "r").value = showTriple(info.r);
      this.showEffective(s, info.cutoff_hz, info.lag_samples);
    }
  }
}
