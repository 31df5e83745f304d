"""The machine a figure was measured on, named as reports and docs print it."""

from __future__ import annotations

import platform
from pathlib import Path

__all__ = ["cpu_model"]


def cpu_model() -> str:
    """The CPU's model name (Linux: ``/proc/cpuinfo``), else what :mod:`platform` knows.

    Timings and, before adaptarm pinned them down, even some results (docs/kim_shin1983.md, "How
    sharp the map is") depend on the CPU, so every generated figure names it.
    """
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()
