"""Kim & Shin (1983): reproduce Tables II and III and Figs. 2-3, then go beyond.

One set of adaptation gains (``scenarios/kim-shin-*.toml``) serves every load and both
commands, as the paper requires.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import build, scenarios
from ..io import atomic_write_text
from ..paths import scenario_path
from ..plotting import figure, save
from ..results import SimResult
from . import Section

DEG = 180.0 / np.pi
LOADS_KG = (0.0, 2.5, 5.0)

# Tables II and III of the paper: maximum position tracking error [deg], joints 1-3.
PAPER_TABLE2 = {0.0: (0.123, 0.399, 0.223), 2.5: (0.712, 0.692, 0.458), 5.0: (1.407, 0.959, 0.793)}
PAPER_TABLE3 = {0.0: (0.089, 0.303, 0.244), 2.5: (0.259, 0.511, 0.467), 5.0: (0.592, 0.734, 0.731)}
COMMANDS = {
    "step": ("kim-shin-step", PAPER_TABLE2, "Table II (step command)"),
    "ramp": ("kim-shin-ramp", PAPER_TABLE3, "Table III (saturated ramp command)"),
}


def run_table(command: str, overrides: dict | None = None) -> dict[float, SimResult]:
    """Run one command for the three loads."""
    stem = COMMANDS[command][0]
    base = scenarios.load(scenario_path(stem), overrides)
    return {m: build.run(base.with_overrides({"payload.mass_kg": m})) for m in LOADS_KG}


def table_rows(results: dict[float, SimResult], paper: dict) -> list[dict]:
    rows = []
    for m, res in results.items():
        err = res.metrics()["max_abs_tracking_error_deg"]
        for j in range(3):
            rows.append(
                {
                    "load_kg": m,
                    "joint": j + 1,
                    "paper_max_error_deg": paper[m][j],
                    "measured_max_error_deg": float(err[j]) if err else float("nan"),
                }
            )
    return rows


def _write_csv(path: Path, rows: list[dict]) -> None:
    cols = ["load_kg", "joint", "paper_max_error_deg", "measured_max_error_deg"]
    lines = [",".join(cols)] + [
        f"{r['load_kg']},{r['joint']},{r['paper_max_error_deg']},{r['measured_max_error_deg']:.4f}"
        for r in rows
    ]
    atomic_write_text(path, "\n".join(lines) + "\n")


def _side_by_side(rows: list[dict]) -> str:
    out = [
        "| load [kg] | joint 1 paper | joint 1 ours | joint 2 paper | joint 2 ours | joint 3 paper | joint 3 ours |",
        "|---|---|---|---|---|---|---|",
    ]
    for m in LOADS_KG:
        cells = [r for r in rows if r["load_kg"] == m]
        out.append(
            f"| {m:g} | "
            + " | ".join(
                f"{r['paper_max_error_deg']:.3f} | **{r['measured_max_error_deg']:.3f}**" for r in cells
            )
            + " |"
        )
    return "\n".join(out)


def _figure(command: str, results: dict[float, SimResult], path: Path) -> None:
    fig, ax = figure(4, 1, sharex=True, height_per_row=2.0)
    for i, (m, res) in enumerate(results.items()):
        ls = ("-", "--", ":")[i]
        if i == 0:
            ax[0, 0].plot(res.t, res.r[:, 1] * DEG, color="0.5", lw=0.8, label="command r")
            ax[0, 0].plot(res.t, res.q_ref[:, 1] * DEG, "k:", lw=1.2, label="reference model")
        ax[0, 0].plot(res.t, res.q[:, 1] * DEG, ls, lw=0.9, label=f"manipulator, {m:g} kg")
        ax[1, 0].plot(res.t, res.error[:, 1] * DEG, ls, label=f"{m:g} kg")
        ax[2, 0].plot(res.t, res.tau[:, 1], ls, label=f"{m:g} kg")
        ax[3, 0].plot(res.t, res.signals["dK_r"][:, 2], ls, label=f"{m:g} kg")
    ax[0, 0].set_ylabel("joint 2 [deg]")
    ax[1, 0].set_ylabel("joint 2 error [deg]")
    ax[2, 0].set_ylabel("joint 2 torque [N m]")
    ax[3, 0].set_ylabel("dK_r, joint 3 [N m/rad]")
    ax[3, 0].set_xlabel("time [s]")
    for a in ax[:, 0]:
        a.legend(fontsize=7, ncol=2)
    fig.suptitle(f"Kim & Shin (1983) Fig. {2 if command == 'step' else 3}: {command} command, PUMA 600")
    save(fig, path)


OTHER_ARMS = {
    "puma560-3": {"reference.start_deg": [0.0, 0.0, -90.0], "reference.target_deg": [-60.0, 45.0, -135.0]},
    "egeland3": {"reference.start_deg": [0.0, -90.0, 90.0], "reference.target_deg": [-60.0, -45.0, 45.0]},
}


def other_arms() -> list[dict]:
    """The same gains on other arms (K_y, K_r recomputed from each arm's inertia)."""
    rows = []
    for arm, ov in OTHER_ARMS.items():
        for command in ("step", "ramp"):
            base = scenarios.load(scenario_path(COMMANDS[command][0]), {"robot.name": arm, **ov})
            for m in (0.0, 2.5):
                res = build.run(base.with_overrides({"payload.mass_kg": m}))
                met = res.metrics()
                rows.append(
                    {
                        "robot": arm,
                        "command": command,
                        "load_kg": m,
                        "status": res.status,
                        "max_error_deg": met["max_abs_tracking_error_deg"],
                        "peak_torque_Nm": met["peak_abs_torque_Nm"],
                    }
                )
    return rows


def stability_map(
    scales=(0.1, 0.3, 1.0, 3.0, 10.0, 30.0), periods_ms=(0.5, 1.0, 2.0, 5.0, 10.0), unstable_deg: float = 10.0
) -> tuple[np.ndarray, tuple, tuple]:
    """Max error (5 kg, step) over a common scale on F, F', M, M' and over the sample period."""
    base = scenarios.load(scenario_path("kim-shin-step"), {"payload.mass_kg": 5.0})
    grid = np.full((len(scales), len(periods_ms)), np.nan)
    for i, s in enumerate(scales):
        for j, tms in enumerate(periods_ms):
            c = base.controller
            sc = base.with_overrides(
                {
                    "controller.F": c.F * s,
                    "controller.M": c.M * s,
                    "controller.F_prime": c.F_prime * s,
                    "controller.M_prime": c.M_prime * s,
                    "simulation.sample_period_s": tms / 1e3,
                }
            )
            res = build.run(sc)
            err = res.metrics()["max_abs_tracking_error_deg"]
            grid[i, j] = np.inf if res.status != "ok" or not err else max(err)
    grid[grid > unstable_deg] = np.inf
    return grid, scales, periods_ms


def _stability_figure(grid, scales, periods, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = figure(1, 1, width=6.0, height_per_row=3.6)
    a = ax[0, 0]
    shown = np.where(np.isfinite(grid), grid, np.nan)
    im = a.imshow(np.log10(shown), origin="lower", cmap="viridis", aspect="auto")
    for i in range(grid.shape[0]):
        for j in range(grid.shape[1]):
            txt = "unstable" if not np.isfinite(grid[i, j]) else f"{grid[i, j]:.3g}"
            a.text(
                j, i, txt, ha="center", va="center", fontsize=7, color="w" if np.isfinite(grid[i, j]) else "r"
            )
    a.set_xticks(range(len(periods)), [f"{p:g}" for p in periods])
    a.set_yticks(range(len(scales)), [f"{s:g}" for s in scales])
    a.set_xlabel("sample period T [ms]")
    a.set_ylabel("scale on F, F', M, M' (1 = shipped gains)")
    a.grid(False)
    plt.colorbar(im, ax=a, label="log10 max error [deg]")
    fig.suptitle("Kim & Shin AMFC stability map: step command, 5 kg load (unstable: diverged or > 10 deg)")
    save(fig, path)


def run(out_dir: Path) -> Section:
    """Run the Kim & Shin experiments; write tables and figures; return the report section."""
    md = []
    numbers: dict = {}
    all_beat = True
    for command, (_stem, paper, title) in COMMANDS.items():
        results = run_table(command)
        rows = table_rows(results, paper)
        tab = "kim_shin_table2.csv" if command == "step" else "kim_shin_table3.csv"
        _write_csv(out_dir / "tables" / tab, rows)
        beat = all(r["measured_max_error_deg"] <= r["paper_max_error_deg"] for r in rows)
        all_beat &= beat
        worst = max(r["measured_max_error_deg"] / r["paper_max_error_deg"] for r in rows)
        fig_name = f"kim_shin_fig{2 if command == 'step' else 3}.png"
        _figure(command, results, out_dir / "figures" / fig_name)
        peaks = ["| load [kg] | joint 1 [N m] | joint 2 [N m] | joint 3 [N m] |", "|---|---|---|---|"]
        for m, res in results.items():
            pk = res.metrics()["peak_abs_torque_Nm"]
            peaks.append(f"| {m:g} | " + " | ".join(f"{x:.1f}" for x in pk) + " |")
        md += [
            f"### {title}",
            "",
            "Maximum position tracking error between the reference model and the manipulator [deg]; ours in bold.",
            "",
            _side_by_side(rows),
            "",
            f"Every cell at or below the paper's: **{'yes' if beat else 'NO'}** (largest ratio ours/paper: {worst:.2f}).",
            "",
            "Peak torques:",
            "",
            *peaks,
            "",
            f"![{title}](figures/{fig_name})",
            "",
        ]
        numbers[command] = rows

    sc = scenarios.load(scenario_path("kim-shin-step"))
    c = sc.controller
    md.insert(
        0,
        "\n".join(
            [
                "Settings as in the paper: PUMA 600 joints 1-3 (Table I), Q = diag(10, 10, 10, 1, 1, 1), zeta = 1,",
                "omega = 3 rad/s (step) and 5 rad/s (ramp, T = 2 s), loads 0, 2.5 and 5 kg at the wrist, from",
                "(-60, -180, 90) deg to (-120, -135, 135) deg. Ours: one set of adaptation gains for all six",
                f"cases, F = M = {c.F:g}, F' = {c.F_prime:g}, M' = {c.M_prime:g}, G = N = 1; the controller runs at",
                f"T = {sc.simulation.sample_period_s * 1e3:g} ms on a continuous RK4 plant; K_y, K_r from D(q) midway between",
                f"start and target, no load; a {sc.simulation.pre_roll_s:g} s pre-roll at the start pose builds Delta K(0) (not counted).",
                "",
                "The paper's figures survive only as captions in the text available to us; ours follow their",
                "layout (joint 2 against command and reference model, errors, torques, Delta K_r of joint 3).",
                "",
            ]
        ),
    )
    md.insert(
        1,
        f"**All cells of Tables II and III at or below the paper's values: {'yes' if all_beat else 'NO'}.**\n",
    )

    arms = other_arms()
    md += [
        "### Beyond the paper: the same controller on other arms",
        "",
        "Unchanged design (same gains; K_y, K_r from each arm's own inertia at the midway pose).",
        "",
        "| robot | command | load [kg] | status | max error per joint [deg] | peak torque per joint [N m] |",
        "|---|---|---|---|---|---|",
    ]
    for r in arms:
        err = "-" if not r["max_error_deg"] else ", ".join(f"{x:.3f}" for x in r["max_error_deg"])
        pk = "-" if not r["peak_torque_Nm"] else ", ".join(f"{x:.0f}" for x in r["peak_torque_Nm"])
        md.append(f"| {r['robot']} | {r['command']} | {r['load_kg']:g} | {r['status']} | {err} | {pk} |")
    md.append("")

    grid, scales, periods = stability_map()
    _stability_figure(grid, scales, periods, out_dir / "figures" / "kim_shin_stability.png")
    stable = np.isfinite(grid)
    j1 = list(periods).index(1.0)
    col = stable[:, j1]
    max_scale = max((s for s, ok in zip(scales, col, strict=True) if ok), default=None)
    md += [
        "### Beyond the paper: stability margin of the chosen gains",
        "",
        "Maximum error over the three joints (step command, 5 kg), with F, F', M and M' scaled together and the",
        "sample period varied. Cells marked unstable diverged or exceeded 10 deg.",
        "",
        f"At T = 1 ms the loop stays stable up to a scale of {max_scale:g} on the shipped gains;"
        f" {int(stable.sum())} of {stable.size} cells are stable.",
        "",
        "![stability map](figures/kim_shin_stability.png)",
        "",
    ]
    numbers.update(all_beat=all_beat, other_arms=arms, stability=grid.tolist())
    return Section(
        "Kim & Shin (1983): adaptive model following control of the PUMA 600", "\n".join(md), numbers=numbers
    )
