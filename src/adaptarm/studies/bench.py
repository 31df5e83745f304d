"""``adaptarm bench``: per-step cost of every controller and of the simulator, in us and in rnea calls.

Every figure is also expressed in units of one ``pin.rnea`` call on the same robot, measured
in the same process: ratios hold across machines, microseconds do not.
"""

from __future__ import annotations

import platform
import time
import timeit
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from adaptarm.base.machine import cpu_model
from adaptarm.model import robots
from adaptarm.model.payload import ParameterMap, Payload
from adaptarm.model.trajectories import SumOfSines
from adaptarm.output.io import atomic_write_json
from adaptarm.sim.loop import simulate
from adaptarm.studies.opcount import count_amfc_step

__all__ = [
    "BENCH_CONTROLLERS",
    "controllers_for",
    "full_markdown",
    "NATIVE_TARGETS",
    "native_targets_markdown",
    "raw_calls_us",
    "ROBOTS",
    "run_bench",
    "runs_per_s_per_core",
    "summary",
    "TABLE4",
    "table4",
    "table4_markdown",
    "table4_section",
    "TARGETS",
    "targets_markdown",
    "write_json",
]

ROBOTS = ("egeland3", "puma600", "puma560")

# Kim & Shin Table IV: (multiplications, additions) as functions of n.
TABLE4 = {
    "Recursive Lagrangian": (lambda n: 412 * n - 277, lambda n: 320 * n - 201),
    "Newton-Euler": (lambda n: 150 * n - 48, lambda n: 131 * n - 48),
    "Horowitz and Tomizuka (without N_m, N_a)": (
        lambda n: n**3 + 2 * n**2 + 10 * n,
        lambda n: n**3 + n**2 + 8 * n,
    ),
    "Dubowsky and DesForges": (lambda n: 33 * n, lambda n: 26 * n),
    "Kim and Shin": (lambda n: 14 * n, lambda n: 13 * n),
}


def _start(robot) -> np.ndarray:
    for k in ("flat", "start", "qn"):
        if k in robot.poses:
            return np.array(robot.poses[k])
    return np.zeros(robot.n)


def raw_calls_us(robot, number: int) -> dict[str, float]:
    """Time of one pin.rnea and one pin.aba call [us]: the best of 7 repeats.

    The best repeat is the least disturbed by other load on a shared machine; it makes the
    ratios of the controller steps to it conservative.
    """
    m, d = robot.model, robot.model.createData()
    rng = np.random.default_rng(0)
    q, v, a = _start(robot), rng.normal(size=robot.n), rng.normal(size=robot.n)
    out = {}
    for name, fn in (("rnea", lambda: pin.rnea(m, d, q, v, a)), ("aba", lambda: pin.aba(m, d, q, v, a))):
        runs = timeit.repeat(fn, number=number, repeat=7)
        out[name] = float(min(runs) / number * 1e6)
    return out


# (label, parameters estimated?, [controller] table, [estimator] table): built through the registry.
_GAINS = {"kp_per_s2": 400.0, "kd_per_s": 40.0}
BENCH_CONTROLLERS = (
    ("computed_torque", False, {"type": "computed_torque", **_GAINS}, {}),
    ("pd_gravity", False, {"type": "pd_gravity", "kp_Nm_per_rad": 2000.0, "kd_Nms_per_rad": 100.0}, {}),
    ("kim_shin_amfc", False, {"type": "kim_shin"}, {}),
    (
        "egeland_pv",
        True,
        {"type": "egeland", "mode": "position_velocity", **_GAINS},
        {"type": "rpem", "P0": 1.0, "V": 1e-4, "W": 0.01},
    ),
    ("egeland_p", True, {"type": "egeland", "mode": "position", **_GAINS}, {"type": "rpem", "V": 1e-4}),
    ("slotine_li", True, {"type": "slotine_li"}, {"type": "gradient", "gamma": 1.0}),
    ("craig_hsu_sastry", True, {"type": "craig_hsu_sastry"}, {"type": "gradient", "gamma": 1.0}),
)


def controllers_for(robot_name: str, p_kind: str):
    """``(label, p or None, controller)`` of each benched controller, built from a scenario.

    Every controller goes through the registry (:func:`adaptarm.scenario.build.build`) with a hold at the
    bench's start pose (its design pose). The estimating ones estimate ``p_kind``; the
    gradient laws start from a wrong but physical payload (0.5 kg at the tool origin, the
    plant carries 1 kg): from ``theta0 = 0`` the full map (no mass, a free first moment)
    diverges within 50 ms on both backends, and a step median over a diverging run measures little.
    """
    from adaptarm.base.units import DEG_PER_RAD
    from adaptarm.scenario import build, scenarios

    robot = robots.get(robot_name)
    pmap = ParameterMap.for_kind(p_kind)
    start_deg = (_start(robot) * DEG_PER_RAD).tolist()
    for label, estimates, ctrl, est in BENCH_CONTROLLERS:
        estimator = {}
        if estimates:
            payload = Payload.point_mass(0.5) if est["type"] == "gradient" else None
            estimator = {"parameters": p_kind, "theta0": pmap.theta_of(payload).tolist(), **est}
        sc = scenarios.from_dict(
            {
                "robot": {"name": robot_name},
                "controller": {**ctrl, "q_design_deg": start_deg},
                "estimator": estimator,
                "reference": {"type": "hold", "start_deg": start_deg},
                "measurement": {"mode": "position_velocity"},
                "simulation": {"sample_period_s": 1e-3},
            }
        )
        yield label, pmap.p if estimates else None, build.build(sc).controller


def _rows(result, name, robot, cname, p, res, wall, backend) -> None:
    """A controller's step row and its simulation row (per control step, in rnea calls)."""
    rnea = result["baseline"][name]["rnea"]
    step_us = float(np.median(res.step_time_ns) / 1e3)
    result["controllers"].append(
        {
            "robot": name,
            "n": robot.n,
            "controller": cname,
            "p": p,
            "backend": backend,
            "step_median_us": step_us,
            "step_in_rnea": step_us / rnea,
            "status": res.status,
        }
    )
    per_step = wall / len(res.t) * 1e6  # with the Python set-up
    row = {
        "robot": name,
        "controller": cname,
        "p": p,
        "backend": backend,
        "wall_s": wall,
        "per_control_step_us": per_step,
        "per_control_step_in_rnea": per_step / rnea,
        "wall_s_for_5s_at_1kHz": per_step * 5001 / 1e6,
    }
    if backend == "native":
        loop_us = res.wall_time_s / len(res.t) * 1e6  # the C++ loop alone
        row |= {"loop_per_control_step_us": loop_us, "loop_per_control_step_in_rnea": loop_us / rnea}
    result["simulations"].append(row)


def run_bench(*, quick: bool = False) -> dict[str, Any]:
    duration = 1.0 if quick else 5.0
    number = 2000 if quick else 20000
    result: dict[str, Any] = {
        "machine": {
            "python": platform.python_version(),
            "processor": cpu_model(),
            "pinocchio": pin.__version__,
            "numpy": np.__version__,
        },
        "settings": {"duration_s": duration, "sample_period_s": 1e-3, "plant_steps_per_sample": 1},
        "baseline": {},
        "controllers": [],
        "simulations": [],
    }
    for name in ROBOTS:
        robot = robots.get(name)
        raw = raw_calls_us(robot, number)
        result["baseline"][name] = raw
        plant = robot.with_payload(Payload.point_mass(1.0))
        q0 = _start(robot)
        ref = SumOfSines(q0, np.full(robot.n, 0.2), (0.3, 0.7))
        seen = set()
        for p_kind in ("mass", "full"):
            for cname, p, ctrl in controllers_for(name, p_kind):
                if p is None and cname in seen:
                    continue
                seen.add(cname)
                t0 = time.perf_counter()
                res = simulate(plant, ctrl, ref, duration_s=duration, sample_period_s=1e-3)
                wall = time.perf_counter() - t0
                if p_kind == "mass" or p is not None:
                    _rows(result, name, robot, cname, p, res, wall, "python")
        _native_rows(result, name, robot, plant, ref, duration, number)
    result["runs_per_s_per_core"] = runs_per_s_per_core()
    result["table4"] = table4()
    from adaptarm.studies.user_costs import animate_cost, cli_costs, memory_cost, sweep_cost

    result["cli"] = cli_costs()
    result["memory"] = memory_cost()
    result["sweep"] = sweep_cost(200 if quick else 400)
    result["animate"] = animate_cost()
    return result


def _native_rows(result, name, robot, plant, ref, duration, number) -> None:
    """The native (C++) twins: step rows, simulation rows and the C++-timed floor (4 aba + 1 rnea)."""
    from adaptarm.sim import native

    if not native.available():
        result.setdefault("native_unavailable", native.IMPORT_ERROR)
        return
    raw = result["baseline"][name]
    raw["floor_4aba_1rnea_cpp"] = native.floor_step_us(robot, number)
    seen = set()
    for p_kind in ("mass", "full"):
        for cname, p, ctrl in controllers_for(name, p_kind):
            if native.unsupported_reason(plant, ctrl) is not None or (cname, p) in seen:
                continue
            seen.add((cname, p))
            _native_row(result, name, robot, plant, ref, duration, cname, p, ctrl)


def _native_row(result, name, robot, plant, ref, duration, cname, p, ctrl) -> None:
    """One native controller: its step row and its simulation row."""
    t0 = time.perf_counter()
    res = simulate(plant, ctrl, ref, duration_s=duration, sample_period_s=1e-3, backend="native")
    _rows(result, name, robot, cname, p, res, time.perf_counter() - t0, "native")


def runs_per_s_per_core(robot_name: str = "puma560", repeat: int = 3) -> dict[str, Any]:
    """Complete 5 s, 1 kHz computed-torque runs per second on one core, per backend (best of ``repeat``).

    Each run is one :func:`~adaptarm.sim.loop.simulate` call (set-up, reference sampling, loop,
    result), as a Monte Carlo or sweep worker runs it.
    """
    from threadpoolctl import threadpool_limits

    from adaptarm.sim import native

    robot = robots.get(robot_name)
    plant = robot.with_payload(Payload.point_mass(1.0))
    q0 = _start(robot)
    ref = SumOfSines(q0, np.full(robot.n, 0.2), (0.3, 0.7))
    out: dict[str, Any] = {"robot": robot_name, "controller": "computed_torque", "duration_s": 5.0}
    backends = ("python", "native") if native.available() else ("python",)
    with threadpool_limits(limits=1):
        for backend in backends:
            best, loop = float("inf"), float("nan")
            for _ in range(repeat):
                _, _, ctrl = next(controllers_for(robot_name, "mass"))  # computed torque
                t0 = time.perf_counter()
                res = simulate(plant, ctrl, ref, duration_s=5.0, sample_period_s=1e-3, backend=backend)
                wall = time.perf_counter() - t0
                if wall < best:
                    best, loop = wall, res.wall_time_s
            out[backend] = 1.0 / best
            out[f"{backend}_run_s"] = best
            out[f"{backend}_loop_s"] = loop  # the loop alone, in the same (best) run
    return out


def table4() -> dict[str, Any]:
    counted = {n: count_amfc_step(r) for n, r in ((3, "puma600"), (6, "puma560"))}
    rows = []
    for method, (fm, fa) in TABLE4.items():
        rows.append({"method": method, "mul_n3": fm(3), "add_n3": fa(3), "mul_n6": fm(6), "add_n6": fa(6)})
    rows.append(
        {
            "method": "adaptarm AMFC step (counted)",
            "mul_n3": counted[3]["multiplications"],
            "add_n3": counted[3]["additions"],
            "mul_n6": counted[6]["multiplications"],
            "add_n6": counted[6]["additions"],
        }
    )
    return {"rows": rows}


def table4_markdown(t4: dict[str, Any], timings: list[dict] | None = None) -> str:
    lines = ["| method | mult. n = 3 | add. n = 3 | mult. n = 6 | add. n = 6 |", "|---|---|---|---|---|"]
    for r in t4["rows"]:
        lines.append(f"| {r['method']} | {r['mul_n3']} | {r['add_n3']} | {r['mul_n6']} | {r['add_n6']} |")
    if timings:
        lines += [
            "",
            "Measured step time on this machine (median, in us and in units of one `pin.rnea` call):",
            "",
            "| robot | controller | p | step [us] | step [rnea calls] |",
            "|---|---|---|---|---|",
        ]
        for r in timings:
            lines.append(
                f"| {r['robot']} | {r['controller']} | {r['p'] if r['p'] else '-'} | "
                f"{r['step_median_us']:.2f} | {r['step_in_rnea']:.1f} |"
            )
    return "\n".join(lines)


TARGETS = [  # (label, controller, p, limit in rnea calls), puma560
    ("computed-torque step", "computed_torque", None, 3.0),
    ("AMFC step", "kim_shin_amfc", None, 4.0),
    ("Egeland RPEM step, p = 1", "egeland_pv", 1, 8.0),
    ("Egeland RPEM step, p = 10", "egeland_pv", 10, 25.0),
    ("Slotine-Li step, p = 10", "slotine_li", 10, 25.0),
]


def _puma560_row(result: dict[str, Any], table: str, controller: str, p, backend: str) -> dict | None:
    """The puma560 row of ``result[table]`` for one controller, p and backend (``None``: not run)."""
    return next(
        (
            x
            for x in result[table]
            if x["robot"] == "puma560"
            and x["controller"] == controller
            and x["p"] == p
            and x.get("backend", "python") == backend
        ),
        None,
    )


def targets_markdown(result: dict[str, Any]) -> str:
    """The issue's targets on puma560 against this run."""
    lines = [
        "| item (puma560, n = 6) | target [rnea calls] | measured [rnea calls] | measured [us] | met |",
        "|---|---|---|---|---|",
    ]
    for label, ctrl, p, limit in TARGETS:
        r = _puma560_row(result, "controllers", ctrl, p, "python")
        ok = "yes" if r["step_in_rnea"] <= limit else f"no ({r['step_in_rnea'] / limit:.1f}x over)"
        lines.append(f"| {label} | {limit:g} | {r['step_in_rnea']:.1f} | {r['step_median_us']:.2f} | {ok} |")
    sim = _puma560_row(result, "simulations", "computed_torque", None, "python")
    ok = (
        "yes"
        if sim["per_control_step_in_rnea"] <= 15
        else f"no ({sim['per_control_step_in_rnea'] / 15:.1f}x over)"
    )
    lines.append(
        f"| simulator per control step (RK4 + computed torque) | 15 | {sim['per_control_step_in_rnea']:.1f} | "
        f"{sim['per_control_step_us']:.2f} | {ok} |"
    )
    c6 = next(r for r in result["table4"]["rows"] if r["method"].startswith("adaptarm"))
    lines.append(
        f"| AMFC multiplications / additions per step, n = 6 | 84 / 78 (14n / 13n) | "
        f"{c6['mul_n6']} / {c6['add_n6']} (counted) | - | "
        f"{'yes' if c6['mul_n6'] <= 84 and c6['add_n6'] <= 78 else 'no'} |"
    )
    return "\n".join(lines)


# Issue 16's targets for the native core, puma560, in rnea calls.
NATIVE_TARGETS = [
    ("computed-torque step", "computed_torque", None, 1.0),
    ("AMFC step", "kim_shin_amfc", None, 1.0),
    ("Egeland RPEM step, p = 1", "egeland_pv", 1, 3.0),
    ("Egeland RPEM step, p = 10", "egeland_pv", 10, 8.0),
    ("Slotine-Li step, p = 10", "slotine_li", 10, 6.0),
]


def native_targets_markdown(result: dict[str, Any]) -> str:
    """Issue 16's native targets on puma560 against this run (a row without a native twin says so)."""
    if "native_unavailable" in result:
        return f"Native backend not measured: {result['native_unavailable']}."
    rnea = result["baseline"]["puma560"]["rnea"]
    lines = [
        "| item (puma560, n = 6, native) | target | measured | met |",
        "|---|---|---|---|",
    ]
    for label, ctrl, p, limit in NATIVE_TARGETS:
        r = _puma560_row(result, "controllers", ctrl, p, "native")
        if r is None:
            lines.append(f"| {label} | <= {limit:g} rnea | no native twin yet | not built |")
            continue
        ok = "yes" if r["step_in_rnea"] <= limit else f"no ({r['step_in_rnea'] / limit:.1f}x over)"
        lines.append(
            f"| {label} | <= {limit:g} rnea | {r['step_in_rnea']:.2f} rnea ({r['step_median_us']:.2f} us) | {ok} |"
        )
    sim = _puma560_row(result, "simulations", "computed_torque", None, "native")
    floor = result["baseline"]["puma560"]["floor_4aba_1rnea_cpp"]
    step = sim["loop_per_control_step_us"]
    ok = step / rnea <= 10 and step <= 2 * floor
    lines.append(
        f"| simulated step (RK4 + computed torque, C++ loop) | <= 10 rnea and <= 2x (4 aba + 1 rnea in C++ "
        f"= {floor:.2f} us) | {step / rnea:.2f} rnea ({step:.2f} us, {step / floor:.2f}x the floor) | "
        f"{'yes' if ok else 'no'} |"
    )
    lines.append(
        f"| same, with the Python set-up of each run | - | {sim['per_control_step_in_rnea']:.2f} rnea "
        f"({sim['per_control_step_us']:.2f} us) | - |"
    )
    rps = result.get("runs_per_s_per_core", {})
    if "native" in rps:
        lines.append(
            f"| runs/s/core, computed torque, 5 s at 1 kHz | >= 25 | {rps['native']:.1f} "
            f"(python: {rps['python']:.2f}) | {'yes' if rps['native'] >= 25 else 'no'} |"
        )
    return "\n".join(lines)


def full_markdown(result: dict[str, Any]) -> str:
    """Everything for docs/performance.md: baseline calls, targets, controllers, simulations, Table IV."""
    lines = ["| robot | pin.rnea [us] | pin.aba [us] |", "|---|---|---|"]
    for name, raw in result["baseline"].items():
        lines.append(f"| {name} | {raw['rnea']:.2f} | {raw['aba']:.2f} |")
    lines += [
        "",
        "Python backend (issue 7's targets):",
        "",
        targets_markdown(result),
        "",
        "Native backend (C++ core, issue 16's targets):",
        "",
        native_targets_markdown(result),
        "",
        "| robot | controller | p | backend | step [us] | step [rnea calls] |",
        "|---|---|---|---|---|---|",
    ]
    for r in result["controllers"]:
        lines.append(
            f"| {r['robot']} | {r['controller']} | {r['p'] or '-'} | {r.get('backend', 'python')} | "
            f"{r['step_median_us']:.2f} | {r['step_in_rnea']:.2f} |"
        )
    lines += [
        "",
        f"Simulated runs ({result['settings']['duration_s']:g} s at 1 kHz, RK4, one plant step per sample):",
        "",
        "| robot | controller | p | backend | per control step [us] | [rnea calls] | 5 s at 1 kHz [s] |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in result["simulations"]:
        lines.append(
            f"| {r['robot']} | {r['controller']} | {r['p'] or '-'} | {r.get('backend', 'python')} | "
            f"{r['per_control_step_us']:.2f} | {r['per_control_step_in_rnea']:.2f} | {r['wall_s_for_5s_at_1kHz']:.3f} |"
        )
    lines += ["", table4_markdown(result["table4"])]
    return "\n".join(lines)


def write_json(path: Path, result: dict[str, Any]) -> None:
    atomic_write_json(Path(path), result)


def summary(result: dict[str, Any]) -> str:
    out = []
    for name, raw in result["baseline"].items():
        out.append(f"{name}: rnea {raw['rnea']:.2f} us, aba {raw['aba']:.2f} us")
    for r in result["controllers"]:
        p = f"p={r['p']}" if r["p"] else "   "
        out.append(
            f"  {r['robot']:9s} {r['controller']:18s} {p:5s} {r.get('backend', 'python'):6s} step {r['step_median_us']:7.2f} us = "
            f"{r['step_in_rnea']:5.1f} rnea"
        )
    for r in result["simulations"]:
        p = f"p={r['p']}" if r["p"] else "   "
        out.append(
            f"  sim {r['robot']:9s} {r['controller']:18s} {p:5s} {r.get('backend', 'python'):6s} {r['per_control_step_us']:7.2f} us/step = "
            f"{r['per_control_step_in_rnea']:5.1f} rnea; 5 s at 1 kHz: {r['wall_s_for_5s_at_1kHz']:.3f} s"
        )
    rps = result.get("runs_per_s_per_core", {})
    for backend in ("python", "native"):
        if backend in rps:
            out.append(
                f"  runs/s/core ({backend}, computed torque, 5 s at 1 kHz, puma560): {rps[backend]:.2f}"
            )
    if "cli" in result:
        c = result["cli"]
        out.append(
            f"  adaptarm run ({c['backend']}, {c['scenario']}): {c['run_plot_s']:.2f} s with the plot, "
            f"{c['run_no_plot_s']:.2f} s with --no-plot (adaptarm serve running); the API's simulate "
            f"{c['api_s']:.3f} s"
        )
        if "cold" in c:
            out.append(
                f"  the same without a server: {c['cold']['run_plot_s']:.2f} s with the plot, "
                f"{c['cold']['run_no_plot_s']:.2f} s with --no-plot"
            )
    if "memory" in result:
        m = result["memory"]
        out.append(
            f"  60 s run with its CSV and metrics: peak RSS +{m['peak_rss_mib_60s']:.1f} MiB "
            f"for {m['arrays_mib_60s']:.1f} MiB of arrays ({m['peak_over_arrays']:.2f}x)"
        )
    if "sweep" in result:
        w = result["sweep"]
        out.append(
            f"  sweep ({w['backend']}, {w['runs']} runs): {w['runs_per_s_per_worker']:.1f} runs/s on one worker "
            f"({w['fraction_of_floor']:.1%} of the floor's {w['floor_bound_runs_per_s']:.1f}, best of "
            f"{len(w['wall_s']['one_worker'])}; first sweep {w['first_sweep_fraction_of_floor']:.1%}); two workers "
            f"{w['two_worker_speedup']:.2f}x, two threads {w['two_thread_speedup']:.2f}x ({w['note']})"
        )
    if "animate" in result:
        a = result["animate"]
        out.append(
            f"  animate: {a['frames']} GIF frames in {a['wall_s']:.2f} s ({a['frames_per_s']:.1f} frames/s)"
        )
    out.append(table4_markdown(result["table4"]))
    return "\n".join(out)


def table4_section():
    """The report's Table IV section: paper formulas, counted operations, measured step times."""
    from adaptarm.studies.experiments import Section

    result = run_bench(quick=True)
    c = next(r for r in result["table4"]["rows"] if r["method"].startswith("adaptarm"))
    md = [
        "Kim & Shin's Table IV formulas at n = 3 and n = 6, beside the operations counted by running",
        "adaptarm's real AMFC step (`KimShinAMFC.adapt`) on counting scalars (`adaptarm.studies.opcount`).",
        "Subtractions count as additions, as in the paper.",
        "",
        table4_markdown(result["table4"]),
        "",
        f"The counted step needs {c['mul_n3'] // 3} multiplications and {c['add_n3'] // 3} additions per joint, within the",
        "paper's 14n and 13n: the linear gains are folded into the integrator states and T F G is",
        "premultiplied.",
        "",
        "Step times on this machine (median over a 1 s run at 1 kHz), in us and in units of one",
        "`pin.rnea` call on the same robot (rnea: "
        + ", ".join(f"{k} {v['rnea']:.2f} us" for k, v in result["baseline"].items())
        + "):",
        "",
        "| robot | controller | p | step [us] | step [rnea calls] |",
        "|---|---|---|---|---|",
    ]
    for r in (x for x in result["controllers"] if x.get("backend", "python") == "python"):
        md.append(
            f"| {r['robot']} | {r['controller']} | {r['p'] or '-'} | {r['step_median_us']:.2f} | "
            f"{r['step_in_rnea']:.1f} |"
        )
    return Section("Kim & Shin (1983) Table IV: computation per step", "\n".join(md), numbers=result)
