"""The dashboard's fleet view: a batch over stored datasets, or a results file opened.

A fleet job runs :func:`imulab.service.batch.characterize` on each stored dataset's ImuLog (the
same rows as ``imulab batch``, with the dataset id in an extra ``dataset_id`` column), applies the
optional spec, and writes the table as Parquet beside the store's data. A results file written by
``imulab batch`` opens the same way. Either table is answered as JSON rows with the limits in SI
(the unit of the rows), so the page draws the spec lines without converting a unit.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pyarrow as pa
import pyarrow.parquet as pq

from imulab.core.spec import Limit, parse_spec
from imulab.errors import InputError
from imulab.service.batch import SCHEMA, apply_spec, characterize, rows_table
from imulab.service.store import Store

if TYPE_CHECKING:  # pandas (40 MB) is imported where a frame is made, not at start-up
    import pandas as pd

#: Largest number of datasets in one fleet job.
MAX_DATASETS = 500
#: Terms the fleet page plots.
PLOTTED_TERMS = ("white", "bias_instability", "random_walk")


def limits_of(spec: Mapping[str, Any] | None) -> tuple[Limit, ...]:
    """The parsed limits of ``spec`` (None: no limits); InputError names a bad entry."""
    return parse_spec(spec) if spec else ()


def run_fleet(
    store: Store,
    dataset_ids: Sequence[str],
    limits: Sequence[Limit],
    out: Path,
    progress: Callable[[float, str], None],
) -> pd.DataFrame:
    """Characterize each dataset (its stored ImuLog), write the table to ``out`` (Parquet).

    ``progress(fraction, message)`` is called after each dataset (it raises when the job is
    cancelled). Returns the table: :data:`SCHEMA` + ``dataset_id`` (+ pass columns of limits).
    """
    tables = []
    for i, dataset_id in enumerate(dataset_ids):
        rows = _dataset_rows(store, dataset_id)
        table = rows_table(rows)
        tables.append(table.append_column("dataset_id", pa.array([dataset_id] * len(rows))))
        progress((i + 1) / len(dataset_ids), f"{i + 1} of {len(dataset_ids)}: {rows[0]['path']}")
    frame = pa.concat_tables(tables).to_pandas()
    if limits:
        frame = apply_spec(frame, limits)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".partial")
    frame.to_parquet(tmp, index=False)
    tmp.replace(out)
    return frame


def _dataset_rows(store: Store, dataset_id: str) -> list[dict[str, Any]]:
    """The batch rows of one stored dataset; one error row when it is gone (deleted while the
    job ran) or cannot be read, so the rest of the fleet is still characterized."""
    try:
        name = str(store.dataset(dataset_id)["name"])
        log = store.arrays(dataset_id).log
    except (InputError, OSError) as exc:
        return [{"path": dataset_id, "hash": None, "status": "error", "error": str(exc)}]
    return characterize(log, name=name)


def read_results(path: Path) -> pd.DataFrame:
    """A results table (``imulab batch -o`` or a fleet job); InputError when it is not one."""
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowInvalid) as exc:
        raise InputError(f"not a Parquet results file: {exc}") from None
    missing = [c for c in SCHEMA.names if c not in table.column_names]
    if missing:
        raise InputError(f"not an imulab batch results file: no column {', '.join(missing[:5])}")
    return table.to_pandas()


def _clean(value: Any) -> Any:
    """A cell as JSON: NaN and pandas' missing values -> None, numpy scalars -> Python."""
    pandas = sys.modules.get("pandas")  # imported by whoever made the frame
    if value is None or (pandas is not None and value is pandas.NA):
        return None
    if hasattr(value, "item"):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def frame_json(frame: pd.DataFrame, limits: Sequence[Limit] = ()) -> dict[str, Any]:
    """The table as the page reads it.

    Returns
    -------
    {"rows": [{column: value}], "limits": [{"sensor", "term", "value", "unit", "max_si",
    "si_unit"}], "terms": PLOTTED_TERMS, "units": number of distinct logs, "failed": logs with an
    error row}.
    """
    if limits:
        frame = apply_spec(frame.drop(columns=[c for c in frame if c.startswith("pass")]), limits)
    rows = [{k: _clean(v) for k, v in rec.items()} for rec in frame.to_dict(orient="records")]
    return {
        "rows": rows,
        "limits": [
            {
                "sensor": lim.sensor,
                "term": lim.term,
                "value": lim.value,
                "unit": lim.unit,
                "max_si": lim.max_si,
                "si_unit": lim.si_unit,
            }
            for lim in limits
        ],
        "terms": list(PLOTTED_TERMS),
        "units": int(frame["path"].nunique()) if len(frame) else 0,
        "failed": int(frame.loc[frame["status"] != "ok", "path"].nunique()) if len(frame) else 0,
    }
