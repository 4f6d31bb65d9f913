// @ts-check
/**
 * Upload: drag-and-drop or the file picker, a preview of the detected column mapping and units
 * (editable), then storing. The file is streamed as the raw request body (?filename=).
 */
import { api } from "./api.js";
import { esc } from "./format.js";

const CHANNELS = [
  ["t", "time"],
  ["acc_x", "acc x"], ["acc_y", "acc y"], ["acc_z", "acc z"],
  ["gyr_x", "gyr x"], ["gyr_y", "gyr y"], ["gyr_z", "gyr z"],
  ["mag_x", "mag x"], ["mag_y", "mag y"], ["mag_z", "mag z"],
  ["qw", "ref qw"], ["qx", "ref qx"], ["qy", "ref qy"], ["qz", "ref qz"],
  ["movement", "movement"],
];

/**
 * @typedef {{upload_id: string, filename: string, preview: any}} Preview
 * @typedef {{onStored: (dataset: any, replaces: string | null) => void, busy: (w: string) => void, done: () => void, error: (e: unknown) => void}} Hooks
 */

export class Uploader {
  /**
   * @param {Hooks} hooks
   */
  constructor(hooks) {
    this.hooks = hooks;
    this.input = /** @type {HTMLInputElement} */ (document.getElementById("upload-input"));
    this.zone = /** @type {HTMLElement} */ (document.getElementById("drop-zone"));
    this.panel = /** @type {HTMLElement} */ (document.getElementById("mapping-panel"));
    this.ask = /** @type {HTMLInputElement} */ (document.getElementById("ask-mapping"));
    /** the upload's own error line: the message stays where the action happened */
    this.problem = /** @type {HTMLElement} */ (document.getElementById("upload-error"));
    /** @type {Preview | null} */
    this.current = null;
    /** @type {string | null} the dataset stored from the current upload */
    this.storedId = null;
    this.input.addEventListener("change", () => {
      const f = this.input.files && this.input.files[0];
      if (f) this.send(f);
      this.input.value = "";
    });
    for (const name of ["dragenter", "dragover"]) {
      this.zone.addEventListener(name, (ev) => {
        ev.preventDefault();
        this.zone.classList.add("over");
      });
    }
    for (const name of ["dragleave", "drop"]) {
      this.zone.addEventListener(name, () => this.zone.classList.remove("over"));
    }
    this.zone.addEventListener("drop", (ev) => {
      ev.preventDefault();
      const f = ev.dataTransfer && ev.dataTransfer.files[0];
      if (f) this.send(f);
    });
  }

  /**
   * Stream the file to the server for a dry run, show the mapping, store unless asked to wait.
   * @param {File} file
   */
  async send(file) {
    this.hooks.busy(`reading ${file.name}`);
    this.problem.textContent = "";
    try {
      /** @type {Preview} */
      const pre = await api("/datasets", {
        method: "POST",
        query: { dry_run: 1, filename: file.name },
        body: file,
      });
      this.current = pre;
      this.storedId = null;
      this.render(pre, null);
      this.hooks.done();
      if (!this.ask.checked) await this.confirm(null);
    } catch (err) {
      this.panel.hidden = true;
      this.problem.textContent = `${file.name}: ${err instanceof Error ? err.message : String(err)}`;
      this.hooks.error(err);
    }
  }

  /**
   * Store the previewed upload with the given mapping (null: as detected).
   * @param {any} mapping
   */
  async confirm(mapping) {
    if (!this.current) return;
    this.hooks.busy(`storing ${this.current.filename}`);
    try {
      const res = await api(`/uploads/${this.current.upload_id}/confirm`, {
        method: "POST",
        json: mapping ? { mapping } : {},
      });
      const replaces = this.storedId;
      this.storedId = res.dataset.id;
      this.render({ ...this.current, preview: res.preview }, res.dataset.id);
      this.problem.textContent = "";
      this.hooks.done();
      this.hooks.onStored(res.dataset, replaces);
    } catch (err) {
      this.showProblem(err);
      this.hooks.error(err);
    }
  }

  /** @param {unknown} err */
  showProblem(err) {
    const box = this.panel.querySelector(".problem");
    if (box) box.textContent = err instanceof Error ? err.message : String(err);
  }

  /**
   * The mapping table: one select per channel (source column or none), one per unit group.
   * @param {Preview} pre
   * @param {string | null} storedId
   */
  render(pre, storedId) {
    const p = pre.preview;
    const cols = /** @type {string[]} */ (p.columns && p.columns.length ? p.columns : Object.values(p.mapping));
    const opts = (/** @type {string | undefined} */ chosen) =>
      [`<option value="">(none)</option>`, ...cols.map((c) => `<option value="${esc(c)}"${c === chosen ? " selected" : ""}>${esc(c)}</option>`)].join("");
    const units = /** @type {Record<string, string[]>} */ (p.unit_choices || {});
    const unitSel = (/** @type {string} */ g) => {
      const cur = p.units[g];
      const list = [...(units[g] || [])];
      if (cur && !list.includes(cur)) list.push(cur);
      if (!cur && g !== "t") return "";
      return `<label>${g} unit <select data-unit="${g}">${list.map((u) => `<option${u === cur ? " selected" : ""}>${esc(u)}</option>`).join("")}</select></label>`;
    };
    const rows = CHANNELS.filter(([k]) => p.mapping[k] || cols.length)
      .map(([k, label]) => `<tr><th scope="row">${esc(label)}</th><td><select data-channel="${k}" aria-label="source column of ${esc(label)}">${opts(p.mapping[k])}</select></td></tr>`)
      .join("");
    const warn = (p.warnings || []).map((/** @type {string} */ w) => `<li>${esc(w)}</li>`).join("");
    this.panel.innerHTML = `
      <p class="summary"><b>${esc(pre.filename)}</b>: ${p.n.toLocaleString()} samples at ${p.rate.toPrecision(5)} Hz
        (${p.duration.toFixed(1)} s), sensors ${esc(p.sensors.join(", ") || "none")}${p.has_reference ? ", with reference" : ""}.
        ${storedId ? "<span class=\"ok\">stored</span>" : "<span class=\"warn\">not stored yet</span>"}</p>
      ${warn ? `<ul class="warnings">${warn}</ul>` : ""}
      <details ${storedId ? "" : "open"}><summary>detected column mapping and units</summary>
        <table class="mapping-table"><tbody>${rows}</tbody></table>
        <div class="units">${["t", "acc", "gyr", "mag"].map(unitSel).join(" ")}</div>
      </details>
      <p class="problem" role="alert"></p>
      <div class="buttons">
        <button type="button" data-action="store">${storedId ? "re-import with this mapping" : "store"}</button>
        ${storedId ? "" : `<button type="button" data-action="cancel">cancel</button>`}
      </div>`;
    this.panel.hidden = false;
    const store = /** @type {HTMLButtonElement} */ (this.panel.querySelector('[data-action="store"]'));
    store.addEventListener("click", () => this.confirm(this.mapping()));
    const cancel = this.panel.querySelector('[data-action="cancel"]');
    if (cancel) {
      cancel.addEventListener("click", async () => {
        if (this.current) await api(`/uploads/${this.current.upload_id}`, { method: "DELETE" }).catch(() => null);
        this.current = null;
        this.panel.hidden = true;
      });
    }
  }

  /** The mapping as edited in the panel (loader format: channel -> column, units). */
  mapping() {
    /** @type {Record<string, any>} */
    const m = {};
    this.panel.querySelectorAll("select[data-channel]").forEach((el) => {
      const sel = /** @type {HTMLSelectElement} */ (el);
      const k = /** @type {string} */ (sel.dataset.channel);
      m[k] = sel.value || null;
    });
    /** @type {Record<string, string>} */
    const units = {};
    this.panel.querySelectorAll("select[data-unit]").forEach((el) => {
      const sel = /** @type {HTMLSelectElement} */ (el);
      units[/** @type {string} */ (sel.dataset.unit)] = sel.value;
    });
    m.units = units;
    return m;
  }
}
