"""The third hostile campaign's families (issue 25), judged by :func:`support.hostile.run_attack`.

Each family holds the issue's examples and at least three siblings of its own: data loss
(an output that is an input, through symlinks, hard links and ``..``), memory and time
(sizes derived from input bounded before allocation), wrong numbers reported as fine,
results of two sweeps mixed, tracebacks, unclear messages, the Python API and leftovers.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import time
from collections.abc import Callable
from pathlib import Path

from adaptarm.output.paths import scenario_dir
from support.hostile import SHORT, Attack, _scenario, _write

TWO_LINK = scenario_dir() / "urdf" / "two_link.urdf"
_FFMPEG = shutil.which("ffmpeg") is not None


def _copy_scenario(work: Path) -> str:
    return _write(work / "s.toml", Path(_scenario()).read_text())


def _copy_urdf(work: Path, replace: tuple[str, str] | None = None) -> str:
    text = TWO_LINK.read_text()
    if replace:
        text = text.replace(*replace, 1)
    _write(work / "arm" / "two_link.urdf", text)
    toml = (scenario_dir() / "urdf-two-link.toml").read_text()
    _write(work / "arm.toml", toml.replace('urdf = "urdf/two_link.urdf"', 'urdf = "arm/two_link.urdf"'))
    return str(work / "arm" / "two_link.urdf")


def _quiet(argv: list[str]) -> int:
    from adaptarm.cli import main

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        return main(argv)


def _make_run(work: Path) -> Path:
    run = work / "run"
    if _quiet(["run", _scenario(), *SHORT, "--out", str(run)]) not in (0, 1):
        raise RuntimeError("the run to attack failed")
    return run


def _make_log(work: Path) -> Path:
    log = work / "log.csv"
    if _quiet(["run", _scenario(), "--out", str(work / "logrun"), "--log", str(log)]) != 0:
        raise RuntimeError("the run to be logged failed")
    return log


# ----------------------------------------------------------------------------------- data loss
def _run_log_is_scenario(w: Path, o: Path) -> list[str]:
    s = _copy_scenario(w)
    return ["run", s, *SHORT, "--out", str(w / "out"), "--log", s]


def _scenario_out_is_urdf(w: Path, o: Path) -> list[str]:
    u = _copy_urdf(w)
    return ["inspect", u, "--scenario-out", u]


def _out_is_log(w: Path, o: Path) -> list[str]:
    return ["run", _copy_scenario(w), *SHORT, "--out", str(w / "d"), "--log", str(w / "d")]


def _log_symlink_to_scenario(w: Path, o: Path) -> list[str]:
    s = _copy_scenario(w)
    (w / "link.csv").symlink_to(s)
    return ["run", s, *SHORT, "--out", str(w / "out"), "--log", str(w / "link.csv")]


def _log_hard_link_to_scenario(w: Path, o: Path) -> list[str]:
    s = _copy_scenario(w)
    os.link(s, w / "hard.csv")
    return ["run", s, *SHORT, "--out", str(w / "out"), "--log", str(w / "hard.csv")]


def _log_dotdot_scenario(w: Path, o: Path) -> list[str]:
    s = _copy_scenario(w)
    (w / "sub").mkdir()
    return ["run", s, *SHORT, "--out", str(w / "out"), "--log", str(w / "sub" / ".." / "s.toml")]


def _out_holds_scenario(w: Path, o: Path) -> list[str]:
    _write(w / "d" / ".adaptarm-run", "written by adaptarm\n")  # looks like a run folder
    s = _write(w / "d" / "s.toml", Path(_scenario()).read_text())
    return ["run", s, *SHORT, "--out", str(w / "d")]


def _excite_over_its_urdf(w: Path, o: Path) -> list[str]:
    _copy_urdf(w)
    return ["excite", str(w / "arm.toml"), "--out", str(w / "arm" / "two_link.urdf")]


def _estimate_out_holds_log(w: Path, o: Path) -> list[str]:
    log = _make_log(w)
    _write(w / ".adaptarm-run", "written by adaptarm\n")
    return ["estimate", str(log), "--robot", "egeland3", "--out", str(w)]


def _animate_over_timeseries(w: Path, o: Path) -> list[str]:
    run = _make_run(w)
    return ["animate", str(run), "--out", str(run / "timeseries.csv")]


def _rerun_into_its_record(w: Path, o: Path) -> list[str]:
    run = _make_run(w)
    return ["run", "--from", str(run), "--out", str(run)]


def _bench_json_is_markdown(w: Path, o: Path) -> list[str]:
    return ["bench", "--quick", "--json", str(w / "b.txt"), "--markdown", str(w / "b.txt")]


DATA_LOSS = [
    Attack("data loss", "run S.toml --log S.toml", _run_log_is_scenario),
    Attack("data loss", "inspect R.urdf --scenario-out R.urdf", _scenario_out_is_urdf),
    Attack("data loss", "--out D --log D", _out_is_log),
    Attack("data loss", "--log a symlink to the scenario", _log_symlink_to_scenario),
    Attack("data loss", "--log a hard link to the scenario", _log_hard_link_to_scenario),
    Attack("data loss", "--log sub/../S.toml", _log_dotdot_scenario),
    Attack("data loss", "--out a run folder holding the scenario", _out_holds_scenario),
    Attack("data loss", "excite ROBOT.toml --out its URDF", _excite_over_its_urdf),
    Attack("data loss", "estimate --out the folder of the log", _estimate_out_holds_log),
    Attack("data loss", "animate --out RUN/timeseries.csv", _animate_over_timeseries),
    Attack("data loss", "run --from R --out R", _rerun_into_its_record),
    Attack("data loss", "bench --json F --markdown F", _bench_json_is_markdown),
]


# ----------------------------------------------------------------------------- memory and time
def _chain(n: int, extra: str = "") -> str:
    out = ['<?xml version="1.0"?>', f'<robot name="chain{n}">', '<link name="base"/>']
    for i in range(n):
        out.append(
            f'<link name="l{i}"><inertial><origin xyz="0 0 0.05"/><mass value="1.0"/><inertia ixx="0.01" '
            f'ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>'
        )
        out.append(
            f'<joint name="j{i}" type="revolute"><parent link="{"base" if i == 0 else f"l{i - 1}"}"/>'
            f'<child link="l{i}"/><origin xyz="0 0 0.1"/><axis xyz="0 1 0"/>'
            '<limit lower="-3" upper="3" effort="100" velocity="3"/></joint>'
        )
    return "\n".join(out) + extra + "\n</robot>\n"


def _inspect_chain(n: int) -> Callable[[Path, Path], list[str]]:
    return lambda w, o: ["inspect", _write(w / f"chain{n}.urdf", _chain(n))]


def _run_chain(w: Path, o: Path) -> list[str]:
    _write(w / "chain200.urdf", _chain(200))
    return ["run", _write(w / "c.toml", '[robot]\nurdf = "chain200.urdf"\n'), "--out", str(w / "out")]


def _huge_urdf(w: Path, o: Path) -> list[str]:
    return ["inspect", _write(w / "huge.urdf", '<robot name="x">' + " " * (17 << 20) + "</robot>")]


MEMORY = [
    Attack("memory and time", "inspect a 1000-link chain (runs)", _inspect_chain(1000), 0),
    Attack("memory and time", "inspect a 300-link chain (runs)", _inspect_chain(300), 0),
    Attack("memory and time", "run a 200-link chain", _run_chain, mentions="at most"),
    Attack(
        "memory and time",
        "inspect a 5000-link chain (a C stack overflow)",
        _inspect_chain(5000),
        mentions="links",
    ),
    Attack("memory and time", "a 17 MiB URDF", _huge_urdf, mentions="larger than"),
    Attack(
        "memory and time",
        "excite --duration-s 1e9",
        lambda w, o: ["excite", "ur5", "--out", str(w / "e.csv"), "--duration-s", "1e9"],
    ),
    Attack(
        "memory and time",
        "excite --harmonics 100000",
        lambda w, o: ["excite", "ur5", "--out", str(w / "e.csv"), "--harmonics", "100000"],
    ),
    Attack(
        "memory and time",
        "excite --iterations 1000000",
        lambda w, o: ["excite", "ur5", "--out", str(w / "e.csv"), "--iterations", "1000000"],
    ),
    Attack(
        "memory and time",
        "excite --sample-period-s 1e-9",
        lambda w, o: ["excite", "ur5", "--out", str(w / "e.csv"), "--sample-period-s", "1e-9"],
    ),
    Attack(
        "memory and time",
        "sample_period_s = plant_step_s = 5e-324",
        lambda w, o: [
            "run",
            _scenario(),
            "--out",
            str(w / "o"),
            "--set",
            "simulation.sample_period_s=5e-324",
            "--set",
            "simulation.plant_step_s=5e-324",
        ],
    ),  # fmt: skip
]


# ------------------------------------------------------------------------ wrong numbers as fine
def _run_set(*sets: str, mentions: str = "") -> Callable[[Path, Path], list[str]]:
    def argv(w: Path, o: Path) -> list[str]:
        args = ["run", _scenario(), *SHORT, "--out", str(w / "out")]
        for x in sets:
            args += ["--set", x]
        return args

    return argv


def _urdf_value(old: str, new: str) -> Callable[[Path, Path], list[str]]:
    def argv(w: Path, o: Path) -> list[str]:
        _copy_urdf(w, (old, new))
        return ["run", str(w / "arm.toml"), *SHORT, "--out", str(w / "out")]

    return argv


_MIMIC = (
    '<link name="tool"/>',
    '<link name="tool"/><link name="f"><inertial><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" '
    'iyy="1e-4" iyz="0" izz="1e-4"/></inertial></link><joint name="jf" type="revolute"><parent link="l2"/>'
    '<child link="f"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/>'
    '<mimic joint="j2" multiplier="1e300"/></joint>',
)


def _estimate_with(*extra: str) -> Callable[[Path, Path], list[str]]:
    return lambda w, o: ["estimate", str(_make_log(w)), "--robot", "egeland3", "--out", str(w / "e"), *extra]


WRONG_NUMBERS = [
    Attack("wrong numbers", "a 1e300 kg payload", _run_set("payload.mass_kg=1e300"), mentions="kg"),
    Attack("wrong numbers", "gravity 1e300", _run_set("robot.gravity_m_s2=1e300"), mentions="m/s^2"),
    Attack("wrong numbers", "centre of mass 1e300 m", _run_set("payload.com_m=[1e300, 0.0, 0.0]"), mentions=" m"),
    Attack("wrong numbers", "encoder step 1e300 rad", _run_set("measurement.position_resolution_rad=1e300"), mentions="rad"),
    Attack("wrong numbers", "a change to 1e300 kg", _run_set("payload.changes=[{t_s = 0.01, mass_kg = 1e300}]"), mentions="kg"),
    Attack("wrong numbers", "torque noise 1e300 N m", _run_set("measurement.torque_noise_std_Nm=1e300"), mentions="N m"),
    Attack("wrong numbers", "URDF link mass 1e300", _urdf_value('mass value="2.0"', 'mass value="1e300"'), mentions="kg"),
    Attack("wrong numbers", "URDF joint offset 1e300 m", _urdf_value('origin xyz="0.5 0 0"', 'origin xyz="1e300 0 0"'), mentions=" m"),
    Attack("wrong numbers", "URDF mimic multiplier 1e300", _urdf_value(*_MIMIC), mentions="multiplier"),
    Attack("wrong numbers", "excite egeland3 from a joint limit", lambda w, o: ["excite", "egeland3", "--out", str(w / "e.csv"), "--start-deg", "0", "0", "0"]),
    Attack("wrong numbers", "excite --max-amplitude-deg 0", lambda w, o: ["excite", "ur5", "--out", str(w / "e.csv"), "--max-amplitude-deg", "0"]),
    Attack("wrong numbers", "excite --max-velocity-rad-s nan", lambda w, o: ["excite", "ur5", "--out", str(w / "e.csv"), "--max-velocity-rad-s", "nan"]),
    Attack("wrong numbers", "excite --max-acceleration-rad-s2 -1", lambda w, o: ["excite", "ur5", "--out", str(w / "e.csv"), "--max-acceleration-rad-s2", "-1"]),
    Attack("wrong numbers", "estimate --cutoff-hz 1e6", _estimate_with("--cutoff-hz", "1e6"), mentions="--cutoff-hz"),
    Attack("wrong numbers", "estimate --params full --com-m", _estimate_with("--params", "full", "--com-m", "0", "0", "0.1"), mentions="--com-m"),
    Attack("wrong numbers", "torque limits of the wrong length on a built-in", _run_set("robot.torque_limits_Nm=[1.0, 2.0]"), mentions="torque_limits_Nm"),
]  # fmt: skip


# -------------------------------------------------------------------------------- results mixed
def _sweep_text(duration: float, name: str = "") -> str:
    head = f'name = "{name}"\n' if name else ""
    return f'{head}base = "{_scenario()}"\n[grid]\n"simulation.duration_s" = [{duration}]\n'


def _second_sweep(make_second: Callable[[Path], Path]) -> Callable[[Path, Path], list[str]]:
    def argv(w: Path, o: Path) -> list[str]:
        first = _write(w / "a.toml", _sweep_text(0.05))
        if _quiet(["sweep", first, "--out", str(w / "out"), "--workers", "1"]) != 0:
            raise RuntimeError("the first sweep failed")
        return ["sweep", str(make_second(w)), "--out", str(w / "out"), "--workers", "1"]

    return argv


def _old_mixed_folder(w: Path, o: Path) -> list[str]:
    import sqlite3

    first = _write(w / "a.toml", _sweep_text(0.05).replace("[0.05]", "[0.05, 0.06]"))
    if _quiet(["sweep", first, "--out", str(w / "out"), "--workers", "1"]) != 0:
        raise RuntimeError("the first sweep failed")
    con = sqlite3.connect(w / "out" / "results.sqlite")  # as an older adaptarm left it: two sweeps' rows
    con.execute("UPDATE runs SET sweep = 'b' WHERE rowid = (SELECT min(rowid) FROM runs)")
    con.execute("DROP TABLE spec")
    con.commit()
    con.close()
    return ["sweep-report", str(w / "out")]


MIXED = [
    Attack("results mixed", "another sweep file into a sweep folder", _second_sweep(lambda w: Path(_write(w / "b.toml", _sweep_text(0.06)))), mentions="another --out"),
    Attack("results mixed", "same sweep name, another file", _second_sweep(lambda w: Path(_write(w / "sub" / "a.toml", _sweep_text(0.05)))), mentions="another --out"),
    Attack("results mixed", "another name in the same file's folder", _second_sweep(lambda w: Path(_write(w / "c.toml", _sweep_text(0.05, "other")))), mentions="another --out"),
    Attack("results mixed", "sweep-report of a folder two sweeps wrote", _old_mixed_folder, mentions="--sweep"),
    Attack("results mixed", "the same sweep, edited, resumes (runs)", _second_sweep(lambda w: Path(_write(w / "a.toml", _sweep_text(0.05).replace("[0.05]", "[0.05, 0.06]")))), 0),
]  # fmt: skip


# ----------------------------------------------------------------------------------- tracebacks
def _log_damage(damage: Callable[[list[str]], list[str]], *extra: str) -> Callable[[Path, Path], list[str]]:
    def argv(w: Path, o: Path) -> list[str]:
        lines = _make_log(w).read_text().splitlines()
        bad = _write(w / "bad.csv", "\n".join(damage(lines)) + "\n")
        return ["estimate", bad, "--robot", "egeland3", "--out", str(w / "e"), *extra]

    return argv


def _still(lines: list[str]) -> list[str]:
    first = lines[1].split(",")
    return [lines[0]] + [",".join([ln.split(",")[0], *first[1:]]) for ln in lines[1:]]


def _static_pose(lines: list[str]) -> list[str]:
    first = lines[1].split(",")
    head = lines[0].split(",")
    out = [lines[0]]
    for ln in lines[1:]:
        cells = ln.split(",")
        out.append(",".join(first[i] if head[i].startswith("q") else c for i, c in enumerate(cells)))
    return out


def _big_field(lines: list[str]) -> list[str]:
    cells = lines[5].split(",")
    cells[1] = "1" * 140_000
    return lines[:5] + [",".join(cells)] + lines[6:]


def _metrics_is_folder(w: Path, o: Path) -> list[str]:
    run = _make_run(w)
    (run / "metrics.json").unlink()
    (run / "metrics.json").mkdir()
    return ["run", _scenario(), *SHORT, "--out", str(run)]


TRACEBACKS = [
    Attack("tracebacks", "estimate a log with no motion", _log_damage(_still)),
    Attack("tracebacks", "estimate --params full on a static pose", _log_damage(_static_pose, "--params", "full")),
    Attack("tracebacks", "header q01_rad", _log_damage(lambda ls: [ls[0].replace("q1_rad", "q01_rad"), *ls[1:]]), mentions="q01_rad"),
    Attack("tracebacks", "a field over 131072 characters", _log_damage(_big_field), mentions="line 6"),
    Attack("tracebacks", "excite --sample-period-s 0", lambda w, o: ["excite", "ur5", "--out", str(w / "e.csv"), "--sample-period-s", "0"]),
    Attack("tracebacks", "excite --sample-period-s nan", lambda w, o: ["excite", "ur5", "--out", str(w / "e.csv"), "--sample-period-s", "nan"]),
    Attack("tracebacks", "excite --duration-s inf", lambda w, o: ["excite", "ur5", "--out", str(w / "e.csv"), "--duration-s", "inf"]),
    Attack("tracebacks", "--out whose metrics.json is a folder (runs)", _metrics_is_folder, 0),
    Attack("tracebacks", "estimate --sample-period-s 1e-300", _log_damage(lambda ls: ls, "--sample-period-s", "1e-300")),
]  # fmt: skip


# ---------------------------------------------------------------------------- unclear messages
def _urdf_error(old: str, new: str) -> Callable[[Path, Path], list[str]]:
    def argv(w: Path, o: Path) -> list[str]:
        return ["inspect", _copy_urdf(w, (old, new))]

    return argv


def _record(edit: Callable[[dict], None]) -> Callable[[Path, Path], list[str]]:
    def argv(w: Path, o: Path) -> list[str]:
        run = _make_run(w)
        rec = json.loads((run / "scenario.json").read_text())
        edit(rec)
        (run / "scenario.json").write_text(json.dumps(rec))
        return ["run", "--from", str(run), "--out", str(w / "again")]

    return argv


UNCLEAR = [
    Attack("unclear messages", "URDF: a duplicate link", _urdf_error('<link name="tool"/>', '<link name="tool"/><link name="l1"/>'), mentions="'l1'"),
    Attack("unclear messages", "URDF: a duplicate joint", _urdf_error('name="j2"', 'name="j1"'), mentions="'j1'"),
    Attack("unclear messages", "URDF: a cycle", _urdf_error('<parent link="base"/><child link="l1"/>', '<parent link="l2"/><child link="l1"/>'), mentions="cycle"),
    Attack("unclear messages", "URDF: a NaN axis", _urdf_error('<axis xyz="0 1 0"/>', '<axis xyz="nan 1 0"/>'), mentions="axis"),
    Attack("unclear messages", "URDF: a missing child link", _urdf_error('<child link="l2"/>', '<child link="nowhere"/>'), mentions="nowhere"),
    Attack("unclear messages", "URDF: a 2-vector origin (urdfdom's reason)", _urdf_error('origin xyz="0.5 0 0"', 'origin xyz="0.5 0"'), mentions="0.5 0"),
    Attack("unclear messages", "estimate --method all --params full --offsets --friction", _estimate_with("--method", "all", "--params", "full", "--offsets", "--friction"), mentions="--params full"),
    Attack("unclear messages", "1e308 in --start-deg", lambda w, o: ["excite", "ur5", "--out", str(w / "e.csv"), "--start-deg", "1e308", "0", "0", "0", "0", "0"], mentions="1e+308"),
    Attack("unclear messages", "a bad --set value is named as the override", _run_set("payload.mass_kg=-1.0"), mentions="the override payload.mass_kg"),
    Attack("unclear messages", "a bad value in RUN_DIR/scenario.json", _record(lambda r: r["reference"].update(start_deg=[999.0, 0.0, 0.0])), mentions="scenario.json"),
    Attack("unclear messages", "run --from format .../999", _record(lambda r: r.update(format="adaptarm.scenario-record/999")), mentions="format"),
    Attack("unclear messages", "animate --out x.mp4 without ffmpeg", lambda w, o: ["animate", str(_make_run(w)), "--out", str(w / "x.mp4"), "--frames", "2"], 0 if _FFMPEG else 2, mentions="" if _FFMPEG else "ffmpeg"),
]  # fmt: skip


# ---------------------------------------------------------------------------------- python API
def _setup(name: str = "egeland-velocity"):
    from adaptarm.scenario import build, scenarios

    return build.build(scenarios.load(scenario_dir() / f"{name}.toml", {"simulation.duration_s": 0.05}))


def _simulate(**changes) -> Callable[[Path], object]:
    def call(work: Path) -> object:
        from adaptarm.sim.loop import simulate

        s = _setup()
        args = {"plant": s.plant, "controller": s.controller, "reference": s.reference}
        kw = {"duration_s": 0.05, "sample_period_s": 0.005}
        for k, v in changes.items():
            (args if k in args else kw)[k] = v() if callable(v) else v
        return simulate(args["plant"], args["controller"], args["reference"], **kw)

    return call


def _build_string(work: Path) -> object:
    from adaptarm.scenario.build import build

    return build("egeland-velocity.toml")


_NOARGV = lambda w, o: []  # noqa: E731 - API attacks have no command line
API = [
    Attack("python API", "simulate(max_speed_rad_s=nan)", _NOARGV, call=_simulate(max_speed_rad_s=float("nan")), mentions="max_speed_rad_s"),
    Attack("python API", "simulate(qd0_rad_s=[inf, 0, 0])", _NOARGV, call=_simulate(qd0_rad_s=[float("inf"), 0.0, 0.0]), mentions="qd0_rad_s"),
    Attack("python API", "a puma560 controller on an egeland3 plant", _NOARGV, call=_simulate(controller=lambda: _setup("egeland-puma560-p4").controller), mentions="controller"),
    Attack("python API", "a string plant", _NOARGV, call=_simulate(plant="egeland3"), mentions="plant"),
    Attack("python API", "q0_rad of the wrong length", _NOARGV, call=_simulate(q0_rad=[0.0, 0.0]), mentions="q0_rad"),
    Attack("python API", "duration_s as a string", _NOARGV, call=_simulate(duration_s="1"), mentions="duration_s"),
    Attack("python API", "rng a list", _NOARGV, call=_simulate(rng=[1, 2]), mentions="rng"),
    Attack("python API", "build('file.toml')", _NOARGV, call=_build_string, mentions="Scenario"),
]  # fmt: skip


# ---------------------------------------------------------------------------------- leftovers
def _stale_staging(w: Path, o: Path) -> list[str]:
    old = w / "runs" / ".earlier.staging-1-abc"
    _write(old / "timeseries.csv", "half written\n")
    an_hour_ago = time.time() - 7200
    os.utime(old, (an_hour_ago, an_hour_ago))
    _write(w / "runs" / ".dead.staging-999999999-xyz" / "metrics.json", "{")
    _write(w / "runs" / f".live.staging-{os.getpid()}-now" / "a.txt", "being written\n")
    return ["run", _scenario(), *SHORT, "--out", str(w / "runs" / "new")]


def _only_live_staging_left(w: Path) -> bool:
    left = sorted(p.name for p in (w / "runs").iterdir() if ".staging-" in p.name)
    return left == [f".live.staging-{os.getpid()}-now"]


LEFTOVERS = [
    Attack("leftovers", "a staging folder older than an hour, another target (runs)", _stale_staging, 0, after=_only_live_staging_left),
    Attack("leftovers", "a dead process's staging folder, another target (runs)", _stale_staging, 0, after=lambda w: not (w / "runs" / ".dead.staging-999999999-xyz").exists()),
    Attack("leftovers", "a live run's fresh staging folder is kept (runs)", _stale_staging, 0, after=lambda w: (w / "runs" / f".live.staging-{os.getpid()}-now").is_dir()),
]  # fmt: skip

ROUND_THREE: list[Attack] = (
    DATA_LOSS + MEMORY + WRONG_NUMBERS + MIXED + TRACEBACKS + UNCLEAR + API + LEFTOVERS
)
