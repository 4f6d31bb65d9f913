"""The one JSON sanitizer: numpy values, dataclasses and tuples to plain JSON, NaN/inf as null.

``json.dumps`` writes NaN and Infinity, which are not JSON (browsers reject them); every layer
that answers JSON (the API, ``--json`` output, stored run summaries) passes its values here.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np


def finite_or_none(value: Any) -> float | None:
    """``value`` as a float, or None when it is None, NaN or infinite."""
    if value is None:
        return None
    v = float(value)
    return v if math.isfinite(v) else None


def jsonable(obj: Any) -> Any:
    """``obj`` with dataclasses as dicts, tuples and arrays as lists, numpy scalars as Python
    numbers and non-finite floats as None; anything else unknown becomes its ``repr``."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return finite_or_none(obj)
    if obj is None or isinstance(obj, str):
        return obj
    return repr(obj)


def float_list(values: Any) -> list[float | None]:
    """Any array-like as a flat list of floats with None where not finite."""
    return [finite_or_none(v) for v in np.asarray(values, dtype=np.float64).ravel()]
