"""Files without a header: columns named by the user, or a common headerless app layout.

Recognized layouts (the first data rows decide):

* Android streaming apps (IMU+GPS-Stream style): ``t, 3, ax, ay, az, 4, gx, gy, gz, 5, mx, my,
  mz``: a time, then groups of a sensor id and three values; Android sensor ids 3 accelerometer,
  4 gyroscope, 5 magnetometer (other ids are skipped).
  Rows may differ in which sensors they carry (a GPS fix, id 1, now and then): the file is
  rewritten as one ``time,acc_x,...`` table of the sensors most rows carry (:func:`android_table`);
  rows without one of them are dropped and counted.
* Raw dumps ``t, ax, ay, az, gx, gy, gz`` (and ``..., mx, my, mz``): 7 or 10 numbers, time
  increasing in the first column, the accelerometer the triad whose norm is gravity.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from imulab.core.units import GRAVITY
from imulab.errors import InputError
from imulab.io.textread import cell_value, decode, is_number, sniff, split

#: Android sensor type ids the streaming apps write before each triad.
ANDROID_IDS = {3: "acc", 4: "gyr", 5: "mag"}

_HINT = (
    "name the columns with --columns NAME,... (e.g. --columns t,acc_x,acc_y,acc_z; _ skips a "
    'column) (API: mapping field "columns")'
)


@dataclass(frozen=True)
class Named:
    """Column names given to a headerless file, its delimiter, and what was assumed."""

    names: list[str]
    delimiter: str
    decimal_comma: bool
    notes: tuple[str, ...]


def headerless(name: str, number: int, rows: list[str], columns: Sequence[str] | None) -> Named:
    """Names for the columns of a file whose line ``number`` (1-based) is already data.

    ``rows`` are the first data lines; ``columns`` the user's names (``--columns``), or None to
    recognize a common layout. InputError names ``--columns`` when neither works.
    """
    delimiter, decimal_comma = sniff(rows[0], rows[1:])
    if not delimiter and all(len(r.split()) <= 1 and "," not in r and ";" not in r for r in rows):
        raise InputError(
            f"{name}: one number per line from line {number} (no delimiter, no header): an "
            "IMU log needs x, y, z columns of a sensor (and a time column or --rate HZ)"
        )
    if not delimiter:
        raise InputError(
            f"{name}: no header line: line {number} is data, not column names, and its rows do "
            f"not split into the same number of fields; {_HINT}"
        )
    cells = [[c.strip() for c in split(r, delimiter)] for r in rows]
    width = len(cells[0])
    if columns:
        names = [str(c).strip() for c in columns]
        if len(names) != width:
            raise InputError(
                f"{name}: --columns / mapping columns names {len(names)} columns but line "
                f"{number} has {width} fields"
            )
        return Named(
            _unique_skips(names), delimiter, decimal_comma, ("columns named by --columns",)
        )
    values = _numbers(cells, decimal_comma)
    if values is not None:
        found = _android(values) or _raw_dump(values)
        if found is not None:
            names, layout = found
            used = ", ".join(n for n in names if not n.startswith("_"))
            note = f"no header: read as the {layout} layout ({used}); if that is wrong, {_HINT}"
            return Named(names, delimiter, decimal_comma, (note,))
    raise InputError(
        f"{name}: no header line: line {number} is data, not column names ({width} fields, "
        f"not a known headerless layout); {_HINT}"
    )


def _unique_skips(names: list[str]) -> list[str]:
    out, k = [], 0
    for n in names:
        if n in ("_", ""):
            out.append(f"_skip{k}")
            k += 1
        else:
            out.append(n)
    return out


def _numbers(cells: list[list[str]], decimal_comma: bool) -> np.ndarray | None:
    width = len(cells[0])
    if any(len(r) != width for r in cells):
        return None
    flat = [c.replace(",", ".") if decimal_comma else c for r in cells for c in r]
    if not all(is_number(c) and c != "" for c in flat):
        return None
    # is_number takes quoted numbers and null tokens ("2", NA); a null is NaN here
    values = [cell_value(c) for c in flat]
    return np.array(values).reshape(len(cells), width)


def _android(v: np.ndarray) -> tuple[list[str], str] | None:
    """Names for ``t, id, x, y, z, id, x, y, z, ...`` rows with Android sensor ids."""
    n, width = v.shape
    if width < 5 or (width - 1) % 4 or n < 2:
        return None
    ids = v[:, 1::4]
    if not np.all(ids == ids[0]) or not np.all(ids[0] == np.round(ids[0])):
        return None
    kinds = [ANDROID_IDS.get(int(i)) for i in ids[0]]
    if not any(kinds) or len({k for k in kinds if k}) != sum(1 for k in kinds if k):
        return None
    names = ["time"]
    for j, (sid, kind) in enumerate(zip(ids[0], kinds, strict=True)):
        names.append(f"_id{j}")
        names += [f"{kind}_{a}" for a in "xyz"] if kind else [f"_s{int(sid)}{a}" for a in "xyz"]
    return names, "Android streaming (time, then sensor id 3 acc / 4 gyr / 5 mag and x, y, z)"


def _raw_dump(v: np.ndarray) -> tuple[list[str], str] | None:
    """Names for ``t, ax, ay, az, gx, gy, gz[, mx, my, mz]`` rows (time increasing)."""
    n, width = v.shape
    if width not in (7, 10) or n < 3 or not np.all(np.diff(v[:, 0]) > 0):
        return None
    dt = np.diff(v[:, 0])
    if float(np.std(dt)) > 0.5 * float(np.median(dt)):  # not a sampled time column
        return None
    if np.any(np.ptp(v[:, 1:], axis=0) == 0):  # a sensor axis never changes: not sensor data
        return None

    def gravity_like(block: np.ndarray) -> bool:
        norm = float(np.median(np.linalg.norm(block, axis=1)))
        return any(0.85 * g < norm < 1.15 * g for g in (GRAVITY, 1.0, 1000.0))

    triads = ["acc", "gyr"] if gravity_like(v[:, 1:4]) else None
    if triads is None and gravity_like(v[:, 4:7]):
        triads = ["gyr", "acc"]
    if triads is None:
        return None
    if width == 10:
        triads.append("mag")
    names = ["time"] + [f"{g}_{a}" for g in triads for a in "xyz"]
    return names, "raw dump (time, " + ", ".join(triads) + ")"


#: Names of the Android sensor ids the table keeps.
_ANDROID_GROUPS = {3: "acc", 4: "gyr", 5: "mag"}


def _android_groups(line: str) -> tuple[float, dict[int, tuple[str, str, str]]] | None:
    """(time, {sensor id: (x, y, z) cells}) of one streaming-app line, or None."""
    cells = [c.strip() for c in line.split(",")]
    if len(cells) < 5 or (len(cells) - 1) % 4:
        return None
    try:
        t = float(cells[0])
        groups = {}
        for i in range(1, len(cells), 4):
            sid = float(cells[i])
            if not 0 < sid < 100 or sid != int(sid):  # range first: int(inf) raises
                return None
            float(cells[i + 1]), float(cells[i + 2]), float(cells[i + 3])
            groups[int(sid)] = (cells[i + 1], cells[i + 2], cells[i + 3])
    except ValueError:
        return None
    return t, groups


def android_table(body: bytes) -> tuple[bytes, list[str]] | None:
    """The Android streaming layout of ``body`` (the data lines) rewritten as a CSV table with
    a header, and notes; None when the first lines are not that layout."""
    text = decode(body)
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    head = [_android_groups(ln) for ln in lines[:50]]
    parsed = [h for h in head if h is not None]
    if len(parsed) < max(3, int(0.9 * len(head))):
        return None
    counts = {sid: sum(sid in g for _, g in parsed) for sid in _ANDROID_GROUPS}
    keep = [sid for sid, c in counts.items() if c >= 0.5 * len(parsed)]
    if not keep:
        return None
    out = ["time," + ",".join(f"{_ANDROID_GROUPS[sid]}_{a}" for sid in keep for a in "xyz")]
    dropped = 0
    for ln in lines:
        row = _android_groups(ln)
        if row is None or any(sid not in row[1] for sid in keep):
            dropped += 1
            continue
        out.append(
            ",".join([ln.split(",", 1)[0].strip(), *(c for sid in keep for c in row[1][sid])])
        )
    names = ", ".join(f"{sid} {_ANDROID_GROUPS[sid]}" for sid in keep)
    notes = [
        f"no header: read as the Android streaming layout (time, then sensor ids {names} with "
        f"x, y, z; other ids skipped); if that is wrong, {_HINT}"
    ]
    if dropped:
        notes.append(f"{dropped} rows without all of those sensors dropped")
    return ("\n".join(out) + "\n").encode(), notes
