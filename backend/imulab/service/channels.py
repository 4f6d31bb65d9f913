"""Names of the columns a dataset and a run store, and of the channels the window serves."""

from __future__ import annotations

from imulab.core.log import QUAT, channel_names

SENSOR_CHANNELS = tuple(channel_names())
"""Sample channels: acc_x .. mag_z."""
ATTITUDE_CHANNELS = ("roll", "pitch", "yaw")
"""Attitude angles (deg); a run stores ``<angle>_raw``, ``_filtered`` and ``_reference``."""
ATTITUDE_SOURCES = ("raw", "filtered")
"""The estimates a run stores: from raw and from filtered signals."""


def attitude_quaternion_columns(label: str) -> list[str]:
    """The four stored columns of one estimate's quaternion, e.g. att_raw_qw .. att_raw_qz."""
    return [f"att_{label}_{name}" for name in QUAT]
