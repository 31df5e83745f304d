"""``adaptarm compare``: every controller on the same plants, payloads, commands and sensors.

The matrix (``MATRIX``) crosses robots, payloads (none, the rated load, twice it, the rated
load picked up mid-motion), commands (model-filtered step and saturated ramp as in Kim &
Shin, a smooth quintic move) and measurements (ideal; encoder noise plus quantisation).
Each controller's gains come from ``scenarios/compare/<controller>.toml``, tuned once on
``scenarios/compare/tuning.toml`` (``docs/compare.md``). All runs share a pre-roll at the
start pose: the arm has been holding its load before the move (this gives Kim & Shin's
adaptive gains their equilibrium and the estimators the same head start).
"""

from __future__ import annotations

import itertools
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import build, scenarios
from .errors import ConfigError
from .io import atomic_write_text
from .metrics import rms_over_columns
from .paths import scenario_dir
from .tables import write_csv

CONTROLLERS = (
    "pd_gravity",
    "computed_torque",
    "computed_torque_oracle",
    "craig_hsu_sastry",
    "slotine_li",
    "egeland",
    "kim_shin",
)
ADAPTIVE = ("craig_hsu_sastry", "slotine_li", "egeland", "kim_shin")

ROBOT_MOVES = {  # start pose and target (deg)
    "egeland3": ([0.0, -90.0, 90.0], [30.0, -60.0, 60.0]),
    "puma600": ([-60.0, -180.0, 90.0], [-120.0, -135.0, 135.0]),
    "puma560": ([0.0, 45.0, -180.0, 0.0, 45.0, 0.0], [30.0, 20.0, -150.0, 20.0, 25.0, 30.0]),
}
PAYLOADS = ("none", "nominal", "twice_nominal", "pickup")
COMMANDS = ("step", "ramp", "smooth")
MEASUREMENTS = ("ideal", "encoder")
QUICK = {
    "robots": ("puma600",),
    "payloads": ("none", "nominal", "twice_nominal"),
    "commands": ("smooth",),
    "measurements": ("ideal",),
}


@dataclass(frozen=True)
class Cell:
    robot: str
    payload: str
    command: str
    measurement: str

    @property
    def label(self) -> str:
        return f"{self.robot}/{self.payload}/{self.command}/{self.measurement}"


def matrix(quick: bool = False) -> list[Cell]:
    axes = (
        QUICK
        if quick
        else {
            "robots": tuple(ROBOT_MOVES),
            "payloads": PAYLOADS,
            "commands": COMMANDS,
            "measurements": MEASUREMENTS,
        }
    )
    return [
        Cell(*c)
        for c in itertools.product(axes["robots"], axes["payloads"], axes["commands"], axes["measurements"])
    ]


def controller_settings(name: str) -> dict[str, Any]:
    path = scenario_dir() / "compare" / f"{name}.toml"
    if not path.is_file():
        raise ConfigError("compare", f"missing tuned settings {path}")
    return tomllib.loads(path.read_text())


def cell_scenario(cell: Cell, controller: str) -> scenarios.Scenario:
    """The scenario of one controller in one cell."""
    from . import robots

    rated = robots.get(cell.robot).rated_payload_kg
    start, target = ROBOT_MOVES[cell.robot]
    raw: dict[str, Any] = {
        "name": f"compare-{cell.label.replace('/', '-')}-{controller}",
        "robot": {"name": cell.robot},
        "payload": {
            "mass_kg": {"none": 0.0, "nominal": rated, "twice_nominal": 2 * rated, "pickup": rated}[
                cell.payload
            ]
        },
        "reference": {"start_deg": start, "target_deg": target},
        "measurement": {"mode": "position_velocity"},
        "simulation": {"duration_s": 4.0, "sample_period_s": 0.001, "pre_roll_s": 2.0, "seed": 1},
    }
    if cell.payload == "pickup":
        raw["payload"]["pickup_s"] = 1.0
    omega = 3.0
    if cell.command == "step":
        raw["reference"] |= {"type": "reference_model", "command": "step", "natural_frequency_rad_s": 3.0}
    elif cell.command == "ramp":
        omega = 5.0
        raw["reference"] |= {
            "type": "reference_model",
            "command": "ramp",
            "ramp_time_s": 2.0,
            "natural_frequency_rad_s": 5.0,
        }
    else:
        omega = 5.0
        raw["reference"] |= {"type": "quintic", "t_start_s": 0.0, "move_time_s": 2.0}
    if cell.measurement == "encoder":
        raw["measurement"] |= {
            "position_noise_std_rad": 2e-5,
            "position_resolution_rad": 1.5e-5,
            "velocity_noise_std_rad_s": 2e-3,
        }
    settings = controller_settings(controller)
    for sec, values in settings.items():
        raw.setdefault(sec, {}).update(values)
    if controller == "kim_shin":
        raw["controller"]["natural_frequency_rad_s"] = omega
    return scenarios.from_dict(raw, source=f"scenarios/compare/{controller}.toml")


def run_batch(batch: list[tuple[int, tuple]]) -> list[dict[str, Any]]:
    """Leaderboard rows of a batch of (index, (cell, controller, backend)) jobs (never raises for one run)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        return [{"job": i, **_run_one(job)} for i, job in batch]


def _lost(batch: list, message: str) -> list[dict[str, Any]]:
    return [
        {"job": i, "robot": c.robot, "payload": c.payload, "command": c.command, "measurement": c.measurement}
        | {"controller": ctrl, "status": "failed", "note": message}
        for i, (c, ctrl, *_) in batch
    ]


def _run_one(args: tuple) -> dict[str, Any]:
    cell, controller, *rest = args
    backend = rest[0] if rest else "auto"
    row: dict[str, Any] = {
        "robot": cell.robot,
        "payload": cell.payload,
        "command": cell.command,
        "measurement": cell.measurement,
        "controller": controller,
    }
    try:
        sc = cell_scenario(cell, controller)
        res = build.run(sc.with_overrides({"simulation.backend": backend}) if backend != "auto" else sc)
    except ConfigError as exc:  # a bad cell is a failure to see, never a silent "not applicable"
        return row | {"status": "failed", "note": str(exc)}
    m = res.metrics()
    row |= {"status": res.status, "note": res.message}
    if m["max_abs_tracking_error_deg"]:  # every number is metrics.json's, summarised over joints
        row |= {
            "rms_error_deg": rms_over_columns(m["rms_tracking_error_deg"]),
            "max_error_deg": max(m["max_abs_tracking_error_deg"]),
            "settling_time_s": m["settling_time_2pct_s"],
            "rms_torque_Nm": rms_over_columns(m["rms_torque_Nm"]),
            "peak_torque_Nm": max(m["peak_abs_torque_Nm"]),
            "step_median_us": m["controller_step_median_us"],
        }
    if m["theta_hat_final"] is not None:
        row["param_error_final"] = float(abs(m["theta_hat_final"][0] - m["theta_true"][0]))
        row["convergence_time_s"] = m["estimate_within_2pct_after_s"]
    else:
        row["param_error_final"] = "no estimate"
        row["convergence_time_s"] = "no estimate"
    return row


FIELDS = [
    "robot",
    "payload",
    "command",
    "measurement",
    "controller",
    "status",
    "rms_error_deg",
    "max_error_deg",
    "settling_time_s",
    "rms_torque_Nm",
    "peak_torque_Nm",
    "param_error_final",
    "convergence_time_s",
    "step_median_us",
    "note",
]


def run_compare(
    out_dir: Path,
    *,
    quick: bool = False,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = False,
    backend: str = "auto",
) -> list[dict]:
    """Run the matrix, write ``leaderboard.csv``, ``leaderboard.md`` and plots; return the rows.

    ``backend`` is every run's ``simulation.backend`` (``auto``: native where a twin exists).

    The runs go through the sweep engine's executor (:mod:`adaptarm.sweep.executor`): local
    workers that survive a dead worker, SIGTERM handled like Ctrl-C, or a Dask cluster.
    """
    from .sweep.executor import check_scheduler, execute, worker_count

    if scheduler:
        check_scheduler(scheduler)
    jobs = list(enumerate((cell, c, backend) for cell in matrix(quick) for c in CONTROLLERS))
    batches = [jobs[i : i + 2] for i in range(0, len(jobs), 2)]
    n = worker_count(workers, len(batches))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(jobs), desc="compare", unit="run")
    found: dict[int, dict] = {}
    stream = execute(batches, n, scheduler, fn=run_batch, lost=_lost)
    try:
        for rows in stream:
            for r in rows:
                found[r.pop("job")] = r
            if bar is not None:
                bar.update(len(rows))
    finally:
        stream.close()
        if bar is not None:
            bar.close()
    rows = [found[i] for i in range(len(jobs))]
    write_outputs(out_dir, rows)
    return rows


def write_outputs(out_dir: Path, rows: list[dict]) -> None:
    write_csv(out_dir / "leaderboard.csv", FIELDS, ([r.get(k) for k in FIELDS] for r in rows))
    atomic_write_text(out_dir / "leaderboard.md", leaderboard_markdown(rows))
    plot_leaderboard(out_dir, rows)


def _num(v) -> float | None:
    return float(v) if isinstance(v, (int, float)) and v is not None and np.isfinite(v) else None


def verdicts(rows: list[dict]) -> list[str]:
    """Does each adaptive controller beat nominal computed torque on every loaded cell?"""
    out = []
    key = lambda r: (r["robot"], r["payload"], r["command"], r["measurement"])  # noqa: E731
    nominal = {key(r): _num(r.get("rms_error_deg")) for r in rows if r["controller"] == "computed_torque"}
    for c in ADAPTIVE:
        lost = [
            r
            for r in rows
            if r["controller"] == c
            and r["payload"] != "none"
            and not (
                _num(r.get("rms_error_deg")) is not None
                and nominal.get(key(r)) is not None
                and r["rms_error_deg"] < nominal[key(r)]
            )
        ]
        n_loaded = sum(1 for r in rows if r["controller"] == c and r["payload"] != "none")
        if not lost:
            out.append(f"- {c}: beats nominal computed torque in RMS error on all {n_loaded} loaded cells.")
        else:
            cells = ", ".join(
                f"{r['robot']}/{r['payload']}/{r['command']}/{r['measurement']}" for r in lost[:6]
            )
            more = "" if len(lost) <= 6 else f" and {len(lost) - 6} more"
            out.append(
                f"- {c}: does NOT beat nominal computed torque on {len(lost)} of {n_loaded} loaded cells "
                f"({cells}{more})."
            )
    return out


def leaderboard_markdown(rows: list[dict]) -> str:
    lines = [
        "# Leaderboard",
        "",
        "Each controller on every cell of the matrix; gains from `scenarios/compare/`.",
        "",
        "## Summary over all cells",
        "",
        "| controller | cells run | median RMS error [deg] | worst max error [deg] | median RMS torque [N m] | median step [us] |",
        "|---|---|---|---|---|---|",
    ]
    for c in CONTROLLERS:
        rs = [r for r in rows if r["controller"] == c and _num(r.get("rms_error_deg")) is not None]
        if not rs:
            lines.append(f"| {c} | 0 | - | - | - | - |")
            continue
        lines.append(
            f"| {c} | {len(rs)} | {np.median([r['rms_error_deg'] for r in rs]):.4f} | "
            f"{max(r['max_error_deg'] for r in rs):.3f} | {np.median([r['rms_torque_Nm'] for r in rs]):.1f} | "
            f"{np.median([r['step_median_us'] for r in rs]):.1f} |"
        )
    lines += [
        "",
        "## Adaptive controllers against nominal computed torque (loaded cells)",
        "",
        *verdicts(rows),
        "",
        "## Every cell",
        "",
        "| cell | controller | status | RMS error [deg] | max error [deg] | settling [s] | RMS torque [N m] | "
        "peak torque [N m] | final param. error | convergence [s] | step [us] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]

    def f(v, nd):
        if v is None or v == "":
            return "never"
        return v if isinstance(v, str) else f"{v:.{nd}f}"

    for r in rows:
        cell = f"{r['robot']}/{r['payload']}/{r['command']}/{r['measurement']}"
        if r["status"] != "ok" and "rms_error_deg" not in r:
            lines.append(
                f"| {cell} | {r['controller']} | {r['status']}: {r.get('note', '')} | | | | | | | | |"
            )
            continue
        lines.append(
            f"| {cell} | {r['controller']} | {r['status']} | {f(r.get('rms_error_deg'), 4)} | "
            f"{f(r.get('max_error_deg'), 3)} | {f(r.get('settling_time_s'), 2)} | {f(r.get('rms_torque_Nm'), 1)} | "
            f"{f(r.get('peak_torque_Nm'), 1)} | {f(r.get('param_error_final'), 4)} | "
            f"{f(r.get('convergence_time_s'), 2)} | {f(r.get('step_median_us'), 1)} |"
        )
    return "\n".join(lines) + "\n"


def plot_leaderboard(out_dir: Path, rows: list[dict]) -> None:
    from .plotting import figure, save

    order = list(PAYLOADS)
    fig, ax = figure(1, 2, width=10.0, height_per_row=3.6)
    for c in CONTROLLERS:
        xs, ys = [], []
        for i, p in enumerate(order):
            vals = [
                r["rms_error_deg"]
                for r in rows
                if r["controller"] == c and r["payload"] == p and _num(r.get("rms_error_deg")) is not None
            ]
            if vals:
                xs.append(i)
                ys.append(float(np.median(vals)))
        ax[0, 0].semilogy(xs, ys, "o-", label=c)
        pts = [
            (r["rms_torque_Nm"], r["rms_error_deg"])
            for r in rows
            if r["controller"] == c and _num(r.get("rms_error_deg")) is not None
        ]
        if pts:
            t, e = zip(*pts, strict=True)
            ax[0, 1].loglog(t, e, "o", ms=3, label=c)
    ax[0, 0].set_xticks(range(len(order)), order)
    ax[0, 0].set_xlabel("payload")
    ax[0, 0].set_ylabel("median RMS tracking error [deg]")
    ax[0, 1].set_xlabel("RMS torque [N m]")
    ax[0, 1].set_ylabel("RMS tracking error [deg]")
    ax[0, 0].legend(fontsize=7)
    fig.suptitle("adaptarm compare: error against payload, and effort against error")
    save(fig, out_dir / "leaderboard.png")
