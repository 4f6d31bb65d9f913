"""thesis-ekf and the bench estimators on one BROAD trial (skipped when the data is absent).

BROAD: Laidig, Caruso, Cereatti, Seel, "BROAD - A Benchmark for Robust Inertial Orientation
Estimation", Data 6(7):72, 2021 (CC BY 4.0). Oracles: the figures in $IMULAB_SHARED_DATA/README.md
(VQF 2.1.2 online 9D, default parameters: total / inclination RMSE 1.38 / 0.43 deg on trial 02)
and docs/algorithms.md, "Kalman filter" (Watson's EKF, raw input: 1.13 deg total on trial 02).
"""

from __future__ import annotations

import pytest
from shareddata import broad_trials, broad_vqf_figures, needs_shared, shared_file

from imulab.core.attitude import estimate_attitude
from imulab.eval.metrics import attitude_errors

TRIAL = ("broad", "02_undisturbed_slow_rotation_B.csv.gz")

pytestmark = [pytest.mark.shared, needs_shared(*TRIAL)]


@pytest.fixture(scope="module")
def log():
    from imulab.io.loader import load

    return load(shared_file(*TRIAL))


def test_reference_and_movement_present(log):
    assert log.q_ref is not None and log.movement is not None
    assert log.rate == pytest.approx(285.714, rel=1e-3)


def test_vqf_online_reproduces_the_documented_figure(log):
    res = estimate_attitude(log, "vqf")
    e = attitude_errors(res.q, log.q_ref, log.movement)
    assert e.total_rmse_deg == pytest.approx(1.38, abs=0.01)
    assert e.inclination_rmse_deg == pytest.approx(0.43, abs=0.01)


def test_thesis_ekf_raw_in_the_documented_range(log):
    res = estimate_attitude(log, "thesis-ekf")
    e = attitude_errors(res.q, log.q_ref, log.movement)
    # measured 1.16 deg total (1.09 heading, 0.41 inclination); docs/algorithms.md gives 1.13
    assert 1.0 < e.total_rmse_deg < 1.3
    assert e.inclination_rmse_deg < 0.6
    # magnetic north vs the optical frame's y axis: about a degree on this trial
    assert abs(e.heading_offset_deg) < 3.0


def test_thesis_filtered_input_makes_it_worse(log):
    """The thesis preset's filter makes attitude several times worse (docs/algorithms.md)."""
    raw = attitude_errors(estimate_attitude(log, "thesis-ekf").q, log.q_ref, log.movement)
    filt = estimate_attitude(log, "thesis-ekf", input="filtered", filter_preset="thesis")
    e = attitude_errors(filt.q, log.q_ref, log.movement)
    assert e.total_rmse_deg > 3 * raw.total_rmse_deg  # measured 6.13 vs 1.16 deg


FIGURES = broad_vqf_figures()


def test_the_readme_gives_a_vqf_figure_for_every_trial_here():
    assert sorted(FIGURES) == sorted(p.name[:2] for p in broad_trials())


@pytest.mark.parametrize("trial", sorted(FIGURES))
def test_vqf_reproduces_the_readme_figure_of_each_trial(trial):
    """The data README's VQF 2.1.2 figures (9D, default parameters, BROAD's metric) for every
    trial here, 07 and 15 among them: a check of the metric, the loader and the estimator glue."""
    from imulab.io.loader import load

    path = next(p for p in broad_trials() if p.name.startswith(trial))
    trial_log = load(path)
    e = attitude_errors(estimate_attitude(trial_log, "vqf").q, trial_log.q_ref, trial_log.movement)
    total, inclination = FIGURES[trial]
    assert e.total_rmse_deg == pytest.approx(total, abs=0.01)
    assert e.inclination_rmse_deg == pytest.approx(inclination, abs=0.01)
