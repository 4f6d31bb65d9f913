"""Greenhall & Riley's edf and the confidence bounds against an independent implementation.

Oracle: allantools (``allantools.ci``, written from Greenhall & Riley, PTTI 2003, independently of
imulab). Its ``edf_greenhall`` covers every case but one; for alpha = +2 with K = ceil(M / S) <= d
it raises NotImplementedError, and there the paper's direct sum (eq. 13, valid for every alpha)
is allantools' ``edf_greenhall_simple``. The bounds are allantools' ``confidence_interval`` (NIST
SP 1065 eq. 45) of the deviation with that independent edf at the same 68.3 % confidence.
"""

from __future__ import annotations

import contextlib
import io
import re

import allantools
import numpy as np
import pytest
from allantools import ci as allantools_ci
from numpy.testing import assert_allclose

from imulab.core.allan import allan_deviation
from imulab.core.allan_ci import CONFIDENCE, edf_greenhall

ALPHAS = (2, 1, 0, -1, -2)
N_PHASE = (101, 201, 1001, 10_001, 100_001)
D = 2  # the Allan variance is the second difference


def oracle_edf(alpha: int, m: int, n_phase: int) -> tuple[float, str]:
    """allantools' edf of the overlapping ADEV and the name of the case it took ("2.1a", ...)."""
    printed = io.StringIO()
    try:
        with contextlib.redirect_stdout(printed):
            edf = allantools.edf_greenhall(alpha, D, m, n_phase, overlapping=True, verbose=True)
    except NotImplementedError:  # alpha = +2, K <= d: the direct sum of eq. 13
        return float(allantools_ci.edf_greenhall_simple(alpha, D, m, m, m, n_phase)), "4.1"
    case = re.search(r"case (\d\.\d\w?)", printed.getvalue())
    assert case, printed.getvalue()
    return float(edf), case[1]


def octave_ms(n_phase: int) -> list[int]:
    """Cluster sizes 1, 2, 4, ... up to the longest an overlapping ADEV of n_phase points has."""
    out, m = [], 1
    while 2 * m <= n_phase - 2:
        out.append(m)
        m *= 2
    return out


@pytest.mark.parametrize("alpha", ALPHAS)
@pytest.mark.parametrize("n_phase", N_PHASE)
def test_edf_equals_allantools_at_every_octave_tau(alpha: int, n_phase: int) -> None:
    for m in octave_ms(n_phase):
        expected, case = oracle_edf(alpha, m, n_phase)
        got = edf_greenhall(alpha, m, n_phase)
        assert got == pytest.approx(expected, rel=1e-9), f"alpha {alpha} m {m} case {case}"


@pytest.mark.parametrize("alpha", ALPHAS)
def test_every_computation_branch_is_compared(alpha: int) -> None:
    """The grid above reaches both branches of each noise type: the direct sum (J <= J_max) and
    the large-J forms (Table 2/3 for r > d + 1, the m' = J_max / r sum otherwise); for alpha = +2
    the closed form (K > d) and the direct sum (K <= d)."""
    needed = {
        2: {"4.1", "4.2"},
        1: {"3.1", "3.2", "3.3"},
        0: {"2.1a", "2.1b", "2.2", "2.3"},
        -1: {"2.1a", "2.1b", "2.2", "2.3"},
        -2: {"2.1a", "2.1b", "2.2", "2.3"},
    }[alpha]
    seen = {oracle_edf(alpha, m, n)[1] for n in N_PHASE for m in octave_ms(n)}
    assert needed <= seen


def test_confidence_is_one_sigma() -> None:
    assert CONFIDENCE == pytest.approx(allantools_ci.ONE_SIGMA_CI, abs=5e-4)


@pytest.mark.parametrize(
    ("name", "make"),
    [
        ("white", lambda rng, n: rng.standard_normal(n)),  # alpha = 0
        ("random walk", lambda rng, n: np.cumsum(rng.standard_normal(n))),  # alpha = -2
        ("white phase", lambda rng, n: np.diff(rng.standard_normal(n + 1))),  # alpha = +2
    ],
)
def test_bounds_from_the_independent_edf(name: str, make) -> None:
    """lo and hi are the chi-squared interval of the ADEV with allantools' edf for the alpha the
    noise identification found, computed by allantools' own interval formula."""
    y = make(np.random.default_rng(7), 20_000)
    r = allan_deviation(y, 1.0, taus="octave")
    for j, m in enumerate(r.m):
        edf, _ = oracle_edf(int(r.alpha[j]), int(m), r.n + 1)
        lo, hi = allantools.confidence_interval(r.adev[j], edf, ci=CONFIDENCE)
        assert_allclose([r.edf[j], r.lo[j], r.hi[j]], [edf, lo, hi], rtol=1e-9, err_msg=name)
    assert {"white": 0, "random walk": -2, "white phase": 2}[name] in set(r.alpha[:4].tolist())
