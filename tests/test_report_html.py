"""The HTML report in a real headless browser, and the animation of a saved run."""

import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from adaptarm.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _chromium() -> str:
    """Find Chromium; install it from Debian's packages if we can; else skip with the reason."""
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    if os.geteuid() != 0 or not shutil.which("apt-get"):
        pytest.skip("Chromium is not installed and cannot be installed here (needs root and apt-get)")
    try:
        subprocess.run(["apt-get", "update", "-qq"], check=True, capture_output=True, timeout=600)
        subprocess.run(
            ["apt-get", "install", "-y", "-qq", "chromium"],
            check=True,
            capture_output=True,
            timeout=900,
            env=os.environ | {"DEBIAN_FRONTEND": "noninteractive"},
        )
    except (subprocess.SubprocessError, OSError) as exc:
        pytest.skip(f"could not install Chromium from Debian's packages: {exc}")
    path = shutil.which("chromium")
    if not path:
        pytest.skip("apt-get installed no chromium binary")
    return path


CHROME_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
]


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    assert main(["reproduce", "--out", str(out), "--only", "egeland1987"]) == 0
    return out / "report.html"


def test_report_html_renders_with_visible_figures(report, tmp_path):
    chrome = _chromium()
    profile = tmp_path / "profile"
    base = [chrome, *CHROME_FLAGS, f"--user-data-dir={profile}"]
    dom = subprocess.run([*base, "--dump-dom", report.as_uri()], capture_output=True, text=True, timeout=120)
    m = re.search(r'data-images-loaded="(\d+)/(\d+)"', dom.stdout)
    assert m, "the page's load script did not run"
    loaded, total = int(m.group(1)), int(m.group(2))
    assert total >= 4 and loaded == total
    shot = tmp_path / "report.png"
    subprocess.run(
        [*base, f"--screenshot={shot}", "--window-size=1200,2400", report.as_uri()],
        capture_output=True,
        timeout=120,
    )
    from PIL import Image

    img = np.asarray(Image.open(shot).convert("L"), dtype=float)
    assert img.shape[0] >= 1000 and img.std() > 10  # not a blank page
    assert "Egeland (1987)" in report.read_text()


def test_report_html_has_contents_and_no_clipped_figure_text(report, tmp_path):
    chrome = _chromium()
    base = [chrome, *CHROME_FLAGS, f"--user-data-dir={tmp_path / 'profile'}"]
    dom = subprocess.run(
        [*base, "--dump-dom", report.as_uri()], capture_output=True, text=True, timeout=120
    ).stdout
    heads = re.findall(r"<h2 id=\"([^\"]+)\"", dom)
    toc = re.findall(r'<nav class="toc">(.*?)</nav>', dom, flags=re.S)
    assert heads and len(toc) == 1
    assert all(f'href="#{h}"' in toc[0] for h in heads), (heads, toc)
    m = re.search(r'data-texts-clipped="(\d+)"', dom)
    assert m and m.group(1) == "0", "a figure's title runs past the image's edge"
    caps = re.search(r'data-captions="(\d+)/(\d+)"', dom)
    assert caps and int(caps.group(2)) >= 4 and caps.group(1) == caps.group(2), (
        "a caption only repeats the alt text"
    )
    for _alt, cap in re.findall(r'<img alt="([^"]*)".*?<figcaption>(.*?)</figcaption>', dom, flags=re.S):
        assert len(cap) > 60 and cap.rstrip().endswith("."), cap  # a sentence, not a label


def test_the_title_fitter_wraps_what_would_be_clipped():
    from adaptarm.output.plotting import figure, fit_titles, text_extents_px

    fig, ax = figure(1, 1, width=3.0)
    fig.suptitle("a title that is much wider than a three-inch figure can show at this font size, by far")
    ax[0, 0].set_title("and an axes title that is also too long for its panel")
    from adaptarm.output.plotting import SAVE_DPI

    width = fig.bbox.width * SAVE_DPI / fig.dpi
    assert any(b - a > width for a, b in text_extents_px(fig))  # before: wider than the image
    fit_titles(fig)
    assert all(b - a <= width for a, b in text_extents_px(fig))


def test_report_html_is_self_contained(report):
    html = report.read_text()
    assert "http://" not in html and "https://" not in html
    assert html.count("data:image/png;base64,") >= 4


@pytest.mark.parametrize("scenario", ["egeland-position", "kim-shin-step"])
def test_animate_a_run_of_each_paper_scenario(tmp_path, scenario):
    run = tmp_path / scenario
    assert (
        main(
            [
                "run",
                str(ROOT / "scenarios" / f"{scenario}.toml"),
                "--out",
                str(run),
                "--set",
                "simulation.duration_s=1.0",
            ]
        )
        == 0
    )
    assert main(["animate", str(run), "--frames", "12"]) == 0
    from PIL import Image

    gif = Image.open(run / "animation.gif")
    assert gif.n_frames == 12
    first = np.asarray(gif.convert("L"), dtype=float)
    gif.seek(11)
    last = np.asarray(gif.convert("L"), dtype=float)
    assert np.abs(first - last).max() > 0  # the arm moved and the clock advanced


def test_animate_errors(tmp_path):
    assert main(["animate", str(tmp_path)]) == 2
    (tmp_path / "scenario.json").write_text("{}")
    (tmp_path / "timeseries.csv").write_text("t_s\n0\n")
    assert main(["animate", str(tmp_path), "--out", str(tmp_path / "x.avi")]) == 2
