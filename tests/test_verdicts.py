"""Verdicts on every estimate (issue 22): each one where it fires and where it must not.

Synthetic UR5 logs as in ``test_identification.py`` (``adaptarm run --log`` of the excitation,
degraded like a real log); the estimator's model has the plant's friction 10 % off.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from ident_support import excite_ur5, simulate, synthetic_log, ur5, ur5_cli, with_friction

from adaptarm.cli import main
from adaptarm.identification.estimate import EstimateOptions, estimate
from adaptarm.identification.logs import read_log, write_log

COM = (0.0, 0.0, 0.1)
SCALES = np.array([1.0, 1.15, 0.85, 1.15, 1.0, 1.0])  # +-15 % torque-scale errors on joints 2-4


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Degraded logs of 1.0 kg at 0.1 m, of no payload, and the 1.0 kg log with wrong torque scales."""
    d = tmp_path_factory.mktemp("verdicts")
    traj = excite_ur5(d / "traj.csv")
    out = {}
    for key, m in (("1.0", 1.0), ("0.0", 0.0)):
        run, sc = simulate(traj, mass_kg=m, com_m=COM)
        out[key] = d / f"log{key}.csv"
        synthetic_log(out[key], run, sc, seed=11)
    clean = read_log(out["1.0"], 6)
    out["scaled"] = d / "scaled.csv"
    write_log(out["scaled"], clean.t, clean.q, clean.tau * SCALES)
    return out


@pytest.fixture(scope="module")
def model():
    return with_friction(ur5(), 1.1)


def _run(log, model, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no leaked divide-by-zero or invalid-value warnings
        return estimate(log, model, EstimateOptions(offsets=True, **kw)).record


def test_right_model_right_scales_is_ok(logs, model):
    r = _run(logs["1.0"], model, params="mass_com")
    assert r["verdict"] == "ok" and r["warnings"] == []
    assert r["tests"]["joint_agreement"]["p_value"] > 1e-3
    assert r["tests"]["nested_model"]["p_value"] > 1e-3
    alpha = np.array(r["tests"]["joint_agreement"]["alpha"])
    used = [i for i, n in enumerate(ur5().joint_names) if n in r["tests"]["joint_agreement"]["joints_used"]]
    assert len(used) >= 3 and np.all(np.abs(alpha[used] - 1.0) < 0.03)


def test_mass_only_on_an_offset_load_is_model_inadequate_naming_mass_com(logs, model):
    r = _run(logs["1.0"], model, params="mass")
    assert r["verdict"] == "model_inadequate"
    (msg,) = [w for w in r["warnings"] if w.startswith("model_inadequate")]
    assert "--params mass_com" in msg and "0.100 m from --com-m" in msg
    nested = r["tests"]["nested_model"]
    assert nested["dof"] == 3 and nested["p_value"] < 1e-10 and nested["residual_reduction"] > 0.5
    np.testing.assert_allclose(
        np.array(nested["theta_richer"][1:4]) / nested["theta_richer"][0], COM, atol=0.01
    )


def test_mass_only_at_the_right_point_is_not_model_inadequate(logs, model):
    r = _run(logs["1.0"], model, params="mass", com_m=COM)
    assert r["verdict"] == "ok", r["warnings"]
    assert abs(r["theta_hat"][0] - 1.0) < 0.02


def test_wrong_torque_scales_make_the_joints_disagree(logs, model):
    r = _run(logs["scaled"], model, params="mass_com")
    assert r["verdict"] == "joints_disagree"
    (msg,) = [w for w in r["warnings"] if w.startswith("joints_disagree")]
    assert "adaptarm calibrate" in msg and "known mass" in msg
    ja = r["tests"]["joint_agreement"]
    assert ja["named"] and all(n in msg for n in ja["named"])
    assert ja["p_value"] < 1e-10
    r_mass = _run(logs["scaled"], model, params="mass")  # a mass-only estimate is judged too
    assert r_mass["verdict"] == "joints_disagree"


def test_full_inertias_are_unidentifiable_and_no_error_bar_is_zero(logs, model):
    r = _run(logs["1.0"], model, params="full")
    assert r["verdict"] == "unidentifiable"
    flagged = [w for w in r["warnings"] if w.startswith("unidentifiable")]
    assert any(w.startswith("unidentifiable: Ixx = ") for w in flagged)
    assert not any(w.startswith("unidentifiable: m_kg") for w in flagged)
    std = np.array(r["theta_std"])
    assert np.all(std > 0)
    assert r["tests"]["nested_model"] is None  # nothing richer than full


def test_no_payload_is_not_unidentifiable(logs, model):
    r = _run(logs["0.0"], model, params="mass_com")
    assert abs(r["theta_hat"][0]) < 0.02
    assert r["verdict"] == "ok", r["warnings"]


def test_unidentifiable_fires_on_a_bar_beyond_the_physical_scale():
    from adaptarm.identification.verdicts import physical_scales, unidentifiable

    names = ["m_kg", "mcx_kgm", "Ixx"]
    scales = physical_scales(names, 1.0, 20.0)
    np.testing.assert_allclose(scales, [1.0, 0.1, 0.01])
    assert unidentifiable(names, np.array([1.0, 0.0, 0.01]), np.array([0.1, 0.01, 0.001]), scales) == []
    bad = unidentifiable(names, np.array([1.0, 0.0, 0.01]), np.array([0.6, 0.06, np.inf]), scales)
    assert [w.split(" = ")[0] for w in bad] == [
        "unidentifiable: m_kg",
        "unidentifiable: mcx_kgm",
        "unidentifiable: Ixx",
    ]
    assert "no finite error bar" in bad[2]


def test_each_method_reports_its_own_error_bar(logs, model):
    r = _run(logs["1.0"], model, params="mass_com", methods=("wls", "rls", "rpem"), forgetting=1.0)
    wls, rls, rpem = (np.array(r["methods"][k]["theta_std"]) for k in ("wls", "rls", "rpem"))
    np.testing.assert_allclose(rls, wls, rtol=0.1)  # RLS without forgetting is recursive WLS
    np.testing.assert_allclose(rpem, wls, rtol=0.1)  # so is RPEM with V = 0
    r2 = _run(logs["1.0"], model, params="mass_com", methods=("rls", "wls"), forgetting=0.99)
    rls99 = np.array(r2["theta_std"])  # the reported bar is the first method's own
    np.testing.assert_allclose(rls99, r2["methods"]["rls"]["theta_std"], rtol=1e-12)
    assert np.max(np.abs(rls99 / np.array(r2["methods"]["wls"]["theta_std"]) - 1)) > 0.2
    assert r2["method"] == "rls"


def test_strict_exits_1_unless_the_verdict_is_ok(logs, tmp_path, capsys):
    def argv(*extra, out):
        return [
            "estimate",
            str(logs["1.0"]),
            "--robot",
            *ur5_cli(),
            "--offsets",
            *extra,
            "--out",
            str(tmp_path / out),
        ]

    assert main(argv("--params", "mass", "--strict", out="a")) == 1
    line = capsys.readouterr().out.splitlines()[0]
    assert line.startswith("mass ") and "[model_inadequate]" in line
    assert json.loads((tmp_path / "a" / "estimate.json").read_text())["verdict"] == "model_inadequate"
    assert main(argv("--params", "mass", out="b")) == 0  # without --strict the exit code stays 0
    assert main(argv("--params", "mass", "--com-m", "0", "0", "0.1", "--strict", out="c")) == 0
    assert "[ok]" in capsys.readouterr().out
