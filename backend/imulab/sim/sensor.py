"""Sensor error model of one triad (accelerometer, gyroscope or magnetometer), datasheet style.

A triad measures its true input x_k (n, 3) as

    y_k = sat(quant(C x_k + b_0 + b_bi(t_k) + b_rw(t_k) + w_k)),    C = (I + M) diag(1 + s)

- w_k: white noise, discrete standard deviation N sqrt(fs) per axis (angle / velocity random walk;
  N is the IEEE density: the Allan deviation is N / sqrt(tau)).
- b_bi: bias instability, a sum of first-order Gauss-Markov processes (below) whose Allan
  deviation is flat at sqrt(2 ln 2 / pi) B = 0.6643 B from one sample up to tau_max.
- b_rw: rate random walk, a random walk with per-step standard deviation K / sqrt(fs) (the Allan
  deviation is K sqrt(tau / 3)), starting at zero.
- b_0: constant (turn-on) bias, s: scale factor errors, M: small-angle misalignment
  (cross-axis coupling, zero diagonal), drawn once per device (per seed) from the 1-sigma values.
- quant: rounding to the output step (the LSB); sat: clipping at the full-scale range.

Rounding the rate samples to a step q adds (nearly) white noise of variance q^2 / 12 per sample
when the noise is larger than about half an LSB: it shows on the Allan plot as white noise, so a fit
sees N_eff = sqrt(N^2 + q^2 / (12 fs)) (``TriadErrors.white_effective``), not a -1 slope.

Bias instability as a sum of Gauss-Markov processes
---------------------------------------------------
A first-order Gauss-Markov process of variance sigma^2 and correlation time T has the Allan
variance (continuous time; IEEE Std 952-1997 annex C, e.g. El-Sheimy et al. 2008, IEEE TIM 57(1))

    AVAR_GM(tau) = sigma^2 h(tau / T),  h(x) = (2 x - 3 + 4 e^-x - e^-2x) / x^2

(rate random walk K^2 = 2 sigma^2 / T for tau << T, white noise N^2 = 2 sigma^2 T for tau >> T).
Take processes with equal variances sigma^2 and log-spaced times T_i = T_0 r^i. With
u = ln(tau / T) the sum is a Riemann sum with step ln r:

    sum_i sigma^2 h(tau / T_i)  ~  (sigma^2 / ln r) * integral_0^inf h(x) dx / x.

That integral is 2 ln 2: h(x) / x is (4 g(x) - g(2x)) / x^3 with g(x) = e^-x - 1 + x - x^2 / 2,
and integral x^(s-1) g(a x) dx = a^-s Gamma(s) for -3 < s < -2; as s -> -2 the pole of Gamma
(residue 1/2) meets the zero of 4 - 2^-s (slope 4 ln 2): 1/2 * 4 ln 2 = 2 ln 2. Setting the flat
value equal to the IEEE bias-instability level (2 ln 2 / pi) B^2 gives

    sigma_i^2 = B^2 ln(r) / pi   for every process

(one process per decade: 0.733 B^2; flat within +-1 % away from the ends of the ladder).

A log sampled at fs is not the continuous process: at tau of a few samples the sampled AVAR of
a process with T near 1 / fs differs from h (at one sample it is exactly sigma^2 (1 - a),
a = exp(-1 / (fs T))), and an Allan fit of white noise reads the shortest taus. So the simulator
keeps the ladder (half a decade apart, from 1 / (10 fs) to 10 tau_max) but takes the weights from a
non-negative least-squares fit of the exact sampled AVAR of each AR(1) process,

    AVAR_m = sigma^2 / m^2 [m (1 + a) / (1 - a) - a (1 - a^m) (3 - a^m) / (1 - a)^2]

(tau = m / fs; from the block-sum covariances of the autocovariance sigma^2 a^|k|), to the flat
target (2 ln 2 / pi) B^2 on 300 log-spaced m from 1 to tau_max fs. The equal-weight rule above is
what the fit reproduces in the middle of the ladder; the fit only corrects its two ends. The sum
is then flat within about 1 % in ADEV from one sample to tau_max (``bias_instability_avar``
evaluates it exactly; a test checks it against a simulation). Each process is simulated exactly,
x_{k+1} = a x_k + sqrt(1 - a^2) sigma e_k from its stationary distribution, at every sample or,
for the slow ones, on a coarser grid (``bias_instability_process``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.optimize import nnls

from imulab.errors import InputError

#: sqrt(2 ln 2 / pi): the flat Allan deviation of bias instability B is this times B.
BIAS_INSTABILITY_FACTOR = float(np.sqrt(2.0 * np.log(2.0) / np.pi))
#: 2 ln 2 / pi: the flat Allan variance of bias instability B is this times B^2.
BIAS_INSTABILITY_AVAR = 2.0 * np.log(2.0) / np.pi


@dataclass(frozen=True)
class TriadErrors:
    """Error parameters of one sensor triad, the same on each axis, in SI units.

    ``u`` is the measured unit: rad/s (gyroscope), m/s^2 (accelerometer), uT (magnetometer).

    Attributes
    ----------
    white : N, white noise density, u/sqrt(Hz) (gyro: rad/s/sqrt(Hz), the angle random walk;
        accel: m/s^2/sqrt(Hz), the velocity random walk). Discrete sigma N sqrt(fs).
    bias_instability : B, u (the IEEE coefficient: the flat ADEV is 0.6643 B).
    bias_instability_tau_max : seconds up to which the bias-instability ADEV is flat (from one
        sample up); above it the Gauss-Markov sum rolls off like white noise.
    random_walk : K, rate random walk density, u/s/sqrt(Hz) = u/sqrt(s) (gyro: rad/s^2/sqrt(Hz)).
    quantization : output step (LSB), u; 0 for none.
    bias_sigma : 1-sigma constant (turn-on) bias per axis, u.
    scale_sigma : 1-sigma scale factor error per axis, fraction (0.01 = 1 %).
    misalignment_sigma : 1-sigma cross-axis coupling per off-diagonal element, rad (small angle;
        0.01 rad = 1 % cross-axis sensitivity).
    range : full-scale range, u: outputs clip at +-range; inf for none.
    """

    white: float = 0.0
    bias_instability: float = 0.0
    bias_instability_tau_max: float = 1.0e4
    random_walk: float = 0.0
    quantization: float = 0.0
    bias_sigma: float = 0.0
    scale_sigma: float = 0.0
    misalignment_sigma: float = 0.0
    range: float = float("inf")

    def __post_init__(self) -> None:
        for name in (
            "white",
            "bias_instability",
            "random_walk",
            "quantization",
            "bias_sigma",
            "scale_sigma",
            "misalignment_sigma",
        ):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0.0:
                raise InputError(f"sensor parameter {name} must be finite and >= 0, got {value}")
        tau_max = self.bias_instability_tau_max
        if not np.isfinite(tau_max) or tau_max <= 0.0:
            raise InputError(f"bias_instability_tau_max must be > 0 s, got {tau_max}")
        if not self.range > 0.0:
            raise InputError(f"sensor range must be > 0, got {self.range}")

    def white_effective(self, fs: float) -> float:
        """sqrt(N^2 + q^2 / (12 fs)): the white density an Allan fit sees with quantization."""
        return float(np.sqrt(self.white**2 + self.quantization**2 / (12.0 * fs)))


@dataclass(frozen=True)
class TriadDevice:
    """The per-device constants drawn from a ``TriadErrors`` (one seed, one physical unit).

    Attributes
    ----------
    bias : (3,) constant bias, u.
    scale : (3,) scale factor errors, fraction.
    misalignment : (3, 3) small-angle coupling M (zero diagonal), rad.
    """

    bias: np.ndarray
    scale: np.ndarray
    misalignment: np.ndarray

    @property
    def matrix(self) -> np.ndarray:
        """(3, 3) C = (I + M) diag(1 + s): true input to measured output."""
        return (np.eye(3) + self.misalignment) @ np.diag(1.0 + self.scale)


def sampled_gauss_markov_avar(m: np.ndarray, corr_time: float, fs: float) -> np.ndarray:
    """Exact overlapping AVAR, per unit variance, of a sampled Gauss-Markov process.

    Parameters
    ----------
    m : cluster sizes in samples (tau = m / fs), >= 1.
    corr_time : correlation time T in s.
    fs : sample rate in Hz.

    Returns
    -------
    AVAR_m / sigma^2 = [m (1 + a) / (1 - a) - a (1 - a^m) (3 - a^m) / (1 - a)^2] / m^2 with
    a = exp(-1 / (fs T)); evaluated in extended precision (the two terms cancel when fs T is
    large; what precision is lost there is lost on a contribution of order m / (fs T)).
    """
    mm = np.asarray(m, dtype=np.longdouble)
    x = np.longdouble(1.0) / (np.longdouble(fs) * np.longdouble(corr_time))
    a = np.exp(-x)
    b = -np.expm1(-x)
    am = np.exp(-mm * x)
    om = -np.expm1(-mm * x)
    out = (mm * (1 + a) / b - a * om * (3 - am) / (b * b)) / (mm * mm)
    return np.asarray(np.maximum(out, 0.0), dtype=np.float64)


@functools.lru_cache(maxsize=64)
def _unit_design(fs: float, tau_max: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Correlation times (s) and variances (per B^2) of the ladder for B = 1."""
    dt = 1.0 / fs
    steps = int(np.floor(2.0 * np.log10(10.0 * tau_max / (0.1 * dt)) + 1e-9)) + 1
    times = 0.1 * dt * 10.0 ** (0.5 * np.arange(steps))
    m_max = max(tau_max * fs, 2.0)
    m = np.unique(np.round(np.logspace(0.0, np.log10(m_max), 300)))
    design = np.stack([sampled_gauss_markov_avar(m, t, fs) for t in times], axis=1)
    weights, _ = nnls(design / BIAS_INSTABILITY_AVAR, np.ones(m.shape[0]))
    keep = weights > 0.0
    return tuple(float(t) for t in times[keep]), tuple(float(w) for w in weights[keep])


def gauss_markov_design(
    bias_instability: float, fs: float, tau_max: float = 1.0e4
) -> tuple[np.ndarray, np.ndarray]:
    """Correlation times (s) and standard deviations (u) of the Gauss-Markov sum for B at fs."""
    if not (np.isfinite(fs) and fs > 0.0 and np.isfinite(tau_max) and tau_max > 0.0):
        raise InputError(f"need fs > 0 Hz and tau_max > 0 s, got {fs}, {tau_max}")
    times, variances = _unit_design(float(fs), float(tau_max))
    return np.array(times), bias_instability * np.sqrt(np.array(variances))


def bias_instability_avar(
    tau: np.ndarray, bias_instability: float, fs: float, tau_max: float = 1.0e4
) -> np.ndarray:
    """Exact AVAR (u^2) of the simulated bias instability sampled at fs, at ``tau`` (s).

    ``tau`` is rounded to whole samples (m = round(tau fs) >= 1).
    """
    m = np.maximum(np.round(np.asarray(tau, dtype=float) * fs), 1.0)
    times, sigmas = gauss_markov_design(bias_instability, fs, tau_max)
    out = np.zeros(m.shape)
    for t, s in zip(times, sigmas, strict=True):
        out += s * s * sampled_gauss_markov_avar(m, t, fs)
    return out


def model_avar(tau: np.ndarray, errors: TriadErrors, fs: float) -> np.ndarray:
    """Allan variance the stationary noise of ``errors`` should show at ``tau`` (s), u^2.

    N_eff^2 / tau + (Gauss-Markov sum) + K^2 tau / 3; the white term includes quantization.
    """
    tau = np.asarray(tau, dtype=float)
    avar = errors.white_effective(fs) ** 2 / tau + errors.random_walk**2 * tau / 3.0
    if errors.bias_instability > 0.0:
        avar = avar + bias_instability_avar(
            tau, errors.bias_instability, fs, errors.bias_instability_tau_max
        )
    return avar


def draw_device(errors: TriadErrors, rng: np.random.Generator) -> TriadDevice:
    """Draw the constant bias, scale factors and misalignment of one device."""
    bias = errors.bias_sigma * rng.standard_normal(3)
    scale = errors.scale_sigma * rng.standard_normal(3)
    mis = errors.misalignment_sigma * rng.standard_normal((3, 3))
    np.fill_diagonal(mis, 0.0)
    return TriadDevice(bias, scale, mis)


#: Gauss-Markov processes with a correlation time of more than this many samples are simulated
#: exactly on a grid of T / COARSE_STEPS and linearly interpolated (see bias_instability_process).
COARSE_STEPS = 1000


def _gauss_markov(
    count: int, step: float, corr_time: float, sigma: float, rng: np.random.Generator, axes: int
) -> np.ndarray:
    """(count, axes) exact stationary AR(1) samples of a Gauss-Markov process every ``step`` s."""
    a = float(np.exp(-step / corr_time))
    # x_0 = sigma e_0 (stationary start), x_k = a x_{k-1} + sqrt(1 - a^2) sigma e_k.
    drive = rng.standard_normal((count, axes))
    drive[1:] *= float(np.sqrt(-np.expm1(-2.0 * step / corr_time))) * sigma
    drive[0] *= sigma
    from scipy.signal import lfilter  # lazy: scipy.signal pulls in scipy.stats (20 MB)

    out: np.ndarray = lfilter([1.0], [1.0, -a], drive, axis=0)
    return out


def bias_instability_process(
    n: int,
    fs: float,
    bias_instability: float,
    tau_max: float,
    rng: np.random.Generator,
    axes: int = 3,
) -> np.ndarray:
    """(n, axes) sum of stationary Gauss-Markov processes with a flat ADEV of 0.6643 B.

    Processes with T < COARSE_STEPS / fs are simulated exactly at every sample. Slower ones are
    simulated exactly every h = floor(T fs / COARSE_STEPS) samples and linearly interpolated:
    that changes their Allan variance only at tau below h / fs, where it is at most about
    (2/3) sigma^2 h / (fs T) = 0.07 % of the flat level each, and saves most of the work
    (at 200 Hz, 8 of the 15 processes of the ladder).
    """
    out = np.zeros((n, axes))
    if bias_instability == 0.0 or n == 0:
        return out
    dt = 1.0 / fs
    slow: list[tuple[int, np.ndarray]] = []
    for corr_time, sigma in zip(*gauss_markov_design(bias_instability, fs, tau_max), strict=True):
        every = int(corr_time * fs // COARSE_STEPS)
        if every <= 1:
            out += _gauss_markov(n, dt, corr_time, sigma, rng, axes)
        else:
            count = (n - 1) // every + 2
            slow.append((every, _gauss_markov(count, every * dt, corr_time, sigma, rng, axes)))
    if slow:
        # sum the slow processes on the finest of their grids, then interpolate once
        base = min(every for every, _ in slow)
        grid = np.arange((n - 1) // base + 2) * float(base)
        total = np.zeros((grid.shape[0], axes))
        for every, coarse in slow:
            knots = np.arange(coarse.shape[0]) * float(every)
            for j in range(axes):
                total[:, j] += np.interp(grid, knots, coarse[:, j])
        k = np.arange(n, dtype=float)
        for j in range(axes):
            out[:, j] += np.interp(k, grid, total[:, j])
    return out


def random_walk_process(
    n: int, fs: float, random_walk: float, rng: np.random.Generator, axes: int = 3
) -> np.ndarray:
    """(n, axes) rate random walk from zero: steps of standard deviation K / sqrt(fs)."""
    out = np.zeros((n, axes))
    if random_walk == 0.0 or n < 2:
        return out
    steps = (random_walk / np.sqrt(fs)) * rng.standard_normal((n - 1, axes))
    np.cumsum(steps, axis=0, out=out[1:])
    return out


@dataclass(frozen=True)
class TriadOutput:
    """What one simulated triad produced.

    Attributes
    ----------
    measured : (n, 3) sensor output, u.
    bias : (n, 3) true additive bias b_0 + b_bi + b_rw at each sample, u.
    device : the per-device constants.
    """

    measured: np.ndarray
    bias: np.ndarray
    device: TriadDevice


def simulate_triad(
    true_input: np.ndarray, fs: float, errors: TriadErrors, seed: np.random.SeedSequence
) -> TriadOutput:
    """Measure ``true_input`` (n, 3) at ``fs`` Hz with the errors of ``errors``.

    ``seed`` is split into independent streams for the device constants, the white noise, the
    bias instability and the random walk, so the device (its bias, scale, misalignment) does not
    change with the log length and one term can be switched off without changing the others.
    """
    n = true_input.shape[0]
    s_dev, s_white, s_bi, s_rw = (np.random.default_rng(s) for s in seed.spawn(4))
    device = draw_device(errors, s_dev)
    bias = (
        device.bias
        + bias_instability_process(
            n, fs, errors.bias_instability, errors.bias_instability_tau_max, s_bi
        )
        + random_walk_process(n, fs, errors.random_walk, s_rw)
    )
    measured = true_input @ device.matrix.T + bias
    if errors.white > 0.0:
        measured += (errors.white * np.sqrt(fs)) * s_white.standard_normal((n, 3))
    if errors.quantization > 0.0:
        measured = np.round(measured / errors.quantization) * errors.quantization
    if np.isfinite(errors.range):
        np.clip(measured, -errors.range, errors.range, out=measured)
    return TriadOutput(measured, bias, device)
