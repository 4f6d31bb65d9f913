// @ts-check
/** Number formatting shared by tables and labels. */

/**
 * @param {number | null | undefined} v
 * @param {number} [digits]
 * @returns {string}
 */
export function fmt(v, digits = 3) {
  if (v === null || v === undefined || !Number.isFinite(v)) return "n/a";
  if (v === 0) return "0";
  const a = Math.abs(v);
  if (a >= 1e-3 && a < 1e5) return Number(v.toPrecision(digits)).toString();
  return v.toExponential(digits - 1);
}

/**
 * Escape text for innerHTML.
 * @param {string} s
 */
export function esc(s) {
  return String(s).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c] || c);
}

/**
 * One colour-blind-safe palette (Okabe and Ito) with one meaning in every view, the 3D scene's
 * too (viz/scene.py): x, y, z axes vermillion, bluish green, blue; the estimate from raw signals
 * orange (dashed), from filtered ones blue (solid), the reference black (dotted). Each colour has
 * at least 3:1 contrast against white except orange, which is drawn 1.6 px wide and dashed.
 */
export const PALETTE = {
  x: "#D55E00",
  y: "#009E73",
  z: "#0072B2",
  raw: "#B35C00",
  filtered: "#0072B2",
  reference: "#000000",
};
export const AXIS_COLORS = [PALETTE.x, PALETTE.y, PALETTE.z];

/** Trace styles by kind (WindowPlot kinds): raw and filtered differ by colour and by dash. */
export const KIND_STYLE = {
  rawSignal: { width: 1, opacity: 0.9, dash: "dot" },
  filteredSignal: { width: 1.8, opacity: 1 },
  reference: { width: 1.6, opacity: 1, dash: "dot", color: PALETTE.reference },
  raw: { width: 1.6, opacity: 1, dash: "dash", color: PALETTE.raw },
  filtered: { width: 1.8, opacity: 1, color: PALETTE.filtered },
};

/** Display units of the stored (SI) signals. */
export const SENSOR_UNIT = /** @type {Record<string, string>} */ ({ acc: "m/s²", gyr: "rad/s", mag: "" });
export const SENSOR_LABEL = /** @type {Record<string, string>} */ ({
  acc: "accelerometer",
  gyr: "gyroscope",
  mag: "magnetometer",
});
