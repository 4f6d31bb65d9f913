"""``imulab attitude FILE -o OUT.csv``: the orientation of a log, one estimator and input."""

from __future__ import annotations

import argparse
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from imulab.cli.loadopts import add_load_options, check_output, load_log
from imulab.cli.progress import Phases, add_progress_option, wanted
from imulab.core.attitude import ESTIMATORS, INPUTS, AttitudeResult, estimate_attitude
from imulab.core.estimators import DEFAULT_ESTIMATOR
from imulab.core.jsonable import jsonable
from imulab.core.kalman import DEFAULT_PRESET, PRESETS
from imulab.errors import InputError
from imulab.io.compression import compressed_as_named


def register(sub: Any) -> None:
    """Add the ``attitude`` sub-command."""
    p = sub.add_parser(
        "attitude",
        help="estimate the orientation of a log (quaternions and roll/pitch/yaw to CSV)",
        description="Estimate the sensor's orientation (wxyz, sensor -> ENU) over a log and write "
        "t, qw, qx, qy, qz, roll_deg, pitch_deg, yaw_deg. When the log has a reference "
        "orientation, the summary gives the errors against it (BROAD's metric).",
    )
    p.add_argument("file", help="CSV or CSV.gz log")
    add_load_options(p)
    add_progress_option(p)
    p.add_argument(
        "-o",
        "--output",
        help="output CSV (.csv, or compressed: .csv.gz, .csv.xz, .csv.bz2, .csv.zst)",
    )
    p.add_argument("--estimator", default=DEFAULT_ESTIMATOR, choices=ESTIMATORS)
    p.add_argument("--input", default="raw", choices=INPUTS, help="raw or Kalman-filtered signals")
    p.add_argument(
        "--preset",
        default=DEFAULT_PRESET,
        choices=PRESETS,
        help="filter preset for --input filtered / smoothed",
    )
    p.add_argument("--no-mag", action="store_true", help="6-axis: ignore the magnetometer")
    p.add_argument("--json", action="store_true", help="print one JSON summary object")
    p.add_argument(
        "--plot",
        metavar="OUT.png",
        help="write roll, pitch and yaw over time (and the reference's) as .png, .svg or .pdf",
    )
    p.set_defaults(func=run)


def attitude_csv_bytes(res: AttitudeResult, comments: list[str]) -> bytes:
    """The CSV text of an attitude result: ``# `` comments, header, one row per sample."""
    buf = io.StringIO()
    for c in comments:
        buf.write("# " + c.replace("\n", " ") + "\n")
    buf.write("t,qw,qx,qy,qz,roll_deg,pitch_deg,yaw_deg\n")
    t = res.t if res.t is not None else np.arange(res.q.shape[0], dtype=np.float64)
    table = np.column_stack((t, res.q, res.euler_deg))
    np.savetxt(buf, table, delimiter=",", fmt=["%.6f"] + ["%.9f"] * 4 + ["%.6f"] * 3)
    return buf.getvalue().encode()


def plot_attitude(log: Any, res: AttitudeResult, path: str, title: str) -> None:
    """Write roll/pitch/yaw of ``res`` (and of the log's reference) to ``path``."""
    # lazy: the CLI imports every command to build its parser; this loads only when it runs
    from imulab.eval.metrics import euler_deg
    from imulab.viz.figures import attitude_figure, save_figure

    series = {f"{res.estimator} ({res.input})": res.euler_deg}
    if log.q_ref is not None:
        series["reference"] = euler_deg(log.q_ref)
    save_figure(attitude_figure(log.t, series, title=title), path)


def run(args: argparse.Namespace) -> int:
    """Estimate, write the CSV, print the summary."""
    # lazy: the CLI imports every command to build its parser; this loads only when it runs
    from imulab.eval.metrics import attitude_errors

    check_output(args)
    with Phases("attitude", 2, wanted(args)) as phases:
        phases.step("load")
        log = load_log(args, "attitude")
        phases.step(args.estimator)
        res = estimate_attitude(
            log,
            estimator=args.estimator,
            input=args.input,
            filter_preset=args.preset,
            mag=not args.no_mag,
        )
    summary: dict[str, Any] = {
        "file": str(args.file),
        "estimator": res.estimator,
        "input": res.input,
        "preset": args.preset if args.input != "raw" else None,
        "mag": bool(res.params.get("mag")),
        "samples": int(log.n),
        "rate_hz": float(log.rate),
        "output": args.output,
        "warnings": list(log.warnings),
    }
    if log.q_ref is not None:
        try:
            err = attitude_errors(res.q, log.q_ref, log.movement, align_heading=not summary["mag"])
        except InputError as exc:
            summary["errors"] = None
            summary["errors_note"] = str(exc)
        else:
            summary["errors"] = jsonable(err.summary())
    if args.output:
        comments = [
            f"imulab attitude: estimator={res.estimator} input={res.input} mag={summary['mag']}",
            "quaternion wxyz sensor->ENU (Hamilton); roll/pitch/yaw ZYX in degrees",
        ]
        out = Path(args.output)
        data = compressed_as_named(out.name, attitude_csv_bytes(res, comments))
        try:
            out.write_bytes(data)
        except OSError as exc:
            raise InputError(f"cannot write {out}: {exc.strerror}") from None
    if args.plot:
        plot_attitude(log, res, args.plot, title=Path(args.file).name)
        summary["plot"] = str(args.plot)
    if args.json:
        print(json.dumps(summary))
        return 0
    print(
        f"{res.estimator} on {res.input} input, {log.n} samples at {log.rate:.3f} Hz"
        f" ({'9-axis' if summary['mag'] else '6-axis'})"
    )
    if args.output:
        print(f"wrote {args.output}")
    if args.plot:
        print(f"wrote {args.plot}")
    errs = summary.get("errors")
    if errs:
        aligned = " (constant heading offset removed)" if errs["heading_aligned"] else ""
        print(
            f"vs reference{aligned}: total {errs['total_rmse_deg']:.3f} deg, heading "
            f"{errs['heading_rmse_deg']:.3f}, inclination {errs['inclination_rmse_deg']:.3f}; "
            f"roll {errs['roll_rmse_deg']:.3f}, pitch {errs['pitch_rmse_deg']:.3f}, yaw "
            f"{errs['yaw_rmse_deg']:.3f} (RMSE over {errs['n_used']} samples)"
        )
    return 0
