"""Kim & Shin: the three variants in the tables, and docs generated from committed outputs."""

import re
from pathlib import Path

import numpy as np
import pytest

from adaptarm.output.paths import scenario_path
from adaptarm.scenario import build, scenarios
from adaptarm.studies.experiments import kim_shin1983 as ks

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "output"
DOC = (ROOT / "docs" / "kim_shin1983.md").read_text()


def _block(name: str) -> str:
    m = re.search(rf"<!-- generated:{name} -->\n(.*?)<!-- end:{name} -->", DOC, re.S)
    assert m, f"docs/kim_shin1983.md lacks the generated:{name} block"
    return m.group(1)


def test_tables_carry_every_variant_and_the_headline_is_the_papers_setup(tmp_path):
    rows, _ = ks.variant_tables(tmp_path, {"simulation.duration_s": 0.2})
    for tab in ("kim_shin_table2.csv", "kim_shin_table3.csv"):
        lines = (tmp_path / "tables" / tab).read_text().splitlines()
        assert lines[0].split(",")[:3] == ["variant", "load_kg", "joint"]
        variants = [line.split(",")[0] for line in lines[1:]]
        assert {v: variants.count(v) for v in set(variants)} == {v: 9 for v in ks.VARIANTS}
    # Only the borrowed-limits row clips: its torque never exceeds the limit.
    for r in rows["step"]["puma560_limits"]:
        assert r["peak_abs_torque_Nm"] <= r["torque_limit_Nm"]
    assert ks.HEADLINE == "paper_setup" and list(ks.VARIANTS)[0] == ks.HEADLINE
    setup = ks.VARIANTS["paper_setup"][2]  # eqs. 8-9: adaptation before t = 0, no torque limit
    assert setup["simulation.pre_roll_s"] > 0 and setup["simulation.torque_limits"] == "flag"
    assert ks.VARIANTS["from_rest"][2]["simulation.pre_roll_s"] == 0.0
    assert "not from the paper" in ks.VARIANTS["puma560_limits"][0]
    assert "unverified" in ks.VARIANTS["puma560_limits"][1]
    assert ks.VARIANTS["period_5ms"][2]["simulation.sample_period_s"] == 0.005
    assert ks.VARIANTS["period_2ms"][2]["simulation.sample_period_s"] == 0.002
    assert ks.VARIANTS["friction"][2]["robot.friction"]["model"] == "viscous_coulomb"
    text = ks.headline(rows)
    assert text.startswith("**Under the paper's own setup (")
    assert text.index("borrowed torque limits") < text.index("T = 5 ms")


def test_docs_headline_is_generated_from_the_published_tables():
    rows = ks.rows_from_tables(ROOT / "tests" / "fixtures" / "published_tables")
    assert set(rows["step"]) == set(ks.VARIANTS)
    assert _block("headline").strip() == ks.headline(rows)


def test_docs_stability_sentence_is_generated_from_the_committed_map():
    maps = ks.read_stability_csv(OUT / "kim_shin_stability.csv")
    assert set(maps) == {"step", "ramp"}
    for grid, scales, periods, loads in maps.values():
        assert loads == (0.0, 2.5, 5.0) and grid.shape == (3, len(scales), len(periods))
    assert _block("stability").strip() == ks.stability_sentences(maps)


@pytest.mark.parametrize(
    "command, load_kg, scale, period_ms",
    [("step", 0.0, 1.0, 5.0), ("step", 5.0, 10.0, 5.0), ("ramp", 2.5, 1.0, 5.0), ("ramp", 0.0, 1.0, 10.0)],
)
def test_committed_stability_map_cells_reproduce(command, load_kg, scale, period_ms):
    grid, scales, periods, loads = ks.read_stability_csv(OUT / "kim_shin_stability.csv")[command]
    committed = grid[loads.index(load_kg), scales.index(scale), periods.index(period_ms)]
    ov = {
        **ks.VARIANTS[ks.STABILITY_VARIANT][2],
        **ks.scaled_gains(scale),
        "simulation.sample_period_s": period_ms / 1e3,
        "payload.mass_kg": load_kg,
    }
    res = build.run(scenarios.load(scenario_path(ks.COMMANDS[command][0]), ov))
    err = res.metrics()["max_abs_tracking_error_deg"]
    fresh = np.inf if "diverged" in res.flags or max(err) > ks.UNSTABLE_DEG else max(err)
    if np.isfinite(committed):
        assert fresh == pytest.approx(committed, rel=1e-4)
    else:
        assert not np.isfinite(fresh)


def test_docs_quote_the_committed_sensitivity_table_and_search_log():
    assert _block("sensitivity").strip() == (OUT / "kim_shin_sensitivity.md").read_text().strip()
    log = (OUT / "kim_shin_gain_search.log").read_text().splitlines()
    summary = [f"    {line}" for line in log if not line.startswith("[")]
    assert _block("search").rstrip("\n").splitlines() == summary
    assert any("A gain set that wins every cell" in line for line in log)
    assert _block("recheck").strip() == (OUT / "kim_shin_recheck.md").read_text().strip()


def test_a_rechecked_set_is_stable_as_the_committed_table_says():
    # one row of benchmarks/output/kim_shin_recheck.md, evaluated again (about 2 s)
    import sys

    sys.path.insert(0, str(ROOT / "benchmarks"))
    from kim_shin_gains import EARLIER_FEASIBLE, KEYS

    row = (OUT / "kim_shin_recheck.md").read_text().splitlines()[2]
    r = ks.evaluate_gains(dict(zip(KEYS, map(float, EARLIER_FEASIBLE[0]), strict=True)))
    assert f"| {r['worst_ratio']:.3f} |" in row and ("none" in row) == (not r["unstable_cases"])
