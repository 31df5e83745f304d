"""Kim & Shin (1983): reproduce Tables II and III and Figs. 2-3, then go beyond.

One set of adaptation gains (``scenarios/kim-shin-*.toml``) serves every load and both
commands, as the paper requires.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from adaptarm.base.units import DEG_PER_RAD
from adaptarm.output.paths import scenario_path
from adaptarm.output.plotting import figure, save
from adaptarm.output.tables import read_csv, write_csv
from adaptarm.scenario import build, scenarios
from adaptarm.sim.results import SimResult
from adaptarm.studies.experiments import Section

__all__ = [
    "COMMANDS",
    "CSV_COLUMNS",
    "evaluate_gains",
    "LOADS_KG",
    "MAP_PERIODS_MS",
    "MAP_SCALES",
    "OTHER_ARMS",
    "other_arms",
    "PAPER_TABLE2",
    "PAPER_TABLE3",
    "read_stability_csv",
    "reference_torque_demand",
    "run",
    "run_table",
    "scaled_gains",
    "stability_map",
    "stability_sentence",
    "stability_sentences",
    "table_rows",
    "UNSTABLE_DEG",
    "variant_tables",
    "headline",
    "rows_from_tables",
    "VARIANTS",
    "HEADLINE",
    "PUMA560_FRICTION",
    "STABILITY_VARIANT",
    "write_stability_csv",
]

LOADS_KG = (0.0, 2.5, 5.0)

# Tables II and III of the paper: maximum position tracking error [deg], joints 1-3.
PAPER_TABLE2 = {0.0: (0.123, 0.399, 0.223), 2.5: (0.712, 0.692, 0.458), 5.0: (1.407, 0.959, 0.793)}
PAPER_TABLE3 = {0.0: (0.089, 0.303, 0.244), 2.5: (0.259, 0.511, 0.467), 5.0: (0.592, 0.734, 0.731)}
COMMANDS = {
    "step": ("kim-shin-step", PAPER_TABLE2, "Table II (step command)"),
    "ramp": ("kim-shin-ramp", PAPER_TABLE3, "Table III (saturated ramp command)"),
}


# Joint friction of the PUMA 560 referred to the link (viscous B G^2, Coulomb Tc G from the motor-side
# values of Corke's Robotics Toolbox mdl_puma560, after Corke & Armstrong-Helouvry 1994): the paper's
# simulator had friction (its footnote 3) but gives no values; the model the controller uses has none.
PUMA560_FRICTION = {
    "model": "viscous_coulomb",
    "viscous_Nms_per_rad": [5.80, 9.50, 3.98],
    "coulomb_Nm": [24.7, 13.6, 7.09],
}
PAPER_SETUP = {"simulation.pre_roll_s": 3.0, "simulation.torque_limits": "flag"}

# The readings of the paper's setting. The paper defines Delta K(0) as the integral from -inf to 0
# (eqs. 8-9): the adaptation has run before t = 0, so the pre-roll is the paper's setup; it gives
# no torque limit. The headline is that setup; every other row changes one thing.
VARIANTS: dict[str, tuple[str, str, dict]] = {
    "paper_setup": (
        "the paper's setup",
        "adaptation running before t = 0 (a 3 s pre-roll at the start pose builds Delta K(0), eqs. 8-9), "
        "no torque limit (the paper gives none; samples over the PUMA 560's limits are only counted), T = 1 ms",
        dict(PAPER_SETUP),
    ),
    "from_rest": (
        "from rest (Delta K(0) = 0)",
        "the paper's setup but starting the adaptation at t = 0 (no pre-roll), no torque limit, T = 1 ms",
        {"simulation.pre_roll_s": 0.0, "simulation.torque_limits": "flag"},
    ),
    "puma560_limits": (
        "from rest, with PUMA 560 torque limits (not from the paper)",
        "Delta K(0) = 0 and the torque clipped at (97.6, 186.4, 89.4) N m, the PUMA 560's limits borrowed "
        "from other sources (unverified against a primary text), T = 1 ms",
        {"simulation.pre_roll_s": 0.0, "simulation.torque_limits": "clip"},
    ),
    "period_2ms": (
        "the paper's setup at T = 2 ms",
        "the paper's setup with a 2 ms sample period (the paper gives none)",
        {**PAPER_SETUP, "simulation.sample_period_s": 0.002},
    ),
    "period_5ms": (
        "the paper's setup at T = 5 ms",
        "the paper's setup with a 5 ms sample period",
        {**PAPER_SETUP, "simulation.sample_period_s": 0.005},
    ),
    "friction": (
        "the paper's setup with joint friction (PUMA 560 values, not from the paper)",
        "the paper's setup with viscous and Coulomb friction in the plant (B = 5.80, 9.50, 3.98 N m s/rad, "
        "Fc = 24.7, 13.6, 7.09 N m: the PUMA 560's, referred to the link); the controller's model has none; "
        "plant step 0.125 ms (stiff near rest)",
        {**PAPER_SETUP, "robot.friction": PUMA560_FRICTION, "simulation.plant_step_s": 1.25e-4},
    ),
}
HEADLINE = "paper_setup"
# The gain search, the sensitivity table and the stability map (benchmarks/kim_shin_gains.py,
# committed outputs) were run from rest with the borrowed limits, the hardest reading.
STABILITY_VARIANT = "puma560_limits"
UNSTABLE_DEG = 10.0  # a run that diverges or exceeds this error counts as unstable


def run_table(
    command: str, overrides: dict | None = None, variant: str | None = None
) -> dict[float, SimResult]:
    """Run one command for the three loads (``variant``: a key of :data:`VARIANTS`, or the file as is)."""
    stem = COMMANDS[command][0]
    ov = {**(VARIANTS[variant][2] if variant else {}), **(overrides or {})}
    base = scenarios.load(scenario_path(stem), ov)
    return {m: build.run(base.with_overrides({"payload.mass_kg": m})) for m in LOADS_KG}


def table_rows(results: dict[float, SimResult], paper: dict, variant: str = "") -> list[dict]:
    rows = []
    for m, res in results.items():
        met = res.metrics()
        err = met["max_abs_tracking_error_deg"]
        sat = met.get("saturated_samples")
        # A diverged run's error and torque are inf, as in the stability map: the values at the
        # instant the loop stopped (1e17 deg, 1e108 N m) mean nothing beyond "diverged" and
        # turn on every last bit of the run.
        diverged = "diverged" in res.flags
        for j in range(3):
            e = float("inf") if diverged else float(err[j]) if err else float("nan")
            tau = float("inf") if diverged else float(met["peak_abs_torque_Nm"][j]) if err else float("nan")
            rows.append(
                {
                    "variant": variant,
                    "load_kg": m,
                    "joint": j + 1,
                    "paper_max_error_deg": paper[m][j],
                    "measured_max_error_deg": e,
                    "ratio": e / paper[m][j],
                    "peak_abs_torque_Nm": tau,
                    "torque_limit_Nm": float(res.robot.torque_limits_Nm[j]),
                    "saturated_samples": int(sat[j]) if sat else 0,
                    "status": res.status,
                }
            )
    return rows


CSV_COLUMNS = (
    "variant",
    "load_kg",
    "joint",
    "paper_max_error_deg",
    "measured_max_error_deg",
    "ratio",
    "peak_abs_torque_Nm",
    "torque_limit_Nm",
    "saturated_samples",
    "status",
)


def _write_csv(path: Path, rows: list[dict]) -> None:
    def fmt(v):
        return f"{v:.4f}" if isinstance(v, float) and not float(v).is_integer() else str(v)

    write_csv(path, CSV_COLUMNS, ([fmt(r[c]) for c in CSV_COLUMNS] for r in rows))


def reference_torque_demand(command: str) -> dict[float, np.ndarray]:
    """max |RNEA| along the reference model's own trajectory, per load: what exact tracking costs."""
    import pinocchio as pin

    out = {}
    for m in LOADS_KG:
        setup = build.build(scenarios.load(scenario_path(COMMANDS[command][0]), {"payload.mass_kg": m}))
        sim = setup.scenario.simulation
        t = np.arange(0.0, sim.duration_s + 0.5 * sim.sample_period_s, sim.sample_period_s)
        q, qd, qdd, _ = setup.reference.sample_many(t)
        model, data = setup.plant.model, setup.plant.model.createData()
        peak = np.zeros(setup.plant.n)
        for k in range(len(t)):
            np.maximum(peak, np.abs(pin.rnea(model, data, q[k], qd[k], qdd[k])), out=peak)
        out[m] = peak
    return out


def evaluate_gains(
    overrides: dict | None = None, periods_ms=(1.0, 2.0, 5.0), *, with_unlimited: bool = False
) -> dict:
    """One gain set from rest with the borrowed limits (:data:`STABILITY_VARIANT`): ratios at T = 1 ms,
    stability at each T, all loads, both commands.

    Stable means: no divergence and every joint's max error at most :data:`UNSTABLE_DEG`.
    With ``with_unlimited`` also the worst ratio and peak torque from rest without limits (what the gains ask for).
    """
    overrides = overrides or {}
    rows, stable, failed = [], {}, []
    for tms in periods_ms:
        ok = True
        for command, (_stem, paper, _title) in COMMANDS.items():
            res = run_table(
                command, {**overrides, "simulation.sample_period_s": tms / 1e3}, STABILITY_VARIANT
            )
            for m, r in res.items():
                err = r.metrics()["max_abs_tracking_error_deg"]
                good = "diverged" not in r.flags and bool(err) and max(err) <= UNSTABLE_DEG
                ok &= good
                if not good:
                    failed.append(f"{command} {m:g} kg {tms:g} ms")
            if tms == 1.0:
                rows += table_rows(res, paper, STABILITY_VARIANT)
        stable[tms] = ok
    out = {
        "worst_ratio": max(r["ratio"] for r in rows) if rows else float("nan"),
        "cells_lost": sum(r["ratio"] > 1.0 for r in rows),
        "saturated_samples": sum(r["saturated_samples"] for r in rows),
        "stable": stable,
        "unstable_cases": failed,
    }
    if with_unlimited:
        c_rows = []
        for command, (_stem, paper, _title) in COMMANDS.items():
            c_rows += table_rows(run_table(command, overrides, "from_rest"), paper)
        out["diverged_unlimited"] = sum(r["status"] == "diverged" for r in c_rows) // 3
        out["worst_ratio_unlimited"] = max(r["ratio"] for r in c_rows)
        out["peak_torque_unlimited_Nm"] = [
            max(
                (r["peak_abs_torque_Nm"] for r in c_rows if r["joint"] == j and r["status"] != "diverged"),
                default=float("nan"),
            )
            for j in (1, 2, 3)
        ]
    return out


def scaled_gains(scale: float) -> dict:
    """Overrides that scale F, F', M and M' of the shipped scenarios together."""
    c = scenarios.load(scenario_path("kim-shin-step")).controller
    return {
        "controller.F": c.F * scale,
        "controller.M": c.M * scale,
        "controller.F_prime": c.F_prime * scale,
        "controller.M_prime": c.M_prime * scale,
    }


def _figure(command: str, results: dict[float, SimResult], path: Path) -> None:
    fig, ax = figure(4, 1, sharex=True, height_per_row=2.0)
    for i, (m, res) in enumerate(results.items()):
        ls = ("-", "--", ":")[i]
        if i == 0:
            ax[0, 0].plot(res.t, res.r[:, 1] * DEG_PER_RAD, color="0.5", lw=0.8, label="command r")
            ax[0, 0].plot(res.t, res.q_ref[:, 1] * DEG_PER_RAD, "k:", lw=1.2, label="reference model")
        ax[0, 0].plot(res.t, res.q[:, 1] * DEG_PER_RAD, ls, lw=0.9, label=f"manipulator, {m:g} kg")
        ax[1, 0].plot(res.t, res.error[:, 1] * DEG_PER_RAD, ls, label=f"{m:g} kg")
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


MAP_SCALES = (0.1, 0.3, 1.0, 3.0, 10.0)
MAP_PERIODS_MS = (1.0, 2.0, 5.0, 10.0)


def stability_map(
    command: str = "step",
    scales=MAP_SCALES,
    periods_ms=MAP_PERIODS_MS,
    loads=LOADS_KG,
    unstable_deg: float = UNSTABLE_DEG,
) -> tuple[np.ndarray, tuple, tuple, tuple]:
    """Max error of ``command`` under :data:`STABILITY_VARIANT`, per load, over a common scale on F, F', M, M' and T.

    Returns ``grid`` of shape (loads, scales, periods), ``inf`` where the run diverged or
    exceeded ``unstable_deg``, and the three axes.
    """
    grid = np.full((len(loads), len(scales), len(periods_ms)), np.nan)
    for i, s in enumerate(scales):
        for j, tms in enumerate(periods_ms):
            res = run_table(
                command, {**scaled_gains(s), "simulation.sample_period_s": tms / 1e3}, STABILITY_VARIANT
            )
            for li, m in enumerate(loads):
                r = res[m]
                err = r.metrics()["max_abs_tracking_error_deg"]
                grid[li, i, j] = np.inf if "diverged" in r.flags or not err else max(err)
    grid[grid > unstable_deg] = np.inf
    return grid, tuple(scales), tuple(periods_ms), tuple(loads)


def _list(xs) -> str:
    xs = [f"{x:g}" for x in xs]
    return xs[0] if len(xs) == 1 else ", ".join(xs[:-1]) + " and " + xs[-1]


def stability_sentence(grid: np.ndarray, scales, periods, loads, command: str = "step") -> str:
    """The docs' and the report's stability statement, generated from the map (every load)."""
    stable = np.isfinite(grid)
    one = list(scales).index(1.0)
    groups: dict[str, list[float]] = {}  # which loads are stable at scale 1 -> the periods
    for j, tms in enumerate(periods):
        ok = [m for li, m in enumerate(loads) if stable[li, one, j]]
        if len(ok) == len(loads):
            key = "with every load"
        elif ok:
            key = f"with {_list(ok)} kg but not {_list([m for m in loads if m not in ok])} kg"
        else:
            key = "with none of the loads"
        groups.setdefault(key, []).append(tms)
    shipped = "; ".join(f"{k} at T = {_list(v)} ms" for k, v in groups.items())
    per_t = []
    for j, tms in enumerate(periods):
        cells = []
        for li, m in enumerate(loads):
            ok_scales = [sc for i, sc in enumerate(scales) if stable[li, i, j]]
            cells.append(f"{m:g} kg: {_list(ok_scales) if ok_scales else 'none'}")
        per_t.append(f"T = {tms:g} ms, " + "; ".join(cells))
    return (
        f"{command.capitalize()} command (from rest with the PUMA 560 limits: no pre-roll, torque clipped; stable = no divergence and "
        f"every error at most {UNSTABLE_DEG:g} deg), with F, F', M and M' scaled together by "
        f"{_list(scales)}: the shipped gains (scale 1) are stable {shipped}. Stable scales per sample "
        f"period and load: {'. '.join(per_t)}."
    )


def stability_sentences(maps: dict[str, tuple]) -> str:
    """One generated sentence per command of :func:`stability_map` results."""
    return "\n\n".join(stability_sentence(*m, command=c) for c, m in maps.items())


def write_stability_csv(path: Path, maps: dict[str, tuple]) -> None:
    rows = [
        (command, f"{m:g}", f"{s:g}", f"{tms:g}", f"{grid[li, i, j]:.6g}")
        for command, (grid, scales, periods, loads) in maps.items()
        for li, m in enumerate(loads)
        for i, s in enumerate(scales)
        for j, tms in enumerate(periods)
    ]
    write_csv(path, ("command", "load_kg", "scale", "sample_period_ms", "max_error_deg"), rows)


def read_stability_csv(path: Path) -> dict[str, tuple]:
    _, rows = read_csv(path)
    out = {}
    for command in dict.fromkeys(r[0] for r in rows):
        sub = [r for r in rows if r[0] == command]
        loads = tuple(sorted({float(r[1]) for r in sub}))
        scales = tuple(sorted({float(r[2]) for r in sub}))
        periods = tuple(sorted({float(r[3]) for r in sub}))
        grid = np.full((len(loads), len(scales), len(periods)), np.nan)
        for r in sub:
            grid[loads.index(float(r[1])), scales.index(float(r[2])), periods.index(float(r[3]))] = float(
                r[4]
            )
        out[command] = (grid, scales, periods, loads)
    return out


def _stability_figure(maps: dict[str, tuple], path: Path) -> None:
    """One panel per command and load; colour is log10 of the max error, unstable cells blank."""
    loads = next(iter(maps.values()))[3]
    fig, ax = figure(len(maps), len(loads), width=4.0 * len(loads), height_per_row=3.2)
    with np.errstate(divide="ignore"):
        shown = {c: np.log10(np.where(np.isfinite(m[0]), m[0], np.nan)) for c, m in maps.items()}
    finite = np.concatenate([v[np.isfinite(v)] for v in shown.values()])
    vmin, vmax = (finite.min(), finite.max()) if finite.size else (0.0, 1.0)
    for ci, (command, (grid, scales, periods, loads)) in enumerate(maps.items()):
        for li, m in enumerate(loads):
            a = ax[ci, li]
            a.imshow(shown[command][li], origin="lower", cmap="viridis", aspect="auto", vmin=vmin, vmax=vmax)
            for i in range(grid.shape[1]):
                for j in range(grid.shape[2]):
                    g = grid[li, i, j]
                    txt = "unstable" if not np.isfinite(g) else f"{g:.3g}"
                    a.text(
                        j, i, txt, ha="center", va="center", fontsize=7, color="w" if np.isfinite(g) else "r"
                    )
            a.set_xticks(range(len(periods)), [f"{p:g}" for p in periods])
            a.set_yticks(range(len(scales)), [f"{s:g}" for s in scales])
            a.set_xlabel("sample period T [ms]")
            a.set_title(f"{command}, {m:g} kg")
            a.grid(False)
        ax[ci, 0].set_ylabel("scale on F, F', M, M'")
    fig.suptitle(
        "Kim & Shin AMFC stability map, from rest with PUMA 560 limits, every load (unstable: diverged or > 10 deg)"
    )
    save(fig, path)


def _cell(r: dict) -> str:
    return f"{r['load_kg']:g} kg joint {r['joint']}: {r['measured_max_error_deg']:.3f} deg against {r['paper_max_error_deg']:.3f}"


def _variant_table(rows_by_variant: dict[str, list[dict]]) -> list[str]:
    """The one table builder: paper / ours / ratio per cell, every variant, and the samples over the limits."""
    out = [
        "| variant | load [kg] | joint 1 paper / ours / ratio | joint 2 paper / ours / ratio | joint 3 paper / ours / ratio | samples over the limit (j1, j2, j3) | status |",
        "|---|---|---|---|---|---|---|",
    ]
    for v, rows in rows_by_variant.items():
        for m in LOADS_KG:
            cells = [r for r in rows if r["load_kg"] == m]
            out.append(
                f"| {VARIANTS[v][0]} | {m:g} | "
                + " | ".join(
                    f"{r['paper_max_error_deg']:.3f} / **{r['measured_max_error_deg']:.3f}** / "
                    + (f"{r['ratio']:.2f}" if r["ratio"] <= 1 else f"**{r['ratio']:.2f} (lost)**")
                    for r in cells
                )
                + " | "
                + ", ".join(str(r["saturated_samples"]) for r in cells)
                + f" | {cells[0]['status']} |"
            )
    return out


def variant_tables(out_dir: Path, overrides: dict | None = None) -> tuple[dict, dict]:
    """Run Tables II and III in every variant; write the CSVs. Returns (rows, results)."""
    rows: dict[str, dict[str, list[dict]]] = {}
    results: dict[str, dict[str, dict[float, SimResult]]] = {}
    for command, (_stem, paper, _title) in COMMANDS.items():
        rows[command], results[command] = {}, {}
        for v in VARIANTS:
            res = run_table(command, overrides, v)
            results[command][v] = res
            rows[command][v] = table_rows(res, paper, v)
        tab = "kim_shin_table2.csv" if command == "step" else "kim_shin_table3.csv"
        _write_csv(out_dir / "tables" / tab, [r for v in VARIANTS for r in rows[command][v]])
    return rows, results


def _worst(rows: dict, variant: str) -> tuple[dict, int]:
    """Worst ratio per command and the number of the 18 cells lost, under ``variant``."""
    worst = {c: max(r["ratio"] for r in rows[c][variant]) for c in COMMANDS}
    lost = sum(r["ratio"] > 1.0 for c in COMMANDS for r in rows[c][variant])
    return worst, lost


def rows_from_tables(tables_dir: Path) -> dict[str, dict[str, list[dict]]]:
    """``rows[command][variant]`` read back from ``kim_shin_table2.csv`` / ``kim_shin_table3.csv``."""
    out: dict[str, dict[str, list[dict]]] = {}
    for command, tab in (("step", "kim_shin_table2.csv"), ("ramp", "kim_shin_table3.csv")):
        head, body = read_csv(Path(tables_dir) / tab)
        out[command] = {}
        for line in body:
            r = dict(zip(head, line, strict=True))
            row = {
                k: float(r[k]) for k in ("load_kg", "paper_max_error_deg", "measured_max_error_deg", "ratio")
            }
            row |= {
                "joint": int(r["joint"]),
                "status": r["status"],
                "saturated_samples": int(r["saturated_samples"]),
            }
            out[command].setdefault(r["variant"], []).append(row)
    return out


def headline(rows: dict) -> str:
    """The report's first Kim & Shin sentence: the paper's setup, then borrowed limits and 5 ms."""

    def ratios(v: str) -> str:
        worst, lost = _worst(rows, v)
        w = {k: f"{x:.2f}" if np.isfinite(x) else "diverged" for k, x in worst.items()}
        return f"worst ratio ours/paper {w['step']} (Table II) and {w['ramp']} (Table III), {lost} of 18 cells lost"

    lost_cells = [
        f"{COMMANDS[c][2].split(' (')[0]} {_cell(r)}"
        for c in COMMANDS
        for r in rows[c][HEADLINE]
        if r["ratio"] > 1.0
    ]
    text = (
        f"**Under the paper's own setup ({VARIANTS[HEADLINE][1]}): {ratios(HEADLINE)}.** "
        f"With the PUMA 560's borrowed torque limits and no pre-roll: {ratios('puma560_limits')}; "
        f"at T = 5 ms in the paper's setup: {ratios('period_5ms')} (T = 2 ms: {ratios('period_2ms')})."
    )
    if lost_cells:
        text += " Under the paper's setup the paper wins " + "; ".join(lost_cells) + "."
    return text


def _settings_md(c) -> list[str]:
    return [
        "Settings as in the paper: PUMA 600 joints 1-3 (Table I), Q = diag(10, 10, 10, 1, 1, 1), zeta = 1,",
        "omega = 3 rad/s (step) and 5 rad/s (ramp, T = 2 s), loads 0, 2.5 and 5 kg at the wrist, from",
        "(-60, -180, 90) deg to (-120, -135, 135) deg. Ours: one set of adaptation gains for all six",
        f"cases, F = M = {c.F:g}, F' = {c.F_prime:g}, M' = {c.M_prime:g}, G = N = 1, tuned by us against the",
        "paper's tables (the paper gives none); K_y, K_r from D(q) midway between start and target, no load;",
        "continuous RK4 plant. The paper states no sample period. The variants, each changing one thing",
        "from the paper's setup:",
        "",
        *[f"- **{VARIANTS[v][0]}** (`{v}`): {VARIANTS[v][1]}." for v in VARIANTS],
        "",
        "The torque limits (97.6, 186.4, 89.4) N m are the PUMA 560's (docs/robots.md), not checked against",
        "a primary text: unverified. The paper gives none for its PUMA 600 and only says that the gains are",
        "limited by the saturation on the control input. Its simulator had friction (footnote 3); the",
        "friction row uses the PUMA 560's, as no PUMA 600 values are given.",
        "",
    ]


def _demand_md(results: dict) -> list[str]:
    """Inverse dynamics along the reference model's trajectory against the borrowed limits."""
    demand = {k: reference_torque_demand(k) for k in COMMANDS}
    md = [
        "Torque that exact tracking of the reference model needs (inverse dynamics along the reference",
        "trajectory), against the borrowed limits: where it exceeds a limit no controller can follow the",
        "model exactly with those limits.",
        "",
        "| command | load [kg] | joint 1 [N m] | joint 2 [N m] | joint 3 [N m] |",
        "|---|---|---|---|---|",
    ]
    lim = results["step"][HEADLINE][0.0].robot.torque_limits_Nm
    for k in COMMANDS:
        for m, pk in demand[k].items():
            md.append(
                f"| {k} | {m:g} | "
                + " | ".join(
                    f"**{x:.1f}** (over {lj:g})" if x > lj else f"{x:.1f}"
                    for x, lj in zip(pk, lim, strict=True)
                )
                + " |"
            )
    return [*md, ""]


def _command_md(command: str, rows: dict, results: dict, out_dir: Path) -> list[str]:
    """One command: the variant table, worst ratios, peak torques and the figure (the paper's setup)."""
    title = COMMANDS[command][2]
    fig_name = f"kim_shin_fig{2 if command == 'step' else 3}.png"
    _figure(command, results[command][HEADLINE], out_dir / "figures" / fig_name)
    worst = {v: max(r["ratio"] for r in rows[command][v]) for v in VARIANTS}
    lost = {v: sum(r["ratio"] > 1.0 for r in rows[command][v]) for v in VARIANTS}
    peaks = [
        "| variant | load [kg] | peak torque joint 1 [N m] | joint 2 [N m] | joint 3 [N m] |",
        "|---|---|---|---|---|",
    ]
    for v in VARIANTS:
        for m, res in results[command][v].items():
            pk = res.metrics()["peak_abs_torque_Nm"] or [float("nan")] * 3
            peaks.append(f"| {VARIANTS[v][0]} | {m:g} | " + " | ".join(f"{x:.1f}" for x in pk) + " |")
    return [
        f"### {title}",
        "",
        "Maximum position tracking error between the reference model and the manipulator [deg]: paper /",
        "ours (bold) / ratio ours/paper; a ratio above 1 is a cell the paper wins. Samples over the limit:",
        "logged samples whose commanded torque exceeded a PUMA 560 limit (clipped only in the",
        "`puma560_limits` row, applied and counted in the others); status as in docs/concepts.md.",
        "",
        *_variant_table(rows[command]),
        "",
        "Worst ratio and cells lost: "
        + "; ".join(
            f"{VARIANTS[v][0]} {worst[v]:.2f}, {lost[v]} of 9 lost"
            if np.isfinite(worst[v])
            else f"{VARIANTS[v][0]} diverged, {lost[v]} of 9 lost"
            for v in VARIANTS
        )
        + ".",
        "",
        "Peak torques:",
        "",
        *peaks,
        "",
        f"![{title}, the paper's setup](figures/{fig_name} \"{title} under the paper's setup: joint 2 against the command and the reference model, the errors, the torques and Delta K_r of joint 3; look at how closely the joint follows the reference model at each load.\")",
        "",
    ]


def _other_arms_md(arms: list[dict]) -> list[str]:
    """One row per arm and command, one column per joint for the errors and for the torques."""
    n = max((len(r["max_error_deg"] or []) for r in arms), default=0)
    head = [f"max error j{j + 1} [deg]" for j in range(n)] + [f"peak torque j{j + 1} [N m]" for j in range(n)]
    md = [
        "### Beyond the paper: the same controller on other arms",
        "",
        "Unchanged design (same gains; K_y, K_r from each arm's own inertia at the midway pose), scenario",
        "settings (3 s pre-roll, torque unlimited); '-' where an arm has fewer joints.",
        "",
        "| robot | command | load [kg] | status | " + " | ".join(head) + " |",
        "|---|---|---|---|" + "---|" * len(head),
    ]
    for r in arms:
        err = [f"{x:.3f}" for x in r["max_error_deg"] or []]
        pk = [f"{x:.0f}" for x in r["peak_torque_Nm"] or []]
        cells = err + ["-"] * (n - len(err)) + pk + ["-"] * (n - len(pk))
        md.append(
            f"| {r['robot']} | {r['command']} | {r['load_kg']:g} | {r['status']} | "
            + " | ".join(cells)
            + " |"
        )
    return [*md, ""]


def _stability_md(out_dir: Path) -> tuple[list[str], dict]:
    maps = {command: stability_map(command) for command in COMMANDS}
    write_stability_csv(out_dir / "tables" / "kim_shin_stability.csv", maps)
    _stability_figure(maps, out_dir / "figures" / "kim_shin_stability.png")
    stable = np.concatenate([np.isfinite(m[0]).ravel() for m in maps.values()])
    md = [
        "### Stability margin of the chosen gains, every load",
        "",
        f"Maximum error over the three joints (both commands, {VARIANTS[STABILITY_VARIANT][0]}: the hardest",
        "reading), with F, F', M and M' scaled together and the sample period varied. Cells marked unstable",
        f"diverged or exceeded {UNSTABLE_DEG:g} deg. {int(stable.sum())} of {stable.size} cells are stable.",
        "",
        "![stability map](figures/kim_shin_stability.png \"One panel per command and load: each cell is the largest error over the three joints [deg] for a scale on the gains F, F', M, M' (rows) and a sample period (columns), colour on a log scale; cells marked unstable diverged or exceeded the threshold. Look along the scale-1 row for the chosen gains.\")",
        "",
    ]
    return md, maps


def run(out_dir: Path) -> Section:
    """Run the Kim & Shin experiments; write tables and figures; return the report section."""
    rows, results = variant_tables(out_dir)
    c = scenarios.load(scenario_path("kim-shin-step")).controller
    md = [headline(rows), "", *_settings_md(c), *_demand_md(results)]
    for command in COMMANDS:
        md += _command_md(command, rows, results, out_dir)
    md += [
        "The paper's figures survive only as captions in the text available to us; ours (the paper's setup)",
        "follow their layout (joint 2 against command and reference model, errors, torques, Delta K_r of",
        "joint 3). The gain search and the gain-sensitivity table are in docs/kim_shin1983.md (from",
        "`benchmarks/kim_shin_gains.py`, too slow for `make run`).",
        "",
    ]
    arms = other_arms()
    md += _other_arms_md(arms)
    stab_md, maps = _stability_md(out_dir)
    md += stab_md
    worst, lost = _worst(rows, HEADLINE)
    numbers = {command: rows[command] for command in COMMANDS}
    numbers.update(
        worst_ratio_paper_setup=worst,
        cells_lost_paper_setup=lost,
        worst_ratio_by_variant={v: _worst(rows, v)[0] for v in VARIANTS},
        other_arms=arms,
        stability={k: m[0].tolist() for k, m in maps.items()},
    )
    return Section(
        "Kim & Shin (1983): adaptive model following control of the PUMA 600", "\n".join(md), numbers=numbers
    )
