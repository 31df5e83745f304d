"""Error bars on a calibration set with coloured noise and quantisation (issue 22, item 4).

30 seeded logs: three closed-loop runs (1.0 kg at 0.1 m, no load, 0.7 kg off-axis), each log
with its own AR(1) torque noise (0.05 N m, correlation time 0.2 s), white noise 0.1 N m,
quantisation 0.037 N m, offsets, repeated rows and jitter, and its own model friction error
(+-10 % per joint). Checked: coverage of the truth at 1 and 2 sigma, the median bar against the
errors' spread, and how much the bar varies between logs of the same trajectory.
"""

from __future__ import annotations

import numpy as np
import pytest
from ident_support import coloured_log, excite_ur5, simulate, theta_true, ur5, with_friction

from adaptarm.identification.estimate import EstimateOptions, estimate

CASES = {"1.0": (1.0, (0.0, 0.0, 0.1)), "0.0": (0.0, (0.0, 0.0, 0.1)), "0.7": (0.7, (0.03, -0.02, 0.06))}
N_LOGS = 30


@pytest.fixture(scope="module")
def calibration_set(tmp_path_factory):
    d = tmp_path_factory.mktemp("coverage")
    traj = excite_ur5(d / "traj.csv")
    runs = [(simulate(traj, mass_kg=m, com_m=c)[0], m, c) for m, c in CASES.values()]
    out = {"stationary": ([], []), "hac": ([], [])}
    for seed in range(N_LOGS):
        run, m, c = runs[seed % len(runs)]
        log = d / f"log{seed}.csv"
        coloured_log(log, run, seed=500 + seed)
        model = with_friction(ur5(), 1.0 + np.random.default_rng(seed).uniform(-0.1, 0.1, 6))
        for cov in out:
            r = estimate(log, model, EstimateOptions(params="mass_com", offsets=True, covariance=cov)).record
            out[cov][0].append(np.array(r["theta_hat"]) - theta_true("mass_first_moment", m, c))
            out[cov][1].append(r["theta_std"])
    return {k: (np.array(e), np.array(s)) for k, (e, s) in out.items()}


def _coverage(e, s):
    z = np.abs(e) / s
    return np.mean(z <= 1, axis=0), np.mean(z <= 2, axis=0), np.median(s, axis=0) / e.std(axis=0)


def test_default_error_bars_cover_nominally(calibration_set):
    e, s = calibration_set["hac"]  # the default
    cov1, cov2, _ = _coverage(e, s)
    # binomial spread of 30 draws: +-9 points at 68 %, +-4 at 95 %
    assert 0.58 <= cov1.mean() <= 0.78 and np.all((cov1 >= 0.5) & (cov1 <= 0.86)), cov1
    assert 0.9 <= cov2.mean() and np.all(cov2 >= 0.86), cov2


def test_the_stationary_bar_is_the_spread_and_the_prewhitened_one_wider(calibration_set):
    """What docs/identification.md reports on coloured noise: ``--covariance stationary`` is near
    the errors' spread and varies less between logs; the prewhitened HAC is wider and varies more."""
    e, s = calibration_set["stationary"]
    e_h, s_h = calibration_set["hac"]
    cov1, cov2, ratio = _coverage(e, s)
    _, _, ratio_h = _coverage(e_h, s_h)
    assert np.all((ratio > 0.8) & (ratio < 1.2)), ratio
    assert np.all(ratio_h > ratio) and np.all(ratio_h > 1.15), (ratio, ratio_h)
    spread, spread_h = s.max(axis=0) / s.min(axis=0), s_h.max(axis=0) / s_h.min(axis=0)
    assert np.median(spread) < np.median(spread_h), (spread, spread_h)
    assert 0.5 <= cov1.mean() <= 0.78 and cov2.mean() >= 0.85, (cov1, cov2)
