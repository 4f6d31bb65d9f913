"""The parsed columns of a log on their way to an :class:`~imulab.core.log.ImuLog`: the holder
that drops each column once its converted copy exists, and the chunk-by-chunk copies into numpy.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa

from imulab.io.textread import PARSE_POOL, Text

#: Rows a whole-log check takes at a time (its temporaries stay small).
BLOCK_ROWS = 1 << 20


def float_column(table: pa.Table, name: str) -> np.ndarray:
    """The float column ``name`` as (n,) float64: a view of its one chunk, or a numpy copy
    filled chunk by chunk (numpy's memory, which a free hands back to the system at once, not
    an Arrow concatenation held by Arrow's pool)."""
    column = table.column(name)
    if column.num_chunks == 1:
        return np.asarray(column.chunk(0).to_numpy(zero_copy_only=False), dtype=np.float64)
    out = np.empty((table.num_rows, 1))
    fill_columns(out, table, [name], 0)
    return out[:, 0]


def _stack(table: pa.Table, names: list[str]) -> np.ndarray:
    """The float columns ``names`` of ``table`` as one new (n, len(names)) float64 array."""
    out = np.empty((table.num_rows, len(names)), dtype=np.float64)
    fill_columns(out, table, names, 0)
    return out


def fill_columns(out: np.ndarray, table: pa.Table, names: Sequence[str], row0: int) -> None:
    """Write the float columns ``names`` of ``table`` into the columns of ``out`` (m, k) from
    row ``row0`` on, chunk by chunk (no concatenated copy of a column on the way)."""
    for j, name in enumerate(names):
        row = row0
        for chunk in table.column(name).chunks:
            values = chunk.to_numpy(zero_copy_only=False)
            out[row : row + values.shape[0], j] = values
            row += values.shape[0]


class Parsed:
    """The parsed columns handed to :func:`build`, which drops each column once it holds its
    converted copy: the log's arrays replace the parsed ones instead of adding to them.

    ``table`` holds parsed columns; ``stacked`` maps the column names of a sensor or the
    quaternion to their (n, k) float64 array already stacked (a long text fills these chunk by
    chunk). ``uses`` counts the channels read from each column (a column mapped to two
    channels is dropped after the second).
    """

    def __init__(self, table: pa.Table, stacked: dict[tuple[str, ...], np.ndarray] | None = None):
        self.table = table
        self.stacked = dict(stacked or {})
        self.uses: Counter[str] = Counter()

    @property
    def num_rows(self) -> int:
        if self.table.num_columns or not self.stacked:
            return int(self.table.num_rows)
        return int(next(iter(self.stacked.values())).shape[0])

    def take(self, names: list[str]) -> np.ndarray:
        """The float columns ``names`` as an (n, k) float64 array, then :meth:`drop` them."""
        values = self.stacked.pop(tuple(names), None)
        if values is None:
            values = _stack(self.table, names)
        self.drop(names)
        return values

    def gather(self, names: list[str]) -> np.ndarray:
        """The float columns ``names`` as a new (n, k) array (from the table or the stacks)."""
        where = {c: (arr, j) for key, arr in self.stacked.items() for j, c in enumerate(key)}
        parts = [
            where[c][0][:, where[c][1]] if c in where else float_column(self.table, c)
            for c in names
        ]
        return np.column_stack(parts)

    def keep_rows(self, keep: np.ndarray) -> None:
        """Keep the rows where the (n,) bool ``keep`` is True, in the table and the stacks."""
        self.table = self.table.filter(pa.array(keep))
        self.stacked = {k: np.ascontiguousarray(v[keep]) for k, v in self.stacked.items()}

    def drop(self, names: list[str]) -> None:
        """One use of each of ``names`` done; a column without uses left leaves the table."""
        self.stacked.pop(tuple(names), None)
        gone = []
        for name in names:
            self.uses[name] -= 1
            if self.uses[name] <= 0 and name in self.table.column_names and name not in gone:
                gone.append(name)
        if gone:
            self.table = self.table.drop_columns(gone)
            PARSE_POOL.release_unused()


@dataclass
class BuildInput:
    """What a log is built from: the text (name, header, line numbers), its parsed columns,
    the channel of each used column (``channels``: channel -> column index, ``names``: the
    unique column names), the units and mapping given, and the warnings so far (appended to)."""

    text: Text
    holder: Parsed
    channels: dict[str, int]
    names: list[str]
    units: dict[str, str | None]
    mapping: Mapping[str, Any] | None
    warnings: list[str]

    def column(self, channel: str) -> str:
        """The (unique) name of the column read as ``channel``."""
        return self.names[self.channels[channel]]
