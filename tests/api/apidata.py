"""Helpers of the HTTP API tests: generated logs with a known truth, an app on a data dir."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from fastapi.testclient import TestClient

from imulab.app import create_app
from imulab.service.settings import Settings


def imu_csv(
    n: int = 4000, fs: float = 100.0, seed: int = 0, mag: bool = True, reference: bool = True
) -> bytes:
    """A log with a known truth: a sensor yawing slowly (0.3 rad amplitude) at rest otherwise.

    acc = gravity (+9.81 m/s^2 up) + white noise; gyr_z = the yaw rate + white noise + a small
    bias; mag = the ENU field (0, 20, -40) uT seen in the sensor frame; q_ref = the true yaw
    quaternion (wxyz, sensor -> ENU).
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    w = 2 * np.pi * 0.2
    yaw = 0.3 * np.sin(w * t)
    rate = 0.3 * w * np.cos(w * t)
    acc = np.column_stack([np.zeros(n), np.zeros(n), np.full(n, 9.81)])
    acc = acc + 0.02 * rng.standard_normal((n, 3))
    gyr = 0.002 * rng.standard_normal((n, 3)) + np.array([0.001, -0.002, 0.0005])
    gyr[:, 2] += rate
    cols = [t, acc, gyr]
    header = ["t", "acc_x", "acc_y", "acc_z", "gyr_x", "gyr_y", "gyr_z"]
    if mag:
        c, s = np.cos(yaw), np.sin(yaw)
        m_enu = np.array([0.0, 20.0, -40.0])
        m = np.column_stack(
            [c * m_enu[0] + s * m_enu[1], -s * m_enu[0] + c * m_enu[1], np.full(n, m_enu[2])]
        )
        cols.append(m + 0.3 * rng.standard_normal((n, 3)))
        header += ["mag_x", "mag_y", "mag_z"]
    if reference:
        q = np.column_stack([np.cos(yaw / 2), np.zeros(n), np.zeros(n), np.sin(yaw / 2)])
        cols.append(q)
        header += ["qw", "qx", "qy", "qz"]
    table = np.column_stack(cols)
    buf = io.StringIO()
    buf.write(",".join(header) + "\n")
    np.savetxt(buf, table, delimiter=",", fmt="%.9g")
    return buf.getvalue().encode()


def make_client(data_dir: Path, **kw: object) -> TestClient:
    settings = Settings(data_dir=data_dir, demo=bool(kw.pop("demo", False)), **kw)  # type: ignore[arg-type]
    return TestClient(
        create_app(settings), raise_server_exceptions=False, base_url="http://127.0.0.1"
    )


def upload(client: TestClient, data: bytes, filename: str = "log.csv", **params: str) -> dict:
    r = client.post("/api/v1/datasets", files={"file": (filename, data, "text/csv")}, params=params)
    assert r.status_code == 201, r.text
    return r.json()


def random_walk_csv(n: int = 40000, fs: float = 100.0, seed: int = 1) -> bytes:
    """A static log whose white noise (N) and bias random walk (K) are known.

    acc: N = 0.002 m/s^2/sqrt(Hz) (sigma 0.02 per sample), K = 1e-3 m/s^3/sqrt(Hz);
    gyr: N = 2e-4 rad/s/sqrt(Hz), K = 1e-4 rad/s^2/sqrt(Hz). Gravity on +z.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    walk = np.cumsum(rng.standard_normal((n, 6)) / np.sqrt(fs), axis=0)
    acc = 0.02 * rng.standard_normal((n, 3)) + 1e-3 * walk[:, :3] + np.array([0.0, 0.0, 9.81])
    gyr = 0.002 * rng.standard_normal((n, 3)) + 1e-4 * walk[:, 3:]
    buf = io.StringIO()
    buf.write("t,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n")
    np.savetxt(buf, np.column_stack([t, acc, gyr]), delimiter=",", fmt="%.10g")
    return buf.getvalue().encode()
