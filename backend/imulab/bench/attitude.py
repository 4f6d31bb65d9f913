"""Attitude benchmarks: estimator speed, and accuracy on the BROAD trials.

Speed: thesis-ekf (goal > 1 M samples/s) and imulab's estimator (goal: at least as fast as VQF's
C++ batch call) on 190,001 samples, against ``vqf.VQF.updateBatch`` in the same run.

Accuracy: for every BROAD trial in $IMULAB_SHARED_DATA/broad (Laidig, Caruso, Cereatti, Seel, Data
6(7):72, 2021, CC BY 4.0), BROAD's metric (total / heading / inclination RMSE over movement
samples, no heading alignment) for thesis-ekf and imulab on raw and thesis-filtered input, VQF
(offline and online, 9D, default parameters) and Madgwick (ahrs package, beta 0.12 as in BROAD's
published results). Rows have unit "deg": ``ours_s`` is the total RMSE, ``anchor_s`` that of
real-time VQF ("vqf") on the same trial.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from imulab.bench import BenchRow, median_time
from imulab.errors import InputError

N_SPEED = 190_001
FS_SPEED = 285.714

#: VQF 2.1.2 online 9D totals on these trials, from $IMULAB_SHARED_DATA/README.md.
VQF_DOCUMENTED_TOTAL = {"02": 1.38, "05": 0.99, "07": 1.75, "15": 2.31}


def broad_dir() -> Path:
    """The BROAD trials: shared/data/broad beside the checkout (see resources.shared_data_dir)."""
    # lazy: `imulab bench` imports every area; each loads its modules only when it runs
    from imulab.resources import shared_data_dir

    root = shared_data_dir()
    return (root / "broad") if root is not None else Path("shared-data-not-found") / "broad"


def _speed_signals(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A moving, noisy 9-axis signal: smooth random rotation rates, gravity and field rotated."""
    # lazy: `imulab bench` imports every area; each loads its modules only when it runs
    from imulab.core.quaternion import from_rotvec, qmul, qrotate_inv

    rng = np.random.default_rng(seed)
    dt = 1.0 / FS_SPEED
    t = np.arange(n) * dt
    gyr = np.stack([np.sin(2 * np.pi * f * t + p) for f, p in ((0.3, 0.0), (0.5, 1), (0.7, 2))], 1)
    q = np.empty((n, 4))
    q[0] = (1.0, 0.0, 0.0, 0.0)
    steps = from_rotvec(gyr * dt)
    for i in range(1, n):  # exact integration of the rate (slow but only once per run)
        q[i] = qmul(q[i - 1], steps[i - 1])
    acc = qrotate_inv(q, np.array([0.0, 0.0, 9.81])) + rng.normal(0, 0.05, (n, 3))
    mag = qrotate_inv(q, np.array([0.0, 20.0, -40.0])) + rng.normal(0, 0.5, (n, 3))
    gyr = gyr + rng.normal(0, 0.005, (n, 3))
    return np.ascontiguousarray(acc), np.ascontiguousarray(gyr), np.ascontiguousarray(mag)


def _speed_rows(quick: bool) -> list[BenchRow]:
    # lazy: `imulab bench` imports every area; each loads its modules only when it runs
    from imulab import _core

    repeats = 3 if quick else 5
    acc, gyr, mag = _speed_signals(N_SPEED)
    q = np.empty((N_SPEED, 4))
    t_ekf = median_time(
        lambda: _core.ekf_thesis(acc, gyr, mag, 1.0 / FS_SPEED, None, q, None), repeats
    )
    try:
        import vqf

        ver = getattr(vqf, "__version__", "")
        anchor = f"vqf {ver} VQF.updateBatch 9D".replace("  ", " ")
        t_vqf = median_time(lambda: vqf.VQF(1.0 / FS_SPEED).updateBatch(gyr, acc, mag), repeats)
        anchor_off = f"vqf {ver} offlineVQF 9D".replace("  ", " ")
        t_vqf_off = median_time(lambda: vqf.offlineVQF(gyr, acc, mag, 1.0 / FS_SPEED), repeats)
    except ImportError:
        anchor, t_vqf, anchor_off, t_vqf_off = "", float("nan"), "", float("nan")
    rate = N_SPEED / t_ekf
    rows = [
        BenchRow(
            name=f"thesis-ekf 9-axis, {N_SPEED:,} samples",
            ours_s=t_ekf,
            anchor=anchor,
            anchor_s=t_vqf,
            ratio=t_vqf / t_ekf if math.isfinite(t_vqf) else float("nan"),
            target="> 1 M samples/s",
            ok=rate > 1e6,
            note=f"{rate / 1e6:.2f} M samples/s",
        )
    ]
    try:
        # lazy: `imulab bench` imports every area; each loads its modules only when it runs
        from imulab.core.ahrs import run_ahrs

        t_ours = median_time(lambda: run_ahrs(acc, gyr, mag, FS_SPEED), repeats)
        t_off = median_time(lambda: run_ahrs(acc, gyr, mag, FS_SPEED, offline=True), repeats)
    except (ImportError, InputError) as exc:
        rows.append(
            BenchRow(
                name=f"imulab 9-axis, {N_SPEED:,} samples",
                ours_s=float("nan"),
                anchor=anchor,
                anchor_s=t_vqf,
                ratio=float("nan"),
                target=">= 1x VQF",
                ok=False,
                note=f"not run: {exc}",
            )
        )
        return rows
    for label, t_run, anc, t_anc in (
        ("imulab 9-axis", t_ours, anchor, t_vqf),
        ("imulab-offline 9-axis", t_off, anchor_off, t_vqf_off),
    ):
        ratio = t_anc / t_run if math.isfinite(t_anc) else float("nan")
        rows.append(
            BenchRow(
                name=f"{label}, {N_SPEED:,} samples",
                ours_s=t_run,
                anchor=anc,
                anchor_s=t_anc,
                ratio=ratio,
                target=">= 1x VQF",
                ok=bool(ratio >= 1.0),
                note=f"{N_SPEED / t_run / 1e6:.2f} M samples/s",
            )
        )
    return rows


CONFIGS: tuple[tuple[str, str], ...] = (
    ("thesis-ekf", "raw"),
    ("thesis-ekf", "filtered"),
    ("imulab", "raw"),
    ("imulab", "filtered"),
    ("imulab-offline", "raw"),
    ("vqf", "raw"),
    ("vqf", "filtered"),
    ("vqf-offline", "raw"),
    ("vqf-tau30", "raw"),
    ("madgwick", "raw"),
)

#: Labels that run an estimator with other than its default options: VQF with the heading time
#: constant of imulab's estimator (30 s), to separate that choice from the rest of the design.
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {"vqf-tau30": ("vqf", {"tauMag": 30.0})}


def broad_table(
    trials: list[Path], configs: tuple[tuple[str, str], ...] = CONFIGS
) -> dict[tuple[str, str, str], dict[str, float]]:
    """BROAD's RMSE (movement samples, no alignment) for each trial x (estimator, input).

    Returns {(trial id, estimator, input): {"total", "heading", "inclination",
    "heading_offset"}} in degrees; configurations that cannot run are left out.
    """
    # lazy: `imulab bench` imports every area; each loads its modules only when it runs
    from imulab.core.attitude import estimate_attitude
    from imulab.core.kalman import filter_log
    from imulab.eval.metrics import attitude_errors
    from imulab.io.loader import load

    out: dict[tuple[str, str, str], dict[str, float]] = {}
    for path in trials:
        trial = path.name[:2]
        log = load(path)
        filtered = None
        for est, inp in configs:
            src = log
            if inp == "filtered":
                if filtered is None:
                    filtered = filter_log(log, preset="thesis").log
                src = filtered
            name, options = VARIANTS.get(est, (est, {}))
            try:
                res = estimate_attitude(src, name, "raw", **options)
            except (InputError, ImportError):
                continue
            err = attitude_errors(res.q, log.q_ref, log.movement)  # type: ignore[arg-type]
            aligned = attitude_errors(
                res.q,
                log.q_ref,  # type: ignore[arg-type]
                log.movement,
                align_heading=True,
            )
            out[(trial, est, inp)] = {
                "total": err.total_rmse_deg,
                "heading": err.heading_rmse_deg,
                "inclination": err.inclination_rmse_deg,
                "heading_offset": err.heading_offset_deg,
                "total_aligned": aligned.total_rmse_deg,
            }
    return out


def _madgwick_published() -> dict[str, float]:
    path = broad_dir() / "results_madgwick_average_rmse.json"
    if not path.exists():
        return {}
    data = json.loads(path.read_text())
    return {name[:2]: v["tagp_parameters"]["total_rmse_deg"] for name, v in data["trials"].items()}


def _accuracy_rows(quick: bool) -> list[BenchRow]:
    folder = broad_dir()
    trials = sorted(folder.glob("*.csv.gz")) if folder.is_dir() else []
    if not trials:
        return [
            BenchRow(
                name="BROAD attitude accuracy",
                ours_s=float("nan"),
                anchor="",
                anchor_s=float("nan"),
                ratio=float("nan"),
                target="",
                ok=False,
                note=f"skipped: no BROAD trials in {folder}",
                unit="deg",
            )
        ]
    if quick:
        trials = trials[:1]
    table = broad_table(trials)
    published = _madgwick_published()
    rows: list[BenchRow] = []
    ids = [p.name[:2] for p in trials]
    for trial in [*ids, "mean"]:
        for est, inp in CONFIGS:
            if trial == "mean":
                vals = [table[(t, est, inp)] for t in ids if (t, est, inp) in table]
                if len(vals) != len(ids) or len(ids) < 2:
                    continue
                cell = {k: float(np.mean([v[k] for v in vals])) for k in vals[0]}
                refs = [table[(t, "vqf", "raw")] for t in ids if (t, "vqf", "raw") in table]
                vqf_total = (
                    float(np.mean([v["total"] for v in refs]))
                    if len(refs) == len(ids)
                    else float("nan")
                )
            else:
                got = table.get((trial, est, inp))
                if got is None:
                    continue
                cell = got
                ref = table.get((trial, "vqf", "raw"))
                vqf_total = ref["total"] if ref else float("nan")
            total = cell["total"]
            note = (
                f"heading {cell['heading']:.2f}, inclination {cell['inclination']:.2f} deg; "
                f"heading offset {cell['heading_offset']:+.2f} deg; "
                f"total {cell['total_aligned']:.2f} deg with it removed"
            )
            target, ok = "measured", math.isfinite(total)
            if est.startswith("imulab") and inp == "raw":
                target, ok = "< VQF", bool(total < vqf_total)
            elif (est, inp) == ("vqf", "raw") and trial in VQF_DOCUMENTED_TOTAL:
                doc = VQF_DOCUMENTED_TOTAL[trial]
                target, ok = f"= {doc} (docs)", abs(total - doc) < 0.02
            elif est == "madgwick" and trial in published:
                note += f"; BROAD's published Madgwick: {published[trial]:.2f} deg"
            rows.append(
                BenchRow(
                    name=f"BROAD {trial} {est} {inp} total RMSE",
                    ours_s=total,
                    anchor="VQF online 9D (same run)" if math.isfinite(vqf_total) else "",
                    anchor_s=vqf_total,
                    ratio=vqf_total / total if total > 0 else float("nan"),
                    target=target,
                    ok=ok,
                    note=note,
                    unit="deg",
                )
            )
    return rows


def run(quick: bool) -> list[BenchRow]:
    """Speed rows, then the BROAD accuracy rows (one trial when quick)."""
    return _speed_rows(quick) + _accuracy_rows(quick)
