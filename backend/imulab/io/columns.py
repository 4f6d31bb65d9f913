"""Column and unit detection for IMU logs written by other tools.

A header cell such as ``Gyroscope X (deg/s)``, ``w_RS_S_x [rad s^-1]``, ``gyro_rad[0]``,
``field.angular_velocity.x``, ``acc_x_g`` or ``AccX`` is split into a channel group (``t``,
``acc``, ``gyr``, ``mag``, ``q``, ``movement``), an axis (``x``, ``y``, ``z``, and ``w`` for the
quaternion) and a unit, case-, space- and underscore-insensitively. The spellings come from the
formats listed in docs/formats.md.

Units are normalized to a canonical spelling per group (``UNIT_SCALE``), with the factor that
converts to the loader's output unit: s, m/s^2, rad/s and uT (magnetometer).
"""

from __future__ import annotations

import math
import re
import unicodedata
from dataclasses import dataclass

from imulab.core.units import GRAVITY

#: The sensor triads of a log and their axes.
SENSORS = ("acc", "gyr", "mag")
AXES = ("x", "y", "z")
#: The reference quaternion's channels, scalar first.
Q_KEYS = ("qw", "qx", "qy", "qz")

#: group -> canonical unit -> factor to the output unit (s, m/s^2, rad/s, uT).
UNIT_SCALE: dict[str, dict[str, float]] = {
    "t": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9},
    "acc": {"m/s^2": 1.0, "g": GRAVITY, "mg": GRAVITY * 1e-3},
    "gyr": {"rad/s": 1.0, "deg/s": math.pi / 180.0, "mdeg/s": math.pi / 180e3, "mrad/s": 1e-3},
    "mag": {"uT": 1.0, "nT": 1e-3, "mT": 1e3, "T": 1e6, "gauss": 100.0, "mgauss": 0.1},
}

# Spellings of each unit after _unit_key (lower case, no spaces, u for micro, no ^ or *).
_UNIT_SPELLINGS: dict[str, dict[str, str]] = {
    "t": {
        **dict.fromkeys(("s", "sec", "secs", "second", "seconds"), "s"),
        **dict.fromkeys(("ms", "msec", "millisecond", "milliseconds"), "ms"),
        **dict.fromkeys(("us", "usec", "microsecond", "microseconds"), "us"),
        **dict.fromkeys(("ns", "nsec", "nanosecond", "nanoseconds"), "ns"),
    },
    "acc": {
        **dict.fromkeys(
            ("m/s2", "ms-2", "m/s/s", "mps2", "ms2", "m/sec2", "m/ss", "mpss"), "m/s^2"
        ),
        **dict.fromkeys(("g", "g0", "gee", "gs"), "g"),
        **dict.fromkeys(("mg", "millig"), "mg"),
    },
    "gyr": {
        **dict.fromkeys(("rad/s", "rads-1", "rad/sec", "rads", "rad", "radps", "rps"), "rad/s"),
        **dict.fromkeys(
            ("deg/s", "degs-1", "deg/sec", "degs", "dps", "degps", "deg", "degree/s", "degrees/s"),
            "deg/s",
        ),
        **dict.fromkeys(("mdps", "mdeg/s", "mdegs-1"), "mdeg/s"),
        **dict.fromkeys(("mrad/s", "mrads-1"), "mrad/s"),
    },
    "mag": {
        **dict.fromkeys(("ut", "microtesla", "utesla"), "uT"),
        **dict.fromkeys(("nt", "nanotesla"), "nT"),
        **dict.fromkeys(("mt", "millitesla"), "mT"),
        **dict.fromkeys(("t", "tesla"), "T"),
        **dict.fromkeys(("gauss", "ga", "g"), "gauss"),
        **dict.fromkeys(("mgauss", "mga", "mg", "milligauss"), "mgauss"),
    },
}

# Channel-name prefixes (after removing separators) -> (group, rank); lower rank wins.
_PREFIXES: dict[str, tuple[str, int]] = {
    **{p: ("acc", 0) for p in ("acc", "accel", "accelerometer", "acceleration", "accl")},
    **{p: ("acc", 1) for p in ("a", "arss", "specificforce")},
    "linearacceleration": ("acc", 2),
    **{p: ("gyr", 0) for p in ("gyr", "gyro", "gyroscope", "angularvelocity", "angularrate")},
    **{p: ("gyr", 1) for p in ("g", "w", "wrss", "omega", "rotationrate")},
    **{p: ("mag", 0) for p in ("mag", "magnetometer", "magneticfield", "magfield")},
    **{p: ("mag", 1) for p in ("m", "magnetic", "compass")},
    **{p: ("q", 0) for p in ("q", "quat", "quaternion", "orientation", "qref", "quatref")},
    **{p: ("q", 1) for p in ("attitudeq", "gamerotationvector", "rotationvector")},
}

_TIME_NAMES: dict[str, int] = {
    "t": 0,
    "time": 1,
    "timestamp": 2,
    "timestamps": 2,
    "secondselapsed": 3,
    "elapsed": 4,
    "timeelapsed": 4,
    "headerstamp": -1,  # ROS header.stamp: the sensor's time, over %time (the recording's)
    "stamp": 5,
}

_MOVEMENT_NAMES = ("movement", "moving", "motion", "inmotion")

_AXIS_DIGITS = {"0": 0, "1": 1, "2": 2, "3": 3}


@dataclass(frozen=True)
class ColumnSpec:
    """What one header cell names.

    Attributes:
        group: "t", "acc", "gyr", "mag", "q" or "movement".
        axis: "x", "y", "z" ("w" for the quaternion scalar); an index "0".."3" when the header
            numbers the axes (resolved by :func:`resolve_axes`); "" for t and movement.
        unit: canonical unit (a key of ``UNIT_SCALE[group]``), "?" + the raw text when the header
            gives a unit that is not recognized, or None when it gives none.
        rank: preference among columns naming the same channel (lower wins).
    """

    group: str
    axis: str
    unit: str | None
    rank: int


def _unit_key(text: str) -> str:
    key = text.strip().lower()
    for a, b in (("µ", "u"), ("μ", "u"), ("²", "2"), ("°", "deg"), ("º", "deg"), ("**", "")):
        key = key.replace(a, b)
    return re.sub(r"[\s^*]", "", key)


def normalize_unit(group: str, text: str) -> str | None:
    """The canonical spelling of unit ``text`` for channel ``group``, or None if unknown.

    ``normalize_unit("gyr", "rad s^-1") == "rad/s"``; ``normalize_unit("mag", "µT") == "uT"``.
    """
    key = _unit_key(text)
    spellings = _UNIT_SPELLINGS.get(group, {})
    if key in spellings:
        return spellings[key]
    for canonical in UNIT_SCALE.get(group, {}):
        if key == _unit_key(canonical):
            return canonical
    return None


def header_unit(group: str, cell: str) -> str | None:
    """The unit header ``cell`` gives for channel ``group``: canonical, "?raw" or None.

    ``header_unit("gyr", "Gyroscope X (deg/s)") == "deg/s"``; used for explicitly mapped columns.
    """
    spec = parse_column(cell)
    if spec is not None and spec.group == group:
        return spec.unit
    _, unit_text = _split_unit(cell.strip().strip('"').lstrip("#%").strip())
    if unit_text is None:
        return None
    return normalize_unit(group, unit_text) or "?" + unit_text.strip()


def _split_unit(cell: str) -> tuple[str, str | None]:
    """Split ``"Gyroscope X (deg/s)"`` into ``("Gyroscope X", "deg/s")``; index brackets stay."""
    m = re.match(r"^(.*?)\s*[\[(]([^\[\]()]*)[\])]\s*$", cell)
    if m and not re.fullmatch(r"\s*\d\s*", m.group(2)):
        return m.group(1), m.group(2)
    return cell, None


def _tokens(base: str) -> list[str]:
    base = re.sub(r"\[(\d)\]", r"_\1", base)  # gyro_rad[0] -> gyro_rad_0
    base = re.sub(r"^field\.", "", base.strip(), flags=re.IGNORECASE)  # rostopic echo -p
    return [tok for tok in re.split(r"[\s_.\-/]+", base.lower()) if tok]


def _channel(tokens: list[str]) -> tuple[str, str, int] | None:
    """(group, axis, rank) for the tokens of a sensor or quaternion column name, else None."""
    if not tokens:
        return None
    last = tokens[-1]
    if len(tokens) > 1 and (last in ("x", "y", "z", "w") or last in _AXIS_DIGITS):
        prefix, axis = "".join(tokens[:-1]), last
    elif len(last) >= 2 and (last[-1] in "xyzw" or last[-1] in _AXIS_DIGITS):
        prefix, axis = "".join(tokens[:-1]) + last[:-1], last[-1]
    else:
        return None
    found = _PREFIXES.get(prefix)
    if found is None:
        return None
    group, rank = found
    if axis == "w" and group != "q":
        return None  # w is only the quaternion scalar ("wx" is an angular rate, handled above)
    if axis == "3" and group != "q":
        return None
    return group, axis, rank


_FULLWIDTH = {cp: unicodedata.normalize("NFKC", chr(cp)) for cp in range(0xFF01, 0xFF5F)}
_FULLWIDTH[0x3000] = " "  # ideographic space


def fold_fullwidth(cell: str) -> str:
    """``cell`` with its fullwidth forms (``ａｃｃ_x``, U+FF01..FF5E) as the ASCII characters NFKC
    gives; other characters (a Cyrillic look-alike, a unit's superscript) stay as they are."""
    return cell.translate(_FULLWIDTH)


def parse_column(cell: str) -> ColumnSpec | None:
    """What header cell ``cell`` names, or None when it is not an IMU channel.

    Examples: ``"Accelerometer X (g)"`` -> acc, x, "g"; ``"#timestamp [ns]"`` -> t, "ns";
    ``"accelerometer_m_s2[1]"`` -> acc, "1", "m/s^2"; ``"field.orientation.w"`` -> q, w;
    fullwidth letters read as ASCII (:func:`fold_fullwidth`: ``"ａｃｃ_x"`` -> acc, x).
    """
    raw = fold_fullwidth(cell).strip().strip('"').strip()
    raw = raw.lstrip("#%").strip()
    base, unit_text = _split_unit(raw)
    tokens = _tokens(base)
    if not tokens:
        return None
    # Unit written as trailing name tokens (acc_x_g, time_us, gyro_rad[0], accelerometer_m_s2).
    candidates: list[tuple[list[str], str | None, bool]] = [(tokens, unit_text, False)]
    if unit_text is None:
        for k in (1, 2, 3):
            if len(tokens) > k:
                candidates.append((tokens[:-k], "".join(tokens[-k:]), True))
        # The unit may sit between the name and a numeric axis: gyro_rad_0, magnetometer_ga_2.
        if len(tokens) > 2 and tokens[-1] in _AXIS_DIGITS:
            for k in (1, 2):
                if len(tokens) > k + 1:
                    head, unit, axis = tokens[: -k - 1], "".join(tokens[-k - 1 : -1]), tokens[-1]
                    candidates.append((head + [axis], unit, True))
    for toks, unit_name, guessed in candidates:
        spec = _spec_from(toks, unit_name, guessed_unit=guessed)
        if spec is not None:
            return spec
    return None


def _spec_from(tokens: list[str], unit_text: str | None, guessed_unit: bool) -> ColumnSpec | None:
    joined = "".join(tokens)
    if joined in _TIME_NAMES:
        group, axis, rank = "t", "", _TIME_NAMES[joined]
    elif joined in _MOVEMENT_NAMES:
        group, axis, rank = "movement", "", 0
    else:
        found = _channel(tokens)
        if found is None:
            return None
        group, axis, rank = found
    if unit_text is None:
        return ColumnSpec(group, axis, None, rank)
    if group in ("q", "movement"):
        return None if guessed_unit else ColumnSpec(group, axis, None, rank)
    unit = normalize_unit(group, unit_text)
    if unit is None:
        if guessed_unit:
            return None  # the trailing token was not a unit after all
        return ColumnSpec(group, axis, "?" + unit_text.strip(), rank)
    return ColumnSpec(group, axis, unit, rank)


@dataclass(frozen=True)
class Detection:
    """The columns chosen for each channel.

    Attributes:
        channels: channel key ("t", "acc_x", ..., "qw", "movement") -> column index.
        channel_units: channel key -> unit as the header gives it (canonical, "?raw" or None).
        ignored: header cells that name a channel already taken by a better column.
    """

    channels: dict[str, int]
    channel_units: dict[str, str | None]
    ignored: tuple[str, ...]


def _axis_letter(group: str, axis: str, digits_base: int) -> str:
    if axis not in _AXIS_DIGITS:
        return axis
    index = _AXIS_DIGITS[axis] - digits_base
    letters = "wxyz" if group == "q" else "xyz"
    return letters[index] if 0 <= index < len(letters) else ""


def detect_columns(names: list[str], filename: str | None = None) -> Detection:
    """Choose, for every channel, the best column of header ``names``.

    Numbered axes are x, y, z from 0 (PX4 ``gyro_rad[0]``); numbered quaternions are scalar
    first, q0..q3 (or q1..q4 when there is no q0). Bare ``x, y, z`` columns (Sensor Logger's
    one-file-per-sensor export, ``time,seconds_elapsed,z,y,x``) are taken as the sensor the
    file name says (Accelerometer.csv, Gyroscope.csv, Magnetometer.csv).
    """
    specs = [parse_column(n) for n in names]
    specs = _bare_axes(names, specs, filename)
    # Numbered quaternion columns: q1..q4 without a q0 are scalar first from 1.
    q_digits = {s.axis for s in specs if s is not None and s.group == "q" and s.axis.isdigit()}
    q_base = 1 if q_digits and "0" not in q_digits else 0
    best: dict[str, tuple[int, int]] = {}
    ignored: list[str] = []
    for index, spec in enumerate(specs):
        if spec is None:
            continue
        axis = _axis_letter(spec.group, spec.axis, q_base if spec.group == "q" else 0)
        if spec.group in ("t", "movement"):
            key = spec.group
        elif not axis:
            continue
        else:
            key = f"q{axis}" if spec.group == "q" else f"{spec.group}_{axis}"
        previous = best.get(key)
        if previous is None or spec.rank < previous[0]:
            if previous is not None:
                ignored.append(names[previous[1]])
            best[key] = (spec.rank, index)
        else:
            ignored.append(names[index])
    channels = {key: index for key, (_, index) in best.items()}
    channel_units: dict[str, str | None] = {}
    for key, index in channels.items():
        spec = specs[index]
        if spec is not None and spec.group not in ("q", "movement"):
            channel_units[key] = spec.unit
    return Detection(channels=channels, channel_units=channel_units, ignored=tuple(ignored))


def _bare_axes(
    names: list[str], specs: list[ColumnSpec | None], filename: str | None
) -> list[ColumnSpec | None]:
    if filename is None:
        return specs
    stem = re.sub(r"[^a-z]", "", filename.lower().rsplit("/", 1)[-1].split(".")[0])
    group = None
    for word, g in (
        ("accelerometer", "acc"),
        ("accel", "acc"),
        ("gyroscope", "gyr"),
        ("gyro", "gyr"),
        ("magnetometer", "mag"),
        ("magnetic", "mag"),
        ("orientation", "q"),
    ):
        if word in stem:
            group = g
            break
    if group is None:
        return specs
    out = list(specs)
    for i, name in enumerate(names):
        base, unit_text = _split_unit(name.strip().strip('"'))
        key = base.strip().lower()
        if specs[i] is None and (key in ("x", "y", "z") or (group == "q" and key == "w")):
            unit = normalize_unit(group, unit_text) if unit_text and group != "q" else None
            out[i] = ColumnSpec(group, key, unit, 3)
    return out
