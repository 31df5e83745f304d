"""What people look at: the response figure, notebook views, the GIF and the 3D page."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import adaptarm
from adaptarm.cli import main
from adaptarm.output.plotting import parameter_unit

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def adaptive_run():
    sc = adaptarm.load_scenario(
        ROOT / "scenarios" / "egeland-puma560-p4.toml", {"simulation.duration_s": 1.0}
    )
    return adaptarm.run(sc)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("views") / "run"
    args = ["run", str(ROOT / "scenarios" / "egeland-load-change.toml"), "--out", str(out)]
    assert main([*args, "--set", "simulation.duration_s=4.0", "--no-plot"]) == 0
    return out


@pytest.mark.parametrize(
    "name, unit",
    [("m_kg", "kg"), ("mcx_kgm", "kg m"), ("mcz_kgm", "kg m"), ("Ixx", "kg m²"), ("Iyz", "kg m²")],
)
def test_parameter_units_follow_their_names(name, unit):
    assert parameter_unit(name) == unit


def test_the_figure_names_joints_draws_torque_limits_and_labels_units(adaptive_run):
    fig = adaptive_run.plot()
    axes = fig.axes
    labels = [t.get_text() for t in axes[0].get_legend().get_texts()]
    assert labels == list(adaptive_run.robot.joint_names)
    torque = axes[2]
    limits = np.asarray(adaptive_run.robot.torque_limits_Nm)
    hlines = sorted(
        {round(float(ln.get_ydata()[0]), 9) for ln in torque.get_lines() if len(set(ln.get_ydata())) == 1}
    )
    assert hlines == sorted({round(s * float(x), 9) for x in limits for s in (1, -1)})
    # the scale comes from the torques and the limits they approach, not from far-away limits
    peak = np.max(np.abs(adaptive_run.tau))
    assert (
        torque.get_ylim()[1] <= max(peak, *limits[np.max(np.abs(adaptive_run.tau), 0) >= 0.5 * limits]) * 1.2
    )
    ylabels = [ax.get_ylabel() for ax in axes]
    assert all("[" in y and "]" in y for y in ylabels), ylabels
    assert ylabels[3:] == ["estimate [kg]", "estimate [kg m]"]
    est = axes[3]
    true_lines = [ln for ln in est.get_lines() if ln.get_linestyle() == ":"]
    assert len(true_lines) == 1 and np.allclose(
        true_lines[0].get_ydata(), adaptive_run.signals["theta_true"][:, 0]
    )


def test_repr_is_one_short_line(adaptive_run):
    text = repr(adaptive_run)
    assert "\n" not in text and len(text) < 300 and "array(" not in text
    assert text.startswith(
        f"<SimResult egeland_pv on puma560: {adaptive_run.status}, 501 samples over 1 s, 6 joints"
    )


def test_repr_html_has_the_summary_the_joints_and_the_figure(adaptive_run):
    page = adaptive_run._repr_html_()
    assert page.count("<table>") == 2 and 'src="data:image/png;base64,' in page
    for name in adaptive_run.robot.joint_names:
        assert f"<th>{name}</th>" in page
    assert "m_kg</td><td>" in page and "(true 2)" in page


def test_to_pandas_is_indexed_by_time_with_joint_names(adaptive_run):
    df = adaptive_run.to_pandas()
    assert df.index.name == "t_s" and np.array_equal(df.index.to_numpy(), adaptive_run.t)
    j = adaptive_run.robot.joint_names[1]
    np.testing.assert_array_equal(df[f"q_rad[{j}]"].to_numpy(), adaptive_run.q[:, 1])
    np.testing.assert_array_equal(df[f"tau_Nm[{j}]"].to_numpy(), adaptive_run.tau[:, 1])
    for k, name in enumerate(adaptive_run.parameter_names):
        np.testing.assert_array_equal(
            df[f"theta_hat[{name}]"].to_numpy(), adaptive_run.signals["theta_hat"][:, k]
        )
    assert df.shape[1] == adaptive_run.columns()[1].shape[1] - 1  # every column but t_s


def test_the_gif_shows_the_payload_only_while_it_is_carried(run_dir, tmp_path):
    from PIL import Image

    out = tmp_path / "a.gif"
    assert main(["animate", str(run_dir), "--out", str(out), "--frames", "20"]) == 0
    gif = Image.open(out)
    assert gif.n_frames == 20

    def orange(k):
        gif.seek(k)
        rgb = np.asarray(gif.convert("RGB"), dtype=int)
        rgb = rgb[: int(0.78 * rgb.shape[0])]  # the views, not the legend under them
        return int(np.sum((rgb[..., 0] > 200) & (abs(rgb[..., 1] - 127) < 40) & (rgb[..., 2] < 80)))

    counts = [orange(k) for k in range(20)]
    # the load-change scenario drops the payload at 2.5 s: frames after it have no orange square
    assert max(counts) > 20 and counts[-1] == 0, counts


def _chromium():
    import test_report_html

    return test_report_html._chromium(), test_report_html.CHROME_FLAGS


def test_animate_3d_writes_a_page_that_draws_in_a_browser(run_dir, tmp_path):
    out = tmp_path / "run.html"
    assert main(["animate", str(run_dir), "--3d", "--out", str(out), "--frames", "40"]) == 0
    page = out.read_text()
    assert "http://" not in page.replace("http://www.w3.org", "") and "MeshCat.Viewer" in page
    chrome, flags = _chromium()
    shot = tmp_path / "shot.png"
    res = subprocess.run(
        [
            chrome,
            *flags,
            "--enable-unsafe-swiftshader",
            "--use-angle=swiftshader",
            f"--user-data-dir={tmp_path / 'profile'}",
            "--enable-logging=stderr",
            "--v=0",
            "--virtual-time-budget=3000",
            "--window-size=800,600",
            f"--screenshot={shot}",
            out.as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )
    console = [ln for ln in res.stderr.splitlines() if ":CONSOLE" in ln]
    errors = [ln for ln in console if "Uncaught" in ln or "Error" in ln.split('"', 1)[-1][:40]]
    assert errors == [], errors
    from PIL import Image

    img = np.asarray(Image.open(shot).convert("RGB"), dtype=float)
    assert img.std() > 10  # the canvas is drawn (sky, grid and the arm)
    grey = (np.abs(img[..., 0] - img[..., 2]) < 25) & (img[..., 0] > 60) & (img[..., 0] < 200)
    assert grey.sum() > 200  # the arm's grey capsules are on screen


def test_animate_3d_refuses_a_non_html_out(run_dir, tmp_path, capsys):
    assert main(["animate", str(run_dir), "--3d", "--out", str(tmp_path / "x.gif")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and ".html" in err[0]
    assert not list(tmp_path.iterdir())


def test_the_estimate_has_notebook_views(tmp_path):
    from adaptarm.identification.estimate import EstimateOptions, estimate, load_robot

    run = tmp_path / "run"
    log = tmp_path / "log.csv"
    sc = ["run", str(ROOT / "scenarios" / "egeland-velocity.toml"), "--out", str(run), "--no-plot"]
    assert main([*sc, "--log", str(log), "--set", "measurement.torque_noise_std_Nm=0.05"]) == 0
    est = estimate(log, load_robot("egeland3"), EstimateOptions(params="mass", methods=("wls", "rls")))
    text = repr(est)
    assert text.startswith("<Estimate of egeland3: mass ") and "\n" not in text
    df = est.to_pandas()
    assert list(df.columns) == ["method", "parameter", "estimate", "std"]
    assert set(df["method"]) == {"wls", "rls"} and set(df["parameter"]) == {"m_kg"}
    wls = df[df["method"] == "wls"].iloc[0]
    assert wls["estimate"] == est.record["theta_hat"][0] and wls["std"] == est.record["theta_std"][0]
    page = est._repr_html_()
    assert "<table>" in page and f"{est.record['theta_hat'][0]:.6g}" in page


def _stderr_through_a_terminal(args: list[str], cwd: Path) -> tuple[int, str]:
    """Run the CLI with stderr on a pseudo-terminal (as a user sees it); its exit code and stderr."""
    import fcntl
    import os
    import pty
    import struct
    import sys
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # a terminal has a size
    proc = subprocess.Popen(
        [sys.executable, "-m", "adaptarm.cli", *args], cwd=cwd, stdout=subprocess.DEVNULL, stderr=slave
    )
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:  # the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    return proc.wait(), b"".join(chunks).decode("utf-8", "replace")


@pytest.mark.parametrize("command", ["excite", "animate", "estimate"])
def test_long_commands_show_progress_on_a_terminal_and_nothing_otherwise(command, run_dir, tmp_path):
    if command == "excite":
        args = ["excite", "egeland3", "--duration-s", "4", "--iterations", "3", "--out", "t.csv"]
        unit = "iteration"
    elif command == "estimate":
        log = tmp_path / "log.csv"
        sc = str(ROOT / "scenarios" / "egeland-velocity.toml")
        assert main(["run", sc, "--out", str(tmp_path / "r"), "--no-plot", "--log", str(log)]) == 0
        args = ["estimate", str(log), "--robot", "egeland3", "--params", "mass", "--method", "all"]
        args += ["--out", "est"]
        unit = "stage"
    else:
        args = ["animate", str(run_dir), "--out", "a.gif", "--frames", "8"]
        unit = "frame"
    code, err = _stderr_through_a_terminal(args, tmp_path)
    assert code == 0, err
    assert command in err and unit in err  # the tqdm bar: "excite: 100%|...| 3/3 [...iteration/s]"
    quiet = subprocess.run(
        [sys.executable, "-m", "adaptarm.cli", *args], cwd=tmp_path, capture_output=True, text=True
    )
    assert quiet.returncode == 0 and unit not in quiet.stderr  # not a terminal: silent
