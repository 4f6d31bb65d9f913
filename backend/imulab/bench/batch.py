"""Fleet batch: ``imulab batch`` on a local Dask cluster against a plain sequential loop.

Both characterize the same generated static logs (100 Hz, mpu6050 preset) with the same function
(:func:`imulab.service.batch.characterize`), so the ratio is the cluster's speed-up including its
scheduling (the cluster is started, and its workers import imulab, before the clock); the rows
must be equal. Full: 200 one-hour logs (the cluster also writes them, one task per log); quick:
6 five-minute logs.
"""

from __future__ import annotations

import importlib
import resource
import tempfile
import time
from pathlib import Path

import pandas as pd

from imulab.bench import BenchRow
from imulab.cpus import usable_cpus


def _write_log(path: str, seconds: float, seed: int) -> str:
    # lazy: `imulab bench` imports every area; each loads its modules only when it runs
    from imulab.io.export import write_csv
    from imulab.sim import simulate

    write_csv(path, simulate(seconds, 100.0, "static", "mpu6050", seed=seed).log)
    return path


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run(quick: bool) -> list[BenchRow]:
    """Rows: sequential vs local cluster wall time, logs per second, peak RSS per worker."""
    from dask.distributed import Client, LocalCluster  # heavy: only for this benchmark

    # lazy: `imulab bench` imports every area; each loads its modules only when it runs
    from imulab.service.batch import characterize, rows_table, run_batch

    count, seconds = (6, 300.0) if quick else (200, 3600.0)
    workers = usable_cpus()
    with tempfile.TemporaryDirectory(prefix="imulab-bench-fleet-") as tmp:
        paths = [str(Path(tmp) / f"unit{i:03d}.csv") for i in range(count)]
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, dashboard_address=":0")
        with cluster, Client(cluster) as client:
            client.gather(client.map(_write_log, paths, [seconds] * count, range(count)))
            client.restart()  # fresh workers: their peak RSS is the batch's
            client.run(importlib.import_module, "imulab.service.batch")  # as warm as this one
            t0 = time.perf_counter()
            sequential = [row for p in paths for row in characterize(p)]
            t_seq = time.perf_counter() - t0
            t0 = time.perf_counter()
            frame = run_batch(paths, client=client)
            t_par = time.perf_counter() - t0
            peaks = client.run(_peak_rss_mb)
        worker_rss = "/".join(f"{v:.0f}" for v in peaks.values()) + " MB"
    same = _same_rows(rows_table(sequential).to_pandas(), frame)
    speedup = t_seq / t_par
    name = f"batch {count} logs x {seconds / 60:.0f} min at 100 Hz, {workers} workers"
    target = "rows equal" if quick else f">= {0.75 * workers:.1f}x"
    ok = same if quick else same and speedup >= 0.75 * workers
    return [
        BenchRow(
            name=name,
            ours_s=t_par,
            anchor="sequential loop",
            anchor_s=t_seq,
            ratio=speedup,
            target=target,
            ok=ok,
            note=f"{count / t_par:.2f} logs/s; rows {'equal' if same else 'DIFFER'}; "
            f"peak RSS per worker {worker_rss}",
        )
    ]


def _same_rows(a: pd.DataFrame, b: pd.DataFrame) -> bool:
    key = ["path", "sensor", "axis"]
    a = a.sort_values(key).reset_index(drop=True)
    b = b[a.columns].sort_values(key).reset_index(drop=True)
    return a.equals(b)
