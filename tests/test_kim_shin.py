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


def test_the_closed_form_lyapunov_solution_is_scipys():
    w, zeta = np.array([3.0, 4.0, 50.0]), np.array([1.0, 0.7, 0.05])
    qp, qv = np.array([1.0, 2.0, 0.5]), np.array([1.0, 0.1, 30.0])
    c = KimShinAMFC(
        robots.get("puma600"), natural_frequency_rad_s=w, damping_ratio=zeta, Q_position=qp, Q_velocity=qv
    )
    assert c.P == pytest.approx(lyapunov_P(c.A_m, c.Q), rel=1e-12, abs=1e-15)
    assert c.H == pytest.approx(c.B_m.T @ c.P, rel=1e-15, abs=0)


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


@pytest.mark.parametrize(
    "w, zeta",
    [(3.0, 1.0), (3.0, 0.7), (3.0, 1.3), (30.0, 1.0), (1.0, 0.05), (5.0, 1 + 1e-9), (5.0, 1 - 1e-9)],
)
def test_the_reference_models_transition_is_the_matrix_exponential(w, zeta):
    from scipy.linalg import expm

    from adaptarm.model.trajectories import _transition

    a = np.zeros((4, 4))
    a[0, 1], a[2, 3] = 1.0, 1.0
    a[1, 0], a[1, 1], a[1, 2] = -w * w, -2 * zeta * w, w * w
    for dt in (1e-4, 1e-3, 5e-3, 0.1, 1.0, 3.0):
        phi = _transition(w, zeta, dt)
        assert phi == pytest.approx(expm(a * dt), rel=1e-12, abs=1e-12), dt
        # a semigroup: two half steps are one step
        half = _transition(w, zeta, dt / 2)
        assert half @ half == pytest.approx(phi, rel=1e-11, abs=1e-12), dt


def test_a_settled_reference_model_is_its_command_exactly():
    # expm(A * 1e9) took dozens of squarings, whose rounding (the CPU's BLAS kernel's) moved the
    # end of a step by 7e-8 rad, and Kim & Shin's design pose, midway to it, with it
    r = robots.get("puma600")
    start, target = r.poses["flat"], r.poses["raised"]
    for command, lag in ((Step(start, target), 0.0), (SaturatedRamp(start, target, 1.0), 0.0)):
        ref = ReferenceModel(command, [3.0, 0.5, 40.0], [1.0, 0.3, 5.0])
        x, xd, _, rr = ref.sample_many(np.array([-1e-9, 1e3, 1e9]))
        assert np.array_equal(x[0], start) and np.array_equal(x[1:], rr[1:] - lag)
        assert np.array_equal(xd[1:], np.zeros((2, 3)))
    ramp = ReferenceModel(SaturatedRamp(start, target, 1e12), 3.0, 1.0)  # still ramping at t = 1e3 s
    x, xd, _, rr = ramp.sample_many(np.array([0.0, 1e3]))
    slope = (target - start) / 1e12
    assert x[1] == pytest.approx(rr[1] - 2.0 / 3.0 * slope, abs=1e-15) and xd[1] == pytest.approx(slope)


def test_the_kim_shin_design_pose_is_midway_and_the_same_on_every_blas_kernel(tmp_path):
    """The pose and gains, and a run's result, do not depend on the BLAS kernel the CPU picks.

    OpenBLAS picks its kernel per CPU (``OPENBLAS_CORETYPE`` forces one): on an AVX-512 Xeon
    and on an AMD EPYC the Kim & Shin stability map differed in 34 of its 120 cells, a
    diverged cell among them, from the design pose, the reference's transition matrix and the Lyapunov solution.
    """
    import json
    import subprocess
    import sys

    code = (
        "import json, warnings; warnings.simplefilter('ignore')\n"
        "from adaptarm.output.paths import scenario_path\n"
        "from adaptarm.scenario import build, scenarios\n"
        "from adaptarm.studies.experiments import kim_shin1983 as ks\n"
        "ov = {**ks.VARIANTS[ks.STABILITY_VARIANT][2], **ks.scaled_gains(3.0), "
        "'simulation.sample_period_s': 0.001}\n"
        "s = build.build(scenarios.load(scenario_path(ks.COMMANDS['step'][0]), ov))\n"
        "res = s.run()\n"
        "print(json.dumps([s.controller.q_design_rad.tolist(), s.controller.K_y.tolist(), "
        "res.metrics()['max_abs_tracking_error_deg'], res.q[-1].tolist()]))\n"
    )
    outs = {}
    for kernel in ("Prescott", "Haswell"):  # SSE3 and AVX2: every x86-64 CPU here has both
        env = {**__import__("os").environ, "OPENBLAS_CORETYPE": kernel}
        res = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300
        )
        assert res.returncode == 0, res.stderr
        outs[kernel] = json.loads(res.stdout.strip().splitlines()[-1])
    assert outs["Prescott"] == outs["Haswell"]
    r = robots.get("puma600")
    assert outs["Haswell"][0] == list(0.5 * (r.poses["flat"] + r.poses["raised"]))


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
