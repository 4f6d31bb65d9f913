// @ts-check
/**
 * A plotly figure of long time series fed by the window endpoint: one subplot per row, all rows
 * on one shared x axis (zoom and unified hover stay in sync), re-requested decimated whenever
 * the visible range changes; responses of superseded requests are dropped (sequence number and
 * AbortController).
 */
import { api } from "./api.js";

/** @typedef {{t: number[], y: number[]}} Series */
/** @typedef {{title: string, unit: string, channels: string[]}} Row */
/**
 * A kind of trace (raw, filtered, reference, ...): its style. ``color`` gives every trace of the
 * kind that colour; without it each channel takes its own colour from ``colors``.
 * @typedef {{kind: string, label: string, width: number, opacity: number, dash?: string, color?: string}} Kind
 */

/**
 * Break a wrapped angle where it jumps by more than ``limit`` (a roll going from +179 to -179
 * deg is drawn as a gap, not as a vertical wall): a null is inserted between the two samples.
 * @param {number[]} t seconds
 * @param {(number | null)[]} y deg
 * @param {number} limit deg
 * @returns {{x: (number | null)[], y: (number | null)[]}}
 */
export function breakWraps(t, y, limit) {
  /** @type {(number | null)[]} */
  const x = [];
  /** @type {(number | null)[]} */
  const out = [];
  for (let i = 0; i < y.length; i++) {
    const a = i > 0 ? y[i - 1] : null;
    const b = y[i];
    if (a !== null && b !== null && Math.abs(b - a) > limit) {
      x.push(null);
      out.push(null);
    }
    x.push(t[i]);
    out.push(b);
  }
  return { x, y: out };
}

export class WindowPlot {
  /**
   * @param {HTMLElement} el
   * @param {{rows: Row[], kinds: Kind[], colors: string[], config: object, height?: number, wrapDeg?: number, onRange?: (r: [number, number] | null) => void, onClick?: (t: number) => void}} opts
   *   ``wrapDeg``: the series are wrapped angles, broken where a step exceeds it
   */
  constructor(el, opts) {
    this.el = el;
    this.opts = opts;
    /** @type {string | null} */
    this.datasetId = null;
    /** @type {string | null} */
    this.runId = null;
    /** @type {[number, number] | null} */
    this.range = null;
    /** @type {number | null} */
    this.cursor = null;
    this.seq = 0;
    /** @type {AbortController | null} */
    this.abort = null;
    /** @type {Record<string, Record<string, Series>>} */
    this.data = {};
    /** @type {Record<string, Series>} preview overrides of the filtered series, by channel */
    this.preview = {};
    this.timer = 0;
    this.bound = false;
    this.lastMs = 0;
  }

  /** All channels shown. */
  channels() {
    return this.opts.rows.flatMap((r) => r.channels);
  }

  /** Points to ask for: about 2 per pixel of plot width. */
  points() {
    const w = this.el.clientWidth || 900;
    return Math.max(200, Math.min(8000, Math.round(2 * w)));
  }

  /**
   * Show another dataset / run at the page's zoom.
   * @param {string} datasetId
   * @param {string | null} runId
   * @param {Row[]} [rows]
   * @param {[number, number] | null} [range] seconds; null: the whole log
   */
  async show(datasetId, runId, rows, range = null) {
    if (rows) this.opts.rows = rows;
    this.range = range;
    this.datasetId = datasetId;
    this.runId = runId;
    this.preview = {};
    await this.refresh();
  }

  /** Request the visible window again (stale answers are dropped). */
  async refresh() {
    if (!this.datasetId) return;
    const seq = ++this.seq;
    if (this.abort) this.abort.abort();
    const abort = new AbortController();
    this.abort = abort;
    const started = performance.now();
    const res = await api(`/datasets/${this.datasetId}/window`, {
      query: {
        channels: this.channels().join(","),
        t0: this.range ? this.range[0] : undefined,
        t1: this.range ? this.range[1] : undefined,
        points: this.points(),
        run: this.runId || undefined,
      },
      signal: abort.signal,
    });
    if (seq !== this.seq) return; // a newer request owns the plot
    this.lastMs = performance.now() - started;
    this.data = res.channels;
    this.draw();
  }

  /**
   * Replace the filtered series of some channels with a preview (re-filtered window).
   * @param {Record<string, Series>} series
   */
  setPreview(series) {
    Object.assign(this.preview, series);
    this.draw();
  }

  /** The plotly traces and layout for the current data. */
  figure() {
    const { rows, kinds, colors } = this.opts;
    /** @type {any[]} */
    const traces = [];
    /** @type {any} */
    const layout = {
      margin: { l: 62, r: 12, t: 26, b: 34 },
      hovermode: "x unified",
      hoverlabel: { namelength: -1 },
      showlegend: true,
      legend: { orientation: "h", x: 0, y: 1.0, yanchor: "bottom", font: { size: 11 } },
      // the view decides the x range: a new revision whenever the dataset or the zoom changes
      uirevision: `${this.datasetId}|${this.range ? this.range.join(",") : "all"}`,
      xaxis: { title: { text: "t (s)", standoff: 2 }, anchor: `y${rows.length > 1 ? rows.length : ""}` },
      shapes: this.cursorShapes(),
      annotations: [],
    };
    if (this.range) layout.xaxis.range = this.range;
    else layout.xaxis.autorange = true;
    const gap = 0.04;
    const h = (1 - gap * (rows.length - 1)) / Math.max(rows.length, 1);
    rows.forEach((row, ri) => {
      const ya = ri === 0 ? "y" : `y${ri + 1}`;
      const top = 1 - ri * (h + gap);
      layout[ri === 0 ? "yaxis" : `yaxis${ri + 1}`] = {
        domain: [Math.max(0, top - h), top],
        title: { text: `${row.title}<br>${row.unit}`, font: { size: 11, color: "#1d232b" }, standoff: 2 },
        automargin: false,
      };
      row.channels.forEach((ch, ci) => {
        const color = colors[ci % colors.length];
        for (const k of kinds) {
          const s = k.kind === "filtered" && this.preview[ch] ? this.preview[ch] : this.data[ch] && this.data[ch][k.kind];
          if (!s) continue;
          const axis = ch.includes("_") ? ch.split("_")[1] : ch;
          const xy = this.opts.wrapDeg ? breakWraps(s.t, s.y, this.opts.wrapDeg) : { x: s.t, y: s.y };
          traces.push({
            x: xy.x, y: xy.y, connectgaps: false, xaxis: "x", yaxis: ya, type: "scatter", mode: "lines",
            name: `${rows.length > 1 && row.channels.length > 1 ? axis : ch} ${k.label}`,
            meta: { channel: ch, kind: k.kind },
            legendgroup: `${ci}-${k.kind}`, showlegend: ri === 0,
            line: { color: k.color || color, width: k.width, dash: k.dash },
            opacity: k.opacity,
            hovertemplate: `${ch} ${k.label}: %{y:.4g}<extra></extra>`,
          });
        }
      });
    });
    return { traces, layout };
  }

  cursorShapes() {
    if (this.cursor === null) return [];
    return [{
      type: "line", xref: "x", yref: "paper", x0: this.cursor, x1: this.cursor, y0: 0, y1: 1,
      line: { color: "#111", width: 1.2, dash: "dash" },
    }];
  }

  draw() {
    const { traces, layout } = this.figure();
    // @ts-ignore Plotly global
    Plotly.react(this.el, traces, layout, this.opts.config);
    if (!this.bound) this.bind();
  }

  bind() {
    this.bound = true;
    const el = /** @type {any} */ (this.el);
    el.on("plotly_relayout", (/** @type {any} */ ev) => {
      let next = this.range;
      if (ev["xaxis.autorange"]) next = null;
      else if (ev["xaxis.range[0]"] !== undefined) next = [Number(ev["xaxis.range[0]"]), Number(ev["xaxis.range[1]"])];
      else if (Array.isArray(ev["xaxis.range"])) next = [Number(ev["xaxis.range"][0]), Number(ev["xaxis.range"][1])];
      else return; // shapes, legend clicks ...
      this.range = next;
      if (this.opts.onRange) this.opts.onRange(next);
      this.scheduleRefresh();
    });
    el.on("plotly_click", (/** @type {any} */ ev) => {
      const p = ev.points && ev.points[0];
      if (p && this.opts.onClick) this.opts.onClick(Number(p.x));
    });
  }

  scheduleRefresh() {
    clearTimeout(this.timer);
    this.timer = window.setTimeout(() => {
      this.refresh().catch((err) => {
        if (!(err instanceof DOMException && err.name === "AbortError")) console.error(err);
      });
    }, 40);
  }

  /**
   * Follow another plot's zoom.
   * @param {[number, number] | null} range
   */
  setRange(range) {
    this.range = range;
    this.scheduleRefresh();
  }

  /** @param {number | null} t */
  setCursor(t) {
    this.cursor = t;
    if (!this.bound) return;
    // @ts-ignore Plotly global
    Plotly.relayout(this.el, { shapes: this.cursorShapes() });
  }

  /** The visible range, or the data's extent. @returns {[number, number] | null} */
  visibleRange() {
    if (this.range) return this.range;
    const first = Object.values(this.data)[0];
    const s = first && (first.raw || first.filtered || first.reference);
    return s && s.t.length ? [s.t[0], s.t[s.t.length - 1]] : null;
  }
}
