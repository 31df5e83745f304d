"""Kim & Shin (1983): the AMFC design equations, closed-form plants and the paper's tables."""

import numpy as np
import pytest

from adaptarm.base.errors import ConfigError
from adaptarm.control.controllers.base import Measurement, ReferenceSample
from adaptarm.control.controllers.kim_shin import KimShinAMFC, lyapunov_P
from adaptarm.model import robots
from adaptarm.model.trajectories import ReferenceModel, SaturatedRamp, Step
from adaptarm.studies.experiments.kim_shin1983 import COMMANDS, run_table, table_rows

DEG = np.pi / 180


def test_lyapunov_solution_satisfies_its_equation():
    c = KimShinAMFC(
        robots.get("puma600"), natural_frequency_rad_s=[3.0, 4.0, 5.0], damping_ratio=[1.0, 0.7, 0.5]
    )
    residual = c.A_m.T @ c.P + c.P @ c.A_m + c.Q
    assert np.abs(residual).max() < 1e-12
    assert np.linalg.eigvalsh(c.P)[0] > 0
    assert c.H == pytest.approx(c.B_m.T @ c.P)


def test_lyapunov_rejects_an_unstable_reference_model():
    with pytest.raises(ConfigError):
        lyapunov_P(np.array([[0.0, 1.0], [1.0, 0.0]]), np.eye(2))


def test_linear_gains_are_the_model_following_pd():
    r = robots.get("puma600")
    c = KimShinAMFC(r, natural_frequency_rad_s=3.0, q_design_rad=r.poses["flat"])
    d = np.diag(r.mass_matrix(r.poses["flat"]))
    assert np.diag(c.K_y[:, :3]) == pytest.approx(9.0 * d)  # K_p = D w^2
    assert np.diag(c.K_y[:, 3:]) == pytest.approx(6.0 * d)  # K_v = 2 zeta w D
    assert np.diag(c.K_r) == pytest.approx(9.0 * d)


def _run_double_integrators(inertia, F, M, duration_s=8.0, T=1e-3):
    """Exact ZOH simulation of J qdd = u per joint (no gravity, no coupling) under AMFC."""
    r = robots.get("puma600")
    start, target = r.poses["flat"], r.poses["raised"]
    ref = ReferenceModel(SaturatedRamp(start, target, 1.0), 3.0, 1.0)
    c = KimShinAMFC(r, natural_frequency_rad_s=3.0, q_design_rad=start, F=F, M=M)
    q, v = start.copy(), np.zeros(3)
    c.reset(0.0, Measurement(q.copy(), v.copy()), T)
    times = np.arange(0, duration_s, T)
    xq, xv, xa, rr = ref.sample_many(times)
    err = np.zeros(len(times))
    for k in range(len(times)):
        u = c.step(times[k], Measurement(q.copy(), v.copy()), ReferenceSample(xq[k], xv[k], xa[k], rr[k]))
        a = u / inertia
        q += v * T + 0.5 * a * T * T
        v += a * T
        err[k] = np.abs(xq[k] - q).max()
    return times, err


def test_known_inertia_linear_plant_error_goes_to_zero():
    r = robots.get("puma600")
    J = np.diag(r.mass_matrix(r.poses["flat"]))
    t, err = _run_double_integrators(J, F=2000.0, M=2000.0)
    assert err[t > 7.0].max() < 1e-6
    assert err[t > 7.0].max() < 1e-3 * err.max()


def test_adaptation_reduces_error_on_a_mismatched_linear_plant():
    r = robots.get("puma600")
    J = 2.0 * np.diag(r.mass_matrix(r.poses["flat"]))  # the design thinks the inertia is half
    _, adaptive = _run_double_integrators(J, F=2000.0, M=2000.0)
    t, linear = _run_double_integrators(J, F=0.0, M=0.0)
    assert adaptive.max() < 0.2 * linear.max()
    assert adaptive[t > 4.0].max() < 0.2 * adaptive.max()


def test_zero_adaptation_gains_reduce_to_linear_model_following(rng):
    r = robots.get("puma600")
    c = KimShinAMFC(r, F=0.0, F_prime=0.0, M=0.0, M_prime=0.0, q_design_rad=r.poses["flat"])
    c.reset(0.0, Measurement(r.poses["flat"], np.zeros(3)), 1e-3)
    for _ in range(5):
        q, qd, x, xd, cmd = (rng.normal(size=3) for _ in range(5))
        u = c.step(0.0, Measurement(q, qd), ReferenceSample(x, xd, np.zeros(3), cmd))
        assert u == pytest.approx(-c.K_y @ np.concatenate([q, qd]) + c.K_r @ cmd, abs=1e-12)


def test_full_matrix_option_with_diagonal_design_equals_decoupled(rng):
    r = robots.get("puma600")
    kw = dict(F=500.0, F_prime=3.0, M=400.0, M_prime=2.0, q_design_rad=r.poses["flat"])
    a, b = KimShinAMFC(r, **kw), KimShinAMFC(r, decoupled=False, **kw)
    b.K_y = a.K_y.copy()  # full D -> diagonal D, to compare the adaptation laws alone
    b.K_r = a.K_r.copy()
    for c in (a, b):
        c.reset(0.0, Measurement(r.poses["flat"], np.zeros(3)), 1e-3)
    # Decoupled: joint i adapts on its own states only; the full law with diagonal F, G has
    # cross terms v_i y_j, so compare only on inputs where the off-diagonal terms vanish.
    q = np.array([0.3, 0.0, 0.0])
    ref = ReferenceSample(np.array([0.5, 0.0, 0.0]), np.zeros(3), np.zeros(3), np.array([0.6, 0.0, 0.0]))
    for _ in range(3):
        ua = a.step(0.0, Measurement(q, np.zeros(3)), ref)
        ub = b.step(0.0, Measurement(q, np.zeros(3)), ref)
        assert ua == pytest.approx(ub, abs=1e-12)


@pytest.mark.parametrize("command", ["step", "ramp"])
def test_every_cell_of_tables_II_and_III_is_beaten_with_one_gain_set(command):
    rows = table_rows(run_table(command), COMMANDS[command][1])
    for r in rows:
        assert r["measured_max_error_deg"] <= r["paper_max_error_deg"], r


def test_reference_model_matches_closed_form_critically_damped_step():
    start, target = np.zeros(2), np.array([1.0, -2.0])
    ref = ReferenceModel(Step(start, target), 3.0, 1.0)
    t = np.linspace(0, 4, 401)
    x, xd, _, _ = ref.sample_many(t)
    closed = target * (1 - (1 + 3 * t[:, None]) * np.exp(-3 * t[:, None]))
    assert x == pytest.approx(closed, abs=1e-12)
    assert xd[0] == pytest.approx(np.zeros(2), abs=1e-12)


def test_full_matrix_law_matches_a_hand_computed_coupled_update(rng):
    """decoupled=False: dK_y += T F v (G y)^T, dK_r += T M v (N r)^T, u = (-K_y + dK_y) y + (K_r + dK_r) r."""
    r = robots.get("puma600")
    a = rng.normal(size=(3, 3))
    F = a @ a.T + np.eye(3)
    Fp = 0.1 * (a.T @ a)
    M = 2.0 * np.eye(3) + 0.3
    Mp = 0.05 * np.eye(3)
    b = rng.normal(size=(6, 6))
    G = b @ b.T + np.eye(6)
    N = np.diag([1.0, 2.0, 0.5])
    c = KimShinAMFC(
        r, decoupled=False, F=F, F_prime=Fp, M=M, M_prime=Mp, G=G, N=N, q_design_rad=r.poses["flat"]
    )
    T = 1e-3
    c.reset(0.0, Measurement(r.poses["flat"], np.zeros(3)), T)
    Iy, Ir = np.zeros((3, 6)), np.zeros((3, 3))
    for _ in range(4):
        q, qd, x, xd, cmd = (rng.normal(size=3) for _ in range(5))
        u = c.step(0.0, Measurement(q, qd), ReferenceSample(x, xd, np.zeros(3), cmd))
        y, e = np.concatenate([q, qd]), np.concatenate([x - q, xd - qd])
        v = c.B_m.T @ c.P @ e
        Iy += T * np.outer(F @ v, G @ y)
        Ir += T * np.outer(M @ v, N @ cmd)
        ky = -c.K_y + Iy + np.outer(Fp @ v, G @ y)
        kr = c.K_r + Ir + np.outer(Mp @ v, N @ cmd)
        assert u == pytest.approx(ky @ y + kr @ cmd, abs=1e-10)
