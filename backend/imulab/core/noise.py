"""IEEE Std 952 / 1293 noise terms fitted to an Allan variance (docs/algorithms.md, "Noise fit").

Model of the Allan variance of a rate signal (IEEE Std 952-1997 annex C):

    AVAR(tau) = 3 Q^2 / tau^2 + N^2 / tau + (2 ln 2 / pi) B^2 + K^2 tau / 3 + R^2 tau^2 / 2

All five terms are fitted at once by non-negative least squares on AVAR, each point weighted by
its equivalent degrees of freedom (residual / AVAR * sqrt(edf / 2), so every residual is in
units of the standard error of that AVAR point; AVAR there is first the measured value, then the
fitted one, iteratively reweighted, since the standard error is AVAR_true * sqrt(2 / edf)). When
the model misfits beyond the statistics (reduced chi-square > 1, as on real sensors, which deviate
from the ideal slopes by a few percent), a relative model error is added in quadrature to
sqrt(2 / edf), sized so the reduced chi-square becomes 1; otherwise short taus with edf ~ 1e6
would dominate the fit.
Grids denser than one tau per octave are down-weighted so that correlated neighbouring taus do
not count as independent information. A term is reported only when it is significant
(coefficient >= 2 standard errors) and not negligible (>= 2 % of the model AVAR at some tau of
the log); otherwise it is None with a reason saying what the log lacks ("needs tau >= ... s").

Representation: each term field is a float (or None) for 1-d input and a tuple with one float
(or None) per axis for (n, k) input. :meth:`NoiseParameters.axis` gives the per-axis tuple in
both cases.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import nnls

from imulab.core.allan import AllanResult
from imulab.errors import InputError

Term = float | None
TermField = Term | tuple[Term, ...]

#: Term names in model order, with the ADEV slope of each.
TERMS = ("quantization", "white", "bias_instability", "random_walk", "rate_ramp")
SLOPES = {"quantization": "-1", "white": "-1/2", "bias_instability": "0",
          "random_walk": "+1/2", "rate_ramp": "+1"}  # fmt: skip
_POWERS = np.array([-2.0, -1.0, 0.0, 1.0, 2.0])  # AVAR ~ tau^power for each term
#: AVAR coefficient c of each term as a function of its parameter p: c = FACTOR * p^2.
_FACTORS = np.array([3.0, 1.0, 2.0 * math.log(2.0) / math.pi, 1.0 / 3.0, 0.5])
#: A term must reach this share of the model AVAR at some tau of the log to be reported.
MIN_SHARE = 0.02
#: ... and its coefficient must be this many standard errors above zero.
MIN_Z = 3.0
#: Real sensors deviate from the five ideal slopes by a few percent (anti-alias filtering,
#: flicker between the slopes), far beyond the 0.1 % statistical error of short taus with
#: edf ~ 1e6, which would then force the fit to chase those deviations and swamp the long taus.
#: When the full five-term fit has a reduced chi-square above CHI2_OK, a relative model error
#: eps is added in quadrature to each point's sqrt(2 / edf), eps chosen so that the reduced
#: chi-square becomes 1; an ideal log (chi-square <= 1) keeps the pure statistical weights.
CHI2_OK = 1.0
#: Reweighting steps with the fitted model as the AVAR in the weights.
IRLS_STEPS = 3

RAD2DEG = 180.0 / math.pi


@dataclass(frozen=True)
class NoiseParameters:
    """Noise terms of a rate sensor in continuous IEEE units.

    Attributes
    ----------
    quantization : float | None | tuple
        Q, in the unit of the samples times s (rad for a gyro, m/s for an accelerometer).
    white : float | None | tuple
        N, angle / velocity random walk: unit/sqrt(Hz) (rad/s/sqrt(Hz), m/s^2/sqrt(Hz)).
    bias_instability : float | None | tuple
        B, in the unit of the samples (rad/s, m/s^2); the flat ADEV floor is 0.6643 B.
    random_walk : float | None | tuple
        K, rate random walk (bias diffusion): rad/s^2/sqrt(Hz) for a gyro, m/s^3/sqrt(Hz)
        for an accelerometer.
    rate_ramp : float | None | tuple
        R, unit/s (rad/s^2, m/s^3).
    white_discrete : float | None | tuple
        Per-sample white noise sigma N sqrt(fs), in the unit of the samples.
    random_walk_discrete : float | None | tuple
        Per-sample bias random walk step K / sqrt(fs), in the unit of the samples.
    fs : float
        Sample rate in Hz.
    reasons : dict[str, tuple[str | None, ...]]
        Per term, one entry per axis: why the term is None there, or None when it was fitted.
    notes : tuple of str
        How the fit was done (weights, taus used).
    tau_range : (float, float)
        Shortest and longest tau of the fit in s.
    coefficients : (5, k) float64
        AVAR coefficients of the reported terms (0 for absent ones), model order Q..R.
    relative_error : dict[str, tuple[float | None, ...]]
        Per term, one entry per axis: the 1-sigma relative uncertainty of the fitted value
        (0.02 = 2 %), or None where the term is absent (see :func:`_relative_errors`).
    """

    quantization: TermField
    white: TermField
    bias_instability: TermField
    random_walk: TermField
    rate_ramp: TermField
    white_discrete: TermField
    random_walk_discrete: TermField
    fs: float
    reasons: dict[str, tuple[str | None, ...]] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    tau_range: tuple[float, float] = (math.nan, math.nan)
    coefficients: np.ndarray = field(default_factory=lambda: np.zeros((5, 1)))
    relative_error: dict[str, tuple[float | None, ...]] = field(default_factory=dict)

    @property
    def n_axes(self) -> int:
        """Number of axes k."""
        return int(self.coefficients.shape[1])

    def axis(self, name: str) -> tuple[Term, ...]:
        """The term ``name`` (a field name) as a per-axis tuple, also for 1-d input."""
        value = getattr(self, name)
        return value if isinstance(value, tuple) else (value,)

    def adev_model(self, tau: np.ndarray) -> np.ndarray:
        """Fitted model ADEV at tau (s): (n,) for 1-d input, (n, k) for k axes."""
        t = np.asarray(tau, dtype=np.float64)
        basis = t[:, None] ** _POWERS[None, :]
        out = np.sqrt(basis @ self.coefficients)
        return out[:, 0] if self._is_1d else out

    def term_adev(self, name: str, tau: np.ndarray, axis: int = 0) -> np.ndarray | None:
        """The ADEV line of one term (s -> unit of the samples) on one axis, or None if absent."""
        j = TERMS.index(name)
        c = float(self.coefficients[j, axis])
        if c <= 0.0:
            return None
        t = np.asarray(tau, dtype=np.float64)
        return np.asarray(np.sqrt(c * t ** _POWERS[j]))

    @property
    def _is_1d(self) -> bool:
        return not isinstance(self.white, tuple)


# --- unit helpers ----------------------------------------------------------------------------


def _map(value: TermField, factor: float) -> TermField:
    if isinstance(value, tuple):
        return tuple(None if v is None else v * factor for v in value)
    return None if value is None else value * factor


def arw_deg_per_sqrt_h(white: TermField) -> TermField:
    """Gyro angle random walk in deg/sqrt(h) from N in rad/s/sqrt(Hz): N * 180/pi * 60."""
    return _map(white, RAD2DEG * 60.0)


def bias_deg_per_h(bias: TermField) -> TermField:
    """Gyro bias instability in deg/h from B in rad/s: B * 180/pi * 3600."""
    return _map(bias, RAD2DEG * 3600.0)


def rrw_deg_per_h_sqrt_h(random_walk: TermField) -> TermField:
    """Gyro rate random walk in deg/h/sqrt(h) from K in rad/s^2/sqrt(Hz): K * 180/pi * 3600 * 60."""
    return _map(random_walk, RAD2DEG * 3600.0 * 60.0)


# --- the fit ---------------------------------------------------------------------------------


def _octave_share(tau: np.ndarray) -> np.ndarray:
    """Each tau's share of an octave: half the log2 distance to its neighbours, at most 1.

    Allan variances at nearby taus are strongly correlated, so a grid denser than one point per
    octave must not count as more independent information: the weights are scaled by this.
    """
    if tau.size < 2:
        return np.ones_like(tau)
    lt = np.log2(tau)
    gaps = np.diff(lt)
    width = np.empty_like(lt)
    width[1:-1] = 0.5 * (gaps[:-1] + gaps[1:])
    width[0] = gaps[0]
    width[-1] = gaps[-1]
    return np.asarray(np.minimum(width, 1.0))


def _weighted_system(
    tau: np.ndarray, avar: np.ndarray, edf: np.ndarray, den: np.ndarray, eps: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """A (n, 5), b (n,): residual_i = (A c - b)_i = (model_i - avar_i) / den_i * sqrt(edf_i/2),
    times sqrt(octave share) (see :func:`_octave_share`); den is AVAR (measured, then fitted);
    eps > 0 adds a relative model error: sqrt(edf / 2) becomes 1 / sqrt(2 / edf + eps^2)."""
    rel_var = 2.0 / edf + eps**2  # relative variance of each AVAR point
    w = np.sqrt(_octave_share(tau) / rel_var) / den
    a = (tau[:, None] ** _POWERS[None, :]) * w[:, None]
    return a, avar * w


def _nnls_subset(a: np.ndarray, b: np.ndarray, active: list[int]) -> np.ndarray:
    """NNLS on the columns `active` (scaled to unit norm for conditioning); c (5,) full."""
    c = np.zeros(5)
    if not active:
        return c
    sub = a[:, active]
    scale = np.linalg.norm(sub, axis=0)
    scale[scale == 0] = 1.0
    sol, _ = nnls(sub / scale, b, maxiter=50 * len(active) + 100)
    c[active] = sol / scale
    return c


def _std_errors(a: np.ndarray, cols: list[int]) -> np.ndarray:
    """Standard errors of the coefficients of the columns `cols` from the weighted least-squares
    covariance (A^T A)^-1. The weights make each residual's sigma 1 (statistical error plus the
    model error eps, which absorbs a misfit of the full model), so there is no further scaling
    by the reduced chi-square: a misfit at short taus must not hide a long-tau term."""
    sub = a[:, cols]
    scale = np.linalg.norm(sub, axis=0)
    scale[scale == 0] = 1.0
    sn = sub / scale
    cov = np.linalg.pinv(sn.T @ sn)
    return np.sqrt(np.maximum(np.diag(cov), 0.0)) / scale


def _reason(j: int, c_up: float, c: np.ndarray, tau: np.ndarray) -> str:
    """Why term j is not reported, from where its upper limit c_up would dominate the fitted
    model c of the other terms (evaluated far beyond the taus of the log)."""
    name = TERMS[j]
    tmin, tmax = float(tau[0]), float(tau[-1])
    grid = np.logspace(math.log10(tmin) - 4, math.log10(tmax) + 6, 2001)
    others = (grid[:, None] ** _POWERS[None, :]) @ c
    with np.errstate(divide="ignore"):
        others = np.log(np.where(others > 0, others, 0.0))
    term = math.log(c_up) + _POWERS[j] * np.log(grid) if c_up > 0 else np.full(grid.shape, -np.inf)
    dominant = term > others
    upper = math.sqrt(c_up / _FACTORS[j]) if c_up > 0 else 0.0
    if not dominant.any():
        return (
            f"not significant at any tau of this log ({tmin:.3g} to {tmax:.3g} s): below the "
            f"other terms everywhere (upper limit {upper:.3g})"
        )
    first = float(grid[np.argmax(dominant)])
    last = float(grid[len(grid) - 1 - np.argmax(dominant[::-1])])
    # a slope is identifiable where the term dominates over two octaves of tau
    if _POWERS[j] >= 0 and 4.0 * first > tmax:
        return (
            f"not identifiable from this log: needs tau >= {4.0 * first:.3g} s for its "
            f"{SLOPES[name]} slope (longest tau here {tmax:.3g} s; upper limit {upper:.3g})"
        )
    if _POWERS[j] < 0 and last / 4.0 < tmin:
        return (
            f"not identifiable from this log: needs tau <= {last / 4.0:.3g} s for its "
            f"{SLOPES[name]} slope, a sample rate >= {4.0 / last:.3g} Hz (shortest tau here "
            f"{tmin:.3g} s; upper limit {upper:.3g})"
        )
    return (
        f"not significant at any tau of this log ({tmin:.3g} to {tmax:.3g} s): "
        f"upper limit {upper:.3g}"
    )


def _prune(a: np.ndarray, b: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, dict[int, float]]:
    """NNLS of all five terms, then drop weak terms one at a time (not significant at MIN_Z
    standard errors, or below MIN_SHARE of the model at every tau) and refit.

    Returns the coefficients (5,) (0 for dropped terms) and, for each dropped term, the upper
    limit of its coefficient (0.0 when NNLS itself set it to zero).
    """
    active = list(range(5))
    c = _nnls_subset(a, b, active)
    dropped: dict[int, float] = {}
    for _ in range(5):
        kept = [j for j in active if c[j] > 0]
        for j in active:
            if c[j] <= 0:
                dropped.setdefault(j, 0.0)
        active = kept
        if not kept:
            break
        se = _std_errors(a, kept)
        model = (tau[:, None] ** _POWERS[None, :]) @ c
        share = {j: float(np.max(c[j] * tau ** _POWERS[j] / model)) for j in kept}
        weak = [
            j for j, s in zip(kept, se, strict=True) if c[j] < MIN_Z * s or share[j] < MIN_SHARE
        ]
        if not weak:
            break
        # drop the weakest term only, refit, and look again
        worst = min(weak, key=lambda j: share[j])
        dropped[worst] = float(c[worst] + MIN_Z * se[kept.index(worst)])
        active = [j for j in kept if j != worst]
        c = _nnls_subset(a, b, active)
    return c, dropped


def _reduced_chi2(tau: np.ndarray, avar: np.ndarray, edf: np.ndarray, den: np.ndarray,
                  eps: float) -> float:  # fmt: skip
    """Reduced chi-square of the full five-term NNLS fit with model error eps."""
    a, b = _weighted_system(tau, avar, edf, den, eps)
    c = _nnls_subset(a, b, list(range(5)))
    r = a @ c - b
    dof = tau.size - int(np.count_nonzero(c))
    return float(r @ r) / dof if dof > 0 else 0.0


def _model_error(tau: np.ndarray, avar: np.ndarray, edf: np.ndarray, den: np.ndarray) -> float:
    """The relative model error eps that brings the reduced chi-square of the full fit to 1 (0
    when it is already <= CHI2_OK), by bisection on log10(eps) in [-4, 0]."""
    if _reduced_chi2(tau, avar, edf, den, 0.0) <= CHI2_OK:
        return 0.0
    lo, hi = -4.0, 0.0
    if _reduced_chi2(tau, avar, edf, den, 10.0**hi) > 1.0:
        return 1.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if _reduced_chi2(tau, avar, edf, den, 10.0**mid) > 1.0:
            lo = mid
        else:
            hi = mid
    return float(10.0**hi)


def _fit_axis(
    tau: np.ndarray, avar: np.ndarray, edf: np.ndarray
) -> tuple[np.ndarray, list[str | None], float]:
    """Fit one axis: AVAR coefficients (5,) of the reported terms, per-term reasons and the
    model error eps used in the weights."""
    ok = avar > 0
    if ok.sum() < 3:
        why = "not identifiable from this log: the Allan variance is zero (constant signal)"
        return np.zeros(5), [why] * 5, 0.0
    tau, avar, edf = tau[ok], avar[ok], edf[ok]
    basis = tau[:, None] ** _POWERS[None, :]
    # The standard error of an AVAR estimate is AVAR_true * sqrt(2 / edf): start with the
    # measured AVAR as AVAR_true, then reweight with the fitted model (a measured value that
    # happens to be low would otherwise get a huge weight at the long taus, where edf ~ 1).
    # The reweighting uses the full five-term fit (flexible enough to follow the data at every
    # tau); the pruning of weak terms is done once, with the final weights.
    den = avar
    eps = 0.0
    for step in range(2 * IRLS_STEPS):
        if step == IRLS_STEPS:
            eps = _model_error(tau, avar, edf, den)
        a, b = _weighted_system(tau, avar, edf, den, eps)
        full = basis @ _nnls_subset(a, b, list(range(5)))
        den = np.where(full > 0, full, avar)
    a, b = _weighted_system(tau, avar, edf, den, eps)
    c, dropped = _prune(a, b, tau)
    active = [j for j in range(5) if c[j] > 0]
    reasons: list[str | None] = [None] * 5
    for j in range(5):
        if c[j] > 0:
            continue
        c_up = dropped.get(j, 0.0)
        if c_up <= 0.0:
            # NNLS put it at zero: its upper limit from a fit with it forced in
            trial = sorted(set(active) | {j})
            ct = _nnls_subset(a, b, trial)
            se = _std_errors(a, trial)
            c_up = float(ct[j] + MIN_Z * se[trial.index(j)])
        reasons[j] = _reason(j, c_up, c, tau)
    return c, reasons, eps


def _relative_errors(
    tau: np.ndarray, edf: np.ndarray, coef: np.ndarray, eps: float = 0.0
) -> list[float | None]:
    """1-sigma relative uncertainty of each fitted term of one axis, from the Allan statistics.

    An AVAR estimate with edf degrees of freedom has a relative standard deviation
    sqrt(2 / edf) (chi-squared). Where term j makes up a share s of the fitted model, its
    coefficient inherits about sqrt(2 / edf) / s of it, and the parameter (the square root of
    the coefficient over its IEEE factor) half of that. The term's uncertainty is the smallest
    of these over the taus, i.e. it is read where the term is best determined, as the IEEE
    slope method reads it; adjacent overlapping estimates are strongly correlated, so combining
    taus as if they were independent would claim too much. Where the 5-term model misfits the
    curve (a moving log, a sensor off the ideal slopes) the fit's relative model error ``eps`` is
    added in quadrature, as in the fit's own weights: sqrt(2 / edf + eps^2).

    Parameters
    ----------
    tau : (n_tau,) s.  edf : (n_tau,) equivalent degrees of freedom.  coef : (5,) AVAR
    coefficients of the fitted terms (0 when absent).  eps : relative model error (0 when the
    model fits within the statistics).

    Returns
    -------
    [5] relative uncertainty per term (dimensionless), None for an absent term.
    """
    ok = np.isfinite(edf) & (edf > 0)
    basis = tau[ok, None] ** _POWERS[None, :]
    parts = basis * coef[None, :]
    model = parts.sum(axis=1)
    out: list[float | None] = []
    for j in range(5):
        if coef[j] <= 0 or not ok.any():
            out.append(None)
            continue
        share = parts[:, j] / model
        with np.errstate(divide="ignore"):
            rel = 0.5 * np.sqrt(2.0 / edf[ok] + eps**2) / share
        out.append(float(np.min(rel)))
    return out


def fit_noise(result: AllanResult) -> NoiseParameters:
    """Fit the five IEEE noise terms to an Allan deviation, per axis.

    Parameters
    ----------
    result : AllanResult
        From :func:`imulab.core.allan.allan_deviation` (rate data).

    Returns
    -------
    NoiseParameters
        Continuous-time terms (Q, N, B, K, R), the discrete N sqrt(fs) and K / sqrt(fs), and a
        reason for every term that is None.
    """
    if result.tau.size < 3:
        raise InputError(
            f"allan: too few taus to fit noise terms: {result.tau.size} (need at least 3; "
            "use a longer log or a denser tau grid)"
        )
    avar = result.avar
    avar2 = avar[:, None] if avar.ndim == 1 else avar
    edf2 = result.edf[:, None] if result.edf.ndim == 1 else result.edf
    k = avar2.shape[1]
    coef = np.zeros((5, k))
    reasons: dict[str, list[str | None]] = {name: [] for name in TERMS}
    misfit: list[str] = []
    rel_err: dict[str, list[float | None]] = {name: [] for name in TERMS}
    for c in range(k):
        coef[:, c], why, eps = _fit_axis(result.tau, avar2[:, c], edf2[:, c])
        for name, r_err in zip(
            TERMS, _relative_errors(result.tau, edf2[:, c], coef[:, c], eps), strict=True
        ):
            rel_err[name].append(r_err)
        for name, r in zip(TERMS, why, strict=True):
            reasons[name].append(r)
        if eps > 0:
            misfit.append(f"{'axis ' + str(c) + ': ' if k > 1 else ''}{eps:.1%}")
    values = {
        name: [math.sqrt(coef[j, c] / _FACTORS[j]) if coef[j, c] > 0 else None for c in range(k)]
        for j, name in enumerate(TERMS)
    }
    one = avar.ndim == 1

    def pack(vals: list[Term]) -> TermField:
        return vals[0] if one else tuple(vals)

    white = pack(values["white"])
    rw = pack(values["random_walk"])
    notes = [
        "weighted NNLS of the 5 IEEE terms on AVAR, weights sqrt(edf/2)/AVAR (AVAR measured, "
        "then the fitted AVAR; denser than 1 tau per octave is down-weighted per octave) "
        f"({result.tau.size} taus, {result.tau[0]:.3g} to {result.tau[-1]:.3g} s); a term is "
        f"kept when >= {MIN_Z:g} standard errors and >= {MIN_SHARE:.0%} of AVAR at some tau"
    ]
    if misfit:
        notes.append(
            "the 5-term model misfits this ADEV beyond its statistical error; relative model "
            f"error added to the weights: {', '.join(misfit)}"
        )
    return NoiseParameters(
        quantization=pack(values["quantization"]),
        white=white,
        bias_instability=pack(values["bias_instability"]),
        random_walk=rw,
        rate_ramp=pack(values["rate_ramp"]),
        white_discrete=_map(white, math.sqrt(result.fs)),
        random_walk_discrete=_map(rw, 1.0 / math.sqrt(result.fs)),
        fs=result.fs,
        reasons={name: tuple(r) for name, r in reasons.items()},
        notes=tuple(notes),
        tau_range=(float(result.tau[0]), float(result.tau[-1])),
        coefficients=coef,
        relative_error={name: tuple(r) for name, r in rel_err.items()},
    )
