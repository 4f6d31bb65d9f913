"""Does the noise identification's point limit change its answers on real logs? Identify the
noise type (Riley's lag-1 ACF, the C code of ``allan_deviation``) at every octave and dense tau
of every accelerometer and gyroscope axis of the shared recordings, with the limit in use
(``NOISE_ID_MAX_POINTS``), with smaller ones and with none, and count the taus whose alpha
differs.

    python scripts/noise_id_points.py [LIMIT ...]    (default 50000 32768; needs ../shared/data
                                                      or IMULAB_SHARED_DATA)
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from imulab import _core
from imulab.core.allan import tau_grid
from imulab.core.allan_ci import NOISE_GROUP_DOUBLES, NOISE_ID_MAX_POINTS, NOISE_ID_MIN_POINTS
from imulab.io.loader import load

NO_LIMIT = 10**9


def shared_logs() -> list[Path]:
    """The recordings of the shared data folder this script reads."""
    root = Path(os.environ.get("IMULAB_SHARED_DATA", Path(__file__).parents[2] / "shared/data"))
    logs = sorted((root / "broad").glob("*.csv.gz"))
    logs += [
        root / "adis16405/adis_16405_imu1_full.csv.gz",
        root / "fusion_sample/sensor_data.csv.gz",
        root / "vqf_testdata/imu_data.csv.gz",
        root / "px4/sample.ulg",
    ]
    return [p for p in logs if p.exists()]


def alphas(phase: np.ndarray, m: np.ndarray, limit: int) -> np.ndarray:
    """alpha (n_tau,) float64 (NaN: too few points) at the cluster sizes m of phase (n + 1,),
    at most ``limit`` decimated points a tau."""
    raw = np.empty(m.size)
    limit = min(limit, phase.size)  # no tau has more points than the phase
    work = np.empty(max(limit, NOISE_GROUP_DOUBLES))
    _core.allan_noise_id(phase, m.astype(np.float64), raw, limit, NOISE_ID_MIN_POINTS, work=work)
    return raw


def main(argv: list[str]) -> int:
    limits = [int(a) for a in argv] or [50_000, 32_768]
    taus, differ = 0, {limit: 0 for limit in limits}
    for path in shared_logs():
        log = load(path)
        for group, arr in (("acc", log.acc), ("gyr", log.gyr)):
            for k in range(0 if arr is None else arr.shape[1]):
                y = np.ascontiguousarray(arr[:, k], dtype=np.float64)
                y = y[np.isfinite(y)]
                phase = np.empty((1, y.size + 1))
                _core.allan_phase(y, phase, column=0)
                for grid in ("octave", "dense"):
                    m = tau_grid(y.size, 1.0, grid)
                    now = alphas(phase[0], m, NOISE_ID_MAX_POINTS)
                    full = alphas(phase[0], m, NO_LIMIT)
                    known = ~np.isnan(now)
                    taus += int(known.sum())
                    if (now[known] != full[known]).any():
                        print(f"{path.name} {group}{k} {grid}: the limit in use differs from none")
                    for limit in limits:
                        a = alphas(phase[0], m, limit)
                        changed = m[known][a[known] != now[known]]
                        differ[limit] += changed.size
                        if changed.size:
                            print(
                                f"{path.name} {group}{k} {grid}: limit {limit:,} changes m = "
                                f"{', '.join(str(int(c)) for c in changed)}"
                            )
    print(f"{taus:,} identified taus (limit {NOISE_ID_MAX_POINTS:,} in use)")
    for limit, count in differ.items():
        print(f"limit {limit:,}: {count} with another alpha")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
