"""Which column feeds each channel: detection from the header, then the user's mapping."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from imulab.errors import InputError
from imulab.io.columns import (
    AXES,
    Q_KEYS,
    SENSORS,
    UNIT_SCALE,
    detect_columns,
    fold_fullwidth,
    header_unit,
    normalize_unit,
)
from imulab.io.textread import Text

_CHANNEL_KEYS = (
    "t",
    *(f"{s}_{a}" for s in SENSORS for a in AXES),
    *Q_KEYS,
    "movement",
)

# -- columns ----------------------------------------------------------------------------------


def _fullwidth_notes(names: list[str], channels: Mapping[str, int]) -> list[str]:
    """A note per chosen column whose name is spelled in fullwidth letters (read as ASCII)."""
    out = []
    for key, index in channels.items():
        name = names[index]
        if fold_fullwidth(name) != name:
            out.append(
                f"column {name[:60]!r} (fullwidth or compatibility letters) read as "
                f"{fold_fullwidth(name)[:60]!r} for {key}"
            )
    return out


def choose_columns(
    text: Text, mapping: Mapping[str, Any] | None, warnings: list[str]
) -> tuple[dict[str, int], dict[str, str | None]]:
    """Channel key -> column index, and group -> unit as the source gives it."""
    detection = detect_columns(text.names, text.name)
    channels = dict(detection.channels)
    channel_units: dict[str, str | None] = dict(detection.channel_units)
    mapping = dict(mapping or {})
    unit_override = mapping.pop("units", None) or {}
    for key in ("rate", "columns", "frame"):
        mapping.pop(key, None)
    for key, column in mapping.items():
        if key not in _CHANNEL_KEYS:
            known = ", ".join(_CHANNEL_KEYS)
            raise InputError(f"--map / mapping: unknown channel {key!r}; use one of {known}")
        if column is None:
            _drop_channel(channels, key)
            continue
        if isinstance(column, int) and 0 <= column < len(text.names):
            index = column
        elif isinstance(column, str) and column in text.names:
            index = text.names.index(column)
        else:
            raise InputError(
                f"--map / mapping: column {column!r} for {key} is not in {text.name} "
                f"(columns: {', '.join(text.names)})"
            )
        channels[key] = index
        group = "t" if key == "t" else key.split("_")[0]
        channel_units[key] = header_unit(group, text.names[index]) if group in UNIT_SCALE else None
    ignored = list(detection.ignored)
    warnings.extend(_fullwidth_notes(text.names, channels))
    if "%time" in ignored and "t" in channels and not mapping:
        ignored.remove("%time")
        warnings.append(
            f"t from {text.names[channels['t']]!r} (the sensor's stamp), not '%time' (when the "
            "message was recorded); --map t=%time takes the other"
        )
    if ignored and not mapping:
        warnings.append("ignored duplicate columns: " + ", ".join(ignored))
    _check_triads(channels, text)
    if not any(f"{s}_x" in channels for s in SENSORS):
        found = ", ".join(repr(n[:40]) for n in text.names[:12])
        if len(text.names) > 12:
            found += f", ... ({len(text.names)} columns)"
        raise InputError(
            f"{text.name}: no accelerometer, gyroscope or magnetometer columns recognized "
            f"(found {found}); name them with --map acc_x=COLUMN (and acc_y, ..., gyr_x, ...), "
            "or --columns NAME,... for a file without a header (API: mapping fields "
            '"acc_x", ... or "columns")'
        )
    units: dict[str, str | None] = {}
    for group in ("t", *SENSORS):
        keys = ["t"] if group == "t" else [f"{group}_{a}" for a in AXES]
        given = {u for k in keys if k in channels and (u := channel_units.get(k)) is not None}
        if len(given) > 1:
            raise InputError(
                f"{text.name}: the {group} columns disagree on their unit: {sorted(given)}"
            )
        units[group] = given.pop() if given else None
    header_units = {g: u for g, u in units.items() if u is not None}  # what the header states
    for group in ("t", *SENSORS):  # "# units: mag=uT" as write_csv puts it
        comment = text.unit_comments.get(group)
        if comment is not None and units[group] is None:
            canonical = normalize_unit(group, comment)
            if canonical is None and not (group == "mag" and comment == "unknown"):
                raise InputError(f"{text.name}: unit comment {group}={comment!r} is not known")
            units[group] = canonical or "unknown"
    for group, value in dict(unit_override).items():
        if group not in UNIT_SCALE:
            raise InputError(f"mapping: units for unknown group {group!r}; use t, acc, gyr or mag")
        canonical = normalize_unit(group, str(value))
        if canonical is None and not (group == "mag" and value == "unknown"):
            known = ", ".join(UNIT_SCALE[group])
            raise InputError(f"mapping: unit {value!r} for {group} is not one of {known}")
        stated = header_units.get(group)
        if stated is not None and canonical not in (None, stated):
            raise InputError(
                f"--units {group}={value} contradicts the header, which says {stated!r}; rename "
                f'the column if the header is wrong (API: mapping field "units")'
            )
        units[group] = canonical or "unknown"
    return channels, units


def _drop_channel(channels: dict[str, int], key: str) -> None:
    group = key.split("_")[0] if "_" in key else ("q" if key in Q_KEYS else key)
    if group in SENSORS:
        for axis in AXES:
            channels.pop(f"{group}_{axis}", None)
    elif group == "q":
        for k in Q_KEYS:
            channels.pop(k, None)
    else:
        channels.pop(key, None)


def _check_triads(channels: dict[str, int], text: Text) -> None:
    for group in SENSORS:
        have = [a for a in AXES if f"{group}_{a}" in channels]
        if have and len(have) < 3:
            missing = [a for a in AXES if a not in have]
            raise InputError(
                f"{text.name}: {group} has axes {', '.join(have)} "
                f"but no {', '.join(missing)} column"
            )
    have_q = [k for k in Q_KEYS if k in channels]
    if have_q and len(have_q) < 4:
        missing = [k for k in Q_KEYS if k not in have_q]
        raise InputError(
            f"{text.name}: quaternion columns {', '.join(have_q)} found but no {', '.join(missing)}"
        )
