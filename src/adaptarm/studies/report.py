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
    cpu = platform.processor() or platform.machine()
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
    md = "\n".join(header + body)
    md_path = out_dir / "report.md"
    atomic_write_text(md_path, md)
    html_path = out_dir / "report.html"
    atomic_write_text(html_path, markdown_to_html(md, out_dir))
    return md_path, html_path


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;
color:#222;line-height:1.45} table{border-collapse:collapse;margin:0.8em 0;font-size:0.9em}
th,td{border:1px solid #ccc;padding:3px 8px;text-align:right} th{background:#f3f3f3} td:first-child{text-align:left}
img{max-width:100%;border:1px solid #eee;margin:0.5em 0} h1{border-bottom:2px solid #333}
h2{border-bottom:1px solid #aaa;margin-top:2em} code{background:#f4f4f4;padding:0 3px}
.meta{color:#555;font-size:0.9em}
"""


def _inline(text: str) -> str:
    t = html.escape(text)
    t = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", t)
    t = re.sub(r"`([^`]+)`", r"<code>\1</code>", t)
    return t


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
            out.append(f"<h{level}>{_inline(line[level:].strip())}</h{level}>")
        elif line.startswith("!["):
            flush()
            m = re.match(r"!\[(.*?)\]\((.*?)\)", line)
            if m:
                p = base / m.group(2)
                if p.is_file():
                    data = base64.b64encode(p.read_bytes()).decode()
                    out.append(
                        f"<figure><img alt='{html.escape(m.group(1))}' src='data:image/png;base64,{data}'>"
                        f"<figcaption>{_inline(m.group(1))}</figcaption></figure>"
                    )
                else:
                    out.append(f"<p><em>missing figure {html.escape(m.group(2))}</em></p>")
        elif line.startswith("|"):
            flush()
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
    # Records how many figures decoded, for the headless-browser test and for readers.
    out.append(
        "<script>window.addEventListener('load',function(){var a=Array.prototype.slice.call(document.images);"
        "document.body.setAttribute('data-images-loaded',a.filter(function(i){return i.complete&&"
        "i.naturalWidth>0;}).length+'/'+a.length);});</script>"
    )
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
