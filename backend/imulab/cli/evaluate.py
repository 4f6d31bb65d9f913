"""``imulab evaluate FILE``: every estimator x input against the log's reference orientation."""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from imulab.cli.loadopts import add_load_options, load_log
from imulab.cli.progress import Phases, add_progress_option, wanted
from imulab.core.attitude import ESTIMATORS, INPUTS
from imulab.core.kalman import DEFAULT_PRESET, PRESETS
from imulab.core.log import SENSORS
from imulab.errors import InputError
from imulab.eval.evaluate import DEFAULT_ESTIMATORS, RMSE_FIELDS
from imulab.eval.tuning import METRICS, TuningResult


def register(sub: Any) -> None:
    """Add the ``evaluate`` sub-command."""
    p = sub.add_parser(
        "evaluate",
        help="attitude error vs the reference in FILE (raw vs filtered vs smoothed)",
        description="Run attitude estimators on the raw, filtered and smoothed signals of a log "
        "and measure each against the log's reference orientation (BROAD's metric: RMSE of the "
        "total, heading and inclination error over movement samples where marked).",
    )
    p.add_argument("file", help="CSV or CSV.gz log with qw, qx, qy, qz")
    add_load_options(p)
    add_progress_option(p)
    p.add_argument(
        "--estimators",
        help=f"comma-separated among {', '.join(ESTIMATORS)} (default "
        f"{','.join(DEFAULT_ESTIMATORS)}, skipping those not installed)",
    )
    p.add_argument(
        "--inputs", default=",".join(INPUTS), help="comma-separated among raw,filtered,smoothed"
    )
    p.add_argument("--preset", default=DEFAULT_PRESET, choices=PRESETS)
    p.add_argument(
        "--tune",
        action="store_true",
        help="also search, per sensor, the noise-model filter cutoff (or no filter) that "
        "minimizes each estimator's attitude error: tuned on the first half of the scored "
        "samples, checked on the second (JSON key 'tuning')",
    )
    p.add_argument(
        "--tune-sensors",
        default="acc,gyr,mag",
        help="comma-separated sensors whose filter --tune searches (default acc,gyr,mag)",
    )
    p.add_argument(
        "--tune-metric",
        default="total",
        choices=METRICS,
        help="the RMSE --tune minimizes (default total)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _split(value: str, allowed: tuple[str, ...], what: str) -> list[str]:
    items = [v.strip() for v in value.split(",") if v.strip()]
    for v in items:
        if v not in allowed:
            raise InputError(f"unknown {what} {v!r}; choose from {', '.join(allowed)}")
    if not items:
        raise InputError(f"no {what} given")
    return items


def _fmt(v: Any) -> str:
    return f"{v:.3f}" if isinstance(v, float) and math.isfinite(v) else "-"


def run(args: argparse.Namespace) -> int:
    """Evaluate and print the table (or the CONTRACT JSON)."""
    # lazy: the CLI imports every command to build its parser; this loads only when it runs
    from imulab.eval.evaluate import evaluate_log

    estimators = (
        _split(args.estimators, ESTIMATORS, "estimator") if args.estimators else DEFAULT_ESTIMATORS
    )
    inputs = _split(args.inputs, INPUTS, "input")
    with Phases("evaluate", 1 + len(estimators), wanted(args)) as phases:
        phases.step("load")
        log = load_log(args, "evaluate")
        ev = evaluate_log(
            log,
            estimators=estimators,
            inputs=inputs,
            filter_preset=args.preset,
            skip_missing=not args.estimators,
            progress=phases.step,
        )
    tunings = _tune(log, args, [e for e in estimators if e not in ev.skipped]) if args.tune else {}
    if args.json:
        out = ev.to_json()
        out["results"] = [
            {k: r[k] for k in ("estimator", "input", *RMSE_FIELDS)} for r in out["results"]
        ]
        out["warnings"] = list(log.warnings)
        if args.tune:
            out["tuning"] = {est: t.to_json() for est, t in tunings.items()}
        print(json.dumps(out))
        return 0
    _print_rows(log, args, ev)
    _print_statistics(ev.statistics)
    for t in tunings.values():
        print()
        _print_tuning(t)
    return 0


def _print_rows(log: Any, args: argparse.Namespace, ev: Any) -> None:
    """The RMSE table: one row per estimator and input, then the skipped estimators."""
    names = ("total", "heading", "inclin.", "roll", "pitch", "yaw")
    print(
        f"{log.source or args.file}: {log.n} samples, RMSE in degrees ({ev.statistics['metric']})"
    )
    header = f"{'estimator':<16} {'input':<9}" + "".join(f"{n:>9}" for n in names) + "  note"
    print(header)
    print("-" * len(header))
    for r in ev.rows:
        note = "heading offset removed" if r["heading_aligned"] else ""
        print(
            f"{r['estimator']:<16} {r['input']:<9}"
            + "".join(f"{_fmt(r[f]):>9}" for f in RMSE_FIELDS)
            + f"  {note}"
        )
    for est, why in ev.skipped.items():
        print(f"skipped {est}: {why}")
    print()


def _print_statistics(st: dict[str, Any]) -> None:
    """The verdicts, the per-block test and the thesis-style test in words."""
    for v in st["verdicts"]:
        print(f"- {v}")
    print()
    print(st["note"])
    pb = st.get("per_block")
    if pb is not None:
        fr = pb["friedman"]
        print(
            f"per-block test: {pb['block_means'] and len(pb['block_means'])} blocks of "
            f"{pb['block_length']} samples; Friedman chi-squared {fr['statistic']:.4g}, "
            f"p = {fr['p_value']:.3g}"
        )
        for name, rank, mean in zip(
            pb["treatments"], fr["average_ranks"], pb["mean_error"], strict=True
        ):
            print(f"  {name:<28} average rank {rank:5.2f}   mean block error {_fmt(mean)} deg")
        for v in st.get("per_block_verdicts", []):
            print(f"- {v}")
    th = st.get("thesis_style")
    if th:
        for angle in ("roll", "pitch"):
            for v in th[angle]["verdicts"]:
                print(f"- thesis-style ({angle}): {v}")


def _tune(log: Any, args: argparse.Namespace, estimators: list[str]) -> dict[str, TuningResult]:
    # lazy: the CLI imports every command to build its parser; this loads only when it runs
    from imulab.eval.tuning import tune_filter_for_attitude

    sensors = _split(args.tune_sensors, SENSORS, "sensor")
    return {
        est: tune_filter_for_attitude(log, est, sensors=sensors, metric=args.tune_metric)
        for est in estimators
    }


def _cutoff(c: float | None) -> str:
    return "none" if c is None else f"{c:.3g} Hz"


def _print_tuning(t: TuningResult) -> None:
    """The search's last pass per sensor (error vs cutoff), the scores and the verdict."""
    m = t.metric
    print(
        f"filter tuning for {t.estimator}: {m} RMSE in degrees on the tuning half (samples before "
        f"t = {t.split_time_s:.1f} s), each sensor's cutoff varied with the others at their tuned "
        f"setting ({t.n_trials} settings tried, {t.passes} passes)"
    )
    last = {s: max(g.pass_index for g in t.grid if g.sensor == s) for s in t.sensors}
    lines = {
        s: {g.cutoff_hz: g.rmse.value(m) for g in t.grid if g.sensor == s and g.pass_index == p}
        for s, p in last.items()
    }
    header = f"{'cutoff':>10}" + "".join(f"{s:>10}" for s in t.sensors)
    print(header)
    print("-" * len(header))
    for c in (None, *sorted(t.cutoffs_hz, reverse=True)):
        cells = []
        for s in t.sensors:
            v = lines.get(s, {}).get(c)
            mark = "*" if t.setting.get(s) == c else " "
            cells.append(f"{_fmt(v):>9}{mark}")
        print(f"{_cutoff(c):>10}" + "".join(cells))
    print("(* = chosen)")
    print()
    tuned = "tuned: " + ", ".join(f"{s} {_cutoff(t.setting[s])}" for s in t.sensors)
    rows = [("no filter", t.no_filter), ("thesis preset", t.thesis), (tuned, t.best)]
    width = max(len(label) for label, _ in rows) + 2
    names = (f"tune {m}", "tune head.", "tune incl.", f"held-out {m}", f"full {m}")
    header = f"{'setting':<{width}}" + "".join(f"{n:>16}" for n in names)
    print(header)
    print("-" * len(header))
    for label, sc in rows:
        if sc is None:
            continue
        vals = (
            sc.tune.value(m),
            sc.tune.heading_deg,
            sc.tune.inclination_deg,
            sc.held_out.value(m),
            sc.full.value(m),
        )
        print(f"{label:<{width}}" + "".join(f"{_fmt(v):>16}" for v in vals))
    if t.thesis is None and t.thesis_error:
        print(f"thesis preset not run: {t.thesis_error}")
    print(f"- {t.verdict}")
