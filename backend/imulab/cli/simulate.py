"""``imulab simulate -o OUT.csv``: a synthetic log with known truth.

Writes the log in the loader's format (t, acc, gyr, mag, qw..qz reference orientation, movement),
the injected noise parameters as ``#`` comment lines at the top, and the full parameters as JSON
in a side file OUT.truth.json (OUT.csv.gz -> OUT.truth.json).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

from imulab.cli.progress import Phases, add_progress_option, wanted
from imulab.errors import InputError
from imulab.io.compression import COMPRESSIONS, refuse_not_text_name
from imulab.sim.presets import PRESETS
from imulab.sim.trajectory import PROFILES


def register(sub: Any) -> None:
    """Add the ``simulate`` sub-command."""
    p = sub.add_parser(
        "simulate",
        help="synthetic IMU log with known truth (reference attitude, injected noise)",
        description="Simulate an IMU log: a motion profile measured by a sensor preset with "
        "white noise, bias instability, rate random walk, quantization, bias, scale, "
        "misalignment and saturation; writes CSV (gzip for .gz) plus OUT.truth.json.",
    )
    p.add_argument("--duration", default="60", help="seconds (default 60)")
    p.add_argument("--rate", default="200", help="sample rate in Hz (default 200)")
    p.add_argument(
        "--profile", default="static", help=f"one of {', '.join(PROFILES)} (default static)"
    )
    p.add_argument(
        "--sensor", default="mpu6050", help=f"one of {', '.join(PRESETS)} (default mpu6050)"
    )
    p.add_argument("--seed", default="0", help="non-negative integer (default 0)")
    p.add_argument("--field", default="50", help="earth field strength in uT (default 50)")
    p.add_argument("--dip", default="60", help="field dip in degrees, + down (default 60)")
    p.add_argument(
        "--disturbance",
        action="append",
        default=[],
        metavar="T0:T1:UT",
        help="a magnet of UT uT along earth east from T0 to T1 s (repeatable)",
    )
    p.add_argument(
        "-o",
        "--output",
        required=True,
        help="output CSV (.csv, or compressed: .csv.gz, .xz, .bz2, .zst)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_progress_option(p)
    p.set_defaults(func=run)


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"--{what} must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise InputError(f"--{what} must be finite, got {text!r}")
    return value


def _seed(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise InputError(f"--seed must be a non-negative integer, got {text!r}") from None


def truth_path(output: str | Path) -> Path:
    """OUT.csv -> OUT.truth.json, OUT.csv.gz (.xz, .bz2, .zst) -> OUT.truth.json, other names
    + .truth.json."""
    path = Path(output)
    name = path.name
    for suffix in (*(".csv" + c for _, _, c in COMPRESSIONS), ".csv"):
        if name.lower().endswith(suffix):
            return path.with_name(name[: -len(suffix)] + ".truth.json")
    return path.with_name(name + ".truth.json")


def comment_lines(params: dict[str, Any]) -> list[str]:
    """Human-readable header: the simulation and the injected noise of each sensor."""
    lines = [
        f"imulab simulate: {params['source']}, {params['n']} samples at {params['rate_hz']:g} Hz",
        f"sensor: {params['sensor_description']}",
        f"field: {params['field']['strength_ut']:g} uT, dip {params['field']['dip_deg']:g} deg; "
        f"gravity {params['gravity_m_s2']} m/s^2; qw..qz = true orientation (sensor to ENU)",
    ]
    for d in params["disturbances"]:
        lines.append(
            f"disturbance: {d['field_ut']} uT ({d['frame']} frame) "
            f"from {d['t_start_s']:g} to {d['t_end_s']:g} s"
        )
    for s in ("acc", "gyr", "mag"):
        p, u = params[s], params[s]["units"]
        lines.append(
            f"{s}: white N = {p['white']:.6g} {u['white']} (with quantization "
            f"{p['white_effective']:.6g}), bias instability B = {p['bias_instability']:.6g} "
            f"{u['bias_instability']}, rate random walk K = {p['random_walk']:.6g} "
            f"{u['random_walk']}, quantization step {p['quantization_step']:.6g} "
            f"{u['quantization_step']}"
        )
    lines.append("truth and device constants: see the .truth.json file next to this one")
    return lines


def run(args: argparse.Namespace) -> int:
    """Simulate, write OUT and OUT.truth.json."""
    # lazy: the CLI imports every command to build its parser; this loads only when it runs
    from imulab.sim.field import MagneticDisturbance

    refuse_not_text_name(Path(args.output).name)
    disturbances = [MagneticDisturbance.parse(text) for text in args.disturbance]
    with Phases("simulate", 2, wanted(args)) as phases:
        phases.step("simulate")
        sim = _simulate(args, disturbances)
        phases.step("write")
        out, side = _write(args, sim)
    summary = {
        "output": str(out),
        "truth": str(side),
        "n": sim.log.n,
        "rate_hz": sim.log.rate,
        "source": sim.log.source,
        "params": sim.params,
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"wrote {out} ({sim.log.n} samples, {sim.log.source}) and {side}")
    return 0


def _simulate(args: argparse.Namespace, disturbances: list[Any]) -> Any:
    """The simulation the options ask for (an :class:`imulab.sim.simulation` result)."""
    # lazy: the CLI imports every command to build its parser; this loads only when it runs
    from imulab.sim.simulation import simulate

    return simulate(
        duration=_number(args.duration, "duration"),
        rate=_number(args.rate, "rate"),
        profile=args.profile,
        sensor=args.sensor,
        seed=_seed(args.seed),
        field_ut=_number(args.field, "field"),
        dip_deg=_number(args.dip, "dip"),
        disturbance=disturbances or None,
    )


def _write(args: argparse.Namespace, sim: Any) -> tuple[Path, Path]:
    """Write OUT and OUT.truth.json; returns both paths."""
    # lazy: the CLI imports every command to build its parser; this loads only when it runs
    from imulab.io.export import write_csv

    out = Path(args.output)
    side = truth_path(out)
    try:
        write_csv(out, sim.log, comments=comment_lines(sim.params))
        side.write_text(json.dumps(sim.params, indent=2) + "\n")
    except OSError as exc:
        raise InputError(f"cannot write {exc.filename or out}: {exc.strerror}") from None
    return out, side
