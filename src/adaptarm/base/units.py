"""Unit conversions, named by direction. Inside adaptarm everything is SI and radians;
degrees appear only at the edges (scenario keys ``*_deg``, reports, plots)."""

from __future__ import annotations

import math

__all__ = ["DEG_PER_RAD", "RAD_PER_DEG"]

RAD_PER_DEG = math.pi / 180.0  # degrees -> radians: angle_rad = angle_deg * RAD_PER_DEG
DEG_PER_RAD = 180.0 / math.pi  # radians -> degrees: angle_deg = angle_rad * DEG_PER_RAD
