"""``adaptarm reproduce``: run the paper experiments and write ``report.md`` and ``report.html``."""

from __future__ import annotations

import base64
import datetime as _dt
import html
import os
import platform
import re
import time
from collections.abc import Callable
from pathlib import Path

from adaptarm.base.machine import cpu_model
from adaptarm.base.version import __version__
from adaptarm.output.io import atomic_write_text
from adaptarm.studies.experiments import Section

__all__ = [
    "EXPERIMENTS",
    "extra_sections",
    "machine_line",
    "markdown_to_html",
    "reproduce",
    "run_experiments",
    "write_report",
]

EXPERIMENTS: dict[str, str] = {
    "egeland1987": "adaptarm.studies.experiments.egeland1987",
    "kim_shin1983": "adaptarm.studies.experiments.kim_shin1983",
}


def machine_line() -> str:
    """One line describing this machine."""
    try:
        import numpy as np

        blas = ""
        cfg = np.show_config(mode="dicts") if hasattr(np, "show_config") else None
        if isinstance(cfg, dict):
            blas = cfg.get("Build Dependencies", {}).get("blas", {}).get("name", "")
    except Exception:  # noqa: BLE001 - purely informational
        blas = ""
    cpu = cpu_model()
    return (
        f"{platform.node() or 'host'}: {cpu}, {os.cpu_count()} cores, Python {platform.python_version()}"
        + (f", BLAS {blas}" if blas else "")
    )


def run_experiments(
    out_dir: Path, names: list[str] | None = None, progress: Callable[[str], None] | None = None
) -> list[Section]:
    """Run the named experiments (default all) and return their sections."""
    import importlib

    sections = []
    for name in names or list(EXPERIMENTS):
        sections.append(importlib.import_module(EXPERIMENTS[name]).run(out_dir))
        if progress:
            progress(name)  # called when the experiment is done
    return sections


def extra_sections(out_dir: Path) -> list[Section]:
    """Sections that are not paper experiments but belong in the report (Table IV)."""
    from adaptarm.studies.bench import table4_section

    return [table4_section()]


def write_report(out_dir: Path, sections: list[Section], wall_time_s: float) -> tuple[Path, Path]:
    """Write ``report.md`` and a self-contained ``report.html``; return both paths."""
    now = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    header = [
        "# adaptarm: paper reproductions",
        "",
        f"adaptarm {__version__} | {now} | {machine_line()} | wall time {wall_time_s:.1f} s",
        "",
        "Every number below was produced by this run of `adaptarm reproduce` (`make run`).",
        "",
    ]
    body = []
    for s in sections:
        body += [f"## {s.title}", "", s.markdown, ""]
    md = "\n".join(header + table_of_contents(body) + body)
    md_path = out_dir / "report.md"
    atomic_write_text(md_path, md)
    html_path = out_dir / "report.html"
    atomic_write_text(html_path, markdown_to_html(md, out_dir))
    return md_path, html_path


def slug(title: str) -> str:
    """The anchor of a heading: lower case, words joined by hyphens."""
    return re.sub(r"[^a-z0-9]+", "-", title.lower()).strip("-")


def table_of_contents(lines: list[str]) -> list[str]:
    """A markdown list of links to the ``##`` and ``###`` headings of ``lines``."""
    out = ["**Contents**", ""]
    for line in lines:
        m = re.match(r"^(#{2,3}) (.+)$", line)
        if m:
            indent = "  " * (len(m.group(1)) - 2)
            out.append(f"{indent}- [{m.group(2)}](#{slug(m.group(2))})")
    return [*out, ""]


def _figure_html(alt: str, path: Path, caption: str | None) -> str:
    """An embedded figure: alt text for the image, a caption of its own, the texts' extents."""
    from PIL import Image

    data = base64.b64encode(path.read_bytes()).decode()
    with Image.open(path) as im:
        extents = im.info.get("adaptarm:text_extents_px", "[]")
    return (
        f"<figure><img alt='{html.escape(alt)}' data-text-extents='{html.escape(extents)}' "
        f"src='data:image/png;base64,{data}'><figcaption>{_inline(caption or alt)}</figcaption></figure>"
    )


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;
color:#222;line-height:1.45} table{border-collapse:collapse;margin:0.8em 0;font-size:0.9em}
th,td{border:1px solid #ccc;padding:3px 8px;text-align:right} th{background:#f3f3f3} td:first-child{text-align:left}
img{max-width:100%;border:1px solid #eee;margin:0.5em 0} h1{border-bottom:2px solid #333}
h2{border-bottom:1px solid #aaa;margin-top:2em} code{background:#f4f4f4;padding:0 3px}
.meta{color:#555;font-size:0.9em} figcaption{color:#444;font-size:0.9em;max-width:60em}
nav.toc{background:#fafafa;border:1px solid #ddd;padding:0.5em 1.5em;margin:1em 0} nav.toc ul{margin:0.2em 0}
"""


def _inline(text: str) -> str:
    t = html.escape(text)
    t = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", t)
    t = re.sub(r"`([^`]+)`", r"<code>\1</code>", t)
    return t


def _table_html(lines: list[str], i: int, out: list[str]) -> int:
    """Render the pipe table starting at line ``i`` into ``out``; return the line after it."""
    rows = []
    while i < len(lines) and lines[i].startswith("|"):
        rows.append([c.strip() for c in lines[i].strip().strip("|").split("|")])
        i += 1
    out.append("<table>")
    for k, row in enumerate(rows):
        if k == 1 and all(set(c) <= set("-: ") for c in row):
            continue
        tag = "th" if k == 0 else "td"
        out.append("<tr>" + "".join(f"<{tag}>{_inline(c)}</{tag}>" for c in row) + "</tr>")
    out.append("</table>")
    return i


# Records how many figures decoded, how many have a text past their edges and how many have a
# caption of their own, for the headless-browser test and for readers.
_LOAD_SCRIPT = (
    "<script>window.addEventListener('load',function(){var a=Array.prototype.slice.call(document.images);"
    "document.body.setAttribute('data-images-loaded',a.filter(function(i){return i.complete&&"
    "i.naturalWidth>0;}).length+'/'+a.length);"
    # a text of a figure is clipped when it reaches past the image's own edges
    "var clipped=a.filter(function(i){var e=JSON.parse(i.getAttribute('data-text-extents')||'[]');"
    "return e.some(function(x){return x[0]<0||x[1]>i.naturalWidth;});}).length;"
    "document.body.setAttribute('data-texts-clipped',String(clipped));"
    "var caps=Array.prototype.slice.call(document.querySelectorAll('figure')).filter(function(f){"
    "var im=f.querySelector('img'),c=f.querySelector('figcaption');return c&&im&&c.textContent.trim()"
    "!==im.alt.trim();}).length;document.body.setAttribute('data-captions',caps+'/'+"
    "document.querySelectorAll('figure').length);});</script>"
)


def markdown_to_html(md: str, base: Path) -> str:
    """Render the report's markdown subset (headings, paragraphs, tables, images) to HTML.

    Images are embedded as base64 data URIs, so the file needs no network and no folder.
    """
    out = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>adaptarm report</title>",
        f"<style>{_CSS}</style></head><body>",
    ]
    lines = md.splitlines()
    i = 0
    para: list[str] = []

    def flush():
        if para:
            out.append("<p>" + _inline(" ".join(para)) + "</p>")
            para.clear()

    while i < len(lines):
        line = lines[i]
        if line.startswith("#"):
            flush()
            level = len(line) - len(line.lstrip("#"))
            title = line[level:].strip()
            out.append(f"<h{level} id='{slug(title)}'>{_inline(title)}</h{level}>")
        elif line == "**Contents**":
            flush()
            i += 2  # the blank line after the label
            items = []
            while i < len(lines) and lines[i].lstrip().startswith("- ["):
                m = re.match(r"^( *)- \[(.+)\]\(#(.+)\)$", lines[i])
                cls = " class='sub'" if m.group(1) else ""
                items.append(f"<li{cls}><a href='#{m.group(3)}'>{_inline(m.group(2))}</a></li>")
                i += 1
            out.append("<nav class='toc'><strong>Contents</strong><ul>" + "".join(items) + "</ul></nav>")
            continue
        elif line.startswith("!["):
            flush()
            m = re.match(r'!\[(.*?)\]\((\S*?)(?: "(.*)")?\)', line)
            if m:
                p = base / m.group(2)
                if p.is_file():
                    out.append(_figure_html(m.group(1), p, m.group(3)))
                else:
                    out.append(f"<p><em>missing figure {html.escape(m.group(2))}</em></p>")
        elif line.startswith("|"):
            flush()
            i = _table_html(lines, i, out)
            continue
        elif not line.strip():
            flush()
        elif line.startswith("adaptarm ") and " | " in line:
            flush()
            out.append(f"<p class='meta'>{_inline(line)}</p>")
        else:
            para.append(line)
        i += 1
    flush()
    out.append(_LOAD_SCRIPT)
    out.append("</body></html>")
    return "\n".join(out)


def reproduce(
    out_dir: Path, names: list[str] | None = None, progress: Callable[[str], None] | None = None
) -> Path:
    """Run the experiments and write the report; returns the markdown path."""
    t0 = time.perf_counter()
    out_dir.mkdir(parents=True, exist_ok=True)
    sections = run_experiments(out_dir, names, progress)
    if names is None:
        sections += extra_sections(out_dir)
    md_path, _ = write_report(out_dir, sections, time.perf_counter() - t0)
    return md_path
