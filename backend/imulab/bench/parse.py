"""A log's CSV text parsed by the loader's compiled parse (imulab.io.numeric_csv over
csrc/src/csvnum.c) against pyarrow's CSV reader, the loader's parse for any other text: the
rows of a simulated log (15 columns as ``imulab simulate`` writes them, the shortest round trip
of every double) as a long file's later chunk reaches ``textread.parse_chunk``, the same columns
and options, one thread each, timed alternately."""

from __future__ import annotations

import io
import statistics
import time
from dataclasses import replace

import numpy as np

from imulab.bench import BenchRow


def _text(rows: int) -> bytes:
    """The CSV text of a simulated static log of ``rows`` rows at 100 Hz."""
    from imulab.io.export import write_csv
    from imulab.sim import simulate

    buf = io.BytesIO()
    write_csv(buf, simulate(duration=rows / 100.0, rate=100.0, profile="static").log)
    return buf.getvalue()


def run(quick: bool) -> list[BenchRow]:
    """One row: a chunk of 20,000 (quick) or 200,000 rows, the median of alternated parses."""
    from imulab.io import numeric_csv
    from imulab.io.channels import choose_columns
    from imulab.io.formats.text import column_groups
    from imulab.io.textread import locate, parse_chunk

    rows = 20_000 if quick else 200_000
    whole = locate(_text(rows), "bench.csv")
    channels, _ = choose_columns(whole, None, [])
    # the rows as a later chunk of a long file comes to the parse (text.py's _next_text)
    data = whole.data[whole.data_offset :]
    text = replace(whole, data=data, header_line=0, data_offset=0, line_offset=1)
    breaks = data.count(b"\n")
    groups = column_groups(whole, channels)  # the triads and the quaternion, as the loader's
    times: dict[bool, list[float]] = {True: [], False: []}
    out = {}
    enabled = numeric_csv.ENABLED
    try:
        for _ in range(3 if quick else 7):
            for compiled in (True, False):
                numeric_csv.ENABLED = compiled
                t0 = time.perf_counter()
                out[compiled] = parse_chunk(
                    text, channels, None, [], chunked=True, groups=groups, breaks=breaks
                )
                times[compiled].append(time.perf_counter() - t0)
    finally:
        numeric_csv.ENABLED = enabled
    ours, anchor = statistics.median(times[True]), statistics.median(times[False])
    fast, slow = out[True], out[False]
    same = fast.num_rows == slow.num_rows == rows and all(
        np.array_equal(
            fast.groups[g].view(np.int64),
            np.column_stack([slow.table.column(c).to_numpy() for c in g]).view(np.int64),
        )
        for g in groups
    )
    mb = len(data) / 1e6
    return [
        BenchRow(
            name=f"CSV parse, {rows:,} rows x 15 columns (a simulated log)",
            ours_s=ours,
            anchor="pyarrow read_csv, one thread",
            anchor_s=anchor,
            ratio=anchor / ours,
            target="-",
            ok=same,
            note=(
                f"{mb / ours:.0f} vs {mb / anchor:.0f} MB/s of text; every value "
                f"{'bit for bit pyarrow' if same else 'NOT EQUAL to pyarrow'}'s; informational"
            ),
            quick_ok=same and anchor / ours > 1.0,
        )
    ]
