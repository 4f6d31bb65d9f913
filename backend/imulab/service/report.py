"""One dataset's report: a self-contained HTML page (inline SVG figures, no external resource).

It holds the Allan figure (drawn by imulab.viz.figures.allan_figure; the API layer renders the
figures and passes them in as SVG text, since viz sits above service), the noise table with the
fit's 1-sigma uncertainties and, when a spec is given, the datasheet verdicts
(imulab.service.datasheet), the Kalibr imu.yaml, the newest finished run's filter settings with
their cutoff and lag, and its attitude verdict, error table and figure (attitude_figure). The
numbers are those of the API's answers (the same dictionaries are rendered), printed with 4
significant digits. A print stylesheet keeps each section on its page when printed to PDF.
"""

from __future__ import annotations

import html
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from imulab.eval.metrics import euler_deg
from imulab.service.store import Store

#: Samples per attitude curve in the report's figure (the SVG stays small).
ATTITUDE_POINTS = 2000
_AXES = ("x", "y", "z")
_ANGLES = ("roll", "pitch", "yaw")

_STYLE = """
body { font: 14px/1.45 system-ui, sans-serif; color: #222; margin: 2em auto; max-width: 1100px;
       padding: 0 1em; }
h1 { font-size: 1.5em; margin-bottom: .2em; } h2 { font-size: 1.15em; margin-top: 1.6em;
     border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: .5em 0; font-variant-numeric: tabular-nums; }
th, td { border: 1px solid #ccc; padding: 2px 8px; text-align: right; }
th:first-child, td:first-child { text-align: left; }
caption { text-align: left; font-weight: bold; padding: 4px 0; }
td.na { color: #999; } td.pass { color: #1a7f37; font-weight: bold; }
td.fail { color: #b42318; font-weight: bold; }
small { color: #666; } pre { background: #f6f6f6; padding: .6em; overflow-x: auto; }
figure { margin: 0; } figure svg { max-width: 100%; height: auto; }
.meta { color: #555; }
@media print {
  body { margin: 0; max-width: none; font-size: 11px; }
  section { break-inside: avoid; page-break-inside: avoid; }
  h2 { break-after: avoid; }
  pre { white-space: pre-wrap; }
}
"""


def fmt(value: Any) -> str:
    """A number as the report prints it: 4 significant digits, "n/a" for None."""
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, float)):
        return f"{value:.4g}"
    return html.escape(str(value))


def _cell(value: Any, rel: Any = None) -> str:
    if value is None:
        return '<td class="na">n/a</td>'
    if rel is None:
        return f"<td>{fmt(value)}</td>"
    return f"<td>{fmt(value)} <small>±{fmt(100 * rel)} %</small></td>"


def noise_tables(allan: Mapping[str, Any]) -> str:
    """The noise table of every sensor: symbol, unit, value per axis with its 1-sigma (%)."""
    parts = []
    for sensor, s in allan["sensors"].items():
        rows = []
        for row in s["table"]:
            rel = row.get("rel") or [None] * len(row["values"])
            cells = "".join(_cell(v, r) for v, r in zip(row["values"], rel, strict=False))
            rows.append(
                f'<tr data-symbol="{html.escape(row["symbol"])}"><td>{html.escape(row["symbol"])}'
                f" <small>{html.escape(row['quantity'])}</small></td>"
                f"<td>{html.escape(row['unit'])}</td>{cells}</tr>"
            )
        note = f" <small>{html.escape(s['note'])}</small>" if s.get("note") else ""
        parts.append(
            f'<table class="noise" data-sensor="{sensor}"><caption>{sensor}{note}</caption>'
            "<tr><th>term</th><th>unit</th><th>x</th><th>y</th><th>z</th></tr>"
            + "".join(rows)
            + "</table>"
        )
    return "\n".join(parts)


def _verdict_cell(passed: bool | None, fitted: float | None) -> str:
    if passed is None:
        return '<td class="na">not identified</td>'
    word, cls = ("pass", "pass") if passed else ("FAIL", "fail")
    return f'<td class="{cls}">{word} ({fmt(fitted)})</td>'


def verdict_table(check: Mapping[str, Any] | None) -> str:
    """The datasheet verdicts: per limit, the limit and, per axis, pass/FAIL with the fitted
    value in the limit's unit; a sentence when no spec was given."""
    if check is None:
        return "<p>No datasheet given (add <code>?spec=</code> with a spec as JSON).</p>"
    rows = []
    for lim in check["limits"]:
        cells = "".join(
            _verdict_cell(p, f) for p, f in zip(lim["pass"], lim["fitted"], strict=False)
        )
        rows.append(
            f"<tr><td>{lim['sensor']} {lim['term']}</td><td>≤ {fmt(lim['value'])} "
            f"{html.escape(lim['unit'])}</td>{cells}</tr>"
        )
    overall = {True: "pass", False: "FAIL", None: "not judged"}[check["pass"]]
    missing = f"<p>Not in this log: {', '.join(check['missing'])}.</p>" if check["missing"] else ""
    return (
        f'<p class="overall">Overall: <b data-verdict="{overall}">{overall}</b></p>'
        '<table class="verdicts"><tr><th>term</th><th>datasheet</th><th>x</th><th>y</th>'
        "<th>z</th></tr>" + "".join(rows) + "</table>" + missing
    )


def filter_table(params: Mapping[str, Any] | None) -> str:
    """The run's filter settings per sensor: preset, model, q, r, cutoff (Hz), lag (samples)."""
    if not params:
        return "<p>No finished filter run yet.</p>"
    head = (
        "<tr><th>sensor</th><th>preset</th><th>model</th><th>axis</th><th>q</th><th>r</th>"
        "<th>cutoff (Hz)</th><th>lag (samples)</th></tr>"
    )
    rows = []
    for sensor, p in params.items():
        for i, axis in enumerate(_AXES[: len(p.get("q") or [])]):
            rows.append(
                f"<tr><td>{sensor}</td><td>{fmt(p.get('preset'))}</td><td>{fmt(p.get('model'))}"
                f"</td><td>{axis}</td><td>{fmt(p['q'][i])}</td><td>{fmt(p['r'][i])}</td>"
                f"<td>{fmt(_at(p.get('cutoff_hz'), i))}</td>"
                f"<td>{fmt(_at(p.get('lag_samples'), i))}</td></tr>"
            )
    return '<table class="filter">' + head + "".join(rows) + "</table>"


def _at(values: Sequence[Any] | None, i: int) -> Any:
    return values[i] if values is not None and i < len(values) else None


def errors_table(errors: Mapping[str, Mapping[str, Any]] | None) -> str:
    """The attitude RMSE (deg) from raw and from filtered signals, one column each."""
    if not errors:
        return "<p>No reference attitude in this log: no error table.</p>"
    labels = list(errors)
    keys = list(next(iter(errors.values())))
    head = "<tr><th>RMSE (deg)</th>" + "".join(f"<th>{k}</th>" for k in labels) + "</tr>"
    rows = [
        f'<tr data-metric="{k}"><td>{k.removesuffix("_rmse_deg")}</td>'
        + "".join(f"<td>{fmt(errors[label].get(k))}</td>" for label in labels)
        + "</tr>"
        for k in keys
    ]
    return '<table class="errors">' + head + "".join(rows) + "</table>"


def attitude_series(
    store: Store, dataset_id: str, run_id: str
) -> tuple[np.ndarray, dict[str, np.ndarray]] | None:
    """The run's roll/pitch/yaw (deg) from raw and filtered signals, and the reference when the
    log has one, decimated to about ATTITUDE_POINTS samples: (t (m,) s, {name: (m, 3) deg})."""
    cols = store.run_columns(run_id).columns
    log = store.arrays(dataset_id).log
    step = max(1, log.n // ATTITUDE_POINTS)
    series = {}
    for label in ("raw", "filtered"):
        names = [f"{a}_{label}" for a in _ANGLES]
        if all(n in cols for n in names):
            series[f"estimate ({label})"] = np.column_stack([cols[n][::step] for n in names])
    if log.q_ref is not None:
        series["reference"] = np.asarray(euler_deg(log.q_ref))[::step]
    if not series:
        return None
    return np.asarray(log.t)[::step], series


def newest_done_run(store: Store, dataset_id: str) -> dict[str, Any] | None:
    """The newest finished run of the dataset (store.run's dict), or None."""
    done = [r for r in store.runs(dataset_id) if r["status"] == "done"]
    return done[0] if done else None


def build_report(
    meta: Mapping[str, Any],
    allan: Mapping[str, Any],
    check: Mapping[str, Any] | None = None,
    run: Mapping[str, Any] | None = None,
    allan_svg: str = "",
    attitude_svg: str = "",
) -> str:
    """The report page (HTML text) of one dataset.

    Parameters
    ----------
    meta : the dataset's metadata (GET /datasets/{id}).
    allan : its Allan answer (GET /datasets/{id}/allan).
    check : datasheet verdicts (imulab.service.datasheet.check), or None.
    run : the newest finished run (GET /runs/{id}), or None.
    allan_svg, attitude_svg : the figures as inline ``<svg>`` text ("" for none).
    """
    name = html.escape(str(meta.get("name", meta.get("id", ""))))
    summary = (run or {}).get("summary") or {}
    kalibr = allan.get("kalibr_yaml")
    kalibr_html = (
        f"<pre>{html.escape(kalibr)}</pre>"
        if kalibr
        else f"<p>No Kalibr file: {fmt(allan.get('kalibr_note') or 'needs acc and gyr')}</p>"
    )
    run_line = (
        f"run {html.escape(str(run['id']))}, estimator {fmt(summary.get('estimator'))}"
        if run
        else "no finished run"
    )
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>imulab report: {name}</title>
<style>{_STYLE}</style></head><body>
<h1>imulab report: {name}</h1>
<p class="meta">dataset {html.escape(str(meta.get("id")))}; {fmt(meta.get("n"))} samples at
{fmt(meta.get("rate"))} Hz ({fmt(meta.get("duration"))} s); sensors
{", ".join(html.escape(s) for s in meta.get("sensors", []))}</p>
<section id="allan"><h2>Allan deviation</h2><figure>{allan_svg}</figure></section>
<section id="noise"><h2>Noise terms (± the fit's 1-sigma uncertainty)</h2>
{noise_tables(allan)}</section>
<section id="datasheet"><h2>Datasheet verdicts</h2>{verdict_table(check)}</section>
<section id="kalibr"><h2>Kalibr imu.yaml</h2>{kalibr_html}</section>
<section id="filter"><h2>Filter settings ({run_line})</h2>{filter_table((run or {}).get("params"))}
</section>
<section id="attitude"><h2>Attitude</h2>
<p class="verdict">{fmt(summary.get("verdict") or "no finished run")}</p>
{errors_table(summary.get("errors"))}<figure>{attitude_svg}</figure></section>
</body></html>
"""
