"""Reading a ROS bag's IMU topic to arrays: ours (topic filter + batched decoding) against a
plain per-message ``rosbags`` deserialization loop, on the same bag in the same run.

The bag (ROS 1, written once into a temporary folder) holds ``n`` ``sensor_msgs/msg/Imu`` at
200 Hz and, beside them, a ``sensor_msgs/msg/Image`` topic at 10 Hz (64 x 48 mono8), as a camera
bag would. Each reader runs in a fresh child process, so its peak memory (VmHWM minus the RSS
after the imports) is its own.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_typestore

from imulab.bench import BenchRow, status_kib

FULL_MESSAGES = 1_000_000
QUICK_MESSAGES = 50_000
RATE = 200.0
IMAGE_EVERY = 20
IMU_TOPIC = "/imu/data"


def write_bench_bag(path: Path, n: int) -> None:
    """A ROS 1 bag of ``n`` Imu messages (stamps k / RATE, values from k) and images beside.

    One message is serialized by rosbags, then its stamp and values are patched per message (the
    layout is fixed), so writing a million messages takes seconds.
    """
    store = get_typestore(Stores.ROS1_NOETIC)
    types = store.types
    vec = types["geometry_msgs/msg/Vector3"]
    header = types["std_msgs/msg/Header"](
        seq=0, stamp=types["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="imu"
    )
    imu = types["sensor_msgs/msg/Imu"](
        header=header,
        orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=np.zeros(9),
        angular_velocity=vec(0.0, 0.0, 0.0),
        angular_velocity_covariance=np.zeros(9),
        linear_acceleration=vec(0.0, 0.0, 9.81),
        linear_acceleration_covariance=np.zeros(9),
    )
    template = bytes(store.serialize_ros1(imu, "sensor_msgs/msg/Imu"))
    image = types["sensor_msgs/msg/Image"](
        header=header, height=48, width=64, encoding="mono8", is_bigendian=0, step=64,
        data=np.zeros(64 * 48, dtype=np.uint8),
    )  # fmt: skip
    image_raw = bytes(store.serialize_ros1(image, "sensor_msgs/msg/Image"))
    rng = np.random.default_rng(0)
    with Writer(path) as writer:
        c_imu = writer.add_connection(IMU_TOPIC, "sensor_msgs/msg/Imu", typestore=store)
        c_img = writer.add_connection("/camera/image", "sensor_msgs/msg/Image", typestore=store)
        for start in range(0, n, 100_000):
            k = np.arange(start, min(n, start + 100_000))
            raws = _imu_batch(template, k, rng)
            for j, raw in zip(k.tolist(), raws, strict=True):
                ns = 1_000_000_000 + round(j * 1e9 / RATE)
                writer.write(c_imu, ns + 100_000, raw)
                if j % IMAGE_EVERY == 0:
                    writer.write(c_img, ns + 200_000, image_raw)


def _imu_batch(template: bytes, k: np.ndarray, rng: np.random.Generator) -> list[bytes]:
    size = len(template)
    buf = np.tile(np.frombuffer(template, dtype=np.uint8), (k.size, 1))
    ns = 1_000_000_000 + np.round(k * 1e9 / RATE).astype(np.int64)
    buf[:, 4:8] = (ns // 1_000_000_000).astype("<u4").view(np.uint8).reshape(-1, 4)
    buf[:, 8:12] = (ns % 1_000_000_000).astype("<u4").view(np.uint8).reshape(-1, 4)
    doubles_at = size - 37 * 8
    values = np.ascontiguousarray(buf[:, doubles_at:]).view("<f8")
    values[:, 13:16] = rng.normal(0.0, 0.01, (k.size, 3))  # angular_velocity
    values[:, 25:28] = rng.normal(0.0, 0.05, (k.size, 3)) + [0.0, 0.0, 9.81]
    buf[:, doubles_at:] = values.view(np.uint8)
    return [row.tobytes() for row in buf]


def read_ours(path: Path) -> int:
    """imulab's reader: the IMU topic to arrays; returns the number of samples."""
    # lazy: `imulab bench` imports every area; each loads its modules only when it runs
    from imulab.io.formats.rosbag import read_streams

    return read_streams(path).log.n


def read_plain(path: Path) -> int:
    """The anchor: rosbags' AnyReader, deserializing every IMU message into Python lists."""
    from rosbags.highlevel import AnyReader

    t, gyr, acc = [], [], []
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS1_NOETIC)) as reader:
        conns = [c for c in reader.connections if c.topic == IMU_TOPIC]
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = msg.header.stamp  # type: ignore[attr-defined]
            t.append(stamp.sec * 1_000_000_000 + stamp.nanosec)
            w, a = msg.angular_velocity, msg.linear_acceleration  # type: ignore[attr-defined]
            gyr.append((w.x, w.y, w.z))
            acc.append((a.x, a.y, a.z))
    arrays = np.asarray(t), np.asarray(gyr), np.asarray(acc)
    return int(arrays[1].shape[0])


def child(which: str, path: str) -> None:
    """Run one reader in this (fresh) process and print {"s", "n", "peak_mb"} as JSON."""
    import rosbags.highlevel  # noqa: F401  (imports before the baseline)

    # lazy: `imulab bench` imports every area; each loads its modules only when it runs
    import imulab.io.formats.rosbag  # noqa: F401

    base = status_kib("VmRSS")
    t0 = time.perf_counter()
    n = (read_ours if which == "ours" else read_plain)(Path(path))
    seconds = time.perf_counter() - t0
    peak = (status_kib("VmHWM") - base) / 1024.0
    print(json.dumps({"s": seconds, "n": n, "peak_mb": peak}))


def _run_child(which: str, path: Path) -> dict[str, float]:
    code = f"from imulab.bench.bags import child; child({which!r}, {str(path)!r})"
    out = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True
    ).stdout
    return json.loads(out.strip().splitlines()[-1])


def run(quick: bool) -> list[BenchRow]:
    """Rows: read time (messages per second) and peak memory, ours vs the deserialization loop."""
    n = QUICK_MESSAGES if quick else FULL_MESSAGES
    with tempfile.TemporaryDirectory(prefix="imulab-bench-bag-") as tmp:
        path = Path(tmp) / "bench.bag"
        write_bench_bag(path, n)
        size_mb = path.stat().st_size / 1e6
        ours = _run_child("ours", path)
        plain = _run_child("plain", path)
    if ours["n"] != n or plain["n"] != n:
        raise RuntimeError(f"bag benchmark read {ours['n']} / {plain['n']} of {n} messages")
    arrays_mb = n * (3 * 8 + 6 * 8 + 5 * 8) / 1e6  # stamps, gyr, acc, q, q covariance[0]
    label = f"{n:,} IMU msgs + images, ROS 1 bag ({size_mb:.0f} MB)"
    ratio = plain["s"] / ours["s"]
    # Opening the bag (rosbags parses its whole index in Python) costs both readers the same
    # fixed time, which weighs more on the quick bag.
    goal = 2.0 if quick else 3.0
    return [
        BenchRow(
            name=f"read {label}",
            ours_s=ours["s"],
            anchor=f"rosbags per-message deserialize loop ({n / plain['s'] / 1e3:.0f} k msg/s)",
            anchor_s=plain["s"],
            ratio=ratio,
            target=f">= {goal:g}x",
            ok=ratio >= goal,
            note=f"ours {n / ours['s'] / 1e3:.0f} k msg/s",
        ),
        BenchRow(
            name=f"peak memory reading {n:,} IMU msgs",
            ours_s=ours["peak_mb"],
            anchor="rosbags per-message deserialize loop",
            anchor_s=plain["peak_mb"],
            ratio=plain["peak_mb"] / ours["peak_mb"] if ours["peak_mb"] > 0 else float("nan"),
            target="<= 3x arrays",
            ok=ours["peak_mb"] <= 3.0 * arrays_mb + 64.0,
            note=f"the output arrays are {arrays_mb:.0f} MB",
            unit="MB",
        ),
    ]
