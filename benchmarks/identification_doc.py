"""Regenerate docs/identification.md: accuracy, calibration and ablations of `adaptarm estimate`.

    .venv/bin/python benchmarks/identification_doc.py

Same protocol as tests/test_identification.py (UR5, `adaptarm excite` trajectory, closed-loop
runs with plant friction, logs degraded like a real log, model friction 10 % off), with the
figures written into the doc. Nothing is read from earlier runs.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import ident_support as S  # noqa: E402

from adaptarm.cli import main as cli  # noqa: E402
from adaptarm.identification.estimate import EstimateOptions, estimate  # noqa: E402
from adaptarm.identification.logs import Degradation, degrade, read_log, write_log  # noqa: E402
from adaptarm.identification.preprocess import PreprocessOptions  # noqa: E402

COM = (0.0, 0.0, 0.1)


def fmt(x, s):
    return f"{x:.4f} ± {s:.4f}"


NAMES = ["m_kg", "mcx_kgm", "mcy_kgm", "mcz_kgm"]


def coverage_rows(label: str, e: np.ndarray, s_: np.ndarray) -> str:
    """One table row: coverage at 1 and 2 sigma, median bar / errors' spread, bar max / min."""
    cells = [
        f"{np.mean(np.abs(e[:, i]) <= s_[:, i]):.0%}, {np.mean(np.abs(e[:, i]) <= 2 * s_[:, i]):.0%}, "
        f"{np.median(s_[:, i]) / e[:, i].std():.2f}, {s_[:, i].max() / s_[:, i].min():.1f}"
        for i in range(len(NAMES))
    ]
    return f"| {label} | " + " | ".join(cells) + " |"


HEADER = [
    "| logs, error bar | "
    + " | ".join(f"{nm}: 1σ, 2σ coverage, bar/spread, bar max/min" for nm in NAMES)
    + " |",
    "|---|" + "---|" * len(NAMES),
]


def calibration_section(tmp: Path, sims: dict) -> list[str]:
    """40 seeded logs (white noise), whole 20 s and first 10 s, both covariances and the white bar."""
    keys = list(sims)
    variants = {
        "20 s": dict(window=None),
        "first 10 s": dict(window=(0.0, 10.0)),
    }
    errs = {(k, c): [] for k in variants for c in ("hac", "stationary")}
    stds = {key: [] for key in errs}
    whites = {k: [] for k in variants}
    for seed in range(40):
        (res, sc), m, c = sims[keys[seed % 4]]
        log = tmp / "cal.csv"
        S.synthetic_log(log, res, sc, seed=1000 + seed)
        scale = 1.0 + np.random.default_rng(seed).uniform(-0.1, 0.1, 6)
        mdl = S.with_friction(S.ur5(), scale)
        for k, v in variants.items():
            for cov in ("hac", "stationary"):
                o = EstimateOptions(
                    params="mass_com",
                    offsets=True,
                    covariance=cov,
                    preprocess=PreprocessOptions(window_s=v["window"]),
                )
                r = estimate(log, mdl, o).record
                errs[(k, cov)].append(np.array(r["theta_hat"]) - S.theta_true("mass_first_moment", m, c))
                stds[(k, cov)].append(r["theta_std"])
                if cov == "hac":
                    whites[k].append(r["theta_std_white_residuals"])
    lines = [
        "## Calibration of `theta_std` (40 seeded logs, white torque noise)",
        "",
        "Each log: one of the four runs above, its own degradation seed, and its own model friction",
        "error (×(1 + U(-0.1, 0.1)) per joint), estimated with `--params mass_com --offsets`.",
        "Coverage is of the truth (|error| <= 1 or 2 std); nominal is 68 % and 95 %. `hac` is the",
        "default (HAC of the scores, VAR(1) prewhitening); `stationary` is `--covariance stationary`",
        "(exact covariance under per-joint stationary noise, the residuals' autocovariance corrected",
        "for the fit); the white-noise bar is what a recursive estimator's covariance would claim.",
        "",
        *HEADER,
    ]
    for (k, cov), e in errs.items():
        lines.append(coverage_rows(f"{k}, {cov}", np.array(e), np.array(stds[(k, cov)])))
    for k in variants:
        lines.append(coverage_rows(f"{k}, white noise", np.array(errs[(k, "hac")]), np.array(whites[k])))
    return lines + [""]


def coloured_section(tmp: Path, sims: dict) -> list[str]:
    """The calibration set of tests/test_coverage.py: coloured torque noise and quantisation."""
    keys = [k for k in sims if not k.startswith("0.3")]
    errs = {"hac": [], "stationary": []}
    stds = {"hac": [], "stationary": []}
    for seed in range(30):
        (res, _sc), m, c = sims[keys[seed % 3]]
        log = tmp / "col.csv"
        S.coloured_log(log, res, seed=500 + seed)
        mdl = S.with_friction(S.ur5(), 1.0 + np.random.default_rng(seed).uniform(-0.1, 0.1, 6))
        for cov in errs:
            r = estimate(log, mdl, EstimateOptions(params="mass_com", offsets=True, covariance=cov)).record
            errs[cov].append(np.array(r["theta_hat"]) - S.theta_true("mass_first_moment", m, c))
            stds[cov].append(r["theta_std"])
    lines = [
        "## Calibration with coloured noise (30 seeded logs, `tests/test_coverage.py`)",
        "",
        "As above on three runs (1.0 kg at 0.1 m, no load, 0.7 kg off-axis), with AR(1) torque noise",
        "(0.05 N m, correlation time 0.2 s) added before the degradation (white 0.1 N m,",
        "quantisation 0.037 N m, offsets, repeats, jitter).",
        "",
        *HEADER,
    ]
    for cov in errs:
        lines.append(coverage_rows(f"20 s, {cov}", np.array(errs[cov]), np.array(stds[cov])))
    return lines + [
        "",
        "Why neither bar is nominal everywhere. The residual is zero-phase filtered and kept at ten",
        "times its cut-off, so neighbouring samples are strongly correlated and the autocorrelation",
        "oscillates over tens of samples. A kernel estimate of the scores' long-run variance from a",
        "few hundred such samples is biased low, and the fit removes from the residuals the part of",
        "the noise that looks like the regressors, the part that moves the estimate. VAR(1)",
        "prewhitening over-corrects: the recolouring `(I - Phi)^-1`, with `Phi` near its 0.97 cap,",
        "makes the HAC bar wider than the errors' spread and makes it vary between logs of one",
        "trajectory (the `bar max/min` column). `--covariance stationary` computes the estimate's",
        "covariance exactly for per-joint stationary noise, `G Sigma G^T`, with the residuals'",
        "autocovariance corrected for the fit's projection: on coloured noise it is the errors'",
        "spread, but a model error that follows the motion (the friction error of the white-noise",
        "set) enters it as long-correlated noise and makes it wide. The default stays the HAC, whose",
        "coverage of the truth is nearer nominal over both sets.",
        "",
    ]


def verdict_section(tmp: Path, sims: dict, model) -> list[str]:
    """The verdict on typical cases (same log as the ablations below)."""
    keys = list(sims)
    (res, sc), m, c = sims[keys[0]]
    log = tmp / "ver.csv"
    S.synthetic_log(log, res, sc, seed=7)
    scaled = tmp / "scaled.csv"
    lg = read_log(log, 6)
    write_log(scaled, lg.t, lg.q, lg.tau * np.array([1.0, 1.15, 0.85, 1.15, 1.0, 1.0]))
    rows = [
        ("1.0 kg at 0.1 m, `--params mass_com`", log, EstimateOptions(params="mass_com", offsets=True)),
        (
            "same, `--params mass` (load assumed at the flange)",
            log,
            EstimateOptions(params="mass", offsets=True),
        ),
        (
            "same, `--params mass --com-m 0 0 0.1`",
            log,
            EstimateOptions(params="mass", offsets=True, com_m=(0.0, 0.0, 0.1)),
        ),
        ("same, `--params full`", log, EstimateOptions(params="full", offsets=True)),
        (
            "torques of joints 2-4 scaled by 1.15, 0.85, 1.15, `--params mass_com`",
            scaled,
            EstimateOptions(params="mass_com", offsets=True),
        ),
    ]
    lines = [
        "## Verdicts (`estimate.json` `verdict`, `--strict` exits 1 unless `ok`)",
        "",
        "| case | mass [kg] | verdict | test statistics |",
        "|---|---|---|---|",
    ]
    for label, path, o in rows:
        r = estimate(path, model, o).record
        t = r["tests"]
        stats = []
        if t["joint_agreement"] and t["joint_agreement"]["p_value"] is not None:
            stats.append(
                f"joints: chi2 {t['joint_agreement']['wald']:.3g}, p {t['joint_agreement']['p_value']:.2g}"
            )
        if t["nested_model"]:
            n = t["nested_model"]
            stats.append(f"vs {n['richer']}: chi2 {n['wald']:.3g} ({n['dof']} dof), p {n['p_value']:.2g}")
        flagged = sum(w.startswith("unidentifiable") for w in r["warnings"])
        if flagged:
            stats.append(f"{flagged} parameters unidentifiable")
        lines.append(
            f"| {label} | {fmt(r['theta_hat'][0], r['theta_std'][0])} | {r['verdict']} | {'; '.join(stats)} |"
        )
    return lines + [""]


def baseline_section(tmp: Path, sims: dict) -> list[str]:
    """--baseline with a wrong arm model, and calibrate with a known mass."""
    import dataclasses

    import pinocchio as pin

    from adaptarm.identification.baseline import Baseline
    from adaptarm.identification.calibrate import calibrate

    keys = list(sims)
    logs = {}
    scale = np.array([1.0, 1.15, 0.85, 1.15, 1.0, 1.0])
    for i, k in enumerate((keys[0], keys[1], keys[3])):
        (res, sc), _m, _c = sims[k]
        clean = read_log(res.log, 6)
        cols, _ = degrade(clean.t, clean.q, clean.tau, clean.qd, np.random.default_rng(70 + i))
        t = cols["t"] + (1.2345 if i == 1 else 0.0)
        logs[k] = tmp / f"b{i}.csv"
        write_log(logs[k], t, cols["q"], cols["tau"])
        logs[k + " scaled"] = tmp / f"b{i}s.csv"
        write_log(logs[k + " scaled"], t, cols["q"], cols["tau"] / scale)
    robot = S.ur5()
    wrong = pin.Model(robot.bare_model)
    for j in range(1, wrong.njoints):
        f = 1.1 if j % 2 else 0.9
        inertia = wrong.inertias[j]
        wrong.inertias[j] = pin.Inertia(inertia.mass * f, inertia.lever, inertia.inertia * f)
    wrong = dataclasses.replace(robot, model=wrong, _bare_model=wrong)
    o = EstimateOptions(params="mass_com", offsets=True)
    base = Baseline(str(logs[keys[1]]))
    with_b = estimate(logs[keys[0]], wrong, o, base).record
    without = estimate(logs[keys[0]], wrong, o).record
    cal = calibrate(logs[keys[0] + " scaled"], Baseline(str(logs[keys[1] + " scaled"])), robot, 1.0)
    robot_cal = dataclasses.replace(robot, drive={"torque_scale": cal.torque_scale})
    second = estimate(
        logs[keys[3] + " scaled"], robot_cal, o, Baseline(str(logs[keys[1] + " scaled"]))
    ).record
    raw = estimate(logs[keys[3] + " scaled"], robot, o, Baseline(str(logs[keys[1] + " scaled"]))).record
    b = with_b["baseline"]
    sc_ = ", ".join(
        f"{x:.4f} ± {e:.4f}" if np.isfinite(e) else f"{x:.4f} (kept)"
        for x, e in zip(cal.record["torque_scale"], cal.record["torque_scale_std"], strict=True)
    )
    return [
        "## Baseline differencing and calibration with a known mass",
        "",
        "Logs of the 1.0 kg, unloaded and 0.7 kg runs, degraded as above; the unloaded one on a clock",
        "shifted by 1.2345 s. Arm model: link masses and inertias alternately ×1.1 and ×0.9, no friction.",
        "",
        "| estimate | mass [kg] | verdict |",
        "|---|---|---|",
        f"| 1.0 kg, wrong arm model, no baseline | {fmt(without['theta_hat'][0], without['theta_std'][0])} | {without['verdict']} |",
        f"| 1.0 kg, wrong arm model, `--baseline` | {fmt(with_b['theta_hat'][0], with_b['theta_std'][0])} | {with_b['verdict']} |",
        f"| 0.7 kg, torque scales 1.15 / 0.85 / 1.15 on joints 2-4, `--baseline` | {fmt(raw['theta_hat'][0], raw['theta_std'][0])} | {raw['verdict']} |",
        f"| same, with the factors of `calibrate` (1.0 kg run) | {fmt(second['theta_hat'][0], second['theta_std'][0])} | {second['verdict']} |",
        "",
        f"Alignment: offset {b['time_offset_s']:.4f} s (the clock shift, plus the few ms the loaded arm",
        f"lags its reference more than the unloaded one), rms position difference {b['rms_motion_difference_rad']:.4f} rad.",
        f"`calibrate` (com estimated): torque_scale [{sc_}] for true [1, 1.15, 0.85, 1.15, 1, 1];",
        f"centre of mass ({', '.join(f'{x:.4f}' for x in cal.record['com_m'])}) m.",
        "",
    ]


def main() -> None:
    lines = [
        "# Payload estimation: measured accuracy and calibration",
        "",
        "Generated by `benchmarks/identification_doc.py` (same protocol as",
        "`tests/test_identification.py`); rerun it after changing the estimator.",
        "",
        "Protocol: UR5 (example-robot-data URDF, load at `tool0`); a 20 s trajectory from",
        "`adaptarm excite --params mass_com` (6 optimiser iterations, as in the tests); closed-loop",
        "computed torque at 1 kHz with the plant's sigmoid friction (Gaz et al. 2019 form); the log",
        "written by `adaptarm run --log` and degraded by `adaptarm.identification.logs.degrade` (torque noise",
        "0.1 N m, quantisation 0.037 N m, offsets uniform in ±0.5 N m, 5 % repeated rows, ±0.3 ms",
        "stamp jitter, no velocity columns). The estimator's model has the plant's friction ×1.1.",
        "The plant friction's values (`tests/ident_support.py`, `PLANT_SIGMOID`) are of plausible size",
        "for a UR5, not a published identification; the model's sigmoid amplitudes are 10 % off.",
        "",
        "**What the error bar covers.** `theta_std` is the spread the estimate would have over",
        "repeated logs of the same motion with new measurement noise, white or coloured (a sandwich",
        "covariance of the method's own estimate: WLS, RPEM, or RLS with its forgetting weights). It",
        "does not cover a wrong model (a centre of mass the parameter set cannot express, missing",
        "friction, wrong link inertias) or wrong torque scales: those bias the number by more than",
        "the bar. The verdicts test for them (`joints_disagree`, `model_inadequate`,",
        "`unidentifiable`), `--baseline` cancels the arm model's errors, and `adaptarm calibrate`",
        "fits the torque scales with a known mass.",
        "",
    ]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        traj = tmp / "traj.csv"
        start = [f"{x:.6f}" for x in np.degrees(S.START)]
        t0 = time.perf_counter()
        cli(
            [
                "excite",
                str(S.ur5_urdf()),
                "--tool-frame",
                "tool0",
                "--duration-s",
                "20",
                "--out",
                str(traj),
                "--iterations",
                "6",
                "--start-deg",
                *start,
            ]
        )
        t_exc = time.perf_counter() - t0
        cases = {
            "1.0 kg at 0.1 m": (1.0, COM),
            "no payload": (0.0, COM),
            "0.3 kg at 0.1 m": (0.3, COM),
            "0.7 kg at (0.03, -0.02, 0.06) m": (0.7, (0.03, -0.02, 0.06)),
        }
        sims = {}
        t0 = time.perf_counter()
        for k, (m, c) in cases.items():
            sims[k] = (S.simulate(traj, mass_kg=m, com_m=c), m, c)
        t_sim = (time.perf_counter() - t0) / len(cases)
        model = S.with_friction(S.ur5(), 1.1)
        opts = EstimateOptions(params="mass_com", offsets=True, methods=("wls", "rls", "rpem"))
        lines += [
            "## Acceptance cases (`--params mass_com --offsets --method all`, log seed 7)",
            "",
            "| case | mass [kg] | centre of mass [m] | RLS - WLS [std] | RPEM - WLS [std] | cond | wall [s] |",
            "|---|---|---|---|---|---|---|",
        ]
        walls = []
        for k, ((res, sc), _m, _c) in sims.items():
            log = tmp / "log.csv"
            S.synthetic_log(log, res, sc, seed=7)
            t0 = time.perf_counter()
            r = estimate(log, model, opts).record
            walls.append(time.perf_counter() - t0)
            com = r["derived"].get("com_m")
            cs = r["derived"].get("com_std_m")
            com_s = "-" if com is None else ", ".join(fmt(x, s) for x, s in zip(com, cs, strict=True))

            def d(name, r=r):
                return ", ".join(f"{x:+.2f}" for x in r["methods"][name]["difference_from_wls_in_std"])

            lines.append(
                f"| {k} | {fmt(r['theta_hat'][0], r['theta_std'][0])} | {com_s} | {d('rls')} | {d('rpem')} | "
                f"{r['condition_number']:.3g} | {walls[-1]:.2f} |"
            )
        lines += [
            "",
            f"Timings on this machine: `excite` {t_exc:.1f} s, one 20 s closed-loop simulation {t_sim:.1f} s,",
            f"one estimate (20 k rows, all three methods) {np.median(walls):.2f} s (median).",
            "",
        ]
        lines += calibration_section(tmp, sims)
        lines += coloured_section(tmp, sims)
        lines += verdict_section(tmp, sims, model)
        lines += baseline_section(tmp, sims)
        # ablations on the 1 kg case
        keys = list(sims)
        (res, sc), m, c = sims[keys[0]]
        log = tmp / "abl.csv"
        S.synthetic_log(log, res, sc, seed=7)
        variants = [
            ("as above (model friction ×1.1, offsets, Butterworth differentiator)", model, opts),
            ("model friction exact", S.with_friction(S.ur5(), 1.0), opts),
            ("no friction in the model", S.ur5(), opts),
            ("offsets not estimated", model, EstimateOptions(params="mass_com", offsets=False)),
            (
                "Savitzky-Golay differentiator (order 5)",
                model,
                EstimateOptions(
                    params="mass_com",
                    offsets=True,
                    preprocess=PreprocessOptions(differentiator="savgol", cutoff_hz=5.0),
                ),
            ),
            (
                "Savitzky-Golay order 3, cut-off 5.5 Hz",
                model,
                EstimateOptions(
                    params="mass_com",
                    offsets=True,
                    preprocess=PreprocessOptions(differentiator="savgol", savgol_polyorder=3, cutoff_hz=5.5),
                ),
            ),
            (
                "`--params mass` (point load at the flange origin: wrong model)",
                model,
                EstimateOptions(params="mass", offsets=True),
            ),
            ("`--params full` (log-Cholesky)", model, EstimateOptions(params="full", offsets=True)),
            (
                "`--friction` (friction corrections estimated too)",
                model,
                EstimateOptions(params="mass_com", offsets=True, friction=True),
            ),
        ]
        lines += [
            "",
            "## What changes the 1 kg estimate (same log)",
            "",
            "| variant | mass [kg] | c_z [m] |",
            "|---|---|---|",
        ]
        for label, mdl, o in variants:
            r = estimate(log, mdl, o).record
            cz = r["derived"].get("com_m")
            czs = "-" if not cz else fmt(cz[2], r["derived"]["com_std_m"][2])
            lines.append(f"| {label} | {fmt(r['theta_hat'][0], r['theta_std'][0])} | {czs} |")
        clean = tmp / "clean.csv"
        S.synthetic_log(clean, res, sc, seed=7, spec=Degradation(0.0, 0.0, 0.0, 0.0, 0.0))
        r = estimate(clean, model, opts).record
        lines.append(
            f"| log without any degradation | {fmt(r['theta_hat'][0], r['theta_std'][0])} | "
            f"{fmt(r['derived']['com_m'][2], r['derived']['com_std_m'][2])} |"
        )
    lines.append("")
    (ROOT / "docs" / "identification.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
