"""Scenario files: validation, overrides, shipped files, and the generated reference."""

from pathlib import Path

import pytest

from adaptarm.base.errors import ConfigError
from adaptarm.output.paths import scenario_dir
from adaptarm.scenario import build, scenarios

SHIPPED = sorted(scenario_dir().glob("*.toml"))


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_scenarios_load_and_build(path):
    sc = scenarios.load(path)
    setup = build.build(sc)
    assert setup.plant.n == setup.reference.n


def _write(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "text, message",
    [
        ("[payload]\nmass_kg = -2\n", "payload.mass_kg: must be >= 0 kg, got -2 kg"),
        ("[payload]\nmas_kg = 2\n", "payload.mas_kg: unknown key (did you mean payload.mass_kg?)"),
        ("[payload]\nmass_kg = 'two'\n", "payload.mass_kg: expected a number, got str"),
        ("[robots]\nname = 'puma600'\n", "robots: unknown section or key (did you mean robot?)"),
        ("[robot]\nname = 'puma6000'\n", "robot.name: 'puma6000' is not one of"),
        (
            "[simulation]\nsaturate_torque = true\n",
            'simulation.saturate_torque: replaced by simulation.torque_limits = "clip"',
        ),
        (
            "[simulation]\ntorque_limits = 'clamp'\n",
            "simulation.torque_limits: 'clamp' is not one of clip, flag, off",
        ),
        ("[controller]\ntype = 'egland'\n", "did you mean 'egeland'"),
        ("[simulation\n", "invalid TOML"),
        ("[payload]\ncom_m = [0, 0]\n", "payload.com_m: expected [x, y, z]"),
        ("[reference]\ntype = 'step'\ntarget_deg = [0, 0]\n", "reference.target_deg: expected 3 angles"),
        ("[reference]\ntype = 'step'\ntarget_deg = [500, 0, 0]\n", "outside its limits"),
        ("[reference]\ntype = 'step'\n", "reference.target_deg: is required"),
        ("[simulation]\nsample_period_s = 0.001\nplant_step_s = 0.0003\n", "does not divide"),
        ("[payload]\nmass_kg = 1\ninertia_kgm2 = [1, 1, 3, 0, 0, 0]\n", "triangle inequality"),
        (
            "[controller]\ntype = 'egeland'\n[estimator]\ntheta0 = [1, 2]\n",
            "estimator.theta0: expected 1 values",
        ),
        ("[controller]\ntype = 'egeland'\n[estimator]\nP0 = -1\n", "estimator.P0: must be positive definite"),
        ("[controller]\nkp_per_s2 = -5\n[reference]\ntype='hold'\n", "controller.kp_per_s2: must be > 0"),
        (
            "[controller]\ntype = 'egeland'\n[estimator]\nW = []\n",
            "estimator.W: expected a number, a diagonal",
        ),
        (
            "[controller]\ntype = 'egeland'\n[estimator]\nP0 = [[1, 2], [3]]\n",
            "estimator.P0: a matrix must be a square list of equal-length rows",
        ),
        (
            "[controller]\ntype = 'egeland'\n[estimator]\ntheta_min = [5.0]\ntheta_max = [1.0]\n",
            "estimator.theta_min: must be <= estimator.theta_max",
        ),
        (
            "[robot]\nname = 'puma560'\nfriction = true\n[simulation]\nsample_period_s = 0.001\n",
            "simulation.plant_step_s: 0.001 s is too long for the plant's friction",
        ),
    ],
)
def test_bad_scenarios_get_one_line_errors_naming_the_key(tmp_path, text, message):
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        build.run(scenarios.load(path, {"simulation.duration_s": 0.01}))
    assert message in str(info.value)
    assert "\n" not in str(info.value)


def test_missing_file():
    with pytest.raises(ConfigError, match="file not found"):
        scenarios.load("does/not/exist.toml")


def test_overrides_are_validated_like_files():
    sc = scenarios.load(scenario_dir() / "egeland-position.toml", {"payload.mass_kg": 3.5})
    assert sc.payload.mass_kg == 3.5
    with pytest.raises(ConfigError, match="override keys look like section.key"):
        scenarios.load(scenario_dir() / "egeland-position.toml", {"mass_kg": 3.5})
    assert scenarios.parse_override("controller.type=egeland") == ("controller.type", "egeland")
    assert scenarios.parse_override("estimator.theta0=[1.5]") == ("estimator.theta0", [1.5])


def test_scenario_reference_doc_is_generated_and_up_to_date():
    doc = Path(__file__).resolve().parents[1] / "docs" / "scenarios.md"
    assert doc.read_text() == scenarios.reference_markdown(), (
        "run `adaptarm scenario-doc --out docs/scenarios.md`"
    )


def test_every_schema_key_is_documented():
    import dataclasses

    from adaptarm.scenario import registry

    text = scenarios.reference_markdown()
    classes = [(n, c) for n, c in scenarios.SECTIONS.items() if c is not None]
    classes += [("controller", registry.controller_type(t).config) for t in registry.BUILTIN]
    for name, cls in classes:
        for f in dataclasses.fields(cls):
            assert f.metadata.get("doc"), f"{name}.{f.name} has no documentation"
            assert f"| `{f.name}` |" in text


def test_api_reference_is_generated_and_up_to_date():
    import importlib.util

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("apidoc", root / "scripts" / "apidoc.py")
    apidoc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(apidoc)
    api_markdown = apidoc.api_markdown

    doc = Path(__file__).resolve().parents[1] / "docs" / "api.md"
    assert doc.read_text() == api_markdown(), "run `python scripts/apidoc.py docs/api.md`"


def test_kim_shin_design_must_match_the_reference_model():
    with pytest.raises(ConfigError, match="controller.natural_frequency_rad_s: 8.0 differs from reference"):
        build.build(
            scenarios.load(scenario_dir() / "kim-shin-step.toml", {"controller.natural_frequency_rad_s": 8.0})
        )


def test_full_matrix_adaptation_gains_need_decoupled_false():
    sc = scenario_dir() / "kim-shin-step.toml"
    full = [[2000.0, 100.0, 0.0], [100.0, 2000.0, 0.0], [0.0, 0.0, 2000.0]]
    with pytest.raises(ConfigError, match="controller.F: a full matrix needs controller.decoupled = false"):
        build.build(scenarios.load(sc, {"controller.F": full}))
    setup = build.build(scenarios.load(sc, {"controller.F": full, "controller.decoupled": False}))
    assert setup.controller.gain_matrices["F"][0, 1] == 100.0
