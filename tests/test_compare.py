"""adaptarm compare: a sweep spec (sweeps/compare.toml) run by the sweep engine, plus a leaderboard.

The quick leaderboard is checked against tests/fixtures/compare_quick_leaderboard.csv, written
by the code before compare became a sweep spec (commit a469ef1), on the python backend (the
native extension was not built yet). On the same backend the new code gives it to the last
digit; on the native backend (``auto``) it agrees to 1e-12 relative.
"""

import math
from pathlib import Path

import pytest

from adaptarm import cli
from adaptarm.base.errors import ConfigError
from adaptarm.model import robots
from adaptarm.output.tables import read_csv
from adaptarm.sim.verdict import is_failure
from adaptarm.studies import compare
from adaptarm.studies.sweep import load_sweep, parse_sweep
from adaptarm.studies.sweep.cases import By

ROOT = Path(__file__).resolve().parents[1]
FIXTURE = ROOT / "tests" / "fixtures" / "compare_quick_leaderboard.csv"
BASE = ROOT / "scenarios" / "compare" / "base.toml"
SETTINGS = ROOT / "scenarios" / "compare"
TIMING = {"step_median_us"}
# |theta_hat - theta_true| in kg: a difference of two numbers near the payload mass, compared
# at the mass's precision (python and native backends differ by ~1e-16 kg there)
DIFFERENCE_KG = {"param_error_final"}


def _float(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def test_quick_leaderboard_equals_the_one_before_the_sweep_engine(compare_quick):
    head0, rows0 = read_csv(FIXTURE)
    head, rows = read_csv(compare_quick[1] / "leaderboard.csv")
    assert head == head0
    label = head.index("controller") + 1
    now = {tuple(r[:label]): r for r in rows}
    assert len(now) == len(rows) == len(rows0) + 3  # today's 21 cells, plus egeland+rls on 3
    for r0 in rows0:
        r = now[tuple(r0[:label])]
        for name, a, b in zip(head, r0, r, strict=True):
            if name in TIMING:
                continue
            x, y = _float(a), _float(b)
            if x is None:
                assert a == b, (r0[:label], name)
            elif name in DIFFERENCE_KG:
                assert y == pytest.approx(x, rel=0.0, abs=1e-9), (r0[:label], name)
            else:
                assert y == pytest.approx(x, rel=1e-9, abs=0.0), (r0[:label], name)


def test_a_second_compare_into_the_same_folder_skips_every_run(compare_quick, capsys):
    board, out = compare_quick
    assert board.total == 24 and board.new + board.skipped == 24
    before = (out / "leaderboard.csv").read_text()
    assert cli.main(["compare", "--quick", "--out", str(out)]) == 0
    assert "24 runs: 0 new, 24 already done" in capsys.readouterr().out
    assert (out / "leaderboard.csv").read_text() == before  # read from the store, timing included


def test_leaderboard_numbers_are_the_stored_metrics_json(compare_quick):
    from adaptarm.sim.metrics import rms_over_columns
    from adaptarm.studies.sweep import read_rows

    board, out = compare_quick
    stored = read_rows(out / "results.sqlite")
    by_cases = {tuple(r["params"][f"case.{a}"] for a in board.axes): r["metrics"] for r in stored}
    for row in board.rows:
        m = by_cases[tuple(row[a] for a in board.axes)]
        assert row["rms_error_deg"] == rms_over_columns(m["rms_tracking_error_deg"])
        assert row["max_error_deg"] == max(m["max_abs_tracking_error_deg"])
        assert row["settling_time_s"] == m["settling_time_2pct_s"]


def test_the_payload_cases_are_multiples_of_each_robots_rated_load():
    cases = parse_sweep(ROOT / "sweeps" / "compare.toml").cases
    for name, factor in (("nominal", 1.0), ("twice_nominal", 2.0), ("pickup", 1.0)):
        by = cases["payload"][name]["payload.mass_kg"]
        assert isinstance(by, By) and by.axis == "robot"
        for robot, mass in by.values.items():
            assert mass == factor * robots.get(robot).rated_payload_kg, (name, robot)


def test_the_full_matrix_is_validated_and_every_run_has_its_own_id():
    sw = load_sweep(ROOT / "sweeps" / "compare.toml")
    n_cells = math.prod(len(sw.cases[a]) for a in ("robot", "payload", "command", "measurement"))
    assert n_cells == 72 and len(sw.runs) == 72 * len(sw.cases["controller"])
    assert len({r.run_id for r in sw.runs}) == len(sw.runs)
    assert len(load_sweep(ROOT / "sweeps" / "compare.toml", subset="quick").runs) == 24


def test_cell_scenario_is_the_run_of_the_spec():
    cell = compare.Cell("puma560", "pickup", "step", "encoder")
    sc = compare.cell_scenario(cell, "kim_shin")
    assert sc.robot.name == "puma560" and sc.payload.mass_kg == 2.5 and sc.payload.pickup_s == 1.0
    assert sc.controller.type == "kim_shin" and sc.controller.natural_frequency_rad_s == 3.0
    assert sc.measurement.position_resolution_rad == 1.5e-5
    rls = compare.cell_scenario(cell, "egeland+rls")
    assert rls.controller.type == "egeland" and rls.estimator.type == "rls"
    assert compare.cell_scenario(cell, "egeland").estimator.type != "rls"


def _spec(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "spec.toml"
    p.write_text(f'name = "tiny"\nbase = "{BASE}"\n' + body.replace("SETTINGS", str(SETTINGS)))
    return p


TINY_EGELAND3 = """
[cases.robot.egeland3]
"robot.name" = "egeland3"
"reference.start_deg" = [0.0, -90.0, 90.0]
"reference.target_deg" = [30.0, -60.0, 60.0]
"reference.type" = "quintic"
"reference.move_time_s" = 1.0
"simulation.duration_s" = 1.0
[cases.payload.two_kg]
"payload.mass_kg" = 2.0
"""


def test_compare_pairs_egeland_with_rpem_and_with_rls(tmp_path, capsys):
    spec = _spec(
        tmp_path,
        TINY_EGELAND3
        + """
[cases.controller.egeland]
include = "SETTINGS/egeland.toml"
[cases.controller."egeland+rls"]
include = ["SETTINGS/egeland.toml", "SETTINGS/rls.toml"]
""",
    )
    assert cli.main(["compare", "--spec", str(spec), "--workers", "1", "--out", str(tmp_path / "o")]) == 0
    assert "nominal computed torque" not in capsys.readouterr().out  # no computed_torque case: no verdict
    head, rows = read_csv(tmp_path / "o" / "leaderboard.csv")
    assert head[:3] == ["robot", "payload", "controller"]
    got = {r[2]: dict(zip(head, r, strict=True)) for r in rows}
    assert set(got) == {"egeland", "egeland+rls"}
    for r in got.values():  # both estimates converge to the 2 kg load and stay within 2 %
        assert not is_failure(r["status"])
        assert float(r["param_error_final"]) < 0.02 * 2.0
        assert float(r["convergence_time_s"]) < 0.5
    assert got["egeland"]["rms_error_deg"] != got["egeland+rls"]["rms_error_deg"]  # another estimator ran


def test_a_compare_whose_run_fails_exits_1_with_the_first_failure(tmp_path, capsys):
    spec = _spec(
        tmp_path,
        """
[cases.robot.egeland3]
"robot.name" = "egeland3"
"reference.start_deg" = [0.0, -90.0]
"simulation.duration_s" = 0.01
[cases.controller.computed_torque]
include = "SETTINGS/computed_torque.toml"
""",
    )
    assert cli.main(["compare", "--spec", str(spec), "--workers", "1", "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "1 of 1 runs failed; first:" in err[0] and "start_deg" in err[0]


@pytest.mark.parametrize(
    "body, message",
    [
        ('[cases.robot.a]\n"payload.mass_kgg" = 1.0\n[cases.controller.c]\n', "mass_kgg"),
        ("[cases.controller.c]\ninclude = 'SETTINGS/nope.toml'\n", "include: scenario file not found"),
        ('[cases.controller.c]\n"controller.type" = "egeland"\n"controller.kp_Nm_per_rad" = 1.0\n', "kp_Nm"),
        ('[cases.payload.p]\n"payload.mass_kg" = { by = "robot", x = 1.0 }\n', "must name another case axis"),
        (
            '[cases.robot.a]\n[cases.robot.b]\n[cases.payload.p]\n"payload.mass_kg" = { by = "robot", a = 1.0 }\n',
            "no value for the robot case",
        ),
        ("[cases.robot.a]\n[subsets.quick]\nrobot = ['b']\n", "'b' is not a case of axis 'robot'"),
        ("[cases.robot.a]\n[subsets.quick]\npayload = ['a']\n", "is not a case axis"),
        ('[cases.robot."a b"]\n', "case names are"),
        ("[cases.robot.a]\nmass_kg = 1.0\n", "case keys are scenario keys"),
    ],
)
def test_bad_compare_specs_are_refused_before_any_run(tmp_path, capsys, body, message):
    spec = _spec(tmp_path, body)
    with pytest.raises(ConfigError, match=message):
        load_sweep(spec)
    out = tmp_path / "o"
    assert cli.main(["compare", "--spec", str(spec), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("adaptarm: error:")
    assert not (out / "results.sqlite").exists()


def test_an_unknown_subset_is_refused(tmp_path, capsys):
    spec = _spec(tmp_path, "[cases.controller.c]\n")
    assert cli.main(["compare", "--spec", str(spec), "--subset", "fast", "--out", str(tmp_path / "o")]) == 2
    assert "no subset 'fast'" in capsys.readouterr().err
    assert cli.main(["compare", "--quick", "--subset", "quick", "--out", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o" / "results.sqlite").exists()
