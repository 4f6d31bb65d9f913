"""pandas DataFrames in: ``imulab.load(df, mapping=...)`` reads a DataFrame as it reads a CSV.

The frame is written to CSV text with pyarrow (the shortest decimal that parses back to the same
double, so values arrive bit for bit) and read by the text loader, so column detection, the
mapping object, unit decisions and every check are the same as for a file. A named index (e.g.
``time``) becomes a column; datetime columns become int64 ns since the epoch.
"""

from __future__ import annotations

import io
import re
from typing import Any

import pyarrow as pa
import pyarrow.csv as pacsv

from imulab.core.log import ImuLog
from imulab.errors import InputError
from imulab.io.formats import LoadOptions


def from_dataframe(df: Any, options: LoadOptions) -> ImuLog:
    """The :class:`ImuLog` of DataFrame ``df`` (columns named as a CSV header would be)."""
    import pandas as pd

    # lazy: the loader imports this module (and pandas is optional)
    from imulab.io.loader import load_text
    from imulab.io.normalize import finish

    frame = df.reset_index() if any(n is not None for n in df.index.names) else df
    frame = frame.copy()
    frame.columns = [str(c) for c in frame.columns]
    for col in frame.columns:
        if pd.api.types.is_datetime64_any_dtype(frame[col]):
            frame[col] = frame[col].astype("int64")
    try:
        table = pa.Table.from_pandas(frame, preserve_index=False)
    except (pa.ArrowInvalid, pa.ArrowTypeError, TypeError, ValueError) as exc:
        raise InputError(f"DataFrame cannot be read as a log ({exc})") from None
    buf = io.BytesIO()
    pacsv.write_csv(table, buf, pacsv.WriteOptions(quoting_style="none"))
    name = options.filename or "<DataFrame>"
    try:
        log, _ = load_text(buf.getvalue(), name, options.mapping, options.max_rows)
    except InputError as exc:
        exc.args = (frame_terms(str(exc)),)
        raise
    return finish(log, options.mapping)


_AT_LINE = re.compile(r"\bat line (\d+)")


def frame_terms(message: str) -> str:
    """A loader message about the CSV text a DataFrame was written as, in the frame's terms:
    "at line N" (the header is line 1) as the row's position in the frame (from 0), "a header
    but no data" as no rows."""
    message = message.replace(
        "the file has a header (line 1) but no data", "the DataFrame has no rows"
    )

    def row(match: re.Match[str]) -> str:
        line = int(match.group(1))
        return (
            f"at row {line - 2} (position in the DataFrame, from 0)"
            if line >= 2
            else match.group(0)
        )

    return _AT_LINE.sub(row, message)
