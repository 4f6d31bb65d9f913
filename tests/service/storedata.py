"""Helpers of the service tests that read datasets back by row groups.

A dataset is stored once and opened by two stores on the same data folder: ``hot`` holds its
decoded log in the LRU (as right after an upload: today's path, the oracle), ``cold`` is a fresh
store (as after a restart), so it reads the dataset's row groups.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from imulab.core.log import ImuLog
from imulab.service import store as store_module
from imulab.service.store import Store


def make_log(n: int, rate: float = 100.0, seed: int = 0, nan_at: int | None = None) -> ImuLog:
    """A log of ``n`` samples at ``rate`` Hz: gravity plus noise on acc (m/s^2), a slow sine
    plus noise on gyr (rad/s), a field plus noise on mag (uT); ``nan_at``: mag_x is NaN there."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    acc = 0.02 * rng.standard_normal((n, 3)) + [0.0, 0.0, 9.81]
    gyr = 0.002 * rng.standard_normal((n, 3))
    gyr[:, 2] += 0.1 * np.sin(2 * np.pi * 0.01 * t)
    mag = 0.3 * rng.standard_normal((n, 3)) + [0.0, 20.0, -40.0]
    if nan_at is not None:
        mag[nan_at, 0] = np.nan
    return ImuLog(t=t, acc=acc, gyr=gyr, mag=mag, q_ref=None, rate=rate)


@dataclass
class Stored:
    """One dataset stored in ``folder``: ``hot`` has it decoded in the LRU, ``cold`` does not."""

    folder: Path
    id: str
    log: ImuLog
    hot: Store
    cold: Store

    def fresh(self) -> Store:
        """Another store on the folder: nothing decoded, no reader cached."""
        self.cold.close()
        self.cold = Store(self.folder)
        return self.cold


def store_log(folder: Path, log: ImuLog, group_rows: int | None = None) -> Stored:
    """``log`` stored in ``folder`` (row groups of ``group_rows`` rows, default the store's)."""
    with pytest.MonkeyPatch.context() as mp:
        if group_rows is not None:
            mp.setattr(store_module, "ROW_GROUP_ROWS", group_rows)
        hot = Store(folder)
        meta = hot.add_dataset(log, "log.csv")
    return Stored(folder, meta["id"], log, hot, Store(folder))
