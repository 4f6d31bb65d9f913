"""Zip archives: a zipped log, and Sensor Logger's per-sensor files merged on one time base."""

from __future__ import annotations

import gzip
import io
import zipfile

import numpy as np
import pytest
from numpy.testing import assert_allclose
from zipfiles import zip_bytes

from imulab.errors import InputError
from imulab.io.archive import Inflated
from imulab.io.loader import load

EPOCH_NS = 1_700_000_000_123_456_789


def _sensor_file(t_s: np.ndarray, xyz: np.ndarray) -> str:
    """Sensor Logger layout: time (ns since epoch), seconds_elapsed, z, y, x."""
    lines = ["time,seconds_elapsed,z,y,x"]
    for ts, (x, y, z) in zip(t_s, xyz, strict=True):
        x, y, z, ts = float(x), float(y), float(z), float(ts)
        lines.append(f"{EPOCH_NS + round(ts * 1e9)},{ts!r},{z!r},{y!r},{x!r}")
    return "\n".join(lines) + "\n"


def _linear(
    t: np.ndarray, slope: tuple[float, float, float], offset: tuple[float, ...]
) -> np.ndarray:
    return np.outer(t, slope) + np.asarray(offset)


def test_sensor_logger_export_is_merged_on_the_gyroscope_time_base() -> None:
    # Linear signals interpolate exactly, so the merged values have a closed form.
    t_gyr = np.arange(400) / 100.0 + 0.013  # 100 Hz
    t_acc = np.arange(120) / 25.0  # 25 Hz, starts first, ends at 4.76 s
    t_mag = np.arange(30) / 8.0 + 0.2  # 8 Hz, from 0.2 s to 3.825 s
    gyr = _linear(t_gyr, (0.1, -0.2, 0.3), (0.0, 0.01, -0.02))
    acc_slope, acc_off = (0.5, 0.0, -0.5), (0.1, 0.2, 9.81)
    mag_slope, mag_off = (1.0, 2.0, -3.0), (20.0, 0.0, -40.0)
    archive = zip_bytes(
        {
            "rec/Gyroscope.csv": _sensor_file(t_gyr, gyr),
            "rec/TotalAcceleration.csv": _sensor_file(t_acc, _linear(t_acc, acc_slope, acc_off)),
            "rec/Magnetometer.csv": _sensor_file(t_mag, _linear(t_mag, mag_slope, mag_off)),
            "rec/Accelerometer.csv": _sensor_file(t_acc, np.zeros((120, 3))),
            "rec/Orientation.csv": "time,seconds_elapsed,qz,qy,qx,qw\n",
            "rec/Metadata.csv": "version,platform\n3,android\n",
            "__MACOSX/._Gyroscope.csv": b"\x00\x01",
        }
    )
    log = load(archive, filename="rec.zip")
    covered = (t_gyr >= 0.2 - 1e-9) & (t_gyr <= 3.825 + 1e-9)
    t_abs = t_gyr[covered]
    assert log.n == covered.sum()
    assert_allclose(log.t, t_abs - t_abs[0], atol=1e-6)
    assert_allclose(log.gyr, gyr[covered], rtol=1e-15)
    assert_allclose(log.acc, _linear(t_abs, acc_slope, acc_off), rtol=1e-9, atol=1e-6)
    assert_allclose(log.mag, _linear(t_abs, mag_slope, mag_off), rtol=1e-9, atol=1e-6)
    assert log.units["gyr"] == "rad/s" and log.units["t"] == "ns"
    assert log.mapping["acc_x"] == "TotalAcceleration.csv:x"
    assert log.mapping["gyr_z"] == "Gyroscope.csv:z"
    assert_allclose(log.rate, 100.0, rtol=1e-6)
    joined = " ".join(log.warnings)
    assert "interpolated (linear) onto the Gyroscope.csv timestamps" in joined
    assert "Orientation.csv" in joined and "not used as a reference" in joined


def test_ios_style_export_without_total_acceleration_leaves_acc_out() -> None:
    t = np.arange(50) / 50.0
    archive = zip_bytes(
        {
            "Gyroscope.csv": _sensor_file(t, np.ones((50, 3))),
            "Accelerometer.csv": _sensor_file(t, np.zeros((50, 3))),
        }
    )
    log = load(archive)
    assert log.acc is None and log.gyr is not None
    assert any("without gravity" in w for w in log.warnings)


def test_zip_with_one_log_and_refusals() -> None:
    text = "t,acc_x,acc_y,acc_z\n" + "".join(f"{i / 100},{i},0,9.8\n" for i in range(20))
    for member in ({"log.csv": text}, {"dir/log.csv.gz": gzip.compress(text.encode())}):
        log = load(zip_bytes(member), filename="up.zip")
        assert log.n == 20 and log.source.startswith("up.zip/log.csv")
    with pytest.raises(InputError, match=r"up.zip: a zip must hold one log .* found: a.csv, b.csv"):
        load(zip_bytes({"a.csv": text, "b.csv": text}), filename="up.zip")
    with pytest.raises(InputError, match="not a valid zip archive"):
        load(b"PK\x03\x04garbage", filename="bad.zip")
    with pytest.raises(InputError, match="mapping cannot be applied"):
        sl = _sensor_file(np.arange(20) / 10.0, np.ones((20, 3)))
        load(zip_bytes({"Gyroscope.csv": sl}), mapping={"gyr_x": "x"})
    t = np.arange(20) / 10.0
    apart = zip_bytes(
        {
            "Gyroscope.csv": _sensor_file(t, np.ones((20, 3))),
            "Magnetometer.csv": _sensor_file(t + 100.0, np.ones((20, 3))),
        }
    )
    with pytest.raises(InputError, match="the sensor files overlap in 0 samples"):
        load(apart)


def test_zip_bomb_is_refused() -> None:
    text = "t,acc_x,acc_y,acc_z\n" + "0,0,0,0\n" * 200_000
    with pytest.raises(InputError, match="more than") as info:
        load(zip_bytes({"log.csv": text}), max_rows=100)
    assert info.value.status_code == 413


class _Unseekable(io.RawIOBase):
    """A write-only stream without seek: zipfile then writes sizes in data descriptors."""

    def __init__(self) -> None:
        self.buf = io.BytesIO()

    def writable(self) -> bool:
        return True

    def write(self, b: bytes) -> int:  # type: ignore[override]
        return self.buf.write(b)


def _members() -> dict[str, bytes]:
    rng = np.random.default_rng(3)
    return {
        "empty.csv": b"",
        "one.csv": b"x",
        "text.csv": b"".join(b"%d,%.6f,0,9.81\n" % (i, i / 100) for i in range(200_000)),
        "noise.csv": rng.integers(0, 256, 1_500_000, dtype=np.uint8).tobytes(),
    }


def _read_all(read: object) -> bytes:
    out = []
    while block := read(1 << 20):  # type: ignore[operator]
        assert len(block) <= 1 << 20
        out.append(block)
    return b"".join(out)


@pytest.mark.parametrize("layout", ["seekable", "zip64", "data descriptors"])
def test_inflated_member_equals_zipfiles_read(layout: str) -> None:
    members = _members()
    if layout == "data descriptors":
        sink = _Unseekable()
        with zipfile.ZipFile(sink, "w", zipfile.ZIP_DEFLATED) as zf:
            for name, content in members.items():
                with zf.open(name, "w") as fh:
                    fh.write(content)
        data = sink.buf.getvalue()
    else:
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
            for name, content in members.items():
                with zf.open(name, "w", force_zip64=layout == "zip64") as fh:
                    fh.write(content)
        data = buf.getvalue()
    fp = io.BytesIO(data)
    archive = zipfile.ZipFile(fp)
    for info in archive.infolist():
        assert (info.flag_bits & 0x8 != 0) == (layout == "data descriptors")
        ours = _read_all(Inflated(fp, info).read)
        assert ours == archive.read(info) == members[info.filename]


def test_inflated_member_checks_its_crc_and_its_end() -> None:
    text = _members()["text.csv"]
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("log.csv", text)
    fp = io.BytesIO(buf.getvalue())
    info = zipfile.ZipFile(fp).infolist()[0]
    info.CRC ^= 1
    with pytest.raises(zipfile.BadZipFile, match="CRC"):
        _read_all(Inflated(fp, info).read)
    info.CRC ^= 1
    info.compress_size -= 100  # the data stops before the deflate stream ends
    with pytest.raises(EOFError, match="ends inside"):
        _read_all(Inflated(fp, info).read)
    info.header_offset += 1
    with pytest.raises(zipfile.BadZipFile, match="local header"):
        Inflated(fp, info)
