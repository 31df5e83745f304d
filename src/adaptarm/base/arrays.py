"""Array shapes shared by every layer: a time-major block as a table of rows.

A run's logs are time-major, ``(N,)`` or ``(N, k, ...)`` over its N samples, and N may be 0 (a
run that diverged in its pre-roll logs no sample). ``x.reshape(len(x), -1)`` fails on such a
block, since ``-1`` cannot be inferred from a size of 0; :func:`as_rows` names the columns
explicitly, so every writer and metric takes zero rows as it takes many.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["as_rows"]


def as_rows(x: Any) -> Any:
    """``x`` (an ndarray, ``(N,)`` or ``(N, k, ...)``) as ``(N, k * ...)``, a view where NumPy allows; zero rows too.

    Raises
    ------
    ValueError
        ``x`` is a scalar (0-D): it has no rows.
    """
    if x.ndim == 0:
        raise ValueError("a scalar has no rows: each block needs one row per sample")
    return x.reshape(x.shape[0], math.prod(x.shape[1:]))
