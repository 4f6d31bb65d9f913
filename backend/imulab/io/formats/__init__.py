"""The registry of log formats: one module per format, each registering a :class:`LogFormat`.

``imulab.io.loader.load`` asks :func:`detect` which format claims a file (from its name and first
bytes) and calls that format's ``read``. Text layouts (CSV and its dialects, zipped phone exports)
and binary logs (ROS bags, MCAP, PX4 ULog) plug in the same way: a new format is one module here
that calls :func:`register` at import, plus its test; nothing else changes.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from imulab.core.log import ImuLog


@dataclass(frozen=True)
class LoadOptions:
    """What a user can tell the loader, the same from the CLI, Python and HTTP.

    Attributes:
        mapping: the HTTP API's mapping object: channel -> source column (``None`` drops it),
            ``"units": {sensor: unit}``, ``"rate": hz``, ``"columns": [...]``, ``"frame"``.
        topics: topic names (ROS) or message/instance names (ULog) to read, in the order the user
            gave them; empty chooses by default (the IMU topic with the most messages).
        max_rows: largest number of samples accepted (InputError 413 beyond it), or None.
        filename: the name used in messages when the source is a buffer.
    """

    mapping: Mapping[str, Any] | None = None
    topics: tuple[str, ...] = ()
    max_rows: int | None = None
    filename: str | None = None


@dataclass(frozen=True)
class StreamInfo:
    """One stream of a multi-stream log (a bag topic, a ULog message instance).

    Attributes:
        name: the topic or ``message[instance]`` name.
        kind: ``"imu"``, ``"mag"``, ``"attitude"`` or ``"other"``.
        msgtype: the message type as the file names it (``sensor_msgs/msg/Imu``).
        count: number of messages.
        rate_hz: mean message rate in Hz (count - 1 over the time span), NaN for one message.
        chosen: True when the default choice (or the user's ``topics``) reads this stream.
    """

    name: str
    kind: str
    msgtype: str
    count: int
    rate_hz: float
    chosen: bool = False


@dataclass(frozen=True)
class LogFormat:
    """A log format the loader can read.

    Attributes:
        name: short id (``"csv"``, ``"rosbag1"``, ``"ros2"``, ``"mcap"``, ``"ulog"``).
        label: what a user calls it (``"ROS 1 bag"``).
        suffixes: file name endings it is known by (lower case, with the dot).
        sniff: ``sniff(head, name)`` -> True when the file is of this format; ``head`` holds at
            least the first 64 bytes (fewer for a shorter file), ``name`` the file name.
        read: ``read(path, options)`` -> :class:`ImuLog` in SI units, sensor frame FLU and earth
            frame ENU; raises :class:`imulab.errors.InputError` naming what is wrong.
        streams: ``streams(path, options)`` -> the file's streams (multi-stream formats), else None.
    """

    name: str
    label: str
    suffixes: tuple[str, ...]
    sniff: Callable[[bytes, str], bool]
    read: Callable[[Path, LoadOptions], ImuLog]
    streams: Callable[[Path, LoadOptions], list[StreamInfo]] | None = None
    extra: Mapping[str, Any] = field(default_factory=dict)


_REGISTRY: dict[str, LogFormat] = {}


def register(fmt: LogFormat) -> LogFormat:
    """Add ``fmt`` to the registry (a second format of the same name is an error)."""
    if fmt.name in _REGISTRY:
        raise ValueError(f"log format {fmt.name!r} is registered twice")
    _REGISTRY[fmt.name] = fmt
    return fmt


def formats() -> tuple[LogFormat, ...]:
    """Every registered format, in registration order."""
    return tuple(_REGISTRY.values())


def get(name: str) -> LogFormat:
    """The format called ``name`` (KeyError names the known ones)."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown log format {name!r}; known: {', '.join(_REGISTRY)}") from None


def detect(head: bytes, name: str) -> LogFormat | None:
    """The first registered format whose ``sniff`` claims the file, or None (then: text)."""
    for fmt in _REGISTRY.values():
        if fmt.sniff(head, name):
            return fmt
    return None


# The binary formats register at import (robotics branch).
from imulab.io.formats import parquet, rosbag, ulog  # noqa: E402, F401
