"""Fixtures of the service tests that read datasets back by row groups (helpers in
storedata.py)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pyarrow.parquet as pq
import pytest

from imulab.service import store as store_module
from imulab.service.store import Store


@pytest.fixture()
def no_decoding(monkeypatch: pytest.MonkeyPatch) -> None:
    """Any decoding of a whole dataset (``Store.arrays``, ``ParquetColumns``) fails the test."""

    def refuse(*args: Any, **kwargs: Any) -> None:
        raise AssertionError("the whole dataset was decoded")

    monkeypatch.setattr(Store, "arrays", refuse)
    monkeypatch.setattr(store_module.ParquetColumns, "__init__", refuse)


@pytest.fixture()
def reads(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[tuple[int, tuple[str, ...]]]]:
    """Every Parquet row-group read from now on: (groups read at once, columns)."""
    seen: list[tuple[int, tuple[str, ...]]] = []
    many, one = pq.ParquetFile.read_row_groups, pq.ParquetFile.read_row_group

    def read_row_groups(self: Any, groups: Any, columns: Any = None, **kw: Any) -> Any:
        seen.append((len(groups), tuple(columns or ())))
        return many(self, groups, columns=columns, **kw)

    def read_row_group(self: Any, group: Any, columns: Any = None, **kw: Any) -> Any:
        seen.append((1, tuple(columns or ())))
        return one(self, group, columns=columns, **kw)

    monkeypatch.setattr(pq.ParquetFile, "read_row_groups", read_row_groups)
    monkeypatch.setattr(pq.ParquetFile, "read_row_group", read_row_group)
    yield seen
