"""Property tests of the Python API (hypothesis, bounded): random shapes, NaN positions and
extreme rates give either a valid result (the promised shapes, finite where promised) or an
InputError, never another exception or a crash of the C core.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from imulab.core.allan import allan_deviation
from imulab.core.attitude import estimate_attitude
from imulab.core.kalman import kalman_filter, rts_smooth
from imulab.core.log import ImuLog
from imulab.core.noise import fit_noise
from imulab.errors import InputError
from imulab.io.loader import load

SETTINGS = settings(
    max_examples=50,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

RATES = st.one_of(
    st.sampled_from([0.0, -1.0, math.nan, math.inf, -math.inf, 5e-324, 1e-300, 2.7e-241]),
    st.sampled_from([1e-6, 1e-3, 0.5, 1.0, 100.0, 400.0, 1e5, 1e12, 1e300]),
    st.floats(min_value=1e-3, max_value=1e4),
)
SCALES = st.sampled_from([0.0, 1e-200, 1e-6, 1.0, 1e3, 1e100])


@st.composite
def arrays(draw: st.DrawFn, max_n: int = 400, one_d: bool = True) -> np.ndarray:
    """(n,) or (n, k) float64 samples: noise times a scale, a few NaN / inf at random places."""
    n = draw(st.integers(0, max_n))
    k = draw(st.sampled_from([None, 1, 2, 3] if one_d else [1, 2, 3]))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    shape = (n,) if k is None else (n, k)
    x = draw(SCALES) * rng.standard_normal(shape) + draw(st.sampled_from([0.0, 1.0, -9.81]))
    if n and draw(st.booleans()):
        for _ in range(draw(st.integers(1, 3))):
            idx = tuple(int(rng.integers(0, s)) for s in shape)
            x[idx] = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
    return x


def _finite(a: object) -> bool:
    return a is None or bool(np.all(np.isfinite(np.asarray(a, dtype=float))))


@SETTINGS
@given(x=arrays(), fs=RATES, taus=st.sampled_from(["octave", "decade", "dense"]))
def test_allan_and_fit(x: np.ndarray, fs: float, taus: str) -> None:
    try:
        res = allan_deviation(x, fs, taus)
    except InputError:
        return
    n_tau = res.tau.shape[0]
    assert n_tau >= 1
    assert res.adev.shape == ((n_tau,) if x.ndim == 1 else (n_tau, x.shape[1]))
    assert res.lo.shape == res.adev.shape and res.hi.shape == res.adev.shape
    assert np.all(np.isfinite(res.tau)) and np.all(res.tau > 0)
    assert np.all(np.diff(res.tau) > 0)
    assert np.all(np.isfinite(res.adev)) and np.all(res.adev >= 0), res.adev
    assert np.all(res.lo <= res.adev + 1e-300) and np.all(res.adev <= res.hi)
    try:
        noise = fit_noise(res)
    except InputError:
        return
    for name in ("quantization", "white", "bias_instability", "random_walk", "rate_ramp"):
        value = getattr(noise, name)
        if value is not None:
            arr = np.asarray(value, dtype=float)
            assert np.all(np.isnan(arr) | (np.isfinite(arr) & (arr >= 0))), (name, value)


@SETTINGS
@given(
    x=arrays(max_n=300, one_d=False),
    fs=RATES,
    q=st.sampled_from([0.0, 1e-300, 1e-12, 1e-4, 1.0, 1e12, -1.0, math.nan, math.inf]),
    r=st.sampled_from([0.0, 1e-300, 1e-6, 1e-2, 1.0, 1e12, -1.0, math.nan, math.inf]),
    smooth=st.booleans(),
)
def test_kalman(x: np.ndarray, fs: float, q: float, r: float, smooth: bool) -> None:
    fn = rts_smooth if smooth else kalman_filter
    try:
        res = fn(x, fs, q, r)
    except InputError:
        return
    assert res.x.shape == x.shape and res.p.shape == x.shape
    assert np.all(np.isfinite(res.x)), "non-finite estimate from finite input"
    assert np.all(np.isfinite(res.p)) and np.all(res.p >= 0)


@st.composite
def logs(draw: st.DrawFn) -> ImuLog:
    n = draw(st.integers(0, 300))
    fs = draw(RATES)
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    with np.errstate(all="ignore"):
        t = np.arange(n, dtype=float) / fs if fs not in (0.0,) else np.zeros(n)
    acc = draw(SCALES) * rng.standard_normal((n, 3)) + np.array([0.0, 0.0, 9.81])
    gyr = draw(st.sampled_from([0.0, 1e-3, 1.0, 1e3, 1e200])) * rng.standard_normal((n, 3))
    mag = None
    if draw(st.booleans()):
        mag = draw(st.sampled_from([0.0, 1.0, 40.0, 1e300])) * rng.standard_normal((n, 3))
    if n and draw(st.booleans()):
        arr = [acc, gyr] + ([mag] if mag is not None else [])
        target = arr[int(rng.integers(0, len(arr)))]
        target[int(rng.integers(0, n)), int(rng.integers(0, 3))] = draw(
            st.sampled_from([math.nan, math.inf])
        )
    return ImuLog(t=t, acc=acc, gyr=gyr, mag=mag, q_ref=None, rate=fs)


@SETTINGS
@given(log=logs(), estimator=st.sampled_from(["thesis-ekf", "imulab"]))
def test_estimate_attitude(log: ImuLog, estimator: str) -> None:
    try:
        res = estimate_attitude(log, estimator=estimator)
    except InputError:
        return
    assert res.q.shape == (log.n, 4)
    assert np.all(np.isfinite(res.q)), "non-finite quaternion"
    np.testing.assert_allclose(np.linalg.norm(res.q, axis=1), 1.0, rtol=0, atol=1e-9)
    assert res.euler_deg.shape == (log.n, 3)


NAMES = [
    "t",
    "time",
    "timestamp",
    "acc_x",
    "acc_y",
    "acc_z",
    "gyr_x",
    "gyr_y",
    "gyr_z",
    "mag_x",
    "mag_y",
    "mag_z",
    "qw",
    "qx",
    "qy",
    "qz",
    "ax",
    "gx",
    "foo",
    "",
]
CELLS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**20), 10**20).map(str),
    st.sampled_from(["", "nan", "NaN", "inf", "-", "abc", "1,5", "1e309", "0x10", " 3 ", '"2"']),
)


@st.composite
def csv_texts(draw: st.DrawFn) -> bytes:
    sep = draw(st.sampled_from([",", ";", "\t", " ", "|"]))
    cols = draw(st.lists(st.sampled_from(NAMES), min_size=1, max_size=10))
    n = draw(st.integers(0, 40))
    increasing = draw(st.booleans())
    lines = [sep.join(cols)] if draw(st.booleans()) or not cols else []
    for i in range(n):
        width = len(cols) if draw(st.integers(0, 9)) else draw(st.integers(0, 12))
        cells = [draw(CELLS) for _ in range(width)]
        if increasing and cells:
            cells[0] = repr(i / 100.0)
        lines.append(sep.join(cells))
    text = "\n".join(lines) + ("\n" if draw(st.booleans()) else "")
    return text.encode(draw(st.sampled_from(["utf-8", "latin-1"])), errors="replace")


@SETTINGS
@given(data=csv_texts())
def test_loader_on_generated_csv(data: bytes) -> None:
    try:
        log = load(data, filename="gen.csv")
    except InputError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    n = log.n
    assert n >= 1 and log.t.shape == (n,)
    assert np.all(np.isfinite(log.t)) and np.all(np.diff(log.t) > 0)
    assert math.isfinite(log.rate) and log.rate > 0
    for name in log.sensors():
        arr = log.sensor(name)
        assert arr is not None and arr.shape == (n, 3) and arr.dtype == np.float64
        assert np.all(np.isfinite(arr)), name
    if log.q_ref is not None:
        assert log.q_ref.shape == (n, 4)


def test_the_properties_can_fail() -> None:
    """The checks above reject what they must: a non-unit quaternion, a NaN estimate."""
    with pytest.raises(AssertionError):
        np.testing.assert_allclose(np.linalg.norm([[2.0, 0, 0, 0]], axis=1), 1.0, atol=1e-9)
    assert not _finite([1.0, math.nan])
