"""A catalogue of hostile command lines, by family, and a runner that judges each one.

Where :mod:`support.reliability` mutates the shipped scenarios, this module attacks the
edges a mutation cannot reach: the parsers' limits, extreme timing keys, output locations,
sweep specs, corrupt result databases, damaged run folders and bad robot files. Every attack
runs the real CLI (:func:`adaptarm.cli.main`, in this process) in a fresh folder, with a
sibling folder ``outside/`` that it must never write into.

An attack passes when the CLI exits with the expected code (2 for bad input), prints exactly
one line on stderr without a traceback, and leaves ``outside/`` untouched. Anything else is
counted as a failure; an exception escaping ``main`` is a ``traceback``.
"""

from __future__ import annotations

import contextlib
import io
import os
import sqlite3
import subprocess
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from adaptarm.output.paths import scenario_dir

SHORT = ["--set", "simulation.duration_s=0.05"]


@dataclass(frozen=True)
class Attack:
    """One hostile invocation: ``argv(work, outside) -> list[str]`` and the exit code expected.

    ``mentions``: text the one error line must contain (the key or file the user wrote).
    ``after(work) -> bool``: a further promise checked after the command (leftovers removed).
    ``call(work)``: a Python API attack instead of a command line; it must raise TypeError or
    ValueError whose message contains ``mentions`` (``argv`` is then unused).
    """

    family: str
    label: str
    argv: Callable[[Path, Path], list[str]]
    expect: int = 2
    needs_mount: bool = False
    mentions: str = ""
    after: Callable[[Path], bool] | None = None
    call: Callable[[Path], object] | None = None


def _scenario(name: str = "egeland-velocity") -> str:
    return str(scenario_dir() / f"{name}.toml")


def _write(path: Path, text: str | bytes) -> str:
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return str(path)


def _run(*sets: str) -> Callable[[Path, Path], list[str]]:
    def argv(work: Path, outside: Path) -> list[str]:
        args = ["run", _scenario(), "--out", str(work / "out")]
        for s in sets:
            args += ["--set", s.replace("OUTSIDE", str(outside))]
        return args

    return argv


# ------------------------------------------------------------------------------- parser limits
def _deep_file(work: Path, outside: Path) -> list[str]:
    text = Path(_scenario()).read_text().replace("[payload]", "[payload]\nx = " + "[" * 800 + "]" * 800)
    return ["run", _write(work / "deep.toml", text), "--out", str(work / "out")]


def _big_int_file(work: Path, outside: Path) -> list[str]:
    text = '[robot]\nname = "egeland3"\n[simulation]\nseed = ' + "7" * 400 + "\n"
    return ["run", _write(work / "bigint.toml", text), "--out", str(work / "out")]


def _huge_file(work: Path, outside: Path) -> list[str]:
    return ["run", _write(work / "huge.toml", "#" * (2 << 20) + "\n"), "--out", str(work / "out")]


def _nul_file(work: Path, outside: Path) -> list[str]:
    return ["run", _write(work / "nul.toml", b'name = "a"\x00\n'), "--out", str(work / "out")]


def _latin1_file(work: Path, outside: Path) -> list[str]:
    return [
        "run",
        _write(work / "latin1.toml", 'name = "caf\xe9"\n'.encode("latin-1")),
        "--out",
        str(work / "out"),
    ]


def _sweep_deep(work: Path, outside: Path) -> list[str]:
    text = f'base = "{_scenario()}"\n[grid]\n"payload.mass_kg" = ' + "[" * 600 + "1" + "]" * 600 + "\n"
    return ["sweep", _write(work / "deep-sweep.toml", text), "--out", str(work / "out")]


PARSER = [
    Attack(
        "parser limits", "--set value nested 1000 deep", _run("payload.mass_kg=" + "[" * 1000 + "]" * 1000)
    ),
    Attack("parser limits", "file value nested 800 deep", _deep_file),
    Attack("parser limits", "400-digit integer in a file", _big_int_file),
    Attack("parser limits", "5000-digit integer in --set", _run("simulation.seed=" + "9" * 5000)),
    Attack("parser limits", "seed -1", _run("simulation.seed=-1")),
    Attack("parser limits", "seed 2**60", _run(f"simulation.seed={2**60}")),
    Attack("parser limits", "2 MiB scenario file", _huge_file),
    Attack("parser limits", "NUL byte in a file", _nul_file),
    Attack("parser limits", "Latin-1 file", _latin1_file),
    Attack("parser limits", "200 000-character --set value", _run("description=" + "x" * 200_000)),
    Attack("parser limits", "sweep grid nested 600 deep", _sweep_deep),
]

# ------------------------------------------------------------------------------ timing extremes
TIMING = [
    Attack(
        "timing extremes",
        "T = plant step = 1e-12 s",
        _run("simulation.sample_period_s=1e-12", "simulation.plant_step_s=1e-12"),
    ),
    Attack("timing extremes", "pre_roll_s = 1e300", _run("simulation.pre_roll_s=1e300")),
    Attack("timing extremes", "pickup_s = 1e308", _run("payload.pickup_s=1e308")),
    Attack("timing extremes", "drop_s = 1e300", _run("payload.drop_s=1e300")),
    Attack("timing extremes", "a change at 1e300 s", _run("payload.changes=[{t_s = 1e300, mass_kg = 1.0}]")),
    Attack("timing extremes", "duration_s = 1e9", _run("simulation.duration_s=1e9")),
    Attack("timing extremes", "plant step 1e-10 s at T = 5 ms", _run("simulation.plant_step_s=1e-10")),
    Attack("timing extremes", "duration shorter than T", _run("simulation.duration_s=1e-5")),
    Attack("timing extremes", "sample period inf", _run("simulation.sample_period_s=inf")),
    Attack(
        "timing extremes",
        "quintic move in 1e-300 s",
        _run(
            "reference.type=quintic",
            "reference.move_time_s=1e-300",
            "reference.target_deg=[10.0, -20.0, 10.0]",
        ),
    ),
    Attack(
        "timing extremes",
        "ramp in 0 s",
        _run("reference.type=ramp", "reference.ramp_time_s=0.0", "reference.target_deg=[10.0, -20.0, 10.0]"),
    ),
    Attack(
        "timing extremes",
        "sines of 1e6 Hz",
        _run("reference.type=sines", "reference.frequencies_hz=[1e6]", "reference.amplitude_deg=[1.0]"),
    ),
]


def _no_sample_run(fmt: str) -> Callable[[Path, Path], list[str]]:
    """A run whose loop diverges in its pre-roll (an absurd position gain): it logs no sample."""
    run = _run("controller.kp_per_s2=1e12", "simulation.pre_roll_s=0.5")
    return lambda work, outside: [*run(work, outside), "--format", fmt]


def _series_written(name: str) -> Callable[[Path], bool]:
    """After a run that logged no sample: its time series (the header alone) and metrics are there."""
    return lambda work: (work / "out" / name).is_file() and (work / "out" / "metrics.json").is_file()


# A diverged run exits 1 with its one line, and every writer takes a table of zero rows.
TIMING += [
    Attack(
        "timing extremes",
        f"diverges in the pre-roll, no sample logged ({fmt})",
        _no_sample_run(fmt),
        expect=1,
        after=_series_written(f"timeseries.{fmt}"),
    )
    for fmt in ("csv", "npz", "parquet")
]


# ----------------------------------------------------------------------------- output locations
def _default_out(*sets: str) -> Callable[[Path, Path], list[str]]:
    def argv(work: Path, outside: Path) -> list[str]:
        args = ["run", _scenario(), *SHORT]
        for s in sets:
            args += ["--set", s.replace("OUTSIDE", str(outside))]
        return args

    return argv


def _out_is_file(work: Path, outside: Path) -> list[str]:
    return ["run", _scenario(), *SHORT, "--out", _write(work / "afile", "keep me\n")]


def _out_foreign_dir(work: Path, outside: Path) -> list[str]:
    _write(work / "mine" / "thesis.tex", "keep me\n")
    return ["run", _scenario(), *SHORT, "--out", str(work / "mine")]


def _out_proc(work: Path, outside: Path) -> list[str]:
    return ["run", _scenario(), *SHORT, "--out", "/proc/adaptarm-attack/out"]


def _mount(target: Path, options: str) -> None:
    target.mkdir(parents=True, exist_ok=True)
    subprocess.run(
        ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(target)], check=True, capture_output=True
    )


def _out_read_only(work: Path, outside: Path) -> list[str]:
    _mount(work / "ro", "size=1m,ro")
    return ["run", _scenario(), *SHORT, "--out", str(work / "ro" / "out")]


def _out_full(work: Path, outside: Path) -> list[str]:
    _mount(work / "full", "size=24k")
    return ["run", _scenario(), *SHORT, "--out", str(work / "full" / "out")]


def _reproduce_to_file(work: Path, outside: Path) -> list[str]:
    return ["reproduce", "--only", "egeland1987", "--out", _write(work / "results", "x\n")]


OUTPUT = [
    Attack("output locations", "name = absolute path", _default_out("name=OUTSIDE/x")),
    Attack("output locations", "name = ../../d", _default_out("name=../../outside")),
    Attack("output locations", "name = ..", _default_out("name=..")),
    Attack("output locations", "name = a/b", _default_out("name=a/b")),
    Attack("output locations", "name = .hidden", _default_out("name=.hidden")),
    Attack("output locations", "--out is an existing file", _out_is_file),
    Attack("output locations", "--out is a folder adaptarm did not write", _out_foreign_dir),
    Attack("output locations", "--out under /proc", _out_proc),
    Attack("output locations", "--out on a read-only file system", _out_read_only, needs_mount=True),
    Attack("output locations", "--out on a full file system", _out_full, needs_mount=True),
    Attack("output locations", "scenario-doc --out a folder", lambda w, o: ["scenario-doc", "--out", str(w)]),
    Attack(
        "output locations",
        "scenario-doc --out under /proc",
        lambda w, o: ["scenario-doc", "--out", "/proc/x/scenarios.md"],
    ),
    Attack("output locations", "bench --json a folder", lambda w, o: ["bench", "--quick", "--json", str(w)]),
    Attack("output locations", "reproduce --out a file", _reproduce_to_file),
    Attack(
        "output locations",
        "run --log under /proc",
        lambda w, o: ["run", _scenario(), *SHORT, "--out", str(w / "r"), "--log", "/proc/x/log.csv"],
    ),
    Attack(
        "output locations",
        "estimate --out an existing file",
        lambda w, o: [
            "estimate",
            _write(w / "log.csv", "time_s\n"),
            "--robot",
            "ur5",
            "--out",
            _write(w / "f", "x"),
        ],
    ),
    Attack("output locations", "excite --out a folder", lambda w, o: ["excite", "ur5", "--out", str(w)]),
]


# ----------------------------------------------------------------------------------- sweep specs
def _sweep(body: str, *extra: str) -> Callable[[Path, Path], list[str]]:
    def argv(work: Path, outside: Path) -> list[str]:
        text = f'base = "{_scenario()}"\n' + body.replace("OUTSIDE", str(outside))
        return ["sweep", _write(work / "sweep.toml", text), "--out", str(work / "out"), *extra]

    return argv


_AXIS = '[random]\nsamples = 3\n[random.axes]\n"simulation.seed" = '
_GRID = '[grid]\n"simulation.duration_s" = [0.05]\n'
SWEEP = [
    Attack("sweep specs", "integers = [5, 1]", _sweep(_AXIS + "{integers = [5, 1]}\n")),
    Attack("sweep specs", "choice = []", _sweep(_AXIS + "{choice = []}\n")),
    Attack("sweep specs", 'uniform = ["a", "b"]', _sweep(_AXIS + '{uniform = ["a", "b"]}\n')),
    Attack("sweep specs", 'choice = "position"', _sweep(_AXIS + '{choice = "position"}\n')),
    Attack("sweep specs", "loguniform from 0", _sweep(_AXIS + "{loguniform = [0.0, 1.0]}\n")),
    Attack("sweep specs", "integers = [1.5, 3]", _sweep(_AXIS + "{integers = [1.5, 3]}\n")),
    Attack("sweep specs", "misspelled grid key", _sweep('[grid]\n"paylod.mass_kg" = [1.0]\n')),
    Attack("sweep specs", "grid value a key refuses", _sweep('[grid]\n"payload.mass_kg" = [1.0, -2.0]\n')),
    Attack("sweep specs", "grid axis not a list", _sweep('[grid]\n"payload.mass_kg" = 1.0\n')),
    Attack(
        "sweep specs",
        "samples = 100000000",
        _sweep(_AXIS.replace("3", "100000000") + "{integers = [1, 5]}\n"),
    ),
    Attack("sweep specs", "samples = 0", _sweep(_AXIS.replace("3", "0") + "{integers = [1, 5]}\n")),
    Attack("sweep specs", "random seed -1", _sweep("[random]\nseed = -1\n")),
    Attack("sweep specs", "batch_size = 0", _sweep("batch_size = 0\n" + _GRID)),
    Attack("sweep specs", "name = ../x", _sweep('name = "../x"\n' + _GRID)),
    Attack("sweep specs", "--scheduler 'not a url'", _sweep(_GRID, "--scheduler", "not a url")),
    Attack("sweep specs", "--scheduler port 99999", _sweep(_GRID, "--scheduler", "tcp://127.0.0.1:99999")),
    Attack(
        "sweep specs",
        "--workers 10000 on a 1-run sweep (capped, runs)",
        _sweep(_GRID, "--workers", "10000"),
        0,
    ),
]


# ------------------------------------------------------------------------------ corrupt databases
def _db(make: Callable[[Path], None], command: str = "sweep") -> Callable[[Path, Path], list[str]]:
    def argv(work: Path, outside: Path) -> list[str]:
        out = work / "out"
        out.mkdir(parents=True, exist_ok=True)
        make(out / "results.sqlite")
        if command == "sweep-report":
            return ["sweep-report", str(out)]
        sw = _write(work / "sweep.toml", f'base = "{_scenario()}"\n{_GRID}')
        return ["sweep", sw, "--out", str(out)]

    return argv


def _foreign(path: Path) -> None:
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE accounts (id INTEGER, balance REAL)")
    con.commit()
    con.close()


def _other_columns(path: Path) -> None:
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE runs (run_id TEXT, x REAL)")
    con.commit()
    con.close()


def _truncated(path: Path) -> None:
    con = sqlite3.connect(path)
    con.execute("CREATE TABLE runs (run_id TEXT)")
    con.executemany("INSERT INTO runs VALUES (?)", [(str(i) * 50,) for i in range(2000)])
    con.commit()
    con.close()
    data = path.read_bytes()
    path.write_bytes(data[:5000])


DATABASE = []
for _cmd in ("sweep", "sweep-report"):
    DATABASE += [
        Attack("corrupt databases", f"{_cmd}: a text file", _db(lambda p: p.write_text("hello\n"), _cmd)),
        Attack(
            "corrupt databases",
            f"{_cmd}: random bytes",
            _db(lambda p: p.write_bytes(np.random.default_rng(1).bytes(4096)), _cmd),
        ),
        Attack("corrupt databases", f"{_cmd}: another program's SQLite", _db(_foreign, _cmd)),
        Attack("corrupt databases", f"{_cmd}: a runs table of other columns", _db(_other_columns, _cmd)),
        Attack("corrupt databases", f"{_cmd}: a truncated SQLite file", _db(_truncated, _cmd)),
        Attack("corrupt databases", f"{_cmd}: a folder named results.sqlite", _db(lambda p: p.mkdir(), _cmd)),
    ]


# ----------------------------------------------------------------------------------- run folders
def _run_dir(
    damage: Callable[[Path], None], command: str = "animate", *sets: str
) -> Callable[[Path, Path], list[str]]:
    def argv(work: Path, outside: Path) -> list[str]:
        run = work / "run"
        from adaptarm.cli import main

        extra = [x for s in sets for x in ("--set", s)]
        base = ["run", _scenario("urdf-two-link"), "--set", "simulation.duration_s=0.1", *extra]
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            rc = main([*base, "--out", str(run)])
        if rc not in (0, 1):
            raise RuntimeError(f"the run to be damaged exited {rc}")
        damage(run)
        if command == "run --from":
            return ["run", "--from", str(run), "--out", str(work / "again")]
        return ["animate", str(run), "--frames", "3"]

    return argv


def _csv(text: str) -> Callable[[Path], None]:
    return lambda run: (run / "timeseries.csv").write_text(text)


def _truncate_csv(run: Path) -> None:
    text = (run / "timeseries.csv").read_text()
    (run / "timeseries.csv").write_text(text[: len(text) // 2 - 3])


def _json(text: str) -> Callable[[Path], None]:
    return lambda run: (run / "scenario.json").write_text(text)


def _edit_urdf_copy(work_run: Path) -> None:
    import json

    record = json.loads((work_run / "scenario.json").read_text())
    urdf = Path(record["inputs"]["robot.urdf"]["path"])
    copy = work_run.parent / "robot.urdf"
    copy.write_text(urdf.read_text())
    record["robot"]["urdf"] = record["inputs"]["robot.urdf"]["path"] = str(copy)
    (work_run / "scenario.json").write_text(json.dumps(record))
    copy.write_text(copy.read_text().replace('value="2.0"', 'value="2.5"'))


RUN_FOLDERS = [
    Attack("run folders", "empty timeseries.csv", _run_dir(_csv(""))),
    Attack("run folders", "header-only timeseries.csv", _run_dir(_csv("t_s,q_rad_1,q_rad_2\n"))),
    Attack("run folders", "truncated timeseries.csv", _run_dir(_truncate_csv)),
    Attack("run folders", "a word in timeseries.csv", _run_dir(lambda r: _csv_word(r))),
    Attack("run folders", "scenario.json not JSON", _run_dir(_json("{not json"))),
    Attack("run folders", "scenario.json nested 5000 deep", _run_dir(_json("[" * 5000 + "]" * 5000))),
    Attack(
        "run folders", "scenario.json with an unknown key", _run_dir(_json('{"robot": {"colour": "red"}}'))
    ),
    Attack("run folders", "URDF edited since the run (animate)", _run_dir(_edit_urdf_copy)),
    Attack("run folders", "URDF edited since the run (run --from)", _run_dir(_edit_urdf_copy, "run --from")),
    Attack("run folders", "no such run folder", lambda w, o: ["animate", str(w / "nope")]),
    Attack("run folders", "run --from a file", lambda w, o: ["run", "--from", _write(w / "f.txt", "x")]),
    Attack(
        "run folders",
        "animate a diverged run (runs)",
        _run_dir(lambda r: None, "animate", "controller.kp_per_s2=1e9", "controller.kd_per_s=1e5"),
        0,
    ),
]


def _csv_word(run: Path) -> None:
    lines = (run / "timeseries.csv").read_text().splitlines()
    cells = lines[3].split(",")
    cells[1] = "banana"
    lines[3] = ",".join(cells)
    (run / "timeseries.csv").write_text("\n".join(lines) + "\n")


# ------------------------------------------------------------------------------------ robot files
def _urdf(attr_from: str, attr_to: str) -> Callable[[Path, Path], list[str]]:
    def argv(work: Path, outside: Path) -> list[str]:
        src = scenario_dir() / "urdf" / "two_link.urdf"
        _write(work / "urdf" / "two_link.urdf", src.read_text().replace(attr_from, attr_to, 1))
        _write(work / "s.toml", (scenario_dir() / "urdf-two-link.toml").read_text())
        return [
            "run",
            str(work / "s.toml"),
            "--set",
            "simulation.duration_s=0.05",
            "--out",
            str(work / "out"),
        ]

    return argv


ROBOT_FILES = [
    Attack("robot files", "link mass -1", _urdf('mass value="2.0"', 'mass value="-1"')),
    Attack("robot files", "link mass abc", _urdf('mass value="2.0"', 'mass value="abc"')),
    Attack("robot files", "link mass nan", _urdf('mass value="2.0"', 'mass value="nan"')),
    Attack("robot files", "inertia not positive definite", _urdf('iyy="0.05"', 'iyy="-0.05"')),
    Attack("robot files", "URDF that is not XML", _urdf("<?xml", "<<<<")),
]


# ----------------------------------------------------------------------------------- robot logs
def _log(damage: Callable[[str, list[list[str]]], str | bytes]) -> Callable[[Path, Path], list[str]]:
    """A healthy egeland3 log from `run --log`, damaged, then handed to `adaptarm estimate`."""

    def argv(work: Path, outside: Path) -> list[str]:
        from adaptarm.cli import main

        good = work / "good.csv"
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            rc = main(["run", _scenario(), "--out", str(work / "run"), "--log", str(good)])
        if rc != 0:
            raise RuntimeError(f"the run to be logged exited {rc}")
        lines = good.read_text().splitlines()
        bad = work / "bad.csv"
        _write(bad, damage(lines[0], [ln.split(",") for ln in lines[1:]]))
        return ["estimate", str(bad), "--robot", "egeland3", "--out", str(work / "est")]

    return argv


def _rows(header: str, rows: list[list[str]]) -> str:
    return header + "\n" + "\n".join(",".join(r) for r in rows) + "\n"


def _set(col: int, row: int, value: str) -> Callable[[str, list[list[str]]], str]:
    def damage(h: str, rows: list[list[str]]) -> str:
        rows[row][col] = value
        return _rows(h, rows)

    return damage


def _scale(col: int, factor: float) -> Callable[[str, list[list[str]]], str]:
    def damage(h: str, rows: list[list[str]]) -> str:
        for r in rows:
            r[col] = repr(float(r[col]) * factor)
        return _rows(h, rows)

    return damage


LOGS = [
    Attack("robot logs", "empty log", _log(lambda h, r: "")),
    Attack("robot logs", "header only", _log(lambda h, r: h + "\n")),
    Attack(
        "robot logs",
        "a missing column",
        _log(lambda h, r: _rows(",".join(h.split(",")[:-1]), [x[:-1] for x in r])),
    ),
    Attack("robot logs", "a NaN", _log(_set(2, 40, "nan"))),
    Attack("robot logs", "an inf", _log(_set(8, 40, "inf"))),
    Attack("robot logs", "a word", _log(_set(3, 40, "banana"))),
    Attack("robot logs", "time going back", _log(_set(0, 40, "0.001"))),
    Attack(
        "robot logs",
        "a joint too many",
        _log(lambda h, r: _rows(h.replace("q1_rad", "q1_rad,q4_rad"), [[x[0], x[1], *x[1:]] for x in r])),
    ),
    Attack("robot logs", "torque in mN m", _log(_scale(8, 1000.0))),
    Attack("robot logs", "position 1e308", _log(_set(2, 40, "1e308"))),
    Attack("robot logs", "velocity in mrad/s", _log(_scale(5, 1000.0))),
    Attack("robot logs", "semicolon separated", _log(lambda h, r: _rows(h, r).replace(",", ";"))),
    Attack("robot logs", "a NUL byte", _log(lambda h, r: _rows(h, r).replace("\n", "\n\x00", 1))),
    Attack("robot logs", "binary garbage", _log(lambda h, r: np.random.default_rng(2).bytes(4096))),
    Attack("robot logs", "Latin-1 header", _log(lambda h, r: (h + ",caf\xe9\n").encode("latin-1"))),
    Attack(
        "robot logs", "a duplicated column", _log(lambda h, r: _rows(h + ",q1_rad", [x + [x[1]] for x in r]))
    ),
    Attack("robot logs", "one row", _log(lambda h, r: _rows(h, r[:1]))),
    Attack(
        "robot logs",
        "a 2 s gap",
        _log(lambda h, r: _rows(h, r[:100] + [[repr(float(x[0]) + 2.0), *x[1:]] for x in r[100:]])),
    ),
]

from support.hostile_round3 import ROUND_THREE  # noqa: E402 - the third campaign's families

ATTACKS: list[Attack] = (
    PARSER + TIMING + OUTPUT + SWEEP + DATABASE + RUN_FOLDERS + ROBOT_FILES + LOGS + ROUND_THREE
)
FAMILIES = tuple(dict.fromkeys(a.family for a in ATTACKS))


@dataclass(frozen=True)
class Outcome:
    """What an attack did: its exit code, its stderr, and the verdict."""

    attack: Attack
    code: int | None
    stderr: str
    verdict: str  # one of VERDICTS


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _unmount_all(folder: Path) -> None:
    for target in ("ro", "full"):
        t = folder / target
        if t.is_mount():
            subprocess.run(["umount", "-l", str(t)], check=False, capture_output=True)


def can_mount() -> bool:
    """Whether tmpfs mounts (for read-only and full file systems) are possible here (root on Linux)."""
    if os.geteuid() != 0:
        return False
    probe = Path(os.environ.get("TMPDIR", "/tmp")) / f"adaptarm-mount-probe-{os.getpid()}"
    try:
        _mount(probe, "size=4k")
    except (OSError, subprocess.CalledProcessError):
        return False
    finally:
        if probe.is_mount():
            subprocess.run(["umount", "-l", str(probe)], check=False, capture_output=True)
        with contextlib.suppress(OSError):
            probe.rmdir()
    return True


def run_attack(attack: Attack, root: Path, *, mount_ok: bool | None = None) -> Outcome:
    """Run one attack in ``root/work`` (as the working folder) with ``root/outside`` beside it."""
    from adaptarm.cli import main

    work, outside = root / "work", root / "outside"
    work.mkdir(parents=True, exist_ok=True)
    outside.mkdir(parents=True, exist_ok=True)
    _write(outside / "precious.txt", "must stay\n")
    if attack.needs_mount and not (can_mount() if mount_ok is None else mount_ok):
        return Outcome(attack, None, "", "skipped")
    before = _snapshot(outside)
    if attack.call is not None:
        return _run_call(attack, work)
    cwd = Path.cwd()
    err = io.StringIO()
    code: int | None = None
    inputs: dict[str, bytes] = {}
    try:
        os.chdir(work)
        argv = attack.argv(work, outside)
        inputs = _snapshot(work)
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            code = main(argv)
    except Exception as exc:  # noqa: BLE001 - an escaping exception is the bug being counted
        return Outcome(attack, None, f"{type(exc).__name__}: {exc}", "traceback")
    finally:
        os.chdir(cwd)
        _unmount_all(work)
    text = err.getvalue()
    after = _snapshot(work)
    # a refused command leaves every file that existed before it byte-identical (and in place)
    changed = [k for k, v in inputs.items() if after.get(k) != v] if attack.expect == 2 else []
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if "Traceback" in text:
        verdict = "traceback"
    elif code != attack.expect:
        verdict = "wrong exit"
    elif attack.expect == 2 and len(lines) != 1:
        verdict = "not one line"
    elif _snapshot(outside) != before:
        verdict = "wrote outside"
    elif changed:
        verdict = "changed an input"
    elif attack.mentions and attack.mentions not in text:
        verdict = "unclear message"
    elif attack.after is not None and not attack.after(work):
        verdict = "left a leftover"
    else:
        verdict = "handled"
    return Outcome(attack, code, text, verdict)


def _run_call(attack: Attack, work: Path) -> Outcome:
    """A Python API attack: TypeError or ValueError naming the argument, nothing else."""
    try:
        attack.call(work)
    except (TypeError, ValueError) as exc:
        text = f"{type(exc).__name__}: {exc}"
        ok = attack.mentions in str(exc) and "\n" not in str(exc)
        return Outcome(attack, 2, text, "handled" if ok else "unclear message")
    except Exception as exc:  # noqa: BLE001 - an escaping exception of another type is the bug
        return Outcome(attack, None, f"{type(exc).__name__}: {exc}", "traceback")
    return Outcome(attack, 0, "", "wrong exit")


def run_campaign(root: Path, attacks: list[Attack] | None = None) -> dict[str, Counter]:
    """Run every attack (or ``attacks``) under ``root``; count verdicts per family."""
    mount_ok = can_mount()
    counts: dict[str, Counter] = {f: Counter() for f in FAMILIES}
    for i, attack in enumerate(attacks or ATTACKS):
        out = run_attack(attack, Path(root) / f"{i:03d}", mount_ok=mount_ok)
        counts[attack.family][out.verdict] += 1
    return counts


VERDICTS = (
    "handled",
    "skipped",
    "traceback",
    "wrong exit",
    "not one line",
    "wrote outside",
    "changed an input",
    "unclear message",
    "left a leftover",
    "worker survived",
    "lost a run",
)


def counts_markdown(counts: dict[str, Counter]) -> str:
    """The per-family table of ``docs/reliability.md``."""
    lines = ["| family | tried | " + " | ".join(VERDICTS) + " |", "|---|---|" + "---|" * len(VERDICTS)]
    total: Counter = Counter()
    for fam, c in counts.items():
        total.update(c)
        lines.append(
            f"| {fam} | {sum(c.values())} | " + " | ".join(str(c.get(v, 0)) for v in VERDICTS) + " |"
        )
    lines.append(
        f"| **all** | {sum(total.values())} | " + " | ".join(str(total.get(v, 0)) for v in VERDICTS) + " |"
    )
    return "\n".join(lines)


# ------------------------------------------------------------------------- signals and worker loss
def _cli(*args: str, **kwargs) -> subprocess.Popen:
    import sys

    return subprocess.Popen(
        [sys.executable, "-m", "adaptarm.cli", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        **kwargs,
    )


def _children(pid: int) -> list[int]:
    out: list[int] = []
    with contextlib.suppress(OSError):
        for task in Path(f"/proc/{pid}/task").iterdir():
            out += [int(x) for x in (task / "children").read_text().split()]
    return out


def _alive(pid: int) -> bool:
    try:
        return "State:\tZ" not in Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False


def _wait_for(predicate: Callable[[], bool], timeout_s: float) -> bool:
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def _signal_sweep(root: Path, signum: int, code: int) -> str:
    import time

    root.mkdir(parents=True, exist_ok=True)
    masses = ", ".join(str(0.5 * k) for k in range(1, 13))
    sw = _write(
        root / "sweep.toml",
        f'base = "{_scenario()}"\nbatch_size = 1\n[grid]\n"payload.mass_kg" = [{masses}]\n'
        '"simulation.duration_s" = [600.0]\n',
    )
    proc = _cli("sweep", sw, "--out", str(root / "out"), "--workers", "2")
    workers: list[int] = []

    def started() -> bool:
        workers[:] = [c for c in _children(proc.pid) if _alive(c)]
        return len(workers) >= 2

    if not _wait_for(started, 60):
        proc.kill()
        return "wrong exit"
    time.sleep(0.5)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    if not _wait_for(lambda: not any(_alive(w) for w in workers), 5.0):
        return "worker survived"
    if proc.returncode == 0:
        return "skipped"  # finished before the signal
    if "Traceback" in err:
        return "traceback"
    return "handled" if proc.returncode == code else "wrong exit"


def _kill_worker(root: Path) -> str:
    import multiprocessing

    from adaptarm.studies.sweep import read_rows, run_sweep

    root.mkdir(parents=True, exist_ok=True)
    sw = _write(
        root / "sweep.toml",
        f'base = "{_scenario()}"\nbatch_size = 1\n[grid]\n"payload.mass_kg" = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0]\n'
        '"simulation.duration_s" = [0.3]\n',
    )
    killed: list[int] = []

    def kill(_written: int) -> None:
        children = multiprocessing.active_children()
        if not killed and children:
            os.kill(children[0].pid, 9)
            killed.append(children[0].pid)

    run_sweep(sw, root / "out", workers=2, on_batch=kill)
    rows = read_rows(root / "out" / "results.sqlite")
    from adaptarm.sim.verdict import is_failure

    # every run landed exactly once and ran (a 0.3 s run may end with its estimate still settling)
    once = (
        len(rows) == 6
        and len({r["run_id"] for r in rows}) == 6
        and not any(is_failure(r["status"]) for r in rows)
    )
    return "handled" if killed and once and not multiprocessing.active_children() else "lost a run"


def _sigterm_run(root: Path) -> str:
    import time

    root.mkdir(parents=True, exist_ok=True)
    proc = _cli(
        "run", _scenario(), "--set", "simulation.duration_s=5000", "--out", str(root / "out"), cwd=root
    )
    time.sleep(2.5)
    proc.send_signal(15)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:
        return "skipped"
    left = [p.name for p in root.iterdir() if p.name != "out"]
    if "Traceback" in err:
        return "traceback"
    if proc.returncode != 143 or (root / "out").exists() or left:
        return "wrong exit"
    return "handled"


SIGNAL_ATTACKS: dict[str, Callable[[Path], str]] = {
    "SIGKILL one local worker mid-sweep": _kill_worker,
    "SIGTERM a sweep (2 workers)": lambda r: _signal_sweep(r, 15, 143),
    "SIGINT a sweep (2 workers)": lambda r: _signal_sweep(r, 2, 130),
    "SIGTERM adaptarm run mid-simulation": _sigterm_run,
}


def run_signal_campaign(root: Path) -> Counter:
    """Run the signal and worker-loss attacks (subprocesses, about 30 s); count verdicts."""
    counts: Counter = Counter()
    for i, attack in enumerate(SIGNAL_ATTACKS.values()):
        counts[attack(Path(root) / f"signal-{i}")] += 1
    return counts


BEGIN, END = "<!-- hostile table: begin -->", "<!-- hostile table: end -->"
