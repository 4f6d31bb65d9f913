"""The fleet job's service: rows of stored datasets equal the batch rows of the same log."""

from __future__ import annotations

from pathlib import Path

import pyarrow.parquet as pq

from imulab.core.spec import parse_spec
from imulab.service.batch import characterize
from imulab.service.fleet import frame_json, read_results, run_fleet
from imulab.service.store import Store
from imulab.sim import simulate

SPEC = {"gyr": {"white": {"max": 0.006, "unit": "deg/s/sqrt(Hz)"}}}


def test_run_fleet_rows_and_a_missing_dataset(tmp_path: Path) -> None:
    store = Store(tmp_path / "data")
    try:
        log = simulate(duration=60.0, rate=100.0, profile="static", sensor="phone", seed=5).log
        meta = store.add_dataset(log, "phone.csv")
        steps: list[float] = []
        out = tmp_path / "fleet.parquet"
        frame = run_fleet(
            store,
            [meta["id"], "0123456789abcdef"],
            parse_spec(SPEC),
            out,
            lambda f, m: steps.append(f),
        )
        assert steps == [0.5, 1.0]
        ok = frame[frame["status"] == "ok"]
        expect = {(r["sensor"], r["axis"]): r for r in characterize(store.arrays(meta["id"]).log)}
        for _, row in ok.iterrows():
            assert row["white"] == expect[(row["sensor"], row["axis"])]["white"]
            assert row["dataset_id"] == meta["id"] and row["path"] == "phone.csv"
        # the phone's gyro (0.007 deg/s/sqrt(Hz)) is above 0.006
        assert list(ok.loc[ok["sensor"] == "gyr", "pass_gyr_white"]) == [False] * 3
        gone = frame[frame["status"] == "error"]
        assert list(gone["path"]) == ["0123456789abcdef"] and "no dataset" in gone["error"].iloc[0]
        assert pq.read_table(out).num_rows == len(frame)
        answer = frame_json(read_results(out), parse_spec(SPEC))
        assert answer["units"] == 2 and answer["failed"] == 1
        assert answer["limits"][0]["max_si"] == parse_spec(SPEC)[0].max_si
    finally:
        store.close()
