"""Simulator speed: one minute at 200 Hz per profile (goal: well under a second, so the tests
can use it as their data source) and a 1,000,000-sample log, with the mpu6050 sensor."""

from __future__ import annotations

import functools

from imulab.bench import BenchRow, median_time


def run(quick: bool) -> list[BenchRow]:
    """Rows: simulate(duration=60, rate=200) per profile, then 1e6 samples of "auv"."""
    # lazy: `imulab bench` imports every area; each loads its modules only when it runs
    from imulab.sim import simulate
    from imulab.sim.trajectory import PROFILES

    rows = []
    for profile in PROFILES:
        t = median_time(
            functools.partial(
                simulate, duration=60.0, rate=200.0, profile=profile, sensor="mpu6050"
            ),
            3 if quick else 7,
        )
        rows.append(
            BenchRow(
                name=f"simulate {profile}, 60 s at 200 Hz (12,000 samples)",
                ours_s=t,
                anchor="",
                anchor_s=float("nan"),
                ratio=float("nan"),
                target="< 1 s",
                ok=t < 1.0,
                note="9 axes + reference quaternion + truth",
            )
        )
    if not quick:
        t = median_time(
            lambda: simulate(duration=5000.0, rate=200.0, profile="auv", sensor="mpu6050"), 1
        )
        rows.append(
            BenchRow(
                name="simulate auv, 1,000,000 samples",
                ours_s=t,
                anchor="",
                anchor_s=float("nan"),
                ratio=float("nan"),
                target="-",
                ok=True,
                note=f"{1e6 / t / 1e6:.2f} M samples/s",
            )
        )
    return rows
