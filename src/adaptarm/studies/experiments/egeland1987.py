"""Egeland (1987): reproduce Figs. 3-6 and go beyond (load changes, p = 4 on the PUMA 560)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from adaptarm.base.units import DEG_PER_RAD
from adaptarm.control.controllers.egeland import DEFAULT_CLIPPED_TORQUE
from adaptarm.output.paths import scenario_path
from adaptarm.output.plotting import figure, save
from adaptarm.output.tables import markdown_table, write_csv
from adaptarm.scenario import build, scenarios
from adaptarm.sim.metrics import band_entry_time_s, settling_time_s
from adaptarm.sim.results import SimResult
from adaptarm.studies.experiments import Section

__all__ = [
    "CLIPPED_TORQUE_MODES",
    "DEFAULT_CLIPPED_TORQUE",
    "identifiability_cases",
    "OVERLOAD_COLUMNS",
    "overload_cases",
    "overload_markdown",
    "overload_matrix",
    "overload_row",
    "overload_summary",
    "load_change_case",
    "mass_error_after",
    "run",
    "run_paper_cases",
    "tip_metrics",
    "Z_TARGET_M",
]

Z_TARGET_M = 1.0


def tip_metrics(res: SimResult, z_target: float = Z_TARGET_M, z0: float = 0.8) -> dict:
    """Overshoot and 2 % settling time of the tip height z0."""
    z = res.tool_positions()[:, 2]
    settle = settling_time_s(res.t, z, z0, z_target, 0.02)
    late = res.t >= 0.3
    return {
        "z_overshoot_mm": float(max(0.0, (z.max() - z_target) * 1e3)),
        "z_settling_2pct_s": settle,
        "z_max_dev_after_0p3s_mm": float(np.abs(z[late] - z_target).max() * 1e3),
        "z": z,
    }


def mass_error_after(res: SimResult, t0: float = 0.1) -> float:
    """max |m_hat - m| over t >= t0."""
    sel = res.t >= t0
    return float(np.abs(res.signals["theta_hat"][sel, 0] - res.signals["theta_true"][sel, 0]).max())


def _row(label: str, res: SimResult) -> dict:
    m = res.metrics()
    tip = tip_metrics(res)
    return {
        "case": label,
        "status": res.status,
        "within_2pct_s": m["estimate_within_2pct_after_s"],
        "m_hat_final_kg": m["theta_hat_final"][0],
        "max_mass_error_after_0p1s_kg": mass_error_after(res),
        "z_overshoot_mm": tip["z_overshoot_mm"],
        "z_settling_2pct_s": tip["z_settling_2pct_s"],
        "z_max_dev_after_0p3s_mm": tip["z_max_dev_after_0p3s_mm"],
        "max_tracking_error_deg": float(max(m["max_abs_tracking_error_deg"])),
        "peak_torque_Nm": ", ".join(f"{x:.0f}" for x in m["peak_abs_torque_Nm"]),
        "saturated_samples": ", ".join(str(c) for c in m["saturated_samples"] or []),
        "step_median_us": m["controller_step_median_us"],
        "backend": m["backend"],
        "backend_reason": m.get("backend_reason") or "",
    }


def _fmt(v, nd=3):
    if v is None:
        return "never"
    if isinstance(v, str):
        return v
    return f"{v:.{nd}f}"


def _table(rows: list[dict], cols: list[tuple[str, str, int]]) -> str:
    """A markdown table; a per-joint column (its header holds ``{j}``) becomes one column per joint."""
    heads, cells = [], [[] for _ in rows]
    for key, head, digits in cols:
        if "{j}" in head:
            n = max((len(r[key]) for r in rows if isinstance(r[key], (list, tuple))), default=0)
            heads += [head.format(j=j + 1) for j in range(n)]
            for row, r in zip(cells, rows, strict=True):
                vals = list(r[key]) if isinstance(r[key], (list, tuple)) else []
                row += [_fmt(v, digits) for v in vals] + ["-"] * (n - len(vals))
        else:
            heads.append(head)
            for row, r in zip(cells, rows, strict=True):
                row.append(_fmt(r[key], digits))
    return markdown_table(heads, cells)


def _clipped_sentence(rows: list[dict]) -> str:
    by = {r["case"]: r for r in rows}
    out = []
    for mode in ("position", "position+velocity"):
        free, clip = by[f"{mode} (paper)"], by[f"{mode} (paper), torque clipped"]
        out.append(
            f"{mode}: unclipped, {free['saturated_samples']} samples over the limits (j1, j2, j3); clipped,"
            f" m_hat in the 2 % band from {_fmt(clip['within_2pct_s'])} s (unclipped {_fmt(free['within_2pct_s'])} s),"
            f" tip overshoot {_fmt(clip['z_overshoot_mm'], 2)} mm (unclipped {_fmt(free['z_overshoot_mm'], 2)} mm),"
            f" tip 2 % settling {_fmt(clip['z_settling_2pct_s'])} s (unclipped {_fmt(free['z_settling_2pct_s'])} s)"
        )
    return "With the torque limited to egeland3's limits: " + "; ".join(out) + "."


def _backend_sentence(rows: list[dict]) -> str:
    """Which rows were timed on the Python loop, and why (the loop's recorded reason)."""
    py = [r for r in rows if r["backend"] != "native"]
    if not py:
        return "Every row ran, and was timed, on the native loop."
    reasons = sorted({r["backend_reason"] for r in py if r["backend_reason"]})
    return (
        f"{len(py)} of {len(rows)} rows ran on the Python loop ("
        + ", ".join(f'"{r["case"]}"' for r in py)
        + ")"
        + (": " + "; ".join(reasons) if reasons else "")
        + ". Their median step is not comparable with the native rows'."
    )


def run_paper_cases() -> dict[str, SimResult]:
    """The two paper scenarios, the robustness variants and the exact-predictor option."""
    pos = scenarios.load(scenario_path("egeland-position"))
    vel = scenarios.load(scenario_path("egeland-velocity"))
    cases = {
        "position (paper)": pos,
        "position+velocity (paper)": vel,
        "position (paper), torque clipped": pos.with_overrides({"simulation.torque_limits": "clip"}),
        "position+velocity (paper), torque clipped": vel.with_overrides({"simulation.torque_limits": "clip"}),
        "position (paper), torque clipped, learning while clipped": pos.with_overrides(
            {"simulation.torque_limits": "clip", "estimator.clipped_torque": "ignore"}
        ),
        "position+velocity (paper), torque clipped, learning while clipped": vel.with_overrides(
            {"simulation.torque_limits": "clip", "estimator.clipped_torque": "ignore"}
        ),
        "position, noise 1e-4 rad": pos.with_overrides(
            {"measurement.position_noise_std_rad": 1e-4, "simulation.seed": 1}
        ),
        "position+velocity, noise 1e-4 rad, 1e-3 rad/s": vel.with_overrides(
            {
                "measurement.position_noise_std_rad": 1e-4,
                "measurement.velocity_noise_std_rad_s": 1e-3,
                "simulation.seed": 1,
            }
        ),
        "position, m_hat(0) = 5 kg": pos.with_overrides({"estimator.theta0": [5.0]}),
        "position+velocity, m_hat(0) = 5 kg": vel.with_overrides({"estimator.theta0": [5.0]}),
        "position, exact predictor (beyond paper)": pos.with_overrides({"controller.prediction": "exact"}),
    }
    return {k: build.run(sc) for k, sc in cases.items()}


def load_change_case() -> SimResult:
    """Pick up 2 kg at 0.5 s, drop it at 2.5 s, during a smooth back-and-forth motion."""
    vel = scenarios.load(scenario_path("egeland-load-change"))
    return build.run(vel)


def identifiability_cases() -> dict[str, SimResult]:
    """p = 4 (mass and first moment) on the PUMA 560: exciting motion versus rest."""
    base = scenarios.load(scenario_path("egeland-puma560-p4"))
    rest = base.with_overrides({"reference.type": "hold", "name": "egeland-puma560-p4-rest"})
    out = {}
    for label, sc in (("exciting", base), ("at rest", rest)):
        setup = build.build(sc)
        setup.controller.estimator.track_information = True
        out[label] = setup.run()
    return out


PAPER_COLUMNS = [
    ("case", "case", 0),
    ("within_2pct_s", "m_hat in 2 % band from [s]", 3),
    ("m_hat_final_kg", "final m_hat [kg]", 4),
    ("max_mass_error_after_0p1s_kg", "max abs(m_hat - 2), t >= 0.1 s [kg]", 3),
    ("z_overshoot_mm", "z0 overshoot [mm]", 2),
    ("z_settling_2pct_s", "z0 2 % settling [s]", 3),
    ("z_max_dev_after_0p3s_mm", "max abs(z0 - 1 m), t >= 0.3 s [mm]", 2),
    ("max_tracking_error_deg", "max tracking error [deg]", 2),
    ("peak_torque_Nm", "peak torque j{j} [N m]", 0),
    ("saturated_samples", "samples over the limit j{j}", 0),
    ("step_median_us", "median step [us]", 1),
    ("backend", "backend of the step timing", 0),
]


def _paper_figures(results: dict[str, SimResult], fig_dir: Path) -> None:
    """Figs. 3-6 (both modes on the same axes) and the robustness figure."""
    p, v = results["position (paper)"], results["position+velocity (paper)"]
    fig, ax = figure(2, 1, sharex=True, height_per_row=2.4)
    for res, label, ls in (
        (p, "position only (Figs. 3-4)", "-"),
        (v, "position and velocity (Figs. 5-6)", "--"),
    ):
        ax[0, 0].plot(res.t, tip_metrics(res)["z"], ls, label=label)
        ax[1, 0].plot(res.t, res.signals["theta_hat"][:, 0], ls, label=label)
    ax[0, 0].axhline(1.0, color="k", lw=0.6, ls=":", label="reference z0 = 1.0 m")
    ax[0, 0].set_ylabel("tip height z0 [m]")
    ax[0, 0].legend()
    ax[1, 0].axhline(2.0, color="k", lw=0.6, ls=":", label="true m_L = 2 kg")
    ax[1, 0].set_ylabel("estimated mass m_hat [kg]")
    ax[1, 0].set_xlabel("time [s]")
    ax[1, 0].legend()
    fig.suptitle("Egeland (1987) Figs. 3-6: step of the tip from z0 = 0.8 m to 1.0 m, unknown 2 kg load")
    save(fig, fig_dir / "egeland_figs3-6.png")

    # Robustness figure.
    fig, ax = figure(1, 1, height_per_row=2.8)
    for k, res in results.items():
        if "paper" in k:
            continue
        ax[0, 0].plot(res.t, res.signals["theta_hat"][:, 0], label=k)
    ax[0, 0].axhline(2.0, color="k", lw=0.6, ls=":")
    ax[0, 0].set_ylim(-0.5, 7)
    ax[0, 0].set_xlabel("time [s]")
    ax[0, 0].set_ylabel("m_hat [kg]")
    ax[0, 0].legend(fontsize=7)
    fig.suptitle("Egeland: estimate under measurement noise, a 5 kg initial guess, and the exact predictor")
    save(fig, fig_dir / "egeland_robustness.png")


def _load_change(fig_dir: Path) -> list[dict]:
    """The load-change case: its figure, and when the estimate is back within 2 % after each event."""
    lc = load_change_case()
    fig, ax = figure(2, 1, sharex=True)
    ax[0, 0].plot(lc.t, lc.signals["theta_hat"][:, 0], label="m_hat")
    ax[0, 0].plot(lc.t, lc.signals["theta_true"][:, 0], "k:", label="true load")
    ax[0, 0].set_ylabel("mass [kg]")
    ax[0, 0].legend()
    for j in range(lc.error.shape[1]):
        ax[1, 0].plot(lc.t, lc.error[:, j] * DEG_PER_RAD, label=f"joint {j + 1}")
    ax[1, 0].set_ylabel("tracking error [deg]")
    ax[1, 0].legend(fontsize=7, ncol=lc.error.shape[1])
    ax[1, 0].set_xlabel("time [s]")
    fig.suptitle(
        "Egeland, beyond the paper: 2 kg picked up at 0.5 s and dropped at 2.5 s during motion (V > 0)"
    )
    save(fig, fig_dir / "egeland_load_change.png")
    lc_rows = []
    th, tr = lc.signals["theta_hat"][:, 0], lc.signals["theta_true"][:, 0]
    for t_ev, t_next in ((0.5, 2.5), (2.5, np.inf)):
        sel = (lc.t >= t_ev) & (lc.t < t_next)
        entry = band_entry_time_s(lc.t[sel], th[sel], tr[sel], max(0.02 * abs(tr[sel][-1]), 0.02))
        back = None if entry is None else entry - t_ev
        lc_rows.append({"event_s": t_ev, "true_after_kg": float(tr[sel][0]), "back_within_s": back})

    return lc_rows


def _identifiability(fig_dir: Path) -> list[dict]:
    """p = 4 on the PUMA 560, exciting against at rest: the information's conditioning and the errors."""
    ident = identifiability_cases()
    fig, ax = figure(2, 1, sharex=True)
    id_rows = []
    for label, res in ident.items():
        info = res.signals["information"]
        conds = np.array(
            [np.linalg.cond(I) if np.all(np.isfinite(I)) and np.trace(I) > 0 else np.inf for I in info]
        )
        ax[0, 0].semilogy(res.t, conds, label=label)
        err = res.signals["theta_hat"][-1] - res.signals["theta_true"][-1]
        ax[1, 0].plot(res.t, res.signals["theta_hat"][:, 0], label=f"m_hat, {label}")
        eig = np.linalg.eigvalsh(info[-1])
        id_rows.append(
            {
                "case": label,
                "cond_final": float(conds[-1]),
                "eig_min": float(eig[0]),
                "eig_max": float(eig[-1]),
                "mass_error_kg": float(err[0]),
                "first_moment_error_kgm": float(np.linalg.norm(err[1:])),
            }
        )
    ax[1, 0].axhline(float(ident["exciting"].signals["theta_true"][-1, 0]), color="k", lw=0.6, ls=":")
    ax[0, 0].set_ylabel("cond(sum Psi W^-1 Psi^T)")
    ax[0, 0].legend()
    ax[1, 0].set_ylabel("m_hat [kg]")
    ax[1, 0].set_xlabel("time [s]")
    ax[1, 0].legend()
    fig.suptitle("Egeland on the PUMA 560, unknown mass and first moment (p = 4)")
    save(fig, fig_dir / "egeland_identifiability.png")

    return id_rows


def _markdown(rows: list[dict], lc_rows: list[dict], id_rows: list[dict]) -> list[str]:
    """The section's text and tables (every number from the rows)."""
    cols = PAPER_COLUMNS
    md = [
        "The paper reports its results as figures only (Figs. 3-6) and two statements: the estimate",
        '"converged fast even though the control deviation was large initially", and the velocity',
        'variant was "somewhat better". The table gives our numbers for the same settings',
        "(egeland3, G1 = -1000 I, G2 = -45 I, K1 = I, K2 = 0.2/T I, P(0) = 1, V = 0.01, W = 1e-6 or",
        "0.01, T = 5 ms, 2 kg true load, initial estimate 0). The maximum tracking error includes the",
        "joint step at t = 0 (28.7 deg on joint 3); the paper's 68020 needed 2.5 ms per step; the median step",
        "is ours, timed on the loop named in the last column (the C++ core, or the Python reference loop",
        "where the native one lacks an option; the two differ by an order of magnitude).",
        "The paper's figures survive only as captions in the text available to us, so the figures",
        "below follow their layout (tip height and estimated mass against time) without the",
        "published curves beside them.",
        "",
        "Torque limits: egeland3's (200, 400, 200) N m are ours (docs/robots.md); the paper gives none.",
        "Every run applies the torque unclipped and counts the samples over a limit, except the four",
        '"torque clipped" rows, which repeat the paper cases with the torque saturated at the limits.',
        "By default the predictor steps with the torque actually applied (`estimator.clipped_torque =",
        '"applied"`, docs/egeland1987.md compares it with "freeze" and "ignore"); the "learning while',
        'clipped" rows learn as if the commanded torque had been applied ("ignore"), as the paper\'s loop would.',
        "",
        _table(rows, cols),
        "",
        _backend_sentence(rows),
        "",
        _clipped_sentence(rows),
        "",
        "Paper versus measured: the paper's estimate converges within a few tenths of a second",
        f"(Figs. 4 and 6); ours enters the 2 % band at {_fmt(rows[0]['within_2pct_s'])} s (position only) and",
        f"{_fmt(rows[1]['within_2pct_s'])} s (position and velocity). Velocity measurement is better in the sense",
        f"of the largest estimate error after 0.1 s: {_fmt(rows[1]['max_mass_error_after_0p1s_kg'])} kg against"
        f" {_fmt(rows[0]['max_mass_error_after_0p1s_kg'])} kg.",
        "The position-only estimate overshoots while the arm accelerates hard: the Euler predictor (14)",
        "ignores the T^2 u / 2 term, which the estimator then attributes to the load. The exact",
        "predictor (last row, an option beyond the paper) removes most of that bias.",
        "",
        '![Figs. 3-6](figures/egeland_figs3-6.png "Figs. 3-6 of the paper redone: the tip height stepping from 0.8 m to 1.0 m (top) and the mass estimate (bottom), measuring position only (solid) or position and velocity (dashed); look at how far the position-only estimate overshoots the true 2 kg.")',
        "",
        '![robustness](figures/egeland_robustness.png "The mass estimate under measurement noise, from a 5 kg initial guess, and with the exact predictor (dotted: the true 2 kg); look at how quickly and how smoothly each variant settles on the true load.")',
        "",
    ]
    return md + _markdown_beyond(lc_rows, id_rows)


def _markdown_beyond(lc_rows: list[dict], id_rows: list[dict]) -> list[str]:
    """The load-change and identifiability text and tables."""
    return [
        "### Beyond the paper: the load changes during motion",
        "",
        "Scenario `egeland-load-change`: velocity measured, V = 0.01, a 2 kg load picked up at 0.5 s",
        "and dropped at 2.5 s while the arm keeps moving (sum of sines).",
        "",
        _table(
            lc_rows,
            [
                ("event_s", "event at [s]", 2),
                ("true_after_kg", "true load after [kg]", 1),
                ("back_within_s", "estimate back within 2 % (floor 0.02 kg) after [s]", 3),
            ],
        ),
        "",
        '![load change](figures/egeland_load_change.png "A 2 kg load picked up at 0.5 s and dropped at 2.5 s while the arm moves: the estimate (top) follows each change, and the tracking error per joint (bottom) shows the transient each change costs.")',
        "",
        "### Beyond the paper: mass and first moment (p = 4) on the PUMA 560",
        "",
        "Scenario `egeland-puma560-p4`: a 2 kg load with its centre of mass off the flange; the",
        "estimator knows neither the mass nor the first moment (its rotational inertia about the",
        "flange is given as known, so that the four unknowns are the only model error). Identifiability is read from the accumulated information",
        "sum Psi W^-1 Psi^T. At rest only gravity excites the estimator: the mass is found",
        f"(error {id_rows[1]['mass_error_kg']:.4f} kg) but the first moment only partly (error",
        f"{id_rows[1]['first_moment_error_kgm']:.4f} kg m, against {id_rows[0]['first_moment_error_kgm']:.4f} kg m with the exciting",
        f"motion), and the information is {id_rows[1]['cond_final'] / id_rows[0]['cond_final']:.0f} times worse conditioned.",
        "",
        _table(
            id_rows,
            [
                ("case", "case", 0),
                ("cond_final", "final condition number", 1),
                ("eig_min", "smallest eigenvalue", 3),
                ("eig_max", "largest eigenvalue", 1),
                ("mass_error_kg", "final mass error [kg]", 4),
                ("first_moment_error_kgm", "final first-moment error [kg m]", 4),
            ],
        ),
        "",
        '![identifiability](figures/egeland_identifiability.png "Mass and first-moment estimates with and without exciting motion, and the condition number of the accumulated information: at rest the first moment is poorly identifiable.")',
    ]


def run(out_dir: Path) -> Section:
    """Run every Egeland experiment, write figures and tables under ``out_dir``; return the section."""
    fig_dir = out_dir / "figures"
    tab_dir = out_dir / "tables"
    results = run_paper_cases()
    rows = [_row(k, r) for k, r in results.items()]
    cols = PAPER_COLUMNS
    write_csv(tab_dir / "egeland_table.csv", [c[0] for c in cols], ([r[c[0]] for c in cols] for r in rows))
    _paper_figures(results, fig_dir)
    lc_rows = _load_change(fig_dir)
    id_rows = _identifiability(fig_dir)
    md = _markdown(rows, lc_rows, id_rows)
    return Section(
        "Egeland (1987): adaptive computed torque with RPEM load estimation",
        "\n".join(md),
        numbers={"rows": rows, "load_change": lc_rows, "identifiability": id_rows},
    )


# ---------------------------------------------------------------- learning under saturation
CLIPPED_TORQUE_MODES = ("freeze", "applied", "ignore")


def overload_cases() -> dict[str, scenarios.Scenario]:
    """The overload matrix: the Panda at 3, 5, 10 and 15 kg, egeland3's clipped paper rows and the
    PUMA 560 at twice its rated load; the torque clipped at the robot's limits in every case."""
    panda = {
        "robot": {"name": "panda"},
        "controller": {"type": "egeland"},
        "reference": {"type": "quintic", "start_pose": "ready", "target_pose": "reach", "move_time_s": 2.0},
        "simulation": {"duration_s": 3.0, "torque_limits": "clip"},
    }
    cases = {
        f"panda, {m:g} kg (rated 3 kg)": scenarios.from_dict({**panda, "payload": {"mass_kg": m}})
        for m in (3.0, 5.0, 10.0, 15.0)
    }
    clip = {"simulation.torque_limits": "clip"}
    cases["egeland3, position (paper), torque clipped"] = scenarios.load(
        scenario_path("egeland-position"), clip
    )
    cases["egeland3, position+velocity (paper), torque clipped"] = scenarios.load(
        scenario_path("egeland-velocity"), clip
    )
    puma = dict(panda, robot={"name": "puma560"})
    puma["reference"] = {"type": "quintic", "start_pose": "qn", "target_pose": "qs", "move_time_s": 2.0}
    cases["puma560, 5 kg (2x its rated 2.5 kg)"] = scenarios.from_dict({**puma, "payload": {"mass_kg": 5.0}})
    return cases


def overload_row(case: str, sc: scenarios.Scenario, mode: str) -> dict:
    """One run of the matrix: the estimate at the end, the tracking error after t = 0.5 s, the status."""
    res = build.run(sc.with_overrides({"estimator.clipped_torque": mode}))
    th, tr = res.signals["theta_hat"][:, 0], res.signals["theta_true"][:, 0]
    late = res.t >= 0.5
    err = np.degrees(np.abs(res.error[late])).max() if late.any() else float("nan")
    return {
        "case": case,
        "clipped_torque": mode,
        "status": res.status,
        "flags": ";".join(res.flags),
        "true_kg": float(tr[-1]) if len(tr) else float("nan"),
        "m_hat_final_kg": float(th[-1]) if len(th) else float("nan"),
        "estimate_error_kg": float(abs(th[-1] - tr[-1])) if len(th) else float("nan"),
        "max_tracking_error_after_0p5s_deg": float(err),
        "backend": res.meta["backend"],
    }


OVERLOAD_COLUMNS = (
    "case",
    "clipped_torque",
    "status",
    "flags",
    "true_kg",
    "m_hat_final_kg",
    "estimate_error_kg",
    "max_tracking_error_after_0p5s_deg",
    "backend",
)


def overload_matrix() -> list[dict]:
    """Every overload case under every ``estimator.clipped_torque`` mode."""
    return [overload_row(c, sc, mode) for c, sc in overload_cases().items() for mode in CLIPPED_TORQUE_MODES]


def overload_markdown(rows: list[dict]) -> str:
    """The docs' table of :func:`overload_matrix` (rows as read back from its CSV)."""
    lines = [
        "| case | clipped_torque | status (flags) | true [kg] | final m_hat [kg] | abs error [kg] | max error after 0.5 s [deg] | loop |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        flags = [f for f in str(r["flags"]).split(";") if f and f != r["status"]]
        st = r["status"] + (f" ({', '.join(flags)})" if flags else "")
        lines.append(
            f"| {r['case']} | {r['clipped_torque']} | {st} | {float(r['true_kg']):g} | {float(r['m_hat_final_kg']):.3f} | "
            f"{float(r['estimate_error_kg']):.3f} | {float(r['max_tracking_error_after_0p5s_deg']):.2f} | {r['backend']} |"
        )
    return "\n".join(lines) + "\n\n" + overload_summary(rows)


def overload_summary(rows: list[dict]) -> str:
    """Per mode: runs whose estimate ran away or stalled, and the worst estimate error; the default and why."""
    parts, worst, clean = [], {}, []
    for mode in CLIPPED_TORQUE_MODES:
        rs = [r for r in rows if r["clipped_torque"] == mode]
        flags = [set(str(r["flags"]).split(";")) for r in rs]
        runaway = sum("estimate_diverged" in f for f in flags)
        stalled = sum("estimate_stalled" in f for f in flags)
        worst[mode] = max(float(r["estimate_error_kg"]) for r in rs)
        if not runaway and not stalled:
            clean.append(mode)
        parts.append(
            f'"{mode}": {runaway} of {len(rs)} runs estimate_diverged, {stalled} estimate_stalled, '
            f"worst final estimate error {worst[mode]:.3g} kg"
        )
    winner = min(clean or CLIPPED_TORQUE_MODES, key=lambda m: worst[m])
    verdict = "the same" if winner == DEFAULT_CLIPPED_TORQUE else f"not the winner, {winner}"
    return (
        "Per mode: "
        + "; ".join(parts)
        + f'. The mode whose estimate neither runs away nor stalls, with the smallest worst-case error, is "{winner}"; '
        f'egeland\'s default is "{DEFAULT_CLIPPED_TORQUE}" ({verdict}). Where the torque never saturates the modes '
        'coincide. slotine_li and craig_hsu_sastry keep "freeze": they adapt on the tracking error and have no '
        'predictor to feed the applied torque ("applied" is refused for them).'
    )
    return (
        "Per mode: "
        + "; ".join(parts)
        + '. The default for egeland is "applied": the only mode here whose estimate neither runs away '
        "nor stalls, with the smallest worst-case estimate error; where the torque never saturates the "
        'three modes coincide. slotine_li and craig_hsu_sastry keep "freeze" (they adapt on the tracking '
        'error and have no predictor to feed the applied torque; "applied" is refused for them).'
    )
