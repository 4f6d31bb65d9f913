"""Choose imulab's estimator parameters by leave-one-trial-out cross-validation.

Runs a small grid of the estimator's disturbance-handling parameters on every shared BROAD trial
(shared data, broad: Laidig, Caruso, Cereatti, Seel, Data 6(7):72, 2021, CC BY 4.0) and on the
simulator's disturbed scenarios (room disturbances, a moving hard iron, vibration, tapping, rests
inside fast rotation; ``imulab.sim.presets.disturbed_scenario``), online and offline, scored with
BROAD's metric (total RMSE over movement samples, deg).

The score of a parameter set on a group of logs is the mean, over those logs and over the online
and offline modes, of its RMSE divided by the log's anchor: VQF 2.1.2 with default parameters
(``VQF.updateBatch`` online, ``offlineVQF`` offline) on the BROAD trials, the estimator with
its previous defaults (``BASELINE``) on the simulated logs (VQF's gyro bias clip of 2 deg/s
cannot follow the simulated MPU-6050's turn-on bias, so it is no anchor there), plus a penalty of
2 x (worst online BROAD ratio - 1.2) when above 1.2.

Leave-one-trial-out: for each BROAD trial, the set with the best score on the other eight trials
and all simulated logs is run on the held-out trial. In-sample: the set with the best score on
everything. Prints both per trial beside VQF's figures from the same run, and the in-sample
choice (the estimator's defaults should be that choice).

Usage: PYTHONPATH=backend python scripts/choose_estimator_params.py [--broad DIR] [--seeds N]
About 2.5 minutes on the shared machine (132 s measured; the online runs, which do not depend
on tau_mag_offline, are computed once per online parameter set).
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from imulab.core.ahrs import AhrsParams, run_ahrs
from imulab.eval.metrics import attitude_errors
from imulab.io.loader import load
from imulab.resources import shared_data_dir
from imulab.sim import simulate
from imulab.sim.presets import DISTURBED_SCENARIOS, disturbed_scenario

_DEG = math.pi / 180.0

#: The parameters before this search (the features it chooses among switched off).
BASELINE = AhrsParams(
    tau_mag=30.0,
    mag_gyr_ref=0.0,
    mag_head_th=0.0,
    mag_hi_tau=0.0,
    rest_kalman=0.0,
    rest_bias_th=0.0,
    rest_clip=0.0,
    mag_lin_ref=0.0,
    tau_mag_offline=0.0,
)

#: The grid: parameter -> candidate values (units as in AhrsParams). rest_kalman is fixed at 1:
#: an earlier run of this script with {0, 1} chose 1 in every fold, and on the simulated rests
#: inside fast rotation the restarted running mean (0) leaves a bias error ten times larger.
#: mag_lin_ref stays 0 (off): a run with {0, 2, 4} improved the in-sample mean (0.86 of VQF) but
#: its held-out choice flipped from fold to fold (held-out 1.02 of VQF online, trials 29 and 33
#: far worse), so it is not offered here.
#: mag_head_th and mag_hi_tau are fixed on: the previous run of this script offered
#: {0, 10 deg} and {0, 5 s} and chose them in every fold. tau_mag_offline (0 = tau_mag) only
#: changes the offline mode. tau_mag 10 s (near VQF's 9 s) is offered and was never chosen.
GRID: dict[str, tuple[float, ...]] = {
    "tau_mag": (10.0, 20.0, 30.0),
    "mag_gyr_ref": (0.5, 1.0, 2.0),
    "mag_head_th": (10.0 * _DEG,),
    "mag_hi_tau": (5.0,),
    "rest_kalman": (1.0,),
    "rest_clip": (0.0, 3.0),
    "tau_mag_offline": (0.0, 40.0, 80.0),
}


@dataclass(frozen=True)
class Log:
    """One scored log: name, kind ("broad" or "sim") and its arrays."""

    name: str
    kind: str
    acc: np.ndarray
    gyr: np.ndarray
    mag: np.ndarray
    rate: float
    q_ref: np.ndarray
    movement: np.ndarray


def rmse(q: np.ndarray, log: Log) -> float:
    """BROAD's total RMSE (deg) of q against the log's reference over movement samples."""
    return attitude_errors(q, log.q_ref, log.movement).total_rmse_deg


def load_logs(broad: Path, seeds: int) -> list[Log]:
    """The BROAD trials found in ``broad`` and ``seeds`` seeds of every disturbed scenario."""
    logs = []
    for path in sorted(broad.glob("[0-9][0-9]_*.csv.gz")):
        lg = load(path)
        logs.append(
            Log(path.name[:2], "broad", lg.acc, lg.gyr, lg.mag, lg.rate, lg.q_ref, lg.movement)  # type: ignore[arg-type]
        )
    for kind, seed in itertools.product(DISTURBED_SCENARIOS, range(seeds)):
        lg = simulate(**disturbed_scenario(kind, seed=seed)).log  # type: ignore[arg-type]
        logs.append(
            Log(f"sim-{kind}-{seed}", "sim", lg.acc, lg.gyr, lg.mag, lg.rate, lg.q_ref, lg.movement)  # type: ignore[arg-type]
        )
    return logs


def vqf_rmse(log: Log) -> tuple[float, float]:
    """(online, offline) total RMSE of VQF 2.1.2 with default parameters."""
    import vqf  # the bench extra: the anchor of the BROAD scores

    dt = 1.0 / log.rate
    on = vqf.VQF(dt).updateBatch(log.gyr, log.acc, log.mag)["quat9D"]
    off = vqf.offlineVQF(log.gyr, log.acc, log.mag, dt)["quat9D"]
    return rmse(on, log), rmse(off, log)


_ONLINE_CACHE: dict[tuple[AhrsParams, str], float] = {}


def ours_rmse(p: AhrsParams, log: Log) -> tuple[float, float]:
    """(online, offline) total RMSE of the estimator with parameters p.

    The online run ignores tau_mag_offline, so it is computed once per other parameters.
    """
    key = (replace(p, tau_mag_offline=0.0), log.name)
    if key not in _ONLINE_CACHE:
        on = run_ahrs(log.acc, log.gyr, log.mag, log.rate, p)
        _ONLINE_CACHE[key] = rmse(on, log)
    off = run_ahrs(log.acc, log.gyr, log.mag, log.rate, p, offline=True)
    return _ONLINE_CACHE[key], rmse(off, log)


def grid() -> list[AhrsParams]:
    """Every combination of GRID on top of BASELINE."""
    names = list(GRID)
    return [
        replace(BASELINE, **dict(zip(names, values, strict=True)))
        for values in itertools.product(*(GRID[n] for n in names))
    ]


def score(ratios: np.ndarray, kinds: np.ndarray, mask: np.ndarray) -> float:
    """Mean ratio (logs in mask, both modes) plus the worst-BROAD-online penalty.

    ratios: (n_logs, 2) RMSE / anchor for one parameter set; kinds: (n_logs,) "broad"/"sim".
    """
    mean = float(ratios[mask].mean())
    broad = mask & (kinds == "broad")
    worst = float(ratios[broad, 0].max()) if broad.any() else 0.0
    return mean + 2.0 * max(0.0, worst - 1.2)


def describe(p: AhrsParams) -> str:
    """The grid parameters of p, in display units."""
    return (
        f"tau_mag={p.tau_mag:g} s, mag_gyr_ref={p.mag_gyr_ref:g} rad/s, "
        f"mag_head_th={p.mag_head_th / _DEG:g} deg, mag_hi_tau={p.mag_hi_tau:g} s, "
        f"rest_clip={p.rest_clip:g}, tau_mag_offline={p.tau_mag_offline:g} s"
    )


def print_broad_table(
    logs: list[Log], vq: np.ndarray, res: np.ndarray, ratios: np.ndarray, cands: list[AhrsParams]
) -> None:
    """The per-trial markdown table: VQF, in-sample and held-out (leave-one-trial-out) RMSE.

    vq: (n_logs, 2) VQF RMSE; res: (n_cand, n_logs, 2) ours; ratios: res over the anchors.
    """
    kinds = np.array([lg.kind for lg in logs])
    everything = np.ones(len(logs), bool)
    best_all = int(np.argmin([score(r, kinds, everything) for r in ratios]))
    print(f"in-sample choice: {describe(cands[best_all])}")
    print()
    print(
        "| trial | VQF | offlineVQF | in-sample online | in-sample offline | "
        "held-out online | held-out offline | held-out choice |"
    )
    print("|---|---|---|---|---|---|---|---|")
    rows = []
    for i, lg in enumerate(logs):
        if lg.kind != "broad":
            continue
        mask = everything.copy()
        mask[i] = False
        best = int(np.argmin([score(r, kinds, mask) for r in ratios]))
        rows.append((*vq[i], *res[best_all, i], *res[best, i]))
        cells = " | ".join(f"{v:.2f}" for v in rows[-1])
        print(f"| {lg.name} | {cells} | {describe(cands[best])} |")
    m = np.mean(rows, axis=0)
    print("| mean | " + " | ".join(f"{v:.2f}" for v in m) + " | |")
    print(
        f"| ratio to VQF | | | {m[2] / m[0]:.2f} | {m[3] / m[1]:.2f} | {m[4] / m[0]:.2f} | "
        f"{m[5] / m[1]:.2f} | |"
    )


def print_sim_rows(logs: list[Log], vq: np.ndarray, base: np.ndarray, chosen: np.ndarray) -> None:
    """One line per simulated log: VQF, baseline and chosen (online / offline) RMSE, deg."""
    print("simulated logs (deg; VQF default, baseline, in-sample choice, online / offline):")
    for i, lg in enumerate(logs):
        if lg.kind == "sim":
            print(
                f"  {lg.name:22s} VQF {vq[i, 0]:6.2f} / {vq[i, 1]:6.2f}   baseline "
                f"{base[i, 0]:5.2f} / {base[i, 1]:5.2f}   chosen {chosen[i, 0]:5.2f} / "
                f"{chosen[i, 1]:5.2f}"
            )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    root = shared_data_dir()
    default_broad = root / "broad" if root is not None else Path("broad")
    ap.add_argument("--broad", type=Path, default=default_broad, help="BROAD trial folder")
    ap.add_argument("--seeds", type=int, default=1, help="seeds per simulated scenario")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    logs = load_logs(args.broad, args.seeds)
    if not any(lg.kind == "broad" for lg in logs):
        print(f"no BROAD trials in {args.broad}", file=sys.stderr)
        return 2
    kinds = np.array([lg.kind for lg in logs])
    base = np.array(
        [vqf_rmse(lg) if lg.kind == "broad" else ours_rmse(BASELINE, lg) for lg in logs]
    )
    vq = np.array([vqf_rmse(lg) for lg in logs])
    cands = grid()
    res = np.array([[ours_rmse(p, lg) for lg in logs] for p in cands])  # (n_cand, n_logs, 2)
    ratios = res / base[None]
    best_all = int(np.argmin([score(r, kinds, np.ones(len(logs), bool)) for r in ratios]))
    print(f"# {len(cands)} parameter sets x {len(logs)} logs, {time.perf_counter() - t0:.0f} s")
    print_broad_table(logs, vq, res, ratios, cands)
    print()
    print_sim_rows(logs, vq, base, res[best_all])
    print(f"# total {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
