"""What a user waits for and what a run costs in memory: the ``cli`` and ``memory`` rows of ``adaptarm bench``.

- ``cli``: the wall time of ``adaptarm run`` (a new process, as a user types it) with and
  without the figure, with ``adaptarm serve`` running and without it (``cold``), against the
  API's :func:`~adaptarm.sim.loop.simulate` of the same scenario in this process (puma560,
  computed torque, 5 s at 1 kHz, native when built).
- ``animate``: frames per second of the 2D GIF of ``adaptarm animate`` (100 frames).
- ``memory``: the peak resident memory of a 60 s run that writes its time series and metrics,
  above the process's baseline after the imports, against the bytes of the arrays it writes.
- ``sweep``: a sweep's runs per second on one worker against the dynamics floor, and the
  speed-up of two workers (processes, and threads in one process), with the machine's load.

Both are measured in child processes, so that this process's imports and caches do not count.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

__all__ = [
    "SCENARIO_TOML",
    "SWEEP_TOML",
    "animate_cost",
    "cli_costs",
    "floor_bound_runs_per_s",
    "memory_cost",
    "sweep_cost",
]

SCENARIO_TOML = """\
name = "bench-cli"
[robot]
name = "puma560"
[payload]
mass_kg = 1.0
[reference]
type = "sines"
[controller]
type = "computed_torque"
[simulation]
duration_s = {duration_s}
sample_period_s = 0.001
plant_step_s = 0.001
backend = "{backend}"
"""


def _backend() -> str:
    from adaptarm.sim import native

    return "native" if native.available() else "python"


def _write_scenario(folder: Path, duration_s: float) -> Path:
    path = folder / "bench-cli.toml"
    path.write_text(SCENARIO_TOML.format(duration_s=duration_s, backend=_backend()))
    return path


def _cli_wall_s(scenario: Path, out: Path, *extra: str, env: dict[str, str] | None = None) -> float:
    cmd = [sys.executable, "-m", "adaptarm.cli", "run", str(scenario), "--out", str(out), *extra]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, env=env)
    return time.perf_counter() - t0


def _run_walls(sc_path: Path, folder: Path, repeat: int, env: dict[str, str]) -> tuple[float, float]:
    """Best-of-``repeat`` wall times of ``adaptarm run`` with and without the plot."""
    plot = min(_cli_wall_s(sc_path, folder / f"plot{i}", env=env) for i in range(repeat))
    no_plot = min(_cli_wall_s(sc_path, folder / f"bare{i}", "--no-plot", env=env) for i in range(repeat))
    return plot, no_plot


def cli_costs(repeat: int = 5) -> dict[str, Any]:
    """Wall times of ``adaptarm run`` with and without the plot, served and cold, and of the API.

    ``run_plot_s`` and ``run_no_plot_s`` are measured with ``adaptarm serve`` running (its own
    server, in a private folder), as a user who keeps one runs; ``cold`` holds the same two
    figures for a fresh process (``ADAPTARM_NO_SERVER=1``), and ``server_start_s`` what
    ``adaptarm serve --detach`` cost once. All best of ``repeat``.
    """
    from adaptarm.scenario import build, scenarios

    base = {k: v for k, v in os.environ.items() if k not in ("ADAPTARM_NO_SERVER", "ADAPTARM_SERVER_DIR")}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        sc_path = _write_scenario(folder, 5.0)
        setup = build.build(scenarios.load(sc_path))
        api = min(_timed(setup.run) for _ in range(repeat))
        cold_plot, cold_no_plot = _run_walls(
            sc_path, folder / "cold", repeat, {**base, "ADAPTARM_NO_SERVER": "1"}
        )
        served = {**base, "ADAPTARM_SERVER_DIR": str(folder / "server")}
        serve = [sys.executable, "-m", "adaptarm.cli", "serve"]
        t0 = time.perf_counter()
        subprocess.run(
            [*serve, "--detach", "--idle-timeout-s", "600"], check=True, capture_output=True, env=served
        )
        start = time.perf_counter() - t0
        try:
            plot, no_plot = _run_walls(sc_path, folder / "served", repeat, served)
        finally:
            subprocess.run([*serve, "--stop"], capture_output=True, env=served)
    return {
        "scenario": "puma560, computed torque, 5 s at 1 kHz",
        "backend": _backend(),
        "server": True,
        "repeat": int(repeat),
        "run_plot_s": plot,
        "run_no_plot_s": no_plot,
        "api_s": api,
        "run_no_plot_over_api": no_plot / api,
        "run_plot_over_api": plot / api,
        "cold": {
            "run_plot_s": cold_plot,
            "run_no_plot_s": cold_no_plot,
            "run_no_plot_over_api": cold_no_plot / api,
            "run_plot_over_api": cold_plot / api,
        },
        "server_start_s": start,
    }


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


# The child's RSS in KiB from /proc (Linux): VmRSS now, VmHWM the high-water mark, which writing
# "5" to clear_refs resets to the current RSS. ru_maxrss is not used: on Linux a child started by
# vfork + exec inherits its parent's high-water mark, so a large parent (the bench itself) hid the
# run's peak (a 0.0 MiB row). Without /proc it falls back to ru_maxrss.
_MEMORY_CHILD = """
import json, resource, sys
from pathlib import Path
from adaptarm.scenario import build, scenarios
from adaptarm.output.io import atomic_write_json

def status(key):
    try:
        for line in open("/proc/self/status"):
            if line.startswith(key + ":"):
                return int(line.split()[1])
    except OSError:
        pass
    return None

def reset_peak():
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False

sc = scenarios.load(sys.argv[1])
setup = build.build(sc)
proc = reset_peak() and status("VmRSS") is not None
base = status("VmRSS") if proc else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
res = setup.run()
out = Path(sys.argv[2]); out.mkdir()
res.to_csv(out / "timeseries.csv")
atomic_write_json(out / "metrics.json", res.metrics())
names, blocks = res.column_blocks()
arrays = sum(b.nbytes for b in blocks)
peak = status("VmHWM") if proc else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"base_kib": base, "peak_kib": peak, "arrays_bytes": arrays, "source": "proc" if proc else "rusage"}))
"""


def memory_cost(duration_s: float = 60.0) -> dict[str, Any]:
    """Peak RSS above the baseline of a ``duration_s`` run with its CSV and metrics, in MiB."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        sc_path = _write_scenario(folder, duration_s)
        out = subprocess.run(
            [sys.executable, "-c", _MEMORY_CHILD, str(sc_path), str(folder / "run")],
            check=True,
            capture_output=True,
            text=True,
        )
    m = json.loads(out.stdout.strip().splitlines()[-1])
    peak = (m["peak_kib"] - m["base_kib"]) / 1024
    arrays = m["arrays_bytes"] / 2**20
    return {
        "duration_s": duration_s,
        "backend": _backend(),
        "peak_rss_mib_60s": peak,
        "arrays_mib_60s": arrays,
        "peak_over_arrays": peak / arrays,
        "note": "peak RSS above the process's RSS after build; outputs: timeseries.csv and metrics.json",
        "rss_source": m.get("source", "rusage"),
    }


def animate_cost(frames: int = 100) -> dict[str, Any]:
    """Frames per second of ``adaptarm animate`` (the GIF) for a 5 s run.

    Timed as the CLI a user runs, in child processes: the difference between ``frames`` and 10
    frames removes the start-up (imports, reading the run) from the rate.
    """
    from adaptarm.output.io import atomic_write_json
    from adaptarm.scenario import build, scenarios
    from adaptarm.scenario.record import scenario_record

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        sc = scenarios.load(_write_scenario(folder, 5.0))
        res = build.build(sc).run()
        run = folder / "run"
        run.mkdir()
        res.to_csv(run / "timeseries.csv")
        atomic_write_json(run / "scenario.json", scenario_record(sc))
        walls = {}
        for n in (10, frames):
            cmd = [sys.executable, "-m", "adaptarm.cli", "animate", str(run), "--frames", str(n)]
            cmd += ["--out", str(folder / f"a{n}.gif")]
            walls[n] = _timed(lambda cmd=cmd: subprocess.run(cmd, check=True, capture_output=True))
    rate = (frames - 10) / max(walls[frames] - walls[10], 1e-9)
    return {"frames": frames, "wall_s": walls[frames], "frames_per_s": rate, "format": "gif"}


SWEEP_TOML = """\
name = "bench-sweep"
base = "bench-cli.toml"
metrics = ["max_abs_tracking_error_deg"]

[random]
samples = {runs}
seed = 26

[random.axes]
"payload.mass_kg" = {{ uniform = [0.0, 5.0] }}
"""


def floor_bound_runs_per_s(robot_name: str = "puma560", steps: int = 5000, number: int = 20_000) -> float:
    """Runs per second of one worker at the dynamics floor: ``1 / (steps * (4 aba + 1 rnea))``, C++-timed.

    ``nan`` without the native extension (the floor is timed in C++).
    """
    from adaptarm.model import robots
    from adaptarm.sim import native

    if not native.available():
        return float("nan")
    return 1.0 / (steps * native.floor_step_us(robots.get(robot_name), number) * 1e-6)


def _sweep_wall_s(folder: Path, runs: int, tag: str, workers: int, threads: int) -> float:
    from adaptarm.studies.sweep import run_sweep

    t0 = time.perf_counter()
    info = run_sweep(folder / "bench-sweep.toml", folder / tag, workers=workers, threads=threads)
    wall = time.perf_counter() - t0
    if info["new"] != runs:
        raise RuntimeError(f"the bench sweep wrote {info['new']} of {runs} rows")
    return wall


def sweep_cost(runs: int = 200, repeat: int = 3) -> dict[str, Any]:
    """The ``sweep`` row: ``runs`` computed-torque runs (puma560, 5 s at 1 kHz) over payload mass.

    The same sweep runs ``repeat`` times on one worker (in this process), twice on two worker
    processes (their start-up included), and once in two threads of one process. Best of the
    repeats, as the floor is: ``floor_bound_runs_per_s`` is one worker at the dynamics floor,
    timed in C++ in this run as the best of 7 batches before the sweeps and 7 after them (the
    higher floor of the two: the machine's fastest moment, so the fraction is not flattered by
    a slow one). Each sweep starts from an empty worker cache (:func:`run_sweep` resets it), so
    every repeat builds its robot, reference and models anew; only this process's imports are
    warm after the first, which ``first_sweep_runs_per_s`` (that first sweep, imports included)
    shows beside the best. The 1-minute load average before and after says whether two cores
    were free (the speed-up targets assume they were).
    """
    import warnings

    from adaptarm.studies.sweep.executor import free_cpus

    repeat = max(1, int(repeat))
    load0 = os.getloadavg()[0]
    floors = [floor_bound_runs_per_s()]
    with tempfile.TemporaryDirectory() as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the robot's published-inertia notes, once per run
        folder = Path(tmp)
        _write_scenario(folder, 5.0)
        (folder / "bench-sweep.toml").write_text(SWEEP_TOML.format(runs=int(runs)))
        ones = [_sweep_wall_s(folder, runs, f"w1-{i}", 1, 1) for i in range(repeat)]
        floors.append(floor_bound_runs_per_s())
        twos = [_sweep_wall_s(folder, runs, f"w2-{i}", 2, 1) for i in range(2)]
        threads = _sweep_wall_s(folder, runs, "t2", 1, 2)
    load1 = os.getloadavg()[0]
    cpus = free_cpus()
    free = cpus >= 2 and max(load0, load1) < 0.5
    one, two = min(ones), min(twos)
    floor = max(floors)
    per_worker = runs / one
    return {
        "scenario": "puma560, computed torque, 5 s at 1 kHz, payload mass uniform in 0-5 kg",
        "backend": _backend(),
        "runs": int(runs),
        "runs_per_s_per_worker": per_worker,
        "floor_bound_runs_per_s": floor,
        "fraction_of_floor": per_worker / floor,
        "first_sweep_runs_per_s": runs / ones[0],
        "first_sweep_fraction_of_floor": runs / ones[0] / floor,
        "two_worker_speedup": one / two,
        "two_thread_speedup": one / threads,
        "wall_s": {"one_worker": ones, "two_workers": twos, "two_threads": threads},
        "floor_bound_runs_per_s_before_after": floors,
        "method": f"best of {repeat} one-worker sweeps and of 2 two-worker sweeps against the best of the floor "
        "timed before and after them; the first one-worker sweep (imports included) in first_sweep_*",
        "cpus": cpus,
        "load_1min_before": load0,
        "load_1min_after": load1,
        "two_cores_free": free,
        "note": "two cores were free"
        if free
        else f"two cores were not free (1-minute load {load0:.2f} before, {load1:.2f} after, on {cpus} CPUs): "
        "the speed-ups are lower bounds",
    }
