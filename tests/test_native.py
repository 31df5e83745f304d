"""The native (C++) backend agrees with the Python reference, allocates nothing per step, and
falls back to python under ``auto`` when a scenario has no native twin."""

from __future__ import annotations

import math
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest

from adaptarm.base.errors import ConfigError
from adaptarm.output.paths import scenario_dir
from adaptarm.scenario import build, scenarios
from adaptarm.sim import native
from adaptarm.sim.verdict import is_failure
from adaptarm.studies import compare

pytestmark = pytest.mark.skipif(not native.available(), reason=native.IMPORT_ERROR)

REL_TOL = 1e-9
# An array whose every entry stays below this (SI units) is a quantity that is exactly zero in
# exact arithmetic, carried as rounding noise (e.g. Craig-Hsu-Sastry's mass estimate on a cell with
# no payload and a perfect model, ~1e-35 kg): it is compared against this scale, not its own.
ZERO_SCALE = 1e-12
NATIVE_CONTROLLERS = (
    "computed_torque",
    "computed_torque_oracle",
    "pd_gravity",
    "egeland",
    "slotine_li",
    "kim_shin",
    "craig_hsu_sastry",
)
# Metrics that are measurements of the machine, not of the simulation.
TIMING_KEYS = {"wall_time_s", "controller_step_median_us", "backend", "backend_reason"}


def _close(a, b, tol=REL_TOL) -> bool:
    """``|a - b| <= tol * max |a|`` everywhere: relative to the trajectory's (or list's) scale,
    so that entries that pass through zero are held to the same absolute bound; the scale is at
    least :data:`ZERO_SCALE`."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape:
        return False
    nan_a, nan_b = np.isnan(a), np.isnan(b)
    if not np.array_equal(nan_a, nan_b):
        return False
    if nan_a.all():
        return True
    scale = max(np.nanmax(np.abs(a)), np.nanmax(np.abs(b)), ZERO_SCALE)
    return bool(np.all(np.abs(a[~nan_a] - b[~nan_b]) <= tol * scale))


def _same_metrics(mp: dict, mn: dict) -> None:
    assert mp.keys() == mn.keys()
    for key in mp.keys() - TIMING_KEYS:
        a, b = mp[key], mn[key]
        if (
            isinstance(a, (list, tuple))
            and a
            and isinstance(a[0], (int, float))
            and not isinstance(a[0], bool)
        ):
            assert _close(a, b), key
        elif isinstance(a, float) and not isinstance(a, bool):
            assert math.isclose(a, b, rel_tol=REL_TOL) or (math.isnan(a) and math.isnan(b)), key
        else:
            assert a == b, key


def _both(sc: scenarios.Scenario):
    rp = build.build(sc.with_overrides({"simulation.backend": "python"})).run()
    rn = build.build(sc.with_overrides({"simulation.backend": "native"})).run()
    assert rp.meta["backend"] == "python" and rn.meta["backend"] == "native"
    return rp, rn


def _assert_equivalent(rp, rn) -> None:
    assert rp.status == rn.status and rp.message == rn.message
    for name in ("t", "q", "qd", "tau"):
        assert _close(getattr(rp, name), getattr(rn, name)), name
    assert rp.signals.keys() == rn.signals.keys()
    for name in rp.signals:
        assert _close(rp.signals[name], rn.signals[name]), name
    _same_metrics(rp.metrics(), rn.metrics())


# Every compare cell axis value appears with every native controller: each robot with each
# payload, the commands and measurement modes rotating through them (12 cells of the 72).
_CELLS = [
    compare.Cell(robot, payload, compare.COMMANDS[(i + j) % 3], compare.MEASUREMENTS[(i + j) % 2])
    for i, robot in enumerate(compare.ROBOT_MOVES)
    for j, payload in enumerate(compare.PAYLOADS)
]


@pytest.mark.parametrize("controller", NATIVE_CONTROLLERS)
def test_compare_scenarios_native_equals_python(controller):
    """scenarios/compare/*: whole q, qd, tau and signal logs and every metric to 1e-9 relative."""
    warnings.filterwarnings("ignore", message=r".*published value kept.*")
    for cell in _CELLS:
        sc = compare.cell_scenario(cell, controller)
        rp, rn = _both(sc)
        assert not is_failure(rp.status), cell
        _assert_equivalent(rp, rn)


def _custom(**over) -> scenarios.Scenario:
    raw = {
        "name": "native-check",
        "robot": {"name": "puma560"},
        "payload": {"mass_kg": 1.0, "pickup_s": 0.2},
        "controller": {"type": "computed_torque"},
        "reference": {
            "type": "quintic",
            "t_start_s": 0.0,
            "move_time_s": 0.5,
            "start_deg": compare.ROBOT_MOVES["puma560"][0],
            "target_deg": compare.ROBOT_MOVES["puma560"][1],
        },
        "measurement": {"mode": "position_velocity"},
        "simulation": {"duration_s": 0.6, "sample_period_s": 0.002, "plant_step_s": 0.0005},
    }
    for key, val in over.items():
        sec, k = key.split(".", 1)
        raw.setdefault(sec, {})[k] = val
    return scenarios.from_dict(raw)


@pytest.mark.parametrize(
    "over",
    [
        {
            "robot.friction": {
                "model": "viscous_coulomb",
                "viscous_Nms_per_rad": 2.0,
                "coulomb_Nm": 1.0,
                "coulomb_smoothing_rad_s": 0.05,
            }
        },
        {
            "robot.friction": {
                "model": "sigmoid",
                "sigmoid_a_Nm": 1.0,
                "sigmoid_b_s_per_rad": 5.0,
                "sigmoid_c_rad_s": 0.02,
            }
        },
        {
            "measurement.mode": "position",
            "measurement.position_noise_std_rad": 1e-4,
            "measurement.position_resolution_rad": 1e-4,
            "controller.type": "pd_gravity",
        },
        {"simulation.torque_limits": "clip", "reference.type": "step", "reference.t_step_s": 0.05},
        {
            "simulation.torque_limits": "off",
            "simulation.pre_roll_s": 0.1,
            "controller.type": "computed_torque_oracle",
        },
    ],
    ids=["viscous_coulomb", "sigmoid", "position_only_noise", "clip", "off_preroll"],
)
def test_plant_options_native_equals_python(over):
    """Friction models, torque limits, position-only measurement with noise, pre-roll."""
    rp, rn = _both(_custom(**over))
    _assert_equivalent(rp, rn)
    if over.get("simulation.torque_limits") == "clip":
        assert rp.metrics()["torque_limit_exceeded"]  # the clip branch ran


@pytest.mark.parametrize(
    "over",
    [
        {"controller.mode": "position", "estimator.parameters": "mass"},
        {
            "controller.mode": "position",
            "controller.prediction": "exact",
            "estimator.parameters": "full",
            "estimator.theta0": [0.0] * 10,
        },
        {
            "controller.mode": "position_velocity",
            "estimator.parameters": "mass_first_moment",
            "estimator.theta0": [0.0] * 4,
            "estimator.dead_zone": 1e-3,
            "estimator.theta_min": [0.0, -1.0, -1.0, -1.0],
            "estimator.theta_max": [1.5, 1.0, 1.0, 1.0],
            "estimator.trace_limit": 2.0,
        },
        {
            "controller.mode": "position_velocity",
            "estimator.parameters": "full",
            "estimator.theta0": [0.0] * 10,
            "measurement.position_noise_std_rad": 1e-5,
            "estimator.P0": 1e-4,
            "estimator.W": 1e-2,
            "measurement.velocity_noise_std_rad_s": 1e-3,
        },
    ],
    ids=["p_mass", "p_full_exact", "pv_p4_bounds_deadzone", "pv_full_noise"],
)
def test_egeland_native_equals_python(over):
    """Egeland + RPEM: both modes, p = 1, 4, 10, both predictors, the estimator's safeguards."""
    rp, rn = _both(_custom(**{"controller.type": "egeland", **over}))
    assert not is_failure(rp.status) and "theta_hat" in rn.signals and "theta_true" in rn.signals
    _assert_equivalent(rp, rn)


@pytest.mark.parametrize(
    "over",
    [
        {"estimator.parameters": "mass"},
        {
            "estimator.parameters": "full",
            "estimator.theta0": [0.0] * 10,
            "estimator.project": False,
            "measurement.mode": "position",
        },
        # The full map with its inertia projection, from an infeasible theta0 (projected at reset).
        {
            "estimator.parameters": "full",
            "estimator.theta0": [1.0, 0.0, 0.0, 0.0, -0.1, 0.0, 0.1, 0.0, 0.0, 0.5],
            "estimator.gamma": 5.0,
        },
    ],
    ids=["p1", "p10_position_only", "p10_projected"],
)
def test_slotine_li_native_equals_python(over):
    rp, rn = _both(_custom(**{"controller.type": "slotine_li", **over}))
    assert not is_failure(rp.status) and "theta_hat" in rn.signals
    _assert_equivalent(rp, rn)


# The overload matrix's clipped cases (docs/egeland1987.md): the Panda far over its rated load
# (cut at 1 s: past it the clipped, diverging estimate amplifies rounding ~10x per 0.1 s on both
# backends alike) and egeland3's clipped paper rows, each under every estimator.clipped_torque.
_CLIPPED_CASES = {
    "panda_15kg": ("panda, 15 kg (rated 3 kg)", {"simulation.duration_s": 1.0}),
    "egeland3_position": ("egeland3, position (paper), torque clipped", {}),
    "egeland3_position_velocity": ("egeland3, position+velocity (paper), torque clipped", {}),
}


@pytest.mark.parametrize("mode", ["freeze", "applied", "ignore"])
@pytest.mark.parametrize("case", sorted(_CLIPPED_CASES))
def test_clipped_torque_modes_native_equals_python(case, mode):
    """Issue 23 item 2, 26 item 5: every estimator.clipped_torque mode runs on the native twin
    (auto picks it, no fallback) and agrees with Python in theta, P, q, tau and every metric."""
    from adaptarm.studies.experiments.egeland1987 import overload_cases

    name, over = _CLIPPED_CASES[case]
    sc = overload_cases()[name].with_overrides({"estimator.clipped_torque": mode, **over})
    assert sc.simulation.torque_limits == "clip"
    setup = build.build(sc)
    assert setup.controller.clipped_torque == mode
    auto = setup.run()
    assert auto.meta["backend"] == "native" and auto.meta["backend_reason"] is None
    rp, rn = _both(sc)
    assert rp.metrics()["torque_limit_exceeded"]  # the clipped branch ran
    assert {"theta_hat", "P_diag"} <= rn.signals.keys()
    _assert_equivalent(rp, rn)


@pytest.mark.parametrize("mode", ["freeze", "ignore"])
@pytest.mark.parametrize("controller", ["slotine_li", "craig_hsu_sastry"])
def test_gradient_laws_clipped_native_equals_python(controller, mode):
    """The gradient laws' clipped_torque (freeze, their default, or ignore) on a clipped step: native under auto."""
    sc = _custom(
        **{
            "controller.type": controller,
            "simulation.torque_limits": "clip",
            "reference.type": "step",
            "reference.t_step_s": 0.05,
            "estimator.clipped_torque": mode,
        }
    )
    assert build.build(sc).controller.freeze_while_clipped == (mode == "freeze")
    assert build.run(sc).meta["backend"] == "native"
    rp, rn = _both(sc)
    assert rp.metrics()["torque_limit_exceeded"]
    _assert_equivalent(rp, rn)


def test_divergence_is_reported_identically():
    sc = _custom(
        **{"controller.kp_per_s2": 1e9, "controller.kd_per_s": 1e2, "simulation.torque_limits": "off"}
    )
    rp, rn = _both(sc)
    assert rp.status == "diverged"
    _assert_equivalent(rp, rn)


def test_auto_falls_back_and_says_why(tmp_path):
    """A scenario whose controller has no native twin (here one registered by the user) runs on
    python under auto; metrics say so, and backend = native refuses it."""
    from adaptarm.control.controllers import computed_torque
    from adaptarm.scenario.registry import register_controller, unregister_controller

    class UserCT(computed_torque.ComputedTorque):
        pass

    def build_user(ctx, cfg):
        return UserCT(ctx.robot, kp_per_s2=400.0, kd_per_s=40.0)

    register_controller("user_ct", computed_torque.ComputedTorqueConfig, build_user)
    try:
        sc = _custom(
            **{"controller.type": "user_ct", "simulation.duration_s": 0.05, "payload.pickup_s": 0.02}
        )
        assert sc.simulation.backend == "auto"
        m = build.run(sc).metrics()
        assert m["backend"] == "python"
        assert "UserCT" in m["backend_reason"] and "no native twin" in m["backend_reason"]
        with pytest.raises(ConfigError, match="simulation.backend"):
            build.run(sc.with_overrides({"simulation.backend": "native"}))
    finally:
        unregister_controller("user_ct")
    m = build.run(_custom(**{"simulation.duration_s": 0.05, "payload.pickup_s": 0.02})).metrics()
    assert m["backend"] == "native" and m["backend_reason"] is None


def test_paper_scenarios_say_which_backend_auto_picks():
    """scenarios/*.toml: each one's auto choice; those with a twin are checked for equivalence."""
    for path in sorted(scenario_dir().glob("*.toml")):
        setup = build.build(scenarios.load(path))
        reason = native.unsupported_reason(setup.plant, setup.controller)
        if reason is None:
            rp, rn = _both(scenarios.load(path))
            _assert_equivalent(rp, rn)
        else:
            assert "no native twin" in reason or "mimic" in reason or "nq != nv" in reason, (path, reason)


def test_cli_metrics_json_records_backend(tmp_path):
    import json

    from adaptarm.cli import main

    path = tmp_path / "s.toml"
    path.write_text(
        'name = "b"\n[robot]\nname = "puma560"\n[controller]\ntype = "pd_gravity"\n'
        "[simulation]\nduration_s = 0.05\n"
    )
    assert main(["run", str(path), "--out", str(tmp_path / "run")]) == 0
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["backend"] == "native" and m["backend_reason"] is None


def test_allocation_counter_binary(tmp_path):
    """cpp/tests/alloc_test.cpp: 1000 steps of each native controller (and RK4) allocate nothing."""
    import adaptarm_native

    from adaptarm.model import robots

    exe = Path(adaptarm_native._core.__file__).parent / "bin" / "alloc_test"
    model = tmp_path / "puma560.txt"
    model.write_text(robots.get("puma560").model.saveToString())
    out = subprocess.run([str(exe), str(model)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    lines = [ln for ln in out.stdout.splitlines() if "1000 steps" in ln]
    assert len(lines) >= 5 and all(ln.endswith(" 0 allocations") for ln in lines), out.stdout
    assert "counter probe: 0 " not in out.stdout  # the counter sees an allocation when there is one


@pytest.mark.parametrize("name", ["egeland-load-change", "egeland-position"])
def test_cpp_example_runs_the_egeland_scenario(tmp_path, name):
    """cpp/examples/egeland_example.cpp runs the scenario with the C++ library alone (inputs from
    adaptarm.sim.native.write_case) and prints the same final estimate as the Python backend."""
    import adaptarm_native

    sc = scenarios.load(scenario_dir() / f"{name}.toml")
    rp = build.build(sc.with_overrides({"simulation.backend": "python"})).run()
    native.export_case(build.build(sc), tmp_path / "case")
    exe = Path(adaptarm_native._core.__file__).parent / "bin" / "egeland_example"
    out = subprocess.run([str(exe), str(tmp_path / "case")], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    lines = dict(ln.split(" ", 1) for ln in out.stdout.splitlines())
    theta = [float(x) for x in lines["theta_hat_final"].split()]
    m = rp.metrics()
    assert _close(theta, m["theta_hat_final"])
    assert [float(x) for x in lines["theta_true_final"].split()] == m["theta_true"]
    assert lines["status"] == f"ok samples {m['samples']}"


def test_information_tracking_native_equals_python():
    """The identifiability experiment's accumulated information (p x p) on both backends."""
    sc = scenarios.load(scenario_dir() / "egeland-puma560-p4.toml").with_overrides(
        {"simulation.duration_s": 1.0}
    )
    out = {}
    for backend in ("python", "native"):
        setup = build.build(sc.with_overrides({"simulation.backend": backend}))
        setup.controller.estimator.track_information = True
        out[backend] = setup.run()
    assert out["native"].meta["backend"] == "native"
    assert out["native"].signals["information"].shape == (out["native"].t.size, 4, 4)
    _assert_equivalent(out["python"], out["native"])


@pytest.mark.parametrize(
    "over",
    [
        {"estimator.forgetting": 0.95},
        {
            "controller.mode": "position",
            "estimator.parameters": "mass_first_moment",
            "estimator.theta0": [0.0] * 4,
            "estimator.forgetting": 0.99,
            "measurement.position_noise_std_rad": 1e-5,
        },
        {
            "controller.mode": "position_velocity",
            "estimator.parameters": "full",
            "estimator.theta0": [0.0] * 10,
            "estimator.forgetting": 1.0,
            "estimator.P0": 1e-3,
        },
    ],
    ids=["pv_mass", "p_p4_noise", "pv_full_no_forgetting"],
)
def test_egeland_rls_native_equals_python(over):
    """Egeland's predictor feeding recursive least squares (adaptarm.control.estimators.rls)."""
    sc = _custom(**{"controller.type": "egeland", "estimator.type": "rls", **over})
    rp, rn = _both(sc)
    assert not is_failure(rp.status) and "P_diag" in rn.signals
    _assert_equivalent(rp, rn)
    assert build.run(sc).metrics()["backend"] == "native"  # auto picks the twin


# Kim-Shin's full-matrix adaptation with gains it survives (the paper's diverge in the pre-roll).
KIM_SHIN_FULL_MATRICES = {
    "controller.decoupled": False,
    "controller.F": [[200.0, 10.0, 0.0], [10.0, 200.0, 0.0], [0.0, 0.0, 150.0]],
    "controller.N": [[1.0, 0.1, 0.0], [0.1, 1.0, 0.0], [0.0, 0.0, 1.0]],
    "controller.M": 200.0,
    "controller.F_prime": 1.0,
    "controller.M_prime": 1.0,
}


def _kim_shin(**over) -> scenarios.Scenario:
    """A short Kim-Shin run on puma600 through the reference model (the paper's set-up)."""
    base = scenarios.load(scenario_dir() / "kim-shin-step.toml")
    return base.with_overrides(
        {"simulation.duration_s": 0.6, "simulation.pre_roll_s": 0.3, "payload.mass_kg": 2.5, **over}
    )


@pytest.mark.parametrize(
    "over",
    [
        {},
        {"measurement.mode": "position", "measurement.position_noise_std_rad": 1e-5},
        {
            "controller.F": [1000.0, 2000.0, 3000.0],
            "controller.N": [1.0, 2.0, 0.5],
            "controller.M_prime": 0.0,
        },
        # Full matrices (with the paper's gains this diverges in the pre-roll on both backends).
        KIM_SHIN_FULL_MATRICES,
        {"simulation.torque_limits": "clip", "reference.command": "ramp", "reference.ramp_time_s": 0.3},
    ],
    ids=["step", "position_only_noise", "per_joint_gains", "full_matrices", "ramp_clip"],
)
def test_kim_shin_native_equals_python(over):
    """Kim-Shin AMFC: decoupled and full-matrix adaptation, both measurement modes, per-joint gains."""
    rp, rn = _both(_kim_shin(**over))
    assert not is_failure(rp.status) and "dK_p" in rn.signals
    _assert_equivalent(rp, rn)


@pytest.mark.parametrize(
    "over",
    [
        {"estimator.parameters": "mass"},
        {
            "estimator.parameters": "mass_first_moment",
            "estimator.theta0": [0.0] * 4,
            "estimator.gamma": 0.2,
            "measurement.mode": "position",
        },
        # The full map with its inertia projection, from an infeasible theta0.
        {
            "estimator.parameters": "full",
            "estimator.theta0": [1.0, 0.0, 0.0, 0.0, -0.1, 0.0, 0.1, 0.0, 0.0, 0.5],
            "estimator.gamma": 5.0,
            "measurement.position_noise_std_rad": 1e-5,
        },
        # (From theta0 = 0 the full map diverges on both backends: no mass, a free first moment.)
        {
            "estimator.parameters": "full",
            "estimator.theta0": [1.0, 0.0, 0.0, 0.0, 0.01, 0.0, 0.01, 0.0, 0.0, 0.01],
            "estimator.gamma": 0.05,
            "estimator.project": False,
        },
    ],
    ids=["p1", "p4_position_only", "p10_projected_noise", "p10_unprojected"],
)
def test_craig_hsu_sastry_native_equals_python(over):
    gains = {"controller.kp_per_s2": 400.0, "controller.kd_per_s": 40.0, "controller.lambda_per_s": 10.0}
    rp, rn = _both(_custom(**{"controller.type": "craig_hsu_sastry", **gains, **over}))
    assert not is_failure(rp.status) and "qdd_est" in rn.signals
    _assert_equivalent(rp, rn)


def test_craig_hsu_sastry_raw_acceleration_native_equals_python():
    """acceleration_filter_cutoff_hz = None (the raw backward difference), built directly."""
    from adaptarm.control.controllers.baselines import CraigHsuSastry
    from adaptarm.model import robots
    from adaptarm.model.payload import ParameterMap, Payload
    from adaptarm.model.trajectories import SumOfSines
    from adaptarm.sim import loop

    robot = robots.get("puma560")
    plant = robot.with_payload(Payload.point_mass(1.0))
    ref = SumOfSines(np.zeros(6), np.full(6, 0.2), (0.3, 0.7))
    out = {}
    for backend in ("python", "native"):
        ctrl = CraigHsuSastry(
            robot, ParameterMap.for_kind("mass"), gamma=2.0, acceleration_filter_cutoff_hz=None
        )
        out[backend] = loop.simulate(plant, ctrl, ref, duration_s=0.3, sample_period_s=1e-3, backend=backend)
    assert out["native"].meta["backend"] == "native"
    _assert_equivalent(out["python"], out["native"])


def test_projection_native_equals_python():
    """The full map's inertia projection moves an infeasible estimate the same way on both backends:
    checked through Slotine-Li's reset (theta0 projected) on the first logged sample."""
    from adaptarm.control.estimators import PhysicalProjection
    from adaptarm.model.payload import ParameterMap

    bad = np.array([1.0, 0.0, 0.0, 0.0, -0.1, 0.0, 0.1, 0.0, 0.0, 0.5])
    projected = PhysicalProjection(ParameterMap.for_kind("full"))(bad.copy())
    assert not np.allclose(projected, bad)  # the eigen-decomposition branch runs
    sc = _custom(
        **{
            "controller.type": "slotine_li",
            "estimator.parameters": "full",
            "estimator.theta0": bad.tolist(),
            "estimator.gamma": 1e-12,
            "simulation.duration_s": 0.01,
            "payload.pickup_s": 0.005,
        }
    )
    rp, rn = _both(sc)
    assert _close(rn.signals["theta_hat"][0], projected, 1e-9)
    _assert_equivalent(rp, rn)


def test_export_case_refuses_what_the_example_cannot_run(tmp_path):
    """The C++ example reads computed torque, PD + gravity and Egeland + RPEM: anything else is a
    clear error before a file is written."""
    with pytest.raises(ConfigError, match="export_case"):
        native.export_case(build.build(_kim_shin()), tmp_path / "case")
    assert not (tmp_path / "case").exists()
