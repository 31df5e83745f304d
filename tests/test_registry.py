"""The controller registry: a tagged union on controller.type, and controllers added from outside src/."""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from adaptarm.base.errors import ConfigError
from adaptarm.base.schema import key
from adaptarm.cli import main
from adaptarm.scenario import registry, scenarios

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class ToyConfig:
    """A PD on the joint error with gravity from the nominal model."""

    type: str = key("toy", "str", "", "Controller type.")
    stiffness_Nm_per_rad: float = key(300.0, "float", "N m/rad", "Stiffness.", min_value=0.0)
    damping_Nms_per_rad: float = key(30.0, "float", "N m s/rad", "Damping.", min_value=0.0)
    q_design_deg: list = key([], "vector", "deg", "Unused.")


class Toy:
    name = "toy"

    def __init__(self, robot, kp, kd):
        self.robot, self.kp, self.kd = robot, kp, kd
        self.signals = {}

    def reset(self, t_s, measurement, sample_period_s):
        self.tau = np.zeros(self.robot.n)

    def step(self, t_s, measurement, reference):
        g = self.robot.gravity(measurement.q)
        np.multiply(self.kp, reference.q - measurement.q, out=self.tau)
        self.tau += self.kd * (reference.qd - measurement.qd) + g
        return self.tau


def build_toy(ctx, cfg: ToyConfig) -> Toy:
    return Toy(ctx.robot, cfg.stiffness_Nm_per_rad, cfg.damping_Nms_per_rad)


@pytest.fixture
def toy():
    registry.register_controller("toy", ToyConfig, build_toy)
    yield
    registry.unregister_controller("toy")


def test_a_controller_registered_in_a_test_runs_through_adaptarm_run(toy, tmp_path, capsys):
    text = (ROOT / "scenarios/egeland-velocity.toml").read_text()
    start = text.index("[controller]")
    end = text.index("\n[", start + 1)
    body = text[:start] + '[controller]\ntype = "toy"\nstiffness_Nm_per_rad = 2000.0\n' + text[end:]
    body = body.replace('name = "egeland-velocity"', 'name = "toy-run"')
    for line in ("P0 = 1.0\n", "V = 0.01\n"):  # the toy takes no estimator: RPEM's keys would be refused
        body = body.replace(line, "")
    body = "\n".join(ln for ln in body.splitlines() if not ln.startswith("W = "))
    (tmp_path / "toy.toml").write_text(body)
    assert (
        main(
            [
                "run",
                str(tmp_path / "toy.toml"),
                "--set",
                "simulation.duration_s=0.5",
                "--out",
                str(tmp_path / "r"),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "controller toy" in out and (tmp_path / "r" / "metrics.json").is_file()


def test_a_key_of_another_type_is_refused_naming_the_type_and_its_keys(toy):
    with pytest.raises(ConfigError) as info:
        scenarios.from_dict({"controller": {"type": "toy", "K1": 1.0}})
    assert info.value.field == "controller.K1"
    assert "not a key of controller type 'toy'" in info.value.problem
    assert "stiffness_Nm_per_rad" in info.value.problem


def test_cli_refuses_a_controller_key_of_another_type_before_running(tmp_path, capsys):
    code = main(
        [
            "run",
            str(ROOT / "scenarios/kim-shin-step.toml"),
            "--set",
            "controller.K1=1.0",
            "--out",
            str(tmp_path / "o"),
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "controller.K1: not a key of controller type 'kim_shin'" in err[0]
    assert not (tmp_path / "o").exists()


def test_defaults_live_in_the_config_only():
    from adaptarm.control.controllers.kim_shin import KimShinConfig

    sc = scenarios.from_dict({"controller": {"type": "kim_shin"}})
    assert sc.controller == KimShinConfig()
    # F is scaled with the arm when not given (F = F_per_inertia * D_ii): the default is the factor.
    assert sc.controller.F is None and sc.controller.F_per_inertia == 2000.0


def test_switching_type_keeps_the_shared_keys_only():
    sc = scenarios.from_dict(
        {"controller": {"type": "egeland", "K1": 0.5, "velocity_filter_cutoff_hz": 40.0}}
    )
    ct = sc.with_overrides({"controller.type": "computed_torque"})
    assert ct.controller.type == "computed_torque" and ct.controller.velocity_filter_cutoff_hz == 40.0
    assert not hasattr(ct.controller, "K1")
