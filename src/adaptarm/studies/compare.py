"""``adaptarm compare``: every controller on the same plants, payloads, commands and sensors.

The matrix is a sweep spec, ``sweeps/compare.toml``: named cases crossing robots (start
pose and target), payloads (none, the rated load, twice it, the rated load picked up
mid-motion), commands (model-filtered step and saturated ramp as in Kim & Shin, a smooth
quintic move), measurements (ideal; encoder noise plus quantisation) and controllers. Each
controller case includes its tuned settings, ``scenarios/compare/<controller>.toml``, tuned
once on ``scenarios/compare/tuning.toml`` (``docs/compare.md``); ``egeland+rls`` is Egeland's
predictor with recursive least squares instead of RPEM. All runs share a pre-roll at the
start pose: the arm has been holding its load before the move (this gives Kim & Shin's
adaptive gains their equilibrium and the estimators the same head start).

:func:`run_compare` runs the spec through the sweep engine (:func:`adaptarm.studies.sweep.run_sweep`:
validation of every run before the first, ``results.sqlite``, resume, local workers or Dask),
then the leaderboard step reads the store and writes ``leaderboard.csv``, ``.md`` and
``.png``. Every number is ``metrics.json``'s, summarised over joints.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from adaptarm.base.errors import ConfigError
from adaptarm.output.io import atomic_write_text
from adaptarm.output.paths import sweep_dir
from adaptarm.output.tables import write_csv
from adaptarm.scenario import scenarios
from adaptarm.sim.metrics import rms_over_columns

__all__ = [
    "ADAPTIVE_TYPES",
    "Cell",
    "cell_row",
    "cell_scenario",
    "Leaderboard",
    "leaderboard_markdown",
    "METRIC_FIELDS",
    "NOMINAL",
    "plot_leaderboard",
    "QUICK",
    "read_leaderboard",
    "run_compare",
    "SPEC",
    "spec_path",
    "UNLOADED",
    "verdicts",
    "write_outputs",
]

SPEC = "compare.toml"  # in the shipped sweeps/ folder
QUICK = "quick"  # the spec's [subsets.quick]: adaptarm compare --quick
NOMINAL = "computed_torque"  # the controller case the adaptive ones are measured against
UNLOADED = "none"  # the payload case without a load (not counted in the verdicts)
ADAPTIVE_TYPES = ("craig_hsu_sastry", "slotine_li", "egeland", "kim_shin")
METRIC_FIELDS = [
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


def spec_path() -> Path:
    """The shipped compare spec, ``sweeps/compare.toml``."""
    return sweep_dir() / SPEC


@functools.cache
def _shipped():
    from adaptarm.studies.sweep import parse_sweep

    return parse_sweep(spec_path())


@dataclass(frozen=True)
class Cell:
    """One cell of the shipped matrix (a case of each axis but the controller)."""

    robot: str
    payload: str
    command: str
    measurement: str

    @property
    def label(self) -> str:
        return f"{self.robot}/{self.payload}/{self.command}/{self.measurement}"


def cell_scenario(cell: Cell, controller: str) -> scenarios.Scenario:
    """The scenario of one controller case in one cell of the shipped spec (as compare runs it)."""
    from adaptarm.studies.sweep.cases import resolve

    sw = _shipped()
    labels = {
        "robot": cell.robot,
        "payload": cell.payload,
        "command": cell.command,
        "measurement": cell.measurement,
        "controller": controller,
    }
    for axis, name in labels.items():
        if name not in sw.cases[axis]:
            raise ConfigError(
                f"cases.{axis}", f"{name!r} is not a case ({', '.join(sw.cases[axis])})", str(sw.path)
            )
    return scenarios.load(sw.bases[0], resolve(sw.cases, labels))


def __getattr__(name: str) -> Any:
    """The shipped spec's case names (``CONTROLLERS``, ``PAYLOADS``, ...) and robot moves."""
    axes = {
        "CONTROLLERS": "controller",
        "PAYLOADS": "payload",
        "COMMANDS": "command",
        "MEASUREMENTS": "measurement",
    }
    if name in axes:
        return tuple(_shipped().cases[axes[name]])
    if name == "ROBOT_MOVES":  # start pose and target (deg)
        robots = _shipped().cases["robot"]
        return {r: (ov["reference.start_deg"], ov["reference.target_deg"]) for r, ov in robots.items()}
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass(frozen=True)
class Leaderboard:
    """The rows of one compare spec's runs, read from the store, and what they were run on.

    Attributes
    ----------
    axes : tuple of str
        The spec's case axes, in order; each row holds its case name of each. ``controller``
        is one of them; the others form the cell.
    controllers, adaptive, payloads : tuple of str
        The controller cases (all; those whose type adapts), the payload cases.
    rows : list of dict
        One per run, in the spec's order: the case names, then :data:`METRIC_FIELDS`.
    total, new, skipped : int
        Runs of the spec; run by this call; found done in the store.
    """

    axes: tuple[str, ...]
    controllers: tuple[str, ...]
    adaptive: tuple[str, ...]
    payloads: tuple[str, ...]
    rows: list[dict[str, Any]]
    total: int = 0
    new: int = 0
    skipped: int = 0

    @property
    def fields(self) -> list[str]:
        return [*self.axes, *METRIC_FIELDS]

    def cell(self, row: dict[str, Any]) -> tuple[str, ...]:
        return tuple(row[a] for a in self.axes if a != "controller")

    def label(self, row: dict[str, Any]) -> str:
        return "/".join(self.cell(row))

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.rows if r["status"] == "failed"]


def run_compare(
    out_dir: Path,
    *,
    quick: bool = False,
    spec: str | Path | None = None,
    subset: str | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    retry_failed: bool = True,
    progress: bool = False,
    backend: str = "auto",
) -> Leaderboard:
    """Run (or resume) the compare spec, then write ``leaderboard.csv``, ``.md`` and ``.png``.

    Parameters
    ----------
    out_dir : Path
        The folder of ``results.sqlite`` and the leaderboard; running again into it skips the
        runs already done (failed ones run again unless ``retry_failed=False``).
    quick : bool
        Run the spec's ``[subsets.quick]`` (same as ``subset="quick"``).
    spec : path-like, optional
        A compare spec (default the shipped ``sweeps/compare.toml``); it needs a
        ``controller`` case axis.
    subset : str, optional
        Run only the cases of the spec's ``[subsets.NAME]``.
    workers, scheduler, progress
        As for :func:`adaptarm.studies.sweep.run_sweep`: local workers, or a Dask scheduler address.
    backend : str
        Every run's ``simulation.backend`` (``auto``: native where a twin exists).
    """
    from adaptarm.studies.sweep import load_sweep, run_sweep

    if quick and subset:
        raise ConfigError("--quick", f"is the subset {QUICK!r}; give --quick or --subset {subset}, not both")
    sw = load_sweep(
        spec or spec_path(),
        subset=subset or (QUICK if quick else None),
        overrides=None if backend == "auto" else {"simulation.backend": backend},
    )
    if "controller" not in sw.cases:
        raise ConfigError("cases.controller", "a compare spec needs a controller case axis", str(sw.path))
    info = run_sweep(
        sw, out_dir, workers=workers, scheduler=scheduler, retry_failed=retry_failed, progress=progress
    )
    board = read_leaderboard(sw, Path(out_dir) / "results.sqlite")
    board = dataclasses.replace(board, total=info["total"], new=info["new"], skipped=info["skipped"])
    write_outputs(Path(out_dir), board)
    return board


def read_leaderboard(sw, db: Path) -> Leaderboard:
    """The leaderboard of a compare spec's runs (a loaded :class:`~adaptarm.studies.sweep.Sweep`) from its store."""
    from adaptarm.studies.sweep import read_rows

    stored = {r["run_id"]: r for r in read_rows(db, {r.run_id for r in sw.runs})}
    missing = [r for r in sw.runs if r.run_id not in stored]
    if missing:
        raise ConfigError(str(db), f"{len(missing)} runs of {sw.path} are not in the store; run it first")
    types: dict[str, str] = {}
    for run in sw.runs:
        if run.cases["controller"] not in types:
            types[run.cases["controller"]] = scenarios.load(run.base, run.overrides).controller.type
    controllers = tuple(sw.cases["controller"])
    return Leaderboard(
        axes=tuple(sw.cases),
        controllers=controllers,
        adaptive=tuple(c for c in controllers if types.get(c) in ADAPTIVE_TYPES),
        payloads=tuple(sw.cases.get("payload", ())),
        rows=[dict(run.cases) | cell_row(stored[run.run_id]) for run in sw.runs],
    )


def _max(v) -> float:
    return float(np.max(np.asarray(v, dtype=float)))


def cell_row(stored: dict[str, Any]) -> dict[str, Any]:
    """A leaderboard row's numbers from a stored run: its ``metrics.json``, summarised over joints."""
    m = stored["metrics"]
    row: dict[str, Any] = {"status": stored["status"], "note": stored["error"] or ""}
    if not m:  # it failed before it ran: a failure to see, never a silent "not applicable"
        return row
    if m["max_abs_tracking_error_deg"]:
        row |= {
            "rms_error_deg": rms_over_columns(m["rms_tracking_error_deg"]),
            "max_error_deg": _max(m["max_abs_tracking_error_deg"]),
            "settling_time_s": m["settling_time_2pct_s"],
            "rms_torque_Nm": rms_over_columns(m["rms_torque_Nm"]),
            "peak_torque_Nm": _max(m["peak_abs_torque_Nm"]),
            "step_median_us": m["controller_step_median_us"],
        }
    if m["theta_hat_final"] is not None:
        row["param_error_final"] = float(abs(m["theta_hat_final"][0] - m["theta_true"][0]))
        row["convergence_time_s"] = m["estimate_within_2pct_after_s"]
    else:
        row["param_error_final"] = "no estimate"
        row["convergence_time_s"] = "no estimate"
    return row


def write_outputs(out_dir: Path, board: Leaderboard) -> None:
    fields = board.fields
    write_csv(out_dir / "leaderboard.csv", fields, ([r.get(k) for k in fields] for r in board.rows))
    atomic_write_text(out_dir / "leaderboard.md", leaderboard_markdown(board))
    plot_leaderboard(out_dir, board)


def _num(v) -> float | None:
    return float(v) if isinstance(v, (int, float)) and v is not None and np.isfinite(v) else None


def _loaded(r: dict[str, Any]) -> bool:
    return r.get("payload") != UNLOADED


def verdicts(board: Leaderboard) -> list[str]:
    """Does each adaptive controller beat nominal computed torque on every loaded cell?

    Empty when the spec has no ``computed_torque`` controller case to measure against.
    """
    out: list[str] = []
    if NOMINAL not in board.controllers:
        return out
    rows = board.rows
    nominal = {board.cell(r): _num(r.get("rms_error_deg")) for r in rows if r["controller"] == NOMINAL}
    for c in board.adaptive:
        lost = [
            r
            for r in rows
            if r["controller"] == c
            and _loaded(r)
            and not (
                _num(r.get("rms_error_deg")) is not None
                and nominal.get(board.cell(r)) is not None
                and r["rms_error_deg"] < nominal[board.cell(r)]
            )
        ]
        n_loaded = sum(1 for r in rows if r["controller"] == c and _loaded(r))
        if not lost:
            out.append(f"- {c}: beats nominal computed torque in RMS error on all {n_loaded} loaded cells.")
        else:
            cells = ", ".join(board.label(r) for r in lost[:6])
            more = "" if len(lost) <= 6 else f" and {len(lost) - 6} more"
            out.append(
                f"- {c}: does NOT beat nominal computed torque on {len(lost)} of {n_loaded} loaded cells "
                f"({cells}{more})."
            )
    return out


def leaderboard_markdown(board: Leaderboard) -> str:
    rows = board.rows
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
    for c in board.controllers:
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
        *verdicts(board),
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
        cell = board.label(r)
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


def plot_leaderboard(out_dir: Path, board: Leaderboard) -> None:
    from adaptarm.output.plotting import figure, save

    rows = board.rows
    order = list(board.payloads)
    fig, ax = figure(1, 2, width=10.0, height_per_row=3.6)
    for c in board.controllers:
        xs, ys = [], []
        for i, p in enumerate(order):
            vals = [
                r["rms_error_deg"]
                for r in rows
                if r["controller"] == c and r.get("payload") == p and _num(r.get("rms_error_deg")) is not None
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
