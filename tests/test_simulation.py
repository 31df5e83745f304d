"""The sampled-data simulator: energy, MuJoCo agreement, timing rules, noise, events."""

import numpy as np
import pytest

from adaptarm.base.errors import ConfigError
from adaptarm.control.controllers.computed_torque import ComputedTorque
from adaptarm.model import robots
from adaptarm.model.payload import Payload
from adaptarm.model.trajectories import Hold, Quintic
from adaptarm.sim.loop import simulate
from adaptarm.sim.measurement import MeasurementModel, PayloadEvent
from adaptarm.sim.plant import Plant

DEG = np.pi / 180


class ZeroTorque:
    name = "zero"

    def __init__(self):
        self.signals = {}

    def reset(self, t_s, measurement, sample_period_s):
        self.tau = np.zeros(len(measurement.q))

    def step(self, t_s, measurement, reference):
        return self.tau


class ConstantTorque(ZeroTorque):
    name = "constant"

    def __init__(self, tau):
        super().__init__()
        self.value = np.asarray(tau, float)

    def step(self, t_s, measurement, reference):
        return self.value


@pytest.mark.parametrize("name", ["puma600", "egeland3", "puma560"])
def test_unforced_plant_conserves_energy(name):
    robot = robots.get(name)
    q0 = (
        robot.poses["flat"]
        if "flat" in robot.poses
        else np.array(robot.poses.get("start", robot.poses.get("qn")))
    )
    res = simulate(
        robot,
        ZeroTorque(),
        Hold(q0),
        duration_s=5.0,
        sample_period_s=1e-3,
        plant_step_s=2.5e-4,
        q0_rad=q0 + 0.3,
        qd0_rad_s=np.full(robot.n, 0.5),
    )
    e = np.array([robot.energy(q, v) for q, v in zip(res.q, res.qd, strict=True)])
    scale = max(abs(e[0]), float(np.max(np.abs(e - e.mean()))) + 1e-9, 1.0)
    assert "diverged" not in res.flags  # it swings freely: tracking_failed against the Hold
    assert np.max(np.abs(e - e[0])) / scale < 1e-8


def test_plant_agrees_with_mujoco():
    mujoco = pytest.importorskip("mujoco")
    from adaptarm.tools.mujoco_export import to_mjcf

    robot = robots.get("puma600").with_payload(Payload.point_mass(2.5))
    h = 1e-3
    mj_model = mujoco.MjModel.from_xml_string(to_mjcf(robot, timestep_s=h))
    mj = mujoco.MjData(mj_model)
    rng = np.random.default_rng(3)
    for _ in range(5):  # accelerations at random states
        q, v, tau = rng.uniform(-2, 2, 3), rng.normal(size=3), rng.normal(size=3) * 20
        mj.qpos[:], mj.qvel[:], mj.qfrc_applied[:] = q, v, tau
        mujoco.mj_forward(mj_model, mj)
        assert mj.qacc == pytest.approx(robot.forward_dynamics(q, v, tau), abs=1e-9)
    # Trajectories after 1 s under the same torques, both RK4 at the same step.
    q0 = robot.poses["flat"]
    tau = np.array([5.0, 90.0, 20.0])
    res = simulate(robot, ConstantTorque(tau), Hold(q0), duration_s=1.0, sample_period_s=h)
    mujoco.mj_resetData(mj_model, mj)
    mj.qpos[:], mj.qvel[:], mj.qfrc_applied[:] = q0, 0.0, tau
    for _ in range(1000):
        mujoco.mj_step(mj_model, mj)
    assert mj.qpos == pytest.approx(res.q[-1], abs=1e-8)


def test_rk4_is_fourth_order():
    robot = robots.get("egeland3")
    plant = Plant(robot)
    q0 = np.array([0.2, -1.0, 0.8])
    tau = np.array([1.0, -3.0, 2.0])

    def run(h, steps):
        q, v = q0.copy(), np.zeros(3)
        for _ in range(steps):
            plant.rk4(q, v, tau, h)
        return q

    ref = run(1e-4, 2000)
    e1 = np.abs(run(4e-3, 50) - ref).max()
    e2 = np.abs(run(2e-3, 100) - ref).max()
    assert 12 < e1 / e2 < 20  # 2^4 = 16


def test_plant_step_must_divide_the_sample_period():
    robot = robots.get("puma600")
    with pytest.raises(ConfigError, match="simulation.plant_step_s: 0.0003 s does not divide"):
        simulate(
            robot,
            ZeroTorque(),
            Hold(robot.poses["flat"]),
            duration_s=0.1,
            sample_period_s=1e-3,
            plant_step_s=3e-4,
        )


def test_controller_runs_once_per_sample_and_its_torque_is_held():
    """A state-dependent controller at T = 10 ms over 1 ms plant steps equals a hand-held loop."""
    robot = robots.get("egeland3")
    q0 = robot.poses["start"]

    class CountingPD(ZeroTorque):
        name = "counting_pd"

        def reset(self, t_s, measurement, sample_period_s):
            self.calls = 0

        def step(self, t_s, measurement, reference):
            self.calls += 1
            return robot.gravity(measurement.q) * 0.5 - 20.0 * measurement.qd

    c = CountingPD()
    res = simulate(robot, c, Hold(q0), duration_s=0.5, sample_period_s=1e-2, plant_step_s=1e-3)
    assert c.calls == len(res.t) == 51
    # The same loop by hand: torque from the sampled state, held over ten RK4 steps.
    plant = Plant(robot)
    q, v = q0.copy(), np.zeros(3)
    for _ in range(50):
        tau = robot.gravity(q) * 0.5 - 20.0 * v
        for _ in range(10):
            plant.rk4(q, v, tau, 1e-3)
    assert res.q[-1] == pytest.approx(q, abs=1e-13)
    assert res.tau[10] == pytest.approx(robot.gravity(res.q[10]) * 0.5 - 20.0 * res.qd[10], abs=1e-12)


def test_friction_plant_runs_at_an_allowed_step():
    robot = robots.get("puma560", friction=True)
    res = simulate(
        robot,
        ComputedTorque(robot),
        Hold(robot.poses["qn"]),
        duration_s=0.2,
        sample_period_s=1e-3,
        plant_step_s=2.5e-4,
    )
    assert res.status == "ok" and np.abs(res.qd).max() < 1e-9  # no spurious chatter at rest


def test_noise_is_deterministic_for_a_seed_and_changes_with_it():
    robot = robots.get("puma600")
    ref = Quintic(robot.poses["flat"], robot.poses["raised"], 0.0, 1.0)
    meas = MeasurementModel("position_velocity", 1e-3, 1e-2)

    def run(seed):
        return simulate(
            robot,
            ComputedTorque(robot),
            ref,
            duration_s=0.5,
            sample_period_s=1e-3,
            measurement=meas,
            rng=np.random.default_rng(seed),
        ).tau

    assert np.array_equal(run(1), run(1))
    assert not np.array_equal(run(1), run(2))


def test_payload_event_changes_the_plant_and_not_the_controller():
    robot = robots.get("puma600")
    q0 = robot.poses["flat"]
    ev = [PayloadEvent(0.2, Payload.point_mass(5.0))]
    res = simulate(
        robot,
        ComputedTorque(robot, kp_per_s2=400, kd_per_s=40),
        Hold(q0),
        duration_s=0.6,
        sample_period_s=1e-3,
        events=ev,
    )
    err = np.abs(res.error).max(axis=1)
    assert err[res.t < 0.2].max() < 1e-9  # exact model before the pick-up
    assert err[res.t > 0.3].max() > 1e-3  # the unmodelled load makes the arm sag


def test_divergence_stops_and_says_where():
    robot = robots.get("puma600")

    class Blowup(ZeroTorque):
        name = "blowup"

        def step(self, t_s, measurement, reference):
            return np.full(3, np.nan) if t_s >= 0.05 else self.tau

    res = simulate(robot, Blowup(), Hold(robot.poses["flat"]), duration_s=1.0, sample_period_s=1e-3)
    assert res.status == "diverged"
    assert "t = 0.0500 s" in res.message and "'blowup'" in res.message and "'tau'" in res.message
    assert len(res.t) == 51 and res.metrics()["status"] == "diverged"


def test_torque_saturation_clips_at_the_limits():
    robot = robots.get("puma600")
    res = simulate(
        robot,
        ConstantTorque([500.0, -500.0, 0.0]),
        Hold(robot.poses["flat"]),
        duration_s=0.01,
        sample_period_s=1e-3,
        torque_limits="clip",
    )
    assert np.abs(res.tau).max(axis=0) == pytest.approx([97.6, 186.4, 0.0])


def test_oracle_computed_torque_tracks_to_sampling_tolerance():
    """With the true payload the only error left is the zero-order hold: O(T), under 1e-4 rad at 1 ms."""
    robot = robots.get("puma560")
    plant = robot.with_payload(Payload.point_mass(2.0, (0.0, 0.0, 0.05)))
    ref = Quintic(robot.poses["qz"], robot.poses["qr"], 0.0, 1.0)

    def max_err(T):
        res = simulate(
            plant,
            ComputedTorque(plant, kp_per_s2=400, kd_per_s=40),
            ref,
            duration_s=1.5,
            sample_period_s=T,
            plant_step_s=T / 4,
        )
        return np.abs(res.error).max()

    e1, e2 = max_err(1e-3), max_err(5e-4)
    assert e1 < 1e-4
    assert 1.8 < e1 / e2 < 2.2
