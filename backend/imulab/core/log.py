"""The in-memory IMU log every layer passes around."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from imulab.errors import InputError

SENSORS = ("acc", "gyr", "mag")
AXES = ("x", "y", "z")
QUAT = ("qw", "qx", "qy", "qz")
"""Column names of the reference quaternion (Hamilton, scalar first)."""


def channel_names(sensors: tuple[str, ...] = SENSORS) -> list[str]:
    """Sample column names of ``sensors`` in storage order, e.g. ["acc_x", ..., "gyr_z"]."""
    return [f"{s}_{a}" for s in sensors for a in AXES]


def _triad(cols: Mapping[str, np.ndarray], sensor: str) -> np.ndarray | None:
    """The (n, 3) float64 array of ``sensor`` from its three columns, or None when absent."""
    names = [f"{sensor}_{a}" for a in AXES]
    if names[0] not in cols:
        return None
    missing = [c for c in names if c not in cols]
    if missing:
        raise InputError(f"{sensor}: column {missing[0]!r} is missing (all of {names} or none)")
    return np.ascontiguousarray(np.column_stack([cols[c] for c in names]), dtype=np.float64)


@dataclass(frozen=True)
class ImuLog:
    """An IMU recording in SI units, time from the first sample.

    Attributes:
        t: (n,) seconds from the first sample (t[0] == 0), strictly increasing.
        acc: (n, 3) specific force in m/s^2 (about +9.81 on the up axis at rest), or None.
        gyr: (n, 3) angular rate in rad/s, or None.
        mag: (n, 3) magnetic field in uT when ``units["mag"] != "unknown"`` (``units["mag"]``
            then names the unit the source used), else as the source wrote it; or None.
        q_ref: (n, 4) reference orientation, Hamilton scalar-first (w, x, y, z), sensor to ENU
            earth frame; rows may be NaN where the reference was lost. None when absent.
        movement: (n,) bool mask of samples where the body moves (BROAD's metric), or None.
        rate: nominal sample rate in Hz (1 / median time step).
        units: the unit each channel group came in, e.g. {"t": "s", "acc": "g", "gyr": "deg/s"}.
        mapping: which source column fed each channel, e.g. {"acc_x": "Accelerometer X (g)"}.
        warnings: human-readable notes about the input (jitter, converted units, dropped rows).
        source: the file name it was read from, when known.
        updates: for a channel group that holds its value between updates (a magnetometer or
            barometer slower than the IMU, written at the IMU rate), the (k,) int64 sample
            indices where a new value arrives (ascending, starting at 0); groups absent here
            update at every sample.
        meta: what the loader found out about the source: ``format`` (the registry's name),
            ``frame`` (``"enu"`` or ``"ned"``: the earth frame the source used, before
            conversion), ``device``, ``reference`` (what the reference orientation is).
    """

    t: np.ndarray
    acc: np.ndarray | None
    gyr: np.ndarray | None
    mag: np.ndarray | None
    q_ref: np.ndarray | None
    rate: float
    movement: np.ndarray | None = None
    units: dict[str, str] = field(default_factory=dict)
    mapping: dict[str, str] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    source: str | None = None
    updates: dict[str, np.ndarray] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last sample."""
        return float(self.t[-1] - self.t[0]) if self.n else 0.0

    def sensor(self, name: str) -> np.ndarray | None:
        """The (n, 3) array of sensor ``name`` ("acc", "gyr" or "mag"), or None."""
        if name not in SENSORS:
            raise KeyError(f"unknown sensor {name!r}; expected one of {SENSORS}")
        return getattr(self, name)

    def own_samples(self, name: str) -> tuple[np.ndarray | None, float]:
        """Sensor ``name``'s own samples and rate: for a held channel (in ``updates``) only the
        (k, 3) samples where a new value arrived and their mean update rate in Hz (k - 1 over
        the time they span); otherwise the (n, 3) samples and ``rate``."""
        values = self.sensor(name)
        idx = self.updates.get(name)
        if values is None or idx is None or idx.size < 2:
            return values, self.rate
        span = float(self.t[idx[-1]] - self.t[idx[0]])
        return values[idx], (idx.size - 1) / span if span > 0 else self.rate

    def to_pandas(self) -> Any:
        """A pandas DataFrame in the CSV layout: ``t`` (s from the first sample), ``acc_x``..
        ``acc_z`` (m/s^2), ``gyr_x``.. (rad/s), ``mag_x``.. (uT, or as the source wrote it when
        ``units["mag"] == "unknown"``), ``qw``..``qz`` and ``movement`` (bool) where present;
        ``imulab.load`` reads it back."""
        import pandas as pd

        cols: dict[str, np.ndarray] = {"t": self.t}
        for name in self.sensors():
            values = getattr(self, name)
            for i, axis in enumerate("xyz"):
                cols[f"{name}_{axis}"] = values[:, i]
        if self.q_ref is not None:
            for i, key in enumerate(("qw", "qx", "qy", "qz")):
                cols[key] = self.q_ref[:, i]
        if self.movement is not None:
            cols["movement"] = self.movement
        return pd.DataFrame(cols)

    def sensors(self) -> tuple[str, ...]:
        """Names of the sensors present, in the order acc, gyr, mag."""
        return tuple(s for s in SENSORS if getattr(self, s) is not None)

    def to_columns(self, contiguous: bool = True) -> dict[str, np.ndarray]:
        """The log as flat columns: t, acc_x..mag_z, qw..qz, movement, each (n,) contiguous
        (``contiguous=False``: the columns of the triads are strided views, nothing copied).

        Sensor and quaternion columns are float64 (SI units, as held); ``movement`` is uint8
        (1 = moving). Absent channels have no column. :meth:`from_columns` is the inverse.
        """

        def column(values: np.ndarray) -> np.ndarray:
            return np.ascontiguousarray(values, dtype=np.float64) if contiguous else values

        cols: dict[str, np.ndarray] = {"t": column(self.t)}
        for sensor in self.sensors():
            arr = self.sensor(sensor)
            for i, axis in enumerate(AXES):
                cols[f"{sensor}_{axis}"] = column(arr[:, i])  # type: ignore[index]
        if self.q_ref is not None:
            for i, name in enumerate(QUAT):
                cols[name] = column(self.q_ref[:, i])
        if self.movement is not None:
            cols["movement"] = np.asarray(self.movement, dtype=np.uint8)
        return cols

    @classmethod
    def from_columns(cls, cols: Mapping[str, np.ndarray], rate: float, **meta: Any) -> ImuLog:
        """The log held by ``cols`` (the names of :meth:`to_columns`), sample rate ``rate`` Hz.

        ``meta`` sets the other fields (units, mapping, warnings, source). A sensor is present
        when its x column is; a quaternion when qw is; movement when its column is (nonzero =
        moving). Raises InputError when a triad or the quaternion is incomplete.
        """
        q_ref = None
        if "qw" in cols:
            missing = [c for c in QUAT if c not in cols]
            if missing:
                raise InputError(f"reference quaternion: column {missing[0]!r} is missing")
            q_ref = np.ascontiguousarray(np.column_stack([cols[c] for c in QUAT]), dtype=float)
        movement = np.asarray(cols["movement"]).astype(bool) if "movement" in cols else None
        return cls(
            t=np.ascontiguousarray(cols["t"], dtype=np.float64),
            acc=_triad(cols, "acc"),
            gyr=_triad(cols, "gyr"),
            mag=_triad(cols, "mag"),
            q_ref=q_ref,
            rate=float(rate),
            movement=movement,
            **meta,
        )
