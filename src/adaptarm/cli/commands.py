"""The ``adaptarm`` commands: the parser, one ``cmd_*`` per command, and :func:`main`.

Every user error is one line on stderr, ``adaptarm: error: <file>: <key>: <problem>``, with
exit code 2 and no traceback. A diverged simulation exits with code 1 after writing its
partial results. The console script enters through :mod:`adaptarm.cli`, which hands the
command to a running ``adaptarm serve`` before anything here is imported.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from adaptarm.base.errors import AdaptarmError, ConfigError, Terminated
from adaptarm.cli import __all__ as _PUBLIC

__all__ = list(_PUBLIC)  # the names adaptarm.cli lists and forwards here


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2
        self.exit(2, f"adaptarm: error: {message}\n")


def _progress_enabled() -> bool:
    return sys.stderr.isatty()


def cmd_robots(args) -> int:
    import numpy as np

    from adaptarm.model import robots

    if args.path:
        print(robots.file_of(args.path))
        return 0
    fmt = lambda v: ", ".join(f"{x:g}" for x in np.round(np.degrees(v), 2))  # noqa: E731
    for name in robots.names():
        r = robots.get(name)
        poses = ", ".join(f"{k} = ({fmt(v)}) deg" for k, v in r.poses.items())
        lo, hi = r.position_limits_rad[:, 0], r.position_limits_rad[:, 1]
        limits = ", ".join(
            f"[{a:g}, {b:g}]"
            for a, b in zip(np.round(np.degrees(lo), 1), np.round(np.degrees(hi), 1), strict=True)
        )
        print(f"{name:10s} n = {r.n}  rated payload {r.rated_payload_kg:g} kg  {r.description}")
        print(f"{'':10s} source: {r.source or 'docs/robots.md'}")
        print(f"{'':10s} poses: {poses}")
        print(f"{'':10s} limits [deg]: {limits}")
        print(f"{'':10s} torque limits [N m]: ({', '.join(f'{t:g}' for t in r.torque_limits_Nm)})")
    return 0


def cmd_run(args) -> int:
    from adaptarm.output.outputs import StagedDir, check_output_file
    from adaptarm.scenario import build, scenarios
    from adaptarm.scenario.record import load_record, scenario_record
    from adaptarm.sim.verdict import exit_code

    if (args.file is None) == (args.from_dir is None):
        raise ConfigError("run", "give a scenario file or --from RUN_DIR (exactly one)")
    overrides = dict(scenarios.parse_override(s) for s in args.set or [])
    if args.from_dir is not None:
        sc = load_record(args.from_dir)
        sc = sc.with_overrides(overrides) if overrides else sc
    else:
        sc = scenarios.load(args.file, overrides)
    out = Path(args.out) if args.out else Path("runs") / sc.name
    _check_io(args, sc, out)  # no output is an input, before anything is built or written
    setup = build.build(sc)
    record = scenario_record(sc, setup.plant.name, setup.model_robot)
    staged = StagedDir(out)  # refuses an unusable --out before the simulation runs
    if args.log:
        check_output_file(args.log, "--log")
    res, canvas = _simulate(setup, plot=args.plot)
    m = res.metrics()
    with staged:
        title = f"{sc.name}: {res.controller_name} on {res.robot.name}"
        wrote = _write_run(args, staged.path, res, canvas, m, record, title)
    if args.log:
        _write_run_log(args.log, res, sc)
    err = m["max_abs_tracking_error_deg"] or []
    print(
        f"{sc.name}: {m['status']}{_flags_note(m)} | robot {m['robot']} | controller {m['controller']} | "
        f"{m['samples']} samples at T = {m['sample_period_s'] * 1e3:g} ms"
    )
    if err:
        print(f"  max |error| per joint [deg]: {', '.join(f'{x:.4f}' for x in err)}")
        print(f"  peak |torque| per joint [N m]: {', '.join(f'{x:.1f}' for x in m['peak_abs_torque_Nm'])}")
    if m["theta_hat_final"] is not None:
        names = ", ".join(m["parameter_names"])
        print(
            f"  theta ({names}): true {m['theta_true']}, final estimate {[round(x, 5) for x in m['theta_hat_final']]}, "
            f"within 2 % from {_s(m['estimate_within_2pct_after_s'])}"
        )
    if m.get("torque_limit_exceeded"):
        verb = "clipped" if m["torque_limits"] == "clip" else "over the limit, applied unclipped"
        counts = ", ".join(str(c) for c in m["saturated_samples"])
        limits = ", ".join(f"{x:g}" for x in m["torque_limits_Nm"])
        print(
            f"adaptarm: warning: torque {verb} in {counts} samples per joint (limits {limits} N m)",
            file=sys.stderr,
        )
    print(f"  wrote {out}/{', '.join(wrote)} (wall {m['wall_time_s']:.2f} s)")
    code = exit_code(res.status)
    if code:
        print(f"adaptarm: {res.message}", file=sys.stderr)
    for flag in res.flags:  # the torque warning is printed above
        if not code and flag != "torque_limited":
            print(f"adaptarm: warning: {res.reasons[flag]}", file=sys.stderr)
    return code


def _simulate(setup, *, plot: bool):
    """The run's result and, for the figure, its empty canvas, built while the loop runs.

    The native loop frees the GIL, so the canvas (11 ms of matplotlib) costs no wall time.
    """
    if not plot:
        return setup.run(), None
    from concurrent.futures import ThreadPoolExecutor

    from adaptarm.output.plotting import estimate_groups, result_canvas

    pmap = getattr(setup.controller, "parameter_map", None)
    panels = 3 + (len(estimate_groups(pmap.names)) if pmap is not None else 0)
    with ThreadPoolExecutor(1) as pool:
        pending = pool.submit(result_canvas, panels)
        res = setup.run()
        return res, pending.result()


def _write_run(args, folder: Path, res, canvas, metrics: dict, record: dict, title: str) -> list[str]:
    """Write a run's files into ``folder``; the names to report.

    With the figure, the time series is written in a thread while the figure is drawn (the
    native CSV formatter frees the GIL).
    """
    from adaptarm.output.io import atomic_write_json

    series_path = folder / f"timeseries.{args.series_format}"
    if args.plot:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(1) as pool:
            pending = pool.submit(res.write_timeseries, series_path, args.series_format)
            res.plot(folder / "response.png", title=title, canvas=canvas)
            series = pending.result()
    else:
        series = res.write_timeseries(series_path, args.series_format)
    atomic_write_json(folder / "metrics.json", metrics)
    atomic_write_json(folder / "scenario.json", record)
    return [series.name, "metrics.json", *(["response.png"] if args.plot else [])]


def _flags_note(m: dict) -> str:
    """`` (flags a, b)`` when the run has flags besides its status."""
    others = [f for f in m.get("flags", []) if f != m["status"]]
    return f" (also {', '.join(others)})" if others else ""


def cmd_reproduce(args) -> int:
    from adaptarm.output.outputs import check_output_dir
    from adaptarm.studies.report import EXPERIMENTS, reproduce

    check_output_dir(args.out)
    names = args.only or None
    bar, total, done = _Progress("reproduce", "paper"), len(names or EXPERIMENTS), [0]

    def progress(name):
        done[0] += 1
        bar(done[0], total)

    try:
        path = reproduce(Path(args.out), names, progress)
    finally:
        bar.close()
    print(f"wrote {path} and {path.with_suffix('.html')}")
    return 0


def _write_or_print(text: str, out: str | None) -> int:
    from adaptarm.output.io import atomic_write_text
    from adaptarm.output.outputs import check_output_file

    if out:
        check_output_file(out)
        atomic_write_text(Path(out), text)
    else:
        sys.stdout.write(text)
    return 0


def cmd_scenario_doc(args) -> int:
    from adaptarm.scenario.scenarios import reference_markdown

    return _write_or_print(reference_markdown(), args.out)


def make_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="adaptarm", description="Payload-adaptive control of robot manipulators.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    s = sub.add_parser("robots", help="list the built-in robots and their named poses")
    s.add_argument(
        "--path",
        metavar="NAME",
        help="print the path of a robot file: a built-in's URDF (ur5, panda, iiwa14) or an "
        "example-robot-data file such as xarm7",
    )
    s.set_defaults(func=cmd_robots)
    s = sub.add_parser("run", help="simulate one scenario file")
    s.add_argument("file", nargs="?", help="scenario TOML file")
    s.add_argument(
        "--from", dest="from_dir", metavar="RUN_DIR", help="run again the scenario.json of an earlier run"
    )
    s.add_argument("--out", help="output folder (default runs/<scenario name>), replaced as a whole")
    s.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a scenario key, e.g. payload.mass_kg=2.5",
    )
    s.add_argument(
        "--log", metavar="FILE.csv", help="also write the measurement as a joint log (docs/logs.md)"
    )
    s.add_argument(
        "--plot",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="draw response.png (default on; --no-plot skips matplotlib entirely)",
    )
    s.add_argument(
        "--format",
        dest="series_format",
        choices=["csv", "npz", "parquet"],
        default="csv",
        help="time-series file: timeseries.csv (default), .npz, or .parquet (needs pyarrow)",
    )
    s.set_defaults(func=cmd_run)
    s = sub.add_parser("reproduce", help="run the paper reproductions and write report.md / report.html")
    s.add_argument("--out", default="results", help="output folder (default results)")
    s.add_argument(
        "--only", action="append", choices=["egeland1987", "kim_shin1983"], help="run only this experiment"
    )
    s.set_defaults(func=cmd_reproduce)
    s = sub.add_parser(
        "scenario-doc", help="print (or write) the scenario reference generated from the schema"
    )
    s.add_argument("--out", help="file to write (default stdout)")
    s.set_defaults(func=cmd_scenario_doc)
    for extra in _EXTRA_COMMANDS:
        extra(sub)
    return p


def cmd_compare(args) -> int:
    from adaptarm.output.outputs import check_output_dir
    from adaptarm.studies.compare import run_compare, verdicts

    out = check_output_dir(args.out)
    try:
        board = run_compare(out, quick=args.quick, spec=args.spec, **_engine_options(args))
    except KeyboardInterrupt as exc:
        return _interrupted(out, exc)
    print(
        f"{board.total} runs: {board.new} new, {board.skipped} already done; results in {out}/results.sqlite; "
        f"wrote {out}/leaderboard.csv, leaderboard.md, leaderboard.png"
    )
    for line in verdicts(board):
        print(line)
    failed = board.failed
    return _failures(len(failed), board.total, failed[0]["note"] if failed else None)


def _engine_options(args) -> dict:
    """The sweep engine's options shared by ``adaptarm sweep`` and ``adaptarm compare``."""
    return {
        "subset": args.subset,
        "workers": args.workers,
        "scheduler": args.scheduler,
        "retry_failed": not args.no_retry_failed,
        "progress": _progress_enabled(),
    }


def _interrupted(out: Path, exc: KeyboardInterrupt) -> int:
    print(
        f"adaptarm: interrupted; completed runs are kept in {out}/results.sqlite (run again to resume)",
        file=sys.stderr,
    )
    return 143 if isinstance(exc, Terminated) else 130


def _failures(failed: int, total: int, first: str | None) -> int:
    """Exit code 1 and one line naming the first failure when runs failed, else 0."""
    if not failed:
        return 0
    print(f"adaptarm: error: {failed} of {total} runs failed; first: {first}", file=sys.stderr)
    return 1


def _add_compare(sub) -> None:
    s = sub.add_parser(
        "compare", help="run the comparison matrix (a sweep spec, resumable) and write a leaderboard"
    )
    s.add_argument("--quick", action="store_true", help="the spec's [subsets.quick]: 24 runs")
    s.add_argument("--spec", help="compare spec (default the shipped sweeps/compare.toml)")
    s.add_argument("--subset", help="run only the cases of the spec's [subsets.NAME]")
    s.add_argument("--out", default="results/compare", help="output folder (default results/compare)")
    s.add_argument("--workers", type=_positive_int, default=None, help="worker processes (default 2)")
    s.add_argument("--scheduler", help="address of an existing Dask scheduler, e.g. tcp://10.0.0.5:8786")
    s.add_argument(
        "--no-retry-failed", action="store_true", help="do not run again the runs recorded as failed"
    )
    s.set_defaults(func=cmd_compare)


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {v}")
    return v


def cmd_sweep(args) -> int:
    from adaptarm.studies.sweep import run_sweep

    out = Path(args.out) if args.out else Path("runs") / Path(args.file).stem
    try:
        info = run_sweep(args.file, out, **_engine_options(args))
    except KeyboardInterrupt as exc:
        return _interrupted(out, exc)
    summary = info["summary"]
    print(
        f"{info['total']} runs: {info['new']} new, {info['skipped']} already done; results in {out}/results.sqlite"
    )
    _print_sweep_summary(summary)
    return _failures(summary["status"].get("failed", 0), info["total"], summary["first_failure"])


MAX_PRINTED_CELLS = 40


def _print_sweep_summary(summary: dict) -> None:
    """Status and flag counts, then each grid cell's metrics (p5 / median / p95 over its Monte Carlo runs)."""
    print("status: " + ", ".join(f"{k} {v}" for k, v in sorted(summary["status"].items())))
    print("flags: " + (", ".join(f"{k} {v}" for k, v in sorted(summary["flags"].items())) or "none"))
    if summary["other_rows"]:
        print(f"  ({summary['other_rows']} rows of earlier versions of this spec are kept but not counted)")
    cells = summary["cells"]
    for c in cells[:MAX_PRINTED_CELLS]:
        where = ", ".join(f"{k}={_plain_value(v)}" for k, v in c["cell"].items() if v is not None)
        parts = []
        for k, st in c["metrics"].items():
            if "value" in st:
                parts.append(f"{k} {st['value']:.4g}")
            else:
                parts.append(
                    f"{k} p5 {st['p5']:.4g}, median {st['p50']:.4g}, p95 {st['p95']:.4g} (n = {st['n']})"
                )
        print(
            f"  {where} ({c['runs']} run{'s' if c['runs'] != 1 else ''}): "
            + ("; ".join(parts) or "no values")
        )
    if len(cells) > MAX_PRINTED_CELLS:
        print(f"  ... {len(cells) - MAX_PRINTED_CELLS} more cells (adaptarm sweep-report writes them all)")


def _plain_value(v) -> str:
    """A parameter as written in a sweep file, without JSON quotes on strings."""
    import json

    return v if isinstance(v, str) else json.dumps(v)


def cmd_sweep_report(args) -> int:
    from adaptarm.studies.sweep import sweep_report

    paths = sweep_report(args.dir, metric=args.metric, x_key=args.x, sweep_file=args.sweep)
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def cmd_bench(args) -> int:
    from adaptarm.output.outputs import check_output_file
    from adaptarm.studies.bench import run_bench, summary, write_json

    for out in (args.json, args.markdown):
        if out:
            check_output_file(out, "--json" if out == args.json else "--markdown")
    if args.montecarlo:
        from adaptarm.studies.montecarlo import montecarlo

        mc = montecarlo(runs=args.runs)
        print(
            f"montecarlo: {mc['runs']} runs on {mc['workers']} workers in {mc['wall_s']:.1f} s "
            f"({mc['runs_per_s']:.1f} runs/s; floor bound {mc['floor_bound_runs_per_s']:.1f}); "
            f"goal 300 s {'met' if mc['goal_met'] else 'not met'}"
        )
        if args.json:
            write_json(Path(args.json), {"montecarlo": mc})
            print(f"wrote {args.json}")
        return 0
    result = run_bench(quick=args.quick)
    print(summary(result))
    if args.markdown:
        from adaptarm.output.io import atomic_write_text
        from adaptarm.studies.bench import full_markdown

        atomic_write_text(Path(args.markdown), full_markdown(result) + "\n")
        print(f"wrote {args.markdown}")
    if args.json:
        write_json(Path(args.json), result)
        print(f"wrote {args.json}")
    return 0


def _add_sweep(sub) -> None:
    s = sub.add_parser("sweep", help="run (or resume) a sweep locally or on a Dask cluster")
    s.add_argument("file", help="sweep TOML file")
    s.add_argument("--workers", type=_positive_int, default=None, help="local worker processes (default 2)")
    s.add_argument("--scheduler", help="address of an existing Dask scheduler, e.g. tcp://10.0.0.5:8786")
    s.add_argument("--out", help="output folder (default runs/<sweep file stem>)")
    s.add_argument("--subset", help="run only the cases of the sweep file's [subsets.NAME]")
    s.add_argument(
        "--no-retry-failed", action="store_true", help="do not run again the runs recorded as failed"
    )
    s.set_defaults(func=cmd_sweep)
    s = sub.add_parser("sweep-report", help="CSV export and plots of a sweep's results")
    s.add_argument("dir", help="the sweep's output folder")
    s.add_argument(
        "--metric",
        default="max_abs_tracking_error_deg_max",
        help="column of results.csv on the y axis (a vector metric: NAME_max or NAME_1, NAME_2, ...)",
    )
    s.add_argument("--x", default="payload.mass_kg", help="swept key on the x axis")
    s.add_argument("--sweep", help="report only the rows of this sweep file's current runs")
    s.set_defaults(func=cmd_sweep_report)
    s = sub.add_parser("bench", help="per-step cost of every controller and of the simulator")
    s.add_argument("--quick", action="store_true", help="shorter runs (under a minute)")
    s.add_argument("--json", help="write all figures as JSON to this file")
    s.add_argument(
        "--montecarlo",
        action="store_true",
        help="only the payload Monte Carlo (10,000 Egeland runs on puma560, 2 workers; minutes)",
    )
    s.add_argument("--runs", type=_positive_int, default=10_000, help="Monte Carlo runs (default 10000)")
    s.add_argument("--markdown", help="write the tables of docs/performance.md to this file")
    s.set_defaults(func=cmd_bench)


class _Progress:
    """A tqdm bar on stderr for work that can take over 2 s; silent when stderr is not a terminal.

    Called as ``progress(done, total)``; ``close()`` ends the bar.
    """

    def __init__(self, desc: str, unit: str = "step") -> None:
        self.desc, self.unit, self.bar = desc, unit, None
        self.enabled = _progress_enabled()

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled:
            return
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=self.desc, unit=self.unit, file=sys.stderr, leave=False)
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def cmd_animate(args) -> int:
    progress = _Progress("animate", "frame")
    try:
        if args.three_d:
            from adaptarm.tools.view3d import write_3d

            out = args.out or str(Path(args.run_dir) / "animation.html")
            path, drawn = write_3d(args.run_dir, out, max_frames=args.frames or 250, progress=progress)
            print(f"wrote {path} (3D, the arm drawn with {drawn}; open it in a browser)")
            return 0
        from adaptarm.tools.animate import animate

        path = animate(args.run_dir, args.out, max_frames=args.frames or 100, progress=progress)
    finally:
        progress.close()
    print(f"wrote {path}")
    return 0


def _add_animate(sub) -> None:
    s = sub.add_parser("animate", help="animation of a run written by `adaptarm run` (2D GIF, or 3D HTML)")
    s.add_argument("run_dir", help="folder written by `adaptarm run`")
    s.add_argument(
        "--out",
        help="output .gif (default RUN_DIR/animation.gif) or .mp4 (needs ffmpeg); with --3d an .html page",
    )
    s.add_argument(
        "--3d", dest="three_d", action="store_true", help="a self-contained 3D HTML page (MeshCat)"
    )
    s.add_argument(
        "--frames", type=_positive_int, default=None, help="number of frames (default 100; 250 with --3d)"
    )
    s.set_defaults(func=cmd_animate)


def cmd_inspect(args) -> int:
    from adaptarm.model.robots.robot import MAX_COORDINATES
    from adaptarm.output.io import atomic_write_text
    from adaptarm.tools.inspection import inspect, starter_scenario, starter_sweep

    if args.sweep_out and not args.scenario_out:
        raise ConfigError("--sweep-out", "needs --scenario-out (the sweep's base scenario)")
    ins = inspect(
        args.robot,
        tool_frame=args.tool_frame,
        xacro_args=_name_values(args.xacro_arg, "--xacro-arg"),
        package_dirs=_name_values(args.package_dir, "--package-dir"),
    )
    text = sweep = None
    try:
        if args.scenario_out and not ins.refused:  # refuses before anything is written
            out = Path(args.scenario_out)
            text = starter_scenario(ins, out)
            sweep = starter_sweep(ins, out, Path(args.sweep_out)) if args.sweep_out else None
    finally:
        sys.stdout.write(ins.text())  # with the starter's notes (friction, locked grippers)
    if ins.refused:
        raise ConfigError("robot", f"cannot be simulated: {ins.refused}")
    if text is not None:
        atomic_write_text(out, text)
        print(f"wrote {out} (run it with: adaptarm run {out})")
        if ins.n > MAX_COORDINATES:
            print(
                f"adaptarm: warning: {ins.n} joint coordinates: `adaptarm run` refuses more than {MAX_COORDINATES}",
                file=sys.stderr,
            )
        if sweep is not None:
            atomic_write_text(Path(args.sweep_out), sweep)
            print(f"wrote {args.sweep_out} (run it with: adaptarm sweep {args.sweep_out})")
    return 0


def _name_values(items: list[str] | None, flag: str) -> dict[str, str]:
    out = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise ConfigError(flag, f"expected NAME=VALUE, got {item!r}")
        out[name] = value
    return out


def _add_inspect(sub) -> None:
    s = sub.add_parser(
        "inspect",
        help="joints, frames, mass, home pose, gravity load and warnings of a robot or robot file",
    )
    s.add_argument(
        "robot", help="a built-in name, a robot file (.urdf, .xacro, .xml/.mjcf, .sdf) or a TOML with [robot]"
    )
    s.add_argument("--tool-frame", metavar="NAME", help="the frame where payloads attach (when ambiguous)")
    s.add_argument(
        "--xacro-arg", action="append", metavar="NAME=VALUE", help="a <xacro:arg> value (repeatable)"
    )
    s.add_argument(
        "--package-dir",
        action="append",
        metavar="NAME=PATH",
        help="a ROS package's folder, for xacro $(find)",
    )
    s.add_argument("--scenario-out", metavar="FILE.toml", help="also write a starter scenario for this robot")
    s.add_argument(
        "--sweep-out", metavar="FILE.toml", help="also write a payload sweep (0 to the rated payload) over it"
    )
    s.set_defaults(func=cmd_inspect)


def _write_run_log(path: str, res, sc) -> None:
    """``run --log``: the simulated measurement in the log format (noise seeded from simulation.seed)."""
    import numpy as np

    from adaptarm.identification.logs import log_from_result, write_log

    m = sc.measurement
    rng = np.random.default_rng([sc.simulation.seed, 15])  # a stream apart from the controller's noise
    cols = log_from_result(
        res, m, rng, torque_noise_std_Nm=m.torque_noise_std_Nm, torque_resolution_Nm=m.torque_resolution_Nm
    )
    write_log(path, cols["t"], cols["q"], cols["tau"], cols["qd"])
    print(f"  wrote the joint log {path} ({len(cols['t'])} rows)")


def _window(text: str) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected A:B in seconds, got {text!r}") from None
    return a, b


def cmd_estimate(args) -> int:
    import math

    from adaptarm.identification.estimate import EstimateOptions, estimate, load_robot, write_outputs
    from adaptarm.identification.preprocess import PreprocessOptions
    from adaptarm.output.outputs import StagedDir

    StagedDir(args.out)  # refuses an unusable --out before the work
    robot = load_robot(args.robot, args.tool_frame)
    methods = ("wls", "rls", "rpem") if args.method == "all" else (args.method,)
    pre = PreprocessOptions(
        sample_period_s=args.sample_period_s,
        clock=args.clock,
        max_gap_s=args.max_gap_s,
        window_s=args.window_s,
        cutoff_hz=args.cutoff_hz,
        savgol_window=args.savgol_window,
        differentiator="savgol" if args.savgol_window else args.differentiator,
    )
    if args.com_m is not None and args.params != "mass":
        raise ConfigError(
            "--com-m", f"is the known load position of --params mass; --params {args.params} estimates it"
        )
    if args.com_m is not None and not all(math.isfinite(x) and abs(x) <= 10.0 for x in args.com_m):
        raise ConfigError("--com-m", f"must be three finite numbers within +-10 m, got {args.com_m}")
    com = tuple(args.com_m) if args.com_m else (0.0, 0.0, 0.0)
    opts = EstimateOptions(
        args.params,
        methods,
        args.offsets,
        com,
        args.forgetting,
        pre,
        args.friction,
        args.covariance,
        args.topic,
        _column_map(args.columns),
    )
    base = None
    if args.baseline:
        from adaptarm.identification.baseline import Baseline

        base = Baseline(args.baseline, args.baseline_tolerance_rad)
    progress = _Progress("estimate", "stage")
    try:
        est = estimate(args.log, robot, opts, base, progress)
    finally:
        progress.close()
    jpath, ppath = write_outputs(est, args.out)
    for w in est.record["warnings"]:
        print(f"adaptarm: warning: {w}", file=sys.stderr)
    print(est.summary())
    for name, m in est.record["methods"].items():
        if name != est.record["method"]:
            diff = ", ".join(f"{d:+.2f}" for d in m["difference_from_wls_in_std"])
            print(f"  {name}: theta {[round(x, 5) for x in m['theta_hat']]} ({diff} std from wls)")
    print(f"  wrote {jpath} and {ppath}")
    return 1 if args.strict and est.record["verdict"] != "ok" else 0


def _add_estimate(sub) -> None:
    s = sub.add_parser("estimate", help="estimate the payload from a joint log (docs/logs.md)")
    s.add_argument(
        "log", help="the log: CSV (time_s, q*_rad, [qd*_rad_s], tau*_Nm), JointState CSV or ROS bag"
    )
    s.add_argument("--topic", help="ROS bag: the sensor_msgs/JointState topic (default: the only one)")
    s.add_argument(
        "--robot", required=True, help="built-in robot name, URDF file or robot TOML ([robot] table)"
    )
    s.add_argument("--out", required=True, help="output folder for estimate.json and estimate.png")
    s.add_argument("--params", default="mass", choices=["mass", "mass_com", "full"], help="p = 1, 4 or 10")
    s.add_argument("--method", default="wls", choices=["wls", "rls", "rpem", "all"])
    s.add_argument("--offsets", action="store_true", help="estimate one constant torque offset per joint")
    s.add_argument(
        "--friction", action="store_true", help="also estimate per-joint corrections to the model's friction"
    )
    s.add_argument("--tool-frame", help="model frame the payload is fixed to")
    s.add_argument("--window-s", type=_window, metavar="A:B", help="use only this time window of the log")
    s.add_argument(
        "--com-m", type=float, nargs=3, metavar=("X", "Y", "Z"), help="--params mass: load position"
    )
    s.add_argument(
        "--cutoff-hz", type=float, help="differentiator and filter cut-off (default: from the data)"
    )
    s.add_argument(
        "--differentiator",
        default="butter",
        choices=["butter", "savgol"],
        help="zero-phase Butterworth + central differences (default) or Savitzky-Golay",
    )
    s.add_argument("--savgol-window", type=int, help="Savitzky-Golay window in samples (odd; implies savgol)")
    s.add_argument("--sample-period-s", type=float, help="nominal sample period (default: from the stamps)")
    s.add_argument(
        "--clock", default="auto", choices=["auto", "index", "stamps"], help="uniform clock rebuild"
    )
    s.add_argument("--max-gap-s", type=float, help="largest gap resampled over (default max(25 T, 25 ms))")
    s.add_argument("--forgetting", type=float, help="RLS forgetting factor per kept sample")
    s.add_argument("--strict", action="store_true", help="exit 1 when the verdict is not ok")
    _add_baseline_args(s, required=False)
    s.add_argument(
        "--covariance",
        default="hac",
        choices=["hac", "stationary"],
        help="error bars: prewhitened HAC of the scores (default) or stationary per-joint noise, corrected for the fit",
    )
    s.set_defaults(func=cmd_estimate)


def _column_map(path: str | None) -> dict | None:
    from adaptarm.identification.logs import read_column_map

    return read_column_map(path) if path else None


def _add_baseline_args(s, *, required: bool) -> None:
    s.add_argument(
        "--baseline",
        required=required,
        metavar="UNLOADED.csv",
        help="unloaded run of the same trajectory: its torque is subtracted (arm-model errors cancel)",
    )
    s.add_argument(
        "--baseline-tolerance-rad",
        type=float,
        default=0.05,
        help="largest rms position difference of the two runs after alignment (default 0.05 rad)",
    )
    s.add_argument(
        "--columns",
        metavar="MAP.toml",
        help='[columns] table: adaptarm name = "the log\'s column" (docs/logs.md)',
    )


def cmd_calibrate(args) -> int:
    from adaptarm.identification.baseline import Baseline
    from adaptarm.identification.calibrate import calibrate, write_calibration
    from adaptarm.identification.estimate import load_robot
    from adaptarm.output.outputs import StagedDir

    StagedDir(args.out)  # refuses an unusable --out before the work
    robot = load_robot(args.robot, args.tool_frame)
    base = Baseline(args.baseline, args.baseline_tolerance_rad)
    cal = calibrate(
        args.log, base, robot, args.known_mass_kg, args.known_com_m, columns=_column_map(args.columns)
    )
    toml, jpath = write_calibration(cal, args.robot, args.tool_frame, args.out)
    print(cal.summary())
    print(f"  wrote {toml} and {jpath}")
    return 0


def _add_calibrate(sub) -> None:
    s = sub.add_parser(
        "calibrate", help="per-joint torque-scale factors from a loaded and an unloaded run with a known mass"
    )
    s.add_argument("log", help="the loaded run's log CSV")
    s.add_argument("--robot", required=True, help="built-in robot name, URDF file or robot TOML")
    s.add_argument("--known-mass-kg", type=float, required=True, help="the mass of the load carried")
    s.add_argument(
        "--known-com-m",
        type=float,
        nargs=3,
        metavar=("X", "Y", "Z"),
        help="its centre of mass (default: estimated)",
    )
    s.add_argument("--tool-frame", help="model frame the payload is fixed to")
    s.add_argument("--out", required=True, help="output folder for robot.toml and calibration.json")
    _add_baseline_args(s, required=True)
    s.set_defaults(func=cmd_calibrate)


def cmd_excite(args) -> int:
    import numpy as np

    from adaptarm.identification.estimate import load_robot
    from adaptarm.identification.excitation import trajectory_rows, write_trajectory
    from adaptarm.output.outputs import check_output_file

    check_output_file(args.out)
    trajectory_rows(args.duration_s, args.sample_period_s)  # bounded before the optimisation
    robot = load_robot(args.robot, args.tool_frame)
    if args.start_deg:
        q0 = np.radians(args.start_deg)
    elif args.pose:
        if args.pose not in robot.poses:
            raise ConfigError(
                "--pose", f"{robot.name} has no pose {args.pose!r}; it has {', '.join(robot.poses)}"
            )
        q0 = np.array(robot.poses[args.pose])
    else:
        q0 = None
    progress = _Progress("excite", "iteration")
    try:
        res = _design(args, robot, q0, progress)
    finally:
        progress.close()
    write_trajectory(args.out, res.trajectory, args.sample_period_s)
    print(
        f"wrote {args.out}: {args.duration_s:g} s Fourier excitation ({args.harmonics} harmonics) for "
        f"--params {args.params}; regressor condition number {res.condition_number:.3g} "
        f"(random start {res.condition_number_initial:.3g}, {res.iterations} iterations)"
    )
    return 0


def _design(args, robot, q0, progress):
    import numpy as np

    from adaptarm.identification.excitation import design

    return design(
        robot,
        duration_s=args.duration_s,
        params=args.params,
        offsets=not args.no_offsets,
        q0=q0,
        harmonics=args.harmonics,
        max_amplitude_rad=np.radians(args.max_amplitude_deg),
        max_velocity_rad_s=args.max_velocity_rad_s,
        max_acceleration_rad_s2=args.max_acceleration_rad_s2,
        iterations=args.iterations,
        rng=np.random.default_rng(args.seed),
        progress=progress,
    )


def _add_excite(sub) -> None:
    s = sub.add_parser("excite", help="design an exciting trajectory for payload estimation (CSV)")
    s.add_argument("robot", help="built-in robot name, URDF file or robot TOML ([robot] table)")
    s.add_argument("--duration-s", type=float, default=20.0)
    s.add_argument("--out", required=True, help="trajectory CSV to write")
    s.add_argument("--params", default="mass_com", choices=["mass", "mass_com", "full"])
    s.add_argument("--no-offsets", action="store_true", help="do not plan for estimating torque offsets")
    s.add_argument("--tool-frame", help="model frame the payload is fixed to")
    s.add_argument("--pose", help="named robot pose to start and end at (default: zero)")
    s.add_argument("--start-deg", type=float, nargs="+", help="start and end configuration [deg]")
    s.add_argument("--harmonics", type=_positive_int, default=5)
    s.add_argument("--max-amplitude-deg", type=float, default=90.0, help="largest excursion from the pose")
    s.add_argument("--max-velocity-rad-s", type=float, help="cap below the model's velocity limits")
    s.add_argument("--max-acceleration-rad-s2", type=float, default=5.0)
    s.add_argument("--iterations", type=_positive_int, default=30, help="optimiser iterations")
    s.add_argument("--sample-period-s", type=float, default=1e-3)
    s.add_argument("--seed", type=int, default=0, help="seed of the random start")
    s.set_defaults(func=cmd_excite)


def cmd_serve(args) -> int:
    from adaptarm.tools import client, server

    if args.stop or args.status:
        info = client.ping()
        if info is None:
            print(f"adaptarm: no server runs on {client.socket_path()}")
            return 1 if args.status else 0
        if args.stop:
            pid = client.stop()
            print(f"adaptarm: stopped the server (pid {pid})" if pid else "adaptarm: the server had ended")
        else:
            since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(info["started"]))
            print(f"adaptarm: a server runs on {info['socket']} (pid {info['server_pid']}, since {since})")
        return 0
    if args.detach:
        info = client.start_detached(idle_timeout_s=args.idle_timeout_s)
        print(
            f"adaptarm: serving on {info['socket']} (pid {info['server_pid']}); adaptarm serve --stop ends it"
        )
        return 0
    started = server.fingerprint()  # before the imports: a file edited meanwhile makes it stale
    server.prepare_environment()
    _prewarm()
    server.serve(
        lambda argv: main(argv, _server=True),
        started_fingerprint=started,
        warm=lambda: _warm_up_run(plot=False),
        idle_timeout_s=args.idle_timeout_s,
        announce=lambda line: print(line, flush=True),
    )
    return 0


_PARSER: list[argparse.ArgumentParser] = []  # the server's parser, built once before it forks


def _prewarm() -> None:
    """Warm the server: the imports and one short run with its figure (:func:`_warm_up_run`).

    Finally the objects built so far are frozen out of the garbage collector's reach
    (:func:`gc.freeze`), so that a forked command does not copy the server's memory page by
    page as it collects.
    """
    import gc
    from concurrent import futures  # noqa: F401 - run draws its figure beside writing the series

    import scipy.linalg  # noqa: F401 - estimating commands

    _PARSER.append(make_parser())
    _warm_up_run(plot=True)
    gc.collect()
    gc.freeze()


def _warm_up_run(*, plot: bool) -> None:
    """One 0.02 s run of puma560 into a temporary folder, printing nothing.

    In the server it imports what a ``run`` needs and fills matplotlib's font cache; in each
    pre-forked worker (without the figure) it makes the pages a command writes first the
    worker's own, ahead of the command. Only state of that kind is kept: the warnings it shows
    are forgotten again, so that a command's own warnings are all said.
    """
    import contextlib
    import io
    import tempfile
    import warnings

    scenario = (
        'name = "warm-up"\n[robot]\nname = "puma560"\n[controller]\ntype = "computed_torque"\n'
        "[simulation]\nduration_s = 0.02\n"
    )
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "s.toml").write_text(scenario)
        sink = io.StringIO()
        args = [
            "run",
            str(Path(tmp) / "s.toml"),
            "--out",
            str(Path(tmp) / "r"),
            *([] if plot else ["--no-plot"]),
        ]
        with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
            main(args, _server=True)
    warnings.onceregistry.clear()


def _add_serve(sub) -> None:
    s = sub.add_parser(
        "serve",
        help="keep a warm adaptarm process so that later commands skip the start-up (docs/performance.md)",
        description="Run a resident server: while it runs, every adaptarm command of this Python "
        "is forked from it, with its own streams, folder and environment, and skips the ~0.3 s of "
        "imports. Commands run as before when no server runs or ADAPTARM_NO_SERVER is set.",
    )
    g = s.add_mutually_exclusive_group()
    g.add_argument("--detach", action="store_true", help="start in the background and return once it answers")
    g.add_argument("--stop", action="store_true", help="stop the running server")
    g.add_argument("--status", action="store_true", help="say whether a server runs (exit 1 if not)")
    s.add_argument(
        "--idle-timeout-s",
        type=float,
        default=3600.0,
        metavar="S",
        help="exit after this many seconds without a command (default 3600)",
    )
    s.set_defaults(func=cmd_serve)


_EXTRA_COMMANDS: list = [
    _add_compare,
    _add_sweep,
    _add_animate,
    _add_inspect,
    _add_estimate,
    _add_calibrate,
    _add_excite,
    _add_serve,
]


def _robot_inputs(spec: str | None) -> dict[str, str | Path | None]:
    """The files a ``--robot`` / ``ROBOT`` argument reads: the file itself and a robot TOML's URDF."""
    if not spec or not Path(spec).is_file():
        return {}
    files: dict[str, str | Path | None] = {"ROBOT": spec}
    if spec.endswith(".toml"):
        from adaptarm.scenario.build import input_files
        from adaptarm.scenario.scenarios import from_dict, read_toml

        raw = read_toml(Path(spec), "robot")
        if isinstance(raw.get("robot"), dict):
            files.update(input_files(from_dict({"robot": raw["robot"]}, source=spec)))
    return files


def _io_paths(args, sc=None, out: Path | None = None) -> tuple[dict, dict, dict]:
    """``(inputs, output files, output folders replaced as a whole)`` of one command line."""
    cmd = args.command
    if cmd == "run":
        from adaptarm.scenario.build import input_files

        ins = {"SCENARIO": args.file, "--from": args.from_dir and Path(args.from_dir) / "scenario.json"}
        if sc is not None:
            ins.update(input_files(sc))
        return ins, {"--log": args.log}, {"--out": out}
    if cmd == "inspect":
        return _robot_inputs(args.robot), {"--scenario-out": args.scenario_out}, {}
    if cmd == "estimate":
        return {"LOG": args.log, **_robot_inputs(args.robot)}, {}, {"--out": args.out}
    if cmd == "excite":
        return _robot_inputs(args.robot), {"--out": args.out}, {}
    if cmd == "animate":
        run = Path(args.run_dir)
        ins = {
            "RUN_DIR/scenario.json": run / "scenario.json",
            "RUN_DIR/timeseries.csv": run / "timeseries.csv",
        }
        return ins, {"--out": args.out or run / "animation.gif"}, {}
    if cmd in ("sweep", "compare"):
        spec = args.file if cmd == "sweep" else args.spec
        folder = Path(args.out) if args.out else Path("runs") / Path(spec).stem
        names = ("results.sqlite",) + (
            ("leaderboard.csv", "leaderboard.md", "leaderboard.png") * (cmd == "compare")
        )
        return {"SPEC": spec}, {f"--out/{n}": folder / n for n in names}, {}
    if cmd == "sweep-report":
        d = Path(args.dir)
        ins = {"DIR/results.sqlite": d / "results.sqlite", "--sweep": args.sweep}
        return ins, {"DIR/results.csv": d / "results.csv", "DIR/sweep.png": d / "sweep.png"}, {}
    if cmd == "bench":
        return {}, {"--json": args.json, "--markdown": args.markdown}, {}
    return {}, {}, {}


def _check_io(args, sc=None, out: Path | None = None) -> None:
    """The one check that no output of a command line is one of its inputs (see ``check_apart``)."""
    from adaptarm.output.outputs import check_apart

    check_apart(*_io_paths(args, sc, out))


def _quiet_stdout() -> None:
    """Point stdout at /dev/null after the reader went away, so the exit flush raises nothing."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):  # stdout is not a file descriptor (tests capture it)
        pass


def _on_sigterm(signum, frame) -> None:
    raise Terminated()


def _one_line_warning(message, category, filename, lineno, line=None) -> str:
    return f"adaptarm: warning: {message}\n"


def main(argv: list[str] | None = None, *, _server: bool = False) -> int:
    """Run one command (``argv``, default ``sys.argv[1:]``) in this process; its exit status."""
    import contextlib
    import signal
    import threading
    import warnings

    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _on_sigterm)
    else:
        previous = None
    try:  # from the first import on, so that Ctrl-C or SIGTERM at start-up also ends in one line
        # A loader's note (a mimic group locked, ...) is one line, as errors are, and said once
        # (a sweep loads the robot file for every run).
        formatwarning, warnings.formatwarning = warnings.formatwarning, _one_line_warning
        from threadpoolctl import threadpool_limits

        args = (_PARSER[0] if _server and _PARSER else make_parser()).parse_args(argv)
        # adaptarm's matrices are tiny: BLAS threads only spin and steal cores from workers.
        if args.command != "run":  # run checks once its scenario names every input
            _check_io(args)
        # A command forked by `adaptarm serve` inherits the server's limit (set before NumPy loaded).
        limits = contextlib.nullcontext() if _server else threadpool_limits(limits=1)
        with limits, warnings.catch_warnings():
            warnings.simplefilter("once", UserWarning)
            warnings.filterwarnings("ignore", message=r".*published value kept.*")
            code = int(args.func(args) or 0)
        sys.stdout.flush()  # inside the handlers: `adaptarm ... | head` closing the pipe is not a traceback
        return code
    except BrokenPipeError:
        _quiet_stdout()
        return 141  # 128 + SIGPIPE, as a shell tool killed by the closed pipe
    except ConfigError as exc:
        print(f"adaptarm: error: {exc}", file=sys.stderr)
        return 2
    except AdaptarmError as exc:
        print(f"adaptarm: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # a file-system failure not caught closer to its cause
        where = f": {exc.filename}" if exc.filename else ""
        print(f"adaptarm: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        print("adaptarm: interrupted; completed outputs were kept", file=sys.stderr)
        return 143 if isinstance(exc, Terminated) else 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        if "formatwarning" in locals():
            warnings.formatwarning = formatwarning


def _s(t: float | None) -> str:
    return "never" if t is None else f"{t:.3f} s"
