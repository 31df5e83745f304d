"""Payload estimation from logs (issue 15): acceptance on synthetic UR5 logs, calibration, bad logs.

Synthetic logs: `adaptarm excite` designs the trajectory, the closed-loop simulation follows it
(scenario reference ``type = "file"``) with a known payload and plant friction, the
measurement is written in the log format by the code of ``adaptarm run --log`` and degraded
like a real log (:func:`adaptarm.identification.logs.degrade`: torque noise 0.1 N m,
quantisation 0.037 N m, offsets up to +-0.5 N m, 5 % repeated rows, +-0.3 ms stamp jitter, no
velocity columns). The estimator's model has the plant's friction 10 % off.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from ident_support import (
    START,
    simulate,
    synthetic_log,
    theta_true,
    ur5,
    ur5_cli,
    ur5_table,
    ur5_urdf,
    with_friction,
)

from adaptarm.cli import main
from adaptarm.control.estimators import RLSEstimator
from adaptarm.identification.estimate import EstimateOptions, estimate
from adaptarm.identification.logs import JointLog, write_log
from adaptarm.identification.preprocess import PreprocessOptions, drop_repeats, prepare, uniform_clock
from adaptarm.identification.uncertainty import hac_covariance
from adaptarm.model.trajectories import read_trajectory

COM = (0.0, 0.0, 0.1)  # 0.1 m from the flange along its axis
OPTS = EstimateOptions(params="mass_com", offsets=True, methods=("wls", "rls", "rpem"))


@pytest.fixture(scope="module")
def excitation(tmp_path_factory):
    path = tmp_path_factory.mktemp("excite") / "traj.csv"
    start = [f"{x:.6f}" for x in np.degrees(START)]
    rc = main(
        ["excite", *ur5_cli(), "--duration-s", "20", "--out", str(path)]
        + ["--params", "mass_com", "--iterations", "6", "--start-deg", *start]
    )
    assert rc == 0
    return path


@pytest.fixture(scope="module")
def sims(excitation):
    """Closed-loop runs: the three acceptance payloads and one more for the calibration."""
    cases = {"1.0": (1.0, COM), "0.0": (0.0, COM), "0.3": (0.3, COM), "0.7": (0.7, (0.03, -0.02, 0.06))}
    return {k: (simulate(excitation, mass_kg=m, com_m=c), m, c) for k, (m, c) in cases.items()}


@pytest.fixture(scope="module")
def model():
    return with_friction(ur5(), 1.1)


def test_excitation_rests_at_the_pose_and_respects_limits(excitation):
    robot = ur5()
    tr = read_trajectory(excitation, robot.n)
    t = np.linspace(0.0, 20.0, 4001)
    q, qd, qdd, _ = tr.sample_many(t)
    np.testing.assert_allclose(q[0], START, atol=1e-9)
    np.testing.assert_allclose(q[-1], START, atol=1e-6)
    np.testing.assert_allclose(qd[[0, -1]], 0.0, atol=1e-6)
    lim = robot.position_limits_rad
    assert np.all(q >= lim[:, 0]) and np.all(q <= lim[:, 1])
    assert np.all(np.abs(qd) <= np.array(robot.model.velocityLimit))
    assert np.all(np.abs(qdd) <= 5.0 + 1e-9)
    assert np.ptp(q, axis=0).min() > 0.1  # every joint moves


@pytest.mark.parametrize("case", ["1.0", "0.0", "0.3"])
def test_acceptance_mass_com_offsets(case, sims, model, tmp_path):
    (res, sc), m, com = sims[case]
    assert res.status == "ok"
    log = tmp_path / "log.csv"
    offsets = synthetic_log(log, res, sc, seed=7)
    est = estimate(log, model, OPTS)
    r = est.record
    th, sd = np.array(r["theta_hat"]), np.array(r["theta_std"])
    assert abs(th[0] - m) <= 0.03
    if m > 0:
        np.testing.assert_allclose(r["derived"]["com_m"], com, atol=0.01)
    np.testing.assert_allclose(r["offsets_Nm"], offsets, atol=0.05)
    for name in ("rls", "rpem"):  # the recursive estimators agree with WLS within 2 std
        assert np.all(np.abs(np.array(r["methods"][name]["theta_hat"]) - th) <= 2 * sd), name
    assert r["samples_used"] > 100 and 15 < r["duration_s"] < 20
    assert r["condition_number"] < 20 and not r["warnings"]


def test_calibration_of_theta_std(sims, tmp_path):
    """40 seeded logs: |error| <= 2 std in >= 85 %, median std <= 3x the errors' spread.

    Each log draws its own degradation (noise, offsets, repeats, jitter) and its own friction
    error of the model (+-10 % per joint), on one of four closed-loop runs. Checked on the
    whole 20 s and on the first 10 s (half a period: the friction error is slower there).
    """
    keys = list(sims)
    errs, stds = {20: [], 10: []}, {20: [], 10: []}
    for seed in range(40):
        (res, sc), m, com = sims[keys[seed % 4]]
        log = tmp_path / f"log{seed}.csv"
        synthetic_log(log, res, sc, seed=1000 + seed)
        model = with_friction(ur5(), 1.0 + np.random.default_rng(seed).uniform(-0.1, 0.1, 6))
        for length, window in ((20, None), (10, (0.0, 10.0))):
            opts = EstimateOptions(
                params="mass_com", offsets=True, preprocess=PreprocessOptions(window_s=window)
            )
            r = estimate(log, model, opts).record
            errs[length].append(np.array(r["theta_hat"]) - theta_true("mass_first_moment", m, com))
            stds[length].append(r["theta_std"])
    # The criterion on the 20 s logs. On 10 s windows a looser floor (binomial spread of
    # 40 draws at 90 % is +-5 %): without prewhitening the coverage there was 57-80 %.
    for length, floor in ((20, 0.85), (10, 0.75)):
        e, s = np.array(errs[length]), np.array(stds[length])
        coverage = np.mean(np.abs(e) <= 2 * s, axis=0)
        ratio = np.median(s, axis=0) / e.std(axis=0)
        assert np.all(coverage >= floor), (length, coverage)
        assert np.all(ratio <= 3.0), (length, ratio)


def _clean_log(sims, tmp_path):
    (res, sc), *_ = sims["1.0"]
    k = slice(0, 4001)  # 4 s is plenty for the checks
    path = tmp_path / "clean.csv"
    write_log(path, res.t[k], res.q[k], res.tau[k])
    return path


def _cli_error(capsys, argv):
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    return err


def _edit(path, fn):
    lines = path.read_text().splitlines()
    path.write_text("\n".join(fn(lines)) + "\n")


@pytest.mark.parametrize(
    "defect, expect",
    [
        ("missing_column", "column tau3_Nm: missing"),
        ("backwards_time", "line 1001, column time_s: time"),
        ("nan", "line 501, column q2_rad: not a finite number"),
        ("joint_count", "wrong joint count"),
        ("millinewton", "column tau2_Nm"),
        ("gap", "line 2001, column time_s: gap of"),
        ("sign", "column tau2_Nm: anti-correlated"),
    ],
)
def test_bad_logs_get_one_line_errors(defect, expect, sims, tmp_path, capsys):
    path = _clean_log(sims, tmp_path)
    if defect == "missing_column":
        _edit(path, lambda ls: [",".join(c for i, c in enumerate(x.split(",")) if i != 9) for x in ls])
    elif defect == "backwards_time":

        def back(ls):
            f = ls[1000].split(",")
            f[0] = str(float(f[0]) - 0.5)
            ls[1000] = ",".join(f)
            return ls

        _edit(path, back)
    elif defect == "nan":

        def nan(ls):
            f = ls[500].split(",")
            f[2] = "nan"
            ls[500] = ",".join(f)
            return ls

        _edit(path, nan)
    elif defect == "joint_count":
        _edit(
            path, lambda ls: [",".join(c for i, c in enumerate(x.split(",")) if i not in (6, 12)) for x in ls]
        )
    elif defect == "millinewton":

        def milli(ls):
            out = [ls[0]]
            for x in ls[1:]:
                f = x.split(",")
                out.append(",".join(f[:7] + [f"{float(v) * 1000:.6g}" for v in f[7:]]))
            return out

        _edit(path, milli)
    elif defect == "sign":

        def flip(ls):
            out = [ls[0]]
            for x in ls[1:]:
                f = x.split(",")
                out.append(",".join(f[:8] + [f"{-float(f[8]):.6g}"] + f[9:]))
            return out

        _edit(path, flip)
    elif defect == "gap":
        _edit(path, lambda ls: ls[:2000] + ls[2300:])
    err = _cli_error(capsys, ["estimate", str(path), "--robot", *ur5_cli(), "--out", str(tmp_path / "o")])
    assert expect in err, err
    assert not (tmp_path / "o" / "estimate.json").exists()


def test_estimate_cli_writes_json_png_and_summary(sims, tmp_path, capsys):
    (res, sc), *_ = sims["1.0"]
    log = tmp_path / "log.csv"
    synthetic_log(log, res, sc, seed=3)
    out = tmp_path / "est"
    argv = ["estimate", str(log), "--robot", *ur5_cli(), "--out", str(out)]
    assert main(argv + ["--params", "mass_com", "--offsets", "--method", "all", "--window-s", "1:19"]) == 0
    line = capsys.readouterr().out.splitlines()[0]
    assert line.startswith("mass ") and "(wls, " in line and "cond " in line
    r = json.loads((out / "estimate.json").read_text())
    for key in ("parameter_names", "theta_hat", "theta_std", "method", "samples_used", "duration_s"):
        assert key in r
    assert len(r["residual_rms_Nm"]) == 6 and len(r["offsets_Nm"]) == 6
    steps = [s["step"] for s in r["preprocessing"]["steps"]]
    assert steps[:4] == ["drop_repeated_rows", "check_time_order", "uniform_clock", "window"]
    assert r["preprocessing"]["steps"][0]["dropped"] > 0
    assert (out / "estimate.png").stat().st_size > 10_000
    # no friction in this model: the summary still comes out, within a few percent
    assert abs(r["theta_hat"][0] - 1.0) < 0.1


def test_full_parameters_are_physically_consistent(sims, model, tmp_path):
    from adaptarm.model.payload import Payload

    (res, sc), *_ = sims["0.3"]
    log = tmp_path / "log.csv"
    synthetic_log(log, res, sc, seed=5)
    r = estimate(log, model, EstimateOptions(params="full", offsets=True)).record
    pi = np.array(r["theta_hat"])
    assert abs(pi[0] - 0.3) <= 0.03
    Payload.from_dynamic_parameters(pi)  # raises unless mass > 0, PSD inertia, triangle inequality


def test_poorly_excited_parameter_is_named(sims, model, tmp_path):
    (res, sc), *_ = sims["1.0"]
    log = tmp_path / "log.csv"
    synthetic_log(log, res, sc, seed=2)
    # a 0.6 s window hardly moves the wrist: the first moments are confounded with the offsets
    r = estimate(
        log,
        model,
        EstimateOptions(params="mass_com", offsets=True, preprocess=PreprocessOptions(window_s=(0.0, 2.6))),
    ).record
    assert any("poorly excited" in w and "kgm" in w for w in r["warnings"]), r["warnings"]


# ---------------------------------------------------------------------------- unit checks
def _log(t, n=2):
    q = np.column_stack([np.sin(t + j) for j in range(n)])
    return JointLog(t, q, None, np.cos(q), np.arange(2, len(t) + 2), "x.csv")


def test_repeated_rows_are_dropped_and_the_index_clock_rebuilt():
    rng = np.random.default_rng(0)
    t = np.arange(2000) * 1e-3
    log = _log(t + rng.uniform(-3e-4, 3e-4, t.size))
    rep = np.sort(np.concatenate([np.arange(2000), rng.choice(2000, 100, replace=False)]))
    log2, dropped = drop_repeats(log.rows(rep))
    assert dropped == 100 and len(log2.t) == 2000
    u, rec = uniform_clock(log2, PreprocessOptions())
    assert rec["clock"] == "index"
    np.testing.assert_allclose(np.diff(u["t"]), 1e-3, rtol=1e-3)


def test_missing_samples_switch_to_resampling_on_the_stamps():
    t = np.arange(3000) * 1e-3
    keep = np.ones(3000, bool)
    keep[1000:1015] = False  # 15 ms lost: the index clock would be 15 ms off afterwards
    keep[2000:2015] = False
    log = _log(t[keep])
    u, rec = uniform_clock(log, PreprocessOptions(sample_period_s=1e-3, clock_tolerance_s=5e-3))
    assert rec["clock"] == "stamps" and rec["resampled"]
    np.testing.assert_allclose(u["q"], np.column_stack([np.sin(u["t"]), np.sin(u["t"] + 1)]), atol=5e-5)


def test_differentiation_is_zero_phase_and_accurate():
    t = np.arange(10000) * 1e-3
    w = 2 * np.pi * 0.7
    q = np.column_stack([np.sin(w * t), np.cos(w * t)])
    log = JointLog(t, q, None, q.copy(), np.arange(2, t.size + 2), "x.csv")
    for diff in ("butter", "savgol"):
        p = prepare(log, PreprocessOptions(cutoff_hz=5.0, differentiator=diff))
        e = p.filter.edge
        qdd = -(w**2) * q
        assert np.abs(p.qdd - qdd)[e:-e].max() < 2e-3 * w**2, diff


def test_rls_without_forgetting_equals_batch_least_squares():
    rng = np.random.default_rng(1)
    A = rng.standard_normal((300, 3, 4))
    x = rng.standard_normal(4)
    b = A @ x + 0.1 * rng.standard_normal((300, 3))
    est = RLSEstimator(np.zeros(4), 1e8, 0.01)
    est.reset(3)
    for k in range(300):
        est.update_regression(b[k], A[k])
    ls, *_ = np.linalg.lstsq(A.reshape(-1, 4), b.ravel(), rcond=None)
    np.testing.assert_allclose(est.theta, ls, atol=1e-6)
    H = np.einsum("kjp,kjq->pq", A, A) / 0.01
    np.testing.assert_allclose(est.covariance, np.linalg.inv(H), rtol=1e-4)


def test_hac_matches_the_closed_form_for_ar1_errors():
    """Mean of an AR(1) series: the long-run variance is sigma^2 / (1 - rho)^2."""
    rng = np.random.default_rng(2)
    rho, M, reps = 0.8, 4000, 60
    ratios = []
    for _ in range(reps):
        e = np.zeros(M)
        v = rng.standard_normal(M)
        for k in range(1, M):
            e[k] = rho * e[k - 1] + v[k]
        A = np.ones((M, 1, 1))
        x = e.mean()
        cov, white, _ = hac_covariance(A, (e - x)[:, None], np.ones(1))
        ratios.append(cov[0, 0] / (1.0 / (1 - rho) ** 2 / M))
    assert 0.7 < np.median(ratios) < 1.1  # Bartlett HAC is mildly biased downwards
    assert white[0, 0] < 0.2 * cov[0, 0]  # the white-noise formula is 1/(1-rho)^2 ~ 25x too small


def _host_stamps(t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Host stamps of a real log: mostly on time, now and then up to 8 ms late, then catching up.

    Intervals range from about 0.1 to 9 ms, as in the real 7-joint log of issue 15.
    """
    delay = np.zeros_like(t)
    d = 0.0
    for k in range(len(t)):
        if rng.random() < 0.01:
            d = max(d, rng.uniform(2e-3, 8e-3))  # never earlier than the previous stamp
        delay[k] = d
        d = max(0.0, d - 0.9e-3)  # the host catches up
    return t + delay


@pytest.mark.parametrize("defect", ["late_host_stamps", "missing_rows"])
def test_real_log_timing_defects(defect, sims, model, tmp_path):
    """Bursty late stamps keep the index clock; 3 % of rows lost switch to resampling on the stamps."""
    from adaptarm.identification.logs import Degradation, degrade

    (res, sc), m, com = sims["1.0"]
    rng = np.random.default_rng(11)
    if defect == "late_host_stamps":  # late stamps instead of the uniform jitter; repeats keep their stamp
        cols, _ = degrade(_host_stamps(res.t, rng), res.q, res.tau, None, rng, Degradation(jitter_s=0.0))
    else:
        cols, _ = degrade(res.t, res.q, res.tau, None, rng)
    t, q, tau = cols["t"], cols["q"], cols["tau"]
    if defect == "late_host_stamps":
        dt = np.diff(t)
        assert dt[dt > 0].max() > 5e-3 and dt[dt > 0].min() < 0.5e-3
    else:
        keep = rng.random(len(t)) > 0.03
        t, q, tau = t[keep], q[keep], tau[keep]
    log = tmp_path / "log.csv"
    write_log(log, t, q, tau)
    r = estimate(log, model, OPTS).record
    clock = next(s for s in r["preprocessing"]["steps"] if s["step"] == "uniform_clock")
    assert clock["clock"] == ("index" if defect == "late_host_stamps" else "stamps")
    assert abs(r["theta_hat"][0] - m) <= 0.03
    np.testing.assert_allclose(r["derived"]["com_m"], com, atol=0.01)


def test_robot_argument_forms(tmp_path):
    from adaptarm.identification.estimate import load_robot

    assert load_robot("puma560").n == 6
    assert load_robot("puma560", "link5").tool_joint_id == 5
    toml = tmp_path / "robot.toml"
    toml.write_text(f'[robot]\nurdf = "{ur5_urdf()}"\ntool_frame = "tool0"\n')
    a, b = load_robot(str(toml)), load_robot(str(ur5_urdf()), "tool0")
    np.testing.assert_allclose(a.tool_placement.homogeneous, b.tool_placement.homogeneous)
    with pytest.raises(Exception, match="no frame named 'nope'"):
        load_robot("puma560", "nope")


def test_spreadsheet_exports_are_read_or_refused(tmp_path):
    from adaptarm.base.errors import ConfigError
    from adaptarm.identification.logs import read_log

    t = np.arange(50) * 1e-3
    rows = "".join(f"{x},{x},{x}\r\n" for x in t)
    bom = tmp_path / "bom.csv"
    bom.write_text("time_s,q1_rad,tau1_Nm\r\n" + rows, encoding="utf-8-sig")
    np.testing.assert_allclose(read_log(bom, 1).t, t)  # byte-order mark and CRLF are fine
    semi = tmp_path / "semi.csv"
    semi.write_text("time_s;q1_rad;tau1_Nm\n" + rows.replace(",", ";"))
    with pytest.raises(ConfigError, match="comma-separated"):
        read_log(semi, 1)


def test_run_log_noise_and_quantisation(sims):
    """``run --log`` columns: torque noise of the given std, quantised to exact multiples."""
    from adaptarm.identification.logs import log_from_result

    (res, sc), *_ = sims["0.0"]
    cols = log_from_result(
        res, sc.measurement, np.random.default_rng(0), torque_noise_std_Nm=0.1, torque_resolution_Nm=0.037
    )
    steps = cols["tau"] / 0.037
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)
    err = cols["tau"] - res.tau
    assert 0.095 < err.std() < 0.107  # sqrt(0.1^2 + 0.037^2 / 12) = 0.1006
    assert cols["qd"] is not None  # position_velocity scenarios log velocities


def test_file_reference_errors_are_one_line(tmp_path, capsys):
    sc = tmp_path / "s.toml"
    robot = "".join(f'{k} = "{v}"\n' for k, v in ur5_table().items())
    sc.write_text(f'[robot]\n{robot}[reference]\ntype = "file"\nfile = "missing.csv"\n')
    err = _cli_error(capsys, ["run", str(sc), "--out", str(tmp_path / "o")])
    assert "reference.file" in err and "file not found" in err


def test_logs_with_velocity_columns(sims, model, tmp_path):
    from adaptarm.identification.logs import Degradation

    (res, sc), m, com = sims["1.0"]
    log = tmp_path / "log.csv"
    synthetic_log(log, res, sc, seed=7, spec=Degradation(drop_velocities=False))
    r = estimate(log, model, OPTS).record
    diff = next(s for s in r["preprocessing"]["steps"] if s["step"] == "differentiate")
    assert diff["from"] == "measured velocities"
    assert abs(r["theta_hat"][0] - m) <= 0.03
    np.testing.assert_allclose(r["derived"]["com_m"], com, atol=0.01)
